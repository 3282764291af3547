"""The size switches: one place that says at which sizes the code runs.

Three profiles of sizes (:mod:`i2f_tutorial.experiments.profiles` holds what each one fixes):

* ``smoke``: toy sizes, for the tests. The test command sets ``I2F_SMOKE=1`` for nbmake, so every
  notebook (and the experiment runner's default profile) shrinks its sizes.
* ``book``: what ``make book`` computes on a reader's machine: the paper's two experiments at the
  paper's sizes, every other study at the smallest size that resolves its claim. The default.
* ``paper``: every experiment at the paper's sizes and statistics (``make reproduce`` computes it,
  ``I2F_PROFILE=paper make book`` renders it).

Read them through :func:`smoke_mode` and :func:`profile` at call time, never copy them into a
module constant.
"""
from __future__ import annotations

import os
from typing import TypeVar

_T = TypeVar("_T")

__all__ = ["smoke_mode", "profile", "device", "pick", "ENV_VAR", "PROFILE_VAR", "DEVICE_VAR", "FULL_PROFILES"]

ENV_VAR = "I2F_SMOKE"
#: Environment variable naming the full-size profile (``book`` or ``paper``; unset: ``book``).
PROFILE_VAR = "I2F_PROFILE"
#: Environment variable naming the torch device of the chapters' experiment runs (``cpu`` or ``cuda``; unset: ``cpu``).
DEVICE_VAR = "I2F_DEVICE"
#: The profiles :data:`PROFILE_VAR` may name.
FULL_PROFILES = ("book", "paper")
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"", "0", "false", "no", "off"}
_UNSET = object()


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


def profile() -> str:
    """The profile the chapters and the experiment runner use by default.

    ``"smoke"`` in smoke mode (:func:`smoke_mode`), else ``$I2F_PROFILE`` (``book`` or ``paper``),
    else ``"book"``.

    Raises:
        ValueError: ``I2F_PROFILE`` names another profile (or ``I2F_SMOKE`` has a bad value).
    """
    if smoke_mode():
        return "smoke"
    raw = os.environ.get(PROFILE_VAR, "").strip().lower()
    if not raw:
        return "book"
    if raw not in FULL_PROFILES:
        raise ValueError(f"{PROFILE_VAR} must be one of {', '.join(FULL_PROFILES)} (or unset: book), got {raw!r}")
    return raw


def device() -> str:
    """The torch device the chapters run their experiments on: ``$I2F_DEVICE`` (``cpu`` or ``cuda``), else ``cpu``.

    ``make reproduce DEVICE=cuda`` fills the cache on a GPU; the device keys the cache, so the book
    that renders those runs is built with the same ``DEVICE`` (``make book PROFILE=paper DEVICE=cuda``).

    Raises:
        ValueError: another value.
    """
    raw = os.environ.get(DEVICE_VAR, "").strip().lower() or "cpu"
    if raw not in ("cpu", "cuda"):
        raise ValueError(f"{DEVICE_VAR} must be cpu or cuda (or unset: cpu), got {raw!r}")
    return raw


def pick(smoke: _T, full: _T, paper: _T = _UNSET) -> _T:  # type: ignore[assignment]
    """A size for a notebook's parameter cell: ``smoke`` in smoke mode, else ``full``.

    ``paper``, when given, is the size under the ``paper`` profile (``I2F_PROFILE=paper``), and
    ``full`` then is the book profile's.
    """
    if smoke_mode():
        return smoke
    if paper is not _UNSET and profile() == "paper":
        return paper
    return full
