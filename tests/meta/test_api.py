"""The public API: every name in an ``__all__`` exists, is documented and typed, and is on the API page."""
from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

import i2f_tutorial

ROOT = Path(__file__).resolve().parents[2]
MODULES = [m for m in i2f_tutorial.__all__ if m != "__version__"]
SUBMODULES = ["experiments.profiles", "experiments.cache", "experiments.runner", "experiments.base", "experiments.scoring",
              "experiments.robot_spec", "experiments.executors", "experiments.jobs",
              "experiments.reference", "experiments.forward_use", "kernels.registry"]


def _public(module):
    for name in module.__all__:
        assert hasattr(module, name), f"{module.__name__}.__all__ names {name!r}, which does not exist"
        yield name, getattr(module, name)


def _library_members(cls):
    """``name -> (defining class, raw member)`` over the MRO, the nearest definition first, for the library's classes.

    Inherited methods count: ``InverseDynamicsGP.fit`` is ``PerJointGP.fit``. Members a library class inherits
    from outside the library (``torch.nn.Module``, ``object``) are not the library's to annotate.
    """
    members = {}
    for klass in cls.__mro__:
        for name, member in vars(klass).items():
            members.setdefault(name, (klass, member))
    return {name: (klass, member) for name, (klass, member) in members.items()
            if klass.__module__.split(".")[0] == "i2f_tutorial"}


def _callables(obj):
    """The object itself (a function) or a class with its public methods (inherited too) defined in the library."""
    if inspect.isclass(obj):
        for name, (klass, member) in _library_members(obj).items():
            func = getattr(member, "__func__", member)
            if (name == "__init__" or not name.startswith("_")) and (
                    inspect.isfunction(member) or isinstance(member, (classmethod, staticmethod))) and (
                    # typing.Protocol classes carry typing's own placeholder __init__
                    getattr(func, "__module__", "").startswith("i2f_tutorial")):
                yield getattr(member, "__func__", member)
    elif inspect.isfunction(obj):
        yield obj


def _where(fn):
    """``module.py:line`` of a function, for the failure message."""
    try:
        return f"{Path(inspect.getsourcefile(fn)).relative_to(ROOT)}:{inspect.getsourcelines(fn)[1]}"
    except (TypeError, OSError, ValueError):
        return fn.__module__


@pytest.mark.parametrize("name", MODULES + SUBMODULES)
def test_public_names_are_documented_and_typed(name):
    module = importlib.import_module(f"i2f_tutorial.{name}")
    assert module.__doc__ and module.__doc__.strip(), f"{name} has no module docstring"
    missing = []
    for attr, obj in _public(module):
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        if getattr(obj, "__module__", "").split(".")[0] != "i2f_tutorial":
            continue
        if not (obj.__doc__ and obj.__doc__.strip()):
            missing.append(f"{attr}: no docstring")
        for fn in _callables(obj):
            sig = inspect.signature(fn)
            label = attr if inspect.isfunction(obj) else f"{attr}.{fn.__name__}"
            untyped = [p.name for p in sig.parameters.values()
                       if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
                       and p.annotation is inspect.Parameter.empty]
            if untyped:
                missing.append(f"{label} ({fn.__qualname__}, {_where(fn)}): untyped parameters {untyped}")
            if sig.return_annotation is inspect.Signature.empty and fn.__name__ != "__init__":
                missing.append(f"{label} ({fn.__qualname__}, {_where(fn)}): no return annotation")
    assert not missing, "\n".join(missing)


def test_api_page_is_generated_from_all():
    page = (ROOT / "book" / "api.md").read_text()
    for name in MODULES:
        block = re.search(rf"\.\. automodule:: i2f_tutorial\.{name}\n((?:   :.*\n)*)", page)
        assert block, f"book/api.md does not document i2f_tutorial.{name}"
        assert re.search(r"   :members:\n", block.group(1)), f"i2f_tutorial.{name}: use a bare :members: (it honours __all__)"
    assert not re.search(r":members: \w", page), "members listed by hand on the API page"
