"""Checks of a run's arguments, done before anything is computed or written.

The list arguments (settings, estimators, seeds: a list, each value once), the device and the result folder: each refused with
a message that names it, so the command line can print it as one line.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["DEVICES", "as_list", "check_distinct", "check_device", "check_folder"]

#: Devices accepted by the runner.
DEVICES = ("cpu", "cuda")


def as_list(name: str, value: Any, example: str = "[2, 3]") -> list | None:
    """``value`` as a list, for an argument that takes a list (None passes through).

    Raises:
        TypeError: ``value`` is a single value (a number, a string) or a mapping, not a list; the
            message names the argument ``name`` and shows the expected form ``example``.
    """
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise TypeError(f"{name} must be a list, e.g. {name}={example}, got the {type(value).__name__} {value!r}")
    return list(value)


def check_distinct(name: str, values: Sequence[Any], *, each: str = "value", given: Sequence[Any] | None = None) -> None:
    """Refuse repeated values in a list argument, naming the value(s) given more than once.

    Args:
        name: the argument as the caller wrote it, e.g. ``"settings (the dof values)"`` or ``"seeds"``.
        values: the values as compared (canonical, e.g. ``20.0`` read as ``20``).
        each: what one value is, for the expectation (``"dof"``, ``"seed"``).
        given: the values as passed, shown in the message (default: ``values``).
    Raises:
        ValueError: ``"repeated values in <name>: 2 is given 2 times in [2, 2]; expected distinct values, each <each> once"``.
    """
    counts: dict[Any, int] = {}
    for v in values:
        counts[v] = counts.get(v, 0) + 1
    repeated = [(v, k) for v, k in counts.items() if k > 1]
    if repeated:
        which = ", ".join(f"{v!r} is given {k} times" for v, k in repeated)
        shown = list(values if given is None else given)
        raise ValueError(f"repeated values in {name}: {which} in {shown}; expected distinct values, each {each} once "
                         f"(e.g. {list(counts)})")


def check_device(device: str) -> None:
    """Refuse a device the runner cannot use, before any work.

    Raises:
        ValueError: not one of :data:`DEVICES`, or ``"cuda"`` with a torch that sees no CUDA GPU
            (a CPU-only build, or no driver).
    """
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"device 'cuda' asked for, but this torch ({torch.__version__}) sees no CUDA GPU; "
                             "use device 'cpu'")


def check_folder(folder: str | Path, *, probe: bool = True) -> Path:
    """Check that results can be written into ``folder`` before any work is done.

    Args:
        folder: the experiment folder. probe: also create it and write and remove a probe file
            (without: only refuse an existing file, which writes nothing).
    Returns:
        The folder.
    Raises:
        NotADirectoryError: ``folder``, or the first of its parents that exists, is a file.
        OSError: it cannot be created or written into (e.g. PermissionError for a read-only folder).
    """
    folder = Path(folder)
    for p in (folder, *folder.parents):  # the folder, or the first of its parents that exists
        if p.exists():
            if not p.is_dir():
                where = "" if p == folder else f" inside {p}, which"
                raise NotADirectoryError(f"the result folder (out) {folder}{where} is an existing file, not a folder")
            break
    if probe:
        tmp = folder / f".write-probe.tmp-{os.getpid()}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o644)
            try:
                os.write(fd, b"probe")
            finally:
                os.close(fd)
            tmp.unlink()
        except OSError as err:
            raise type(err)(f"cannot write into the result folder (out) {folder}: {err.strerror or err}") from err
    return folder
