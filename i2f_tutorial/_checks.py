"""Input validation shared inside the package (private)."""
from __future__ import annotations

import numpy as np


def as_real_array(name: str, x, shape: str) -> np.ndarray:
    """``x`` as a float64 array; a ``TypeError`` naming ``name`` and the expected ``shape`` for complex or non-numeric input."""
    if np.iscomplexobj(x):
        raise TypeError(f"{name} must be real, got complex values (shape {np.shape(x)}); pass the real part explicitly")
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a numeric array of shape {shape}, got {type(x).__name__}") from err


def as_batch(name: str, x, n: int | None = None) -> tuple[np.ndarray, bool]:
    """Return ``x`` as a finite float64 array of shape ``(T, n)`` and whether it was 1-D.

    Raises ``TypeError`` for non-numeric input and ``ValueError`` for a wrong shape,
    a DoF mismatch, an empty batch, NaN or inf, always naming ``name`` and the expected shape.
    """
    arr = as_real_array(name, x, f"(T, {n or 'n'})")
    was_1d = arr.ndim == 1
    if was_1d:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (T, {n or 'n'}) or ({n or 'n'},), got shape {np.shape(x)}")
    if n is not None and arr.shape[1] != n:
        raise ValueError(
            f"{name} must have shape (T, {n}) for a robot with {n} DoF, got shape {arr.shape}"
        )
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty: expected at least one sample of shape (T, {arr.shape[1]})")
    if not np.all(np.isfinite(arr)):
        bad = int(np.sum(~np.isfinite(arr)))
        raise ValueError(f"{name} contains {bad} NaN or inf value(s); expected finite numbers")
    return arr, was_1d


def as_batches(n: int, **arrays) -> tuple[list[np.ndarray], bool]:
    """Validate several ``(T, n)`` arrays that must share the same T; return them and was_1d."""
    out = []
    flags = []
    for name, x in arrays.items():
        arr, was_1d = as_batch(name, x, n)
        out.append(arr)
        flags.append(was_1d)
    lengths = {a.shape[0] for a in out}
    if len(lengths) > 1:
        desc = ", ".join(f"{k}: {a.shape}" for k, a in zip(arrays, out))
        raise ValueError(f"inputs must have the same number of samples T; got {desc}")
    return out, all(flags)


def unbatch(x: np.ndarray, was_1d: bool) -> np.ndarray:
    """Undo the batching of :func:`as_batch` for single samples."""
    return x[0] if was_1d else x


class NonFiniteOutput(ValueError):
    """A computation returned NaN or inf from finite inputs (an overflow, a degenerate model)."""


def check_finite_output(name: str, out: np.ndarray, hint: str = "") -> np.ndarray:
    """Raise :class:`NonFiniteOutput` if a computed result ``out`` holds NaN or inf (e.g. an overflow from huge inputs)."""
    if not np.all(np.isfinite(out)):
        bad = int(np.sum(~np.isfinite(out)))
        raise NonFiniteOutput(f"{name} produced {bad} NaN or inf value(s) from finite inputs{': ' + hint if hint else ''}")
    return out


def check_number(name: str, value, *, low: float | None = None, strict: bool = True, integer: bool = False):
    """A real (or integer) scalar ``value`` with an optional lower bound; TypeError/ValueError naming ``name``.

    Args:
        name: argument name for the message. low: lower bound (None: none). strict: ``value > low``
            (else ``>=``). integer: require an integer (bools are refused).
    Returns:
        ``value`` as ``int`` or ``float``.
    """
    kind = "an integer" if integer else "a real number"
    bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer) if integer else (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be {kind}{bound}, got {value!r} ({type(value).__name__})")
    v = int(value) if integer else float(value)
    if not integer and not np.isfinite(v):
        raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")
    if low is not None and (v <= low if strict else v < low):
        raise ValueError(f"{name} must be {kind}{bound}, got {value!r}")
    return v
