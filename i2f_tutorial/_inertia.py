"""What Inverse2Forward does to a learned inertia matrix B̂: the report of a solve and the PD repair.

Part of :mod:`i2f_tutorial.inverse2forward` (re-exported there): nothing makes a learned ``B̂``
symmetric, positive definite or even invertible (paper section 3, eq. 3 needs ``B̂⁻¹``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["SolveReport", "repair_inertia", "REPAIR_METHODS"]


@dataclass(frozen=True)
class SolveReport:
    """What happened in :func:`forward_dynamics` for one batch.

    Attributes:
        n_samples: T.
        singular: samples whose B̂ was numerically singular (solved by least squares).
        not_pd: samples whose B̂ is not positive definite (its symmetric part has an
            eigenvalue <= 0), counted before any repair.
        max_asymmetry: max over samples of ||B̂ − B̂ᵀ||_F / ||B̂||_F.
        repaired: whether the PD repair was applied.
    """

    n_samples: int
    singular: int
    not_pd: int
    max_asymmetry: float
    repaired: bool


REPAIR_METHODS = ("reflect", "clip")


def repair_inertia(B: npt.ArrayLike, min_eig: float = 1e-6, method: str = "reflect") -> np.ndarray:
    """Symmetrize each ``B̂`` and make it positive definite, keeping its eigenvectors.

    With ``V Λ Vᵀ`` the eigendecomposition of ``(B + Bᵀ)/2`` and ``λ_floor = min_eig · max|λ|``:

    * ``"reflect"`` (default): ``λ ← max(|λ|, λ_floor)``. A negative eigenvalue is taken as an
      estimate of the curvature along its eigenvector with the wrong sign, and keeps its size (the
      absolute-value modification of Newton's method).
    * ``"clip"``: ``λ ← max(λ, λ_floor)``, the nearest symmetric matrix in Frobenius norm with
      eigenvalues of at least ``λ_floor``. A negative eigenvalue becomes the tiny floor, a nearly
      singular direction along which ``B̂⁻¹`` amplifies ``τ − n̂`` by up to ``1 / λ_floor``.

    Either way a PD matrix only loses its antisymmetric part. A physically consistent inertia
    matrix is symmetric positive definite (chapter 3 measures what each method does to the errors).

    Args:
        B: shape ``(T, n, n)``. min_eig: relative eigenvalue floor, in (0, 1].
        method: ``"reflect"`` or ``"clip"``.
    Returns:
        repaired matrices, shape ``(T, n, n)``.
    """
    if method not in REPAIR_METHODS:
        raise ValueError(f"method must be one of {REPAIR_METHODS}, got {method!r}")
    if not 0.0 < float(min_eig) <= 1.0:
        raise ValueError(f"min_eig must be in (0, 1], got {min_eig!r}")
    B = np.asarray(B, dtype=np.float64)
    if B.ndim != 3 or B.shape[1] != B.shape[2]:
        raise ValueError(f"B must have shape (T, n, n), got {B.shape}")
    S = 0.5 * (B + np.swapaxes(B, -1, -2))
    lam, V = np.linalg.eigh(S)
    floor = min_eig * np.maximum(np.abs(lam).max(axis=-1, keepdims=True), np.finfo(float).tiny)
    lam = np.maximum(np.abs(lam) if method == "reflect" else lam, floor)
    return (V * lam[..., None, :]) @ np.swapaxes(V, -1, -2)
