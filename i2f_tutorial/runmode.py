"""The smoke switch: one place that says whether the code runs at reduced size.

The test command sets the environment variable ``I2F_SMOKE=1`` for nbmake, so every
notebook (and the experiment runner's default profile) shrinks its sizes. Read it
through :func:`smoke_mode` at call time, never copy it into a module constant.
"""
from __future__ import annotations

import os
from typing import TypeVar

_T = TypeVar("_T")

__all__ = ["smoke_mode", "pick", "ENV_VAR"]

ENV_VAR = "I2F_SMOKE"
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"", "0", "false", "no", "off"}


def smoke_mode() -> bool:
    """Return True when the code should run at reduced (smoke-test) sizes.

    Reads ``I2F_SMOKE`` each time it is called: ``1/true/yes/on`` mean smoke mode,
    unset or ``0/false/no/off`` mean full size. Any other value raises ``ValueError``
    rather than guessing.
    """
    raw = os.environ.get(ENV_VAR, "").strip().lower()
    if raw in _TRUE:
        return True
    if raw in _FALSE:
        return False
    raise ValueError(f"{ENV_VAR} must be one of 1/true/yes/on or 0/false/no/off, got {raw!r}")


def pick(smoke: _T, full: _T) -> _T:
    """Return ``smoke`` in smoke mode and ``full`` otherwise (for notebook parameter cells)."""
    return smoke if smoke_mode() else full
