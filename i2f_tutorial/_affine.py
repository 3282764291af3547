"""Torques of a model affine in q̈ from its components (private; used by the GP and Lagrangian models).

For a model whose posterior-mean torques are exactly ``τ̂ = B̂(q) q̈ + n̂(q, q̇)`` (eq. 1 with the
learned components of eqs. 7-9: GIP, and the energy models LIP and LSE), the torques at
``(q, q̇, q̈)`` follow from the components at ``(q, q̇)``: scoring a model's torques after its
accelerations then needs no second pass over the training data.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["affine_torques"]


def affine_torques(components: tuple[np.ndarray, np.ndarray, np.ndarray], qdd: npt.ArrayLike, n: int) -> np.ndarray:
    """``B̂ q̈ + n̂`` (eq. 1) from the components ``(ĝ, B̂, n̂)`` at the same states, ``(T, n)``.

    Raises:
        ValueError: the components or ``qdd`` are not of shapes ``(T, n)``, ``(T, n, n)``, ``(T, n)`` and ``(T, n)``.
    """
    _, B, nh = (np.asarray(c, dtype=np.float64) for c in components)
    qdd = np.asarray(qdd, dtype=np.float64)
    if B.ndim != 3 or nh.shape != B.shape[:2] or qdd.shape != nh.shape or B.shape[1:] != (n, n):
        raise ValueError(f"expected components (g (T, {n}), B (T, {n}, {n}), n (T, {n})) and "
                         f"qdd (T, {n}); got B {B.shape}, n {nh.shape}, qdd {qdd.shape}")
    return np.einsum("tij,tj->ti", B, qdd) + nh
