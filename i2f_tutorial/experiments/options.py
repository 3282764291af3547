"""Typed experiment options: a frozen dataclass per experiment, validated when it is built.

An experiment with options sets ``Options`` (a subclass of :class:`ExperimentOptions`) on its class;
``ExperimentConfig.options`` (a plain dict in the profiles) overrides any of the defaults, and
:meth:`Experiment.options <i2f_tutorial.experiments.Experiment.options>` builds the instance:
an unknown name or a bad value raises ``ValueError`` before anything is computed. Every option, with
its default, enters the cache key (:meth:`ExperimentOptions.key`, tuples as lists), except the options
an experiment added later (:attr:`ExperimentOptions.key_if_changed`), which enter it only when they
differ from their defaults: the cached runs made before them keep their keys. The values are
kept as given (an ``int`` stays an ``int``), so equal configurations keep equal keys.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from types import MappingProxyType
from typing import Any, ClassVar, Mapping

__all__ = ["ExperimentOptions", "check_positive_int", "check_positive_number", "check_nonnegative_number"]


@dataclasses.dataclass(frozen=True)
class ExperimentOptions:
    """Base of the experiments' options (subclasses add fields with defaults and check them in ``__post_init__``).

    Attributes:
        key_if_changed: names of options that enter the cache key only when set to something other
            than their defaults (options added after runs were cached under keys without them); a
            subclass lists its own, its bases' count too.
    """

    key_if_changed: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def of(cls, experiment: str, options: Mapping[str, Any]) -> "ExperimentOptions":
        """The defaults updated by ``options`` (``ExperimentConfig.options``).

        Raises:
            ValueError: a name that is not an option of ``experiment`` (the message lists the known
                ones), or a bad value.
        """
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ValueError(f"unknown {experiment} options {unknown}; known: {sorted(known)}")
        return cls(**options)

    @classmethod
    def defaults(cls) -> Mapping[str, Any]:
        """The options and their defaults, read-only."""
        return MappingProxyType(cls().as_dict())

    def as_dict(self) -> dict:
        """Every option by name, as given."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def key(self) -> dict:
        """The options as the cache key holds them: every option with its default (those of
        :attr:`key_if_changed`, of this class and of its bases, only when changed), tuples as lists."""
        d = self.as_dict()
        later = dict.fromkeys(n for c in type(self).__mro__ for n in c.__dict__.get("key_if_changed", ()))
        for name in later:
            if d[name] == getattr(type(self)(), name):
                del d[name]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def check_positive_int(name: str, value: Any) -> None:
    """Raises ValueError unless ``value`` is a positive integer (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"options[{name!r}] must be a positive integer, got {value!r}")


def check_positive_number(name: str, value: Any) -> None:
    """Raises ValueError unless ``value`` is a finite positive number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"options[{name!r}] must be a positive number, got {value!r}")


def check_nonnegative_number(name: str, value: Any) -> None:
    """Raises ValueError unless ``value`` is a finite non-negative number."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"options[{name!r}] must be a non-negative number, got {value!r}")
