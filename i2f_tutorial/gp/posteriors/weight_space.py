"""Bayesian linear regression on a kernel's explicit features (the weight-space form of eq. 4).

For a kernel with ``k(x, x') = phi(x) phi(x')^T`` (:class:`FeatureKernel`: GIP and GIP with friction
expose ``weight_space_features``), the posterior needs no N x N matrix: the sufficient statistics
``Phi^T Phi`` and ``Phi^T y`` are summed over row chunks (memory ``8 F^2`` bytes whatever N), the mean
weights are ``w = (Phi^T Phi + sigma^2 I)^-1 Phi^T y``, and the covariance is ``sigma^2 V^T V`` with
``V = L^-1 phi(x*)^T``, ``L L^T = Phi^T Phi + sigma^2 I`` (Woodbury). Used by
:class:`~i2f_tutorial.gp.FeaturePosterior` (``method="weight_space"``) and by the exact posterior's
variances where the features are fewer than the data.
"""
from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

import torch

from ...kernels.base import memo

__all__ = ["FeatureKernel", "has_features", "uses_feature_variance", "feature_factor", "feature_root",
           "remember_feature_factor", "factor_key", "solve_weights", "check_feature_size", "MAX_FEATURES", "REFINEMENT_STEPS"]

#: Largest feature space the weight-space method accepts: its Gram matrix is ``8 F^2`` bytes (0.8 GB here).
MAX_FEATURES = 10_000
#: Steps of iterative refinement of ``w`` in :func:`solve_weights`.
REFINEMENT_STEPS = 2


@runtime_checkable
class FeatureKernel(Protocol):
    """A kernel with explicit features, ``k(x, x') = phi(x) phi(x')^T`` (the contract of the weight-space posterior)."""

    chunk: int

    def weight_space_features(self, x: torch.Tensor) -> torch.Tensor:
        """``phi(x)``, (T, F)."""

    def weight_space_features_dim(self) -> int:
        """F, the number of features."""

    def uses_weight_space_variance(self, n_train: int) -> bool:
        """Whether variances on ``n_train`` rows are computed in feature space (F <= N, or forced)."""


def has_features(kernel: Any) -> bool:
    """Whether ``kernel`` (an instance or a class) exposes explicit features (:class:`FeatureKernel`)."""
    return all(callable(getattr(kernel, name, None))
               for name in ("weight_space_features", "weight_space_features_dim", "uses_weight_space_variance"))


def uses_feature_variance(kernel: Any, n_train: int, dtype: torch.dtype = torch.float64) -> bool:
    """Whether posterior variances on ``n_train`` rows of ``dtype`` go through the features (Woodbury) instead of an
    N x N factor: only in float64, as ``Phi^T Phi`` squares the features' condition number (in float32 its factor
    fails or not with the BLAS thread count; the N x N factor of an exact posterior does not)."""
    return dtype == torch.float64 and has_features(kernel) and kernel.uses_weight_space_variance(n_train)


def factor_key(kernel: FeatureKernel, noise: float) -> tuple:
    """The memo key of a feature factor: the noise and every kernel parameter's value."""
    return (float(noise),) + tuple(torch.cat([p.detach().flatten() for p in kernel.parameters()]).tolist())


def feature_factor(kernel: FeatureKernel, x: torch.Tensor, y: torch.Tensor | None, noise: float,
                   progress: Callable[[int], Any] | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``(L, Phi^T y)``: the lower factor of ``Phi^T Phi + noise I``, summed over row chunks (memory
    ``8 (D F)^2`` bytes plus one chunk, whatever N), and ``Phi^T y`` in the same pass (None without y)."""
    m = kernel.weight_space_features_dim()
    A = torch.zeros(m, m, dtype=x.dtype, device=x.device)
    b = torch.zeros(m, dtype=x.dtype, device=x.device) if y is not None else None
    rows = max(1, kernel.chunk // m)
    for r in range(0, x.shape[0], rows):
        f = kernel.weight_space_features(x[r : r + rows])
        A.addmm_(f.T, f)
        if b is not None:
            b.addmv_(f.T, y[r : r + rows])
        if progress is not None:
            progress(min(rows, x.shape[0] - r))
    A.diagonal().add_(float(noise))
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) != 0:
        hint = "" if A.dtype == torch.float64 else (  # the normal equations square the condition number
            f" in {str(A.dtype).removeprefix('torch.')}: Phi^T Phi squares the features' condition number beyond "
            "its precision; use dtype='float64' for method='weight_space'")
        raise RuntimeError(f"Phi^T Phi + noise I ({m} x {m}) is not positive definite (noise {noise:.3g}){hint}")
    return L, b


def feature_root(kernel: FeatureKernel, x_train: torch.Tensor, noise: float) -> torch.Tensor:
    """The lower factor ``L`` of ``Phi^T Phi + noise I`` of the training rows, built once per training set,
    hyperparameters and noise (remembered on the kernel), so that the posterior covariance is
    ``noise V^T V``, ``V = L^-1 phi(x*)^T`` (Woodbury on eq. 4)."""
    return memo(kernel, "gip_weight_space_cov", [x_train], factor_key(kernel, noise),
                lambda: feature_factor(kernel, x_train, None, noise)[0])


def remember_feature_factor(kernel: FeatureKernel, x_train: torch.Tensor, noise: float, L: torch.Tensor) -> None:
    """Remember ``L`` as :func:`feature_root`'s factor for ``(x_train, noise)`` (the fit already built it)."""
    memo(kernel, "gip_weight_space_cov", [x_train], factor_key(kernel, noise), lambda: L)


def check_feature_size(kernel: FeatureKernel) -> None:
    """Raise ``ValueError`` where the explicit feature space is too large for the weight-space method."""
    m = kernel.weight_space_features_dim()
    if m > MAX_FEATURES:
        D = getattr(kernel, "weight_space_dim", None)
        parts = "" if D is None else (f" (D = {D:,} position features times {m // D} motion features)")
        raise ValueError(f"method='weight_space' needs the {m:,}-dimensional feature space of this "
                         f"{getattr(kernel, 'n_dof', '?')}-joint {type(kernel).__name__}{parts}: its Gram "
                         f"matrix would take {8 * m * m / 2**30:.1f} GiB, over the limit of {MAX_FEATURES:,} "
                         f"features; use method='inducing' (inducing points, any N) or method='exact' (up to a few 10,000 samples)")


@torch.no_grad()
def solve_weights(kernel: FeatureKernel, x: torch.Tensor, y: torch.Tensor, noise: float, *,
                  progress: Callable[[int], Any] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The exact GP posterior of eq. 4 in weight space, for any N: ``(w (F,), alpha (N,))``.

    Bayesian linear regression on the explicit features (``k = phi phi^T``): the sufficient
    statistics ``Phi^T Phi`` and ``Phi^T y`` are accumulated over row chunks, so memory does not
    grow with N beyond the data; ``w = (Phi^T Phi + noise I)^-1 Phi^T y`` is the posterior mean
    of the feature weights and ``alpha = (y - Phi w) / noise`` (push-through identity) the same
    weights an N x N Cholesky gives. The normal equations square the features' condition number
    (about 1e13 for nearly noise-free torques at 10^6 rows), so ``w`` gets :data:`REFINEMENT_STEPS`
    steps of iterative refinement, ``w += (Phi^T Phi + noise I)^-1 (Phi^T (y - Phi w) - noise w)``,
    each one pass over the rows.

    Predict from ``w`` (the kernel's ``weight_space_mean``, ``weight_space_components``), not from
    alpha: ``Phi^T alpha = w`` holds exactly, but summed over 10^6 rows with small noise the
    terms ``alpha_i phi_i`` cancel to a few per cent of the result (measured: 108 N m torque RMSE
    through alpha against 0.011 N m through w on a 3-DoF PANDA joint). The factor is remembered
    for :func:`feature_root` (variances).

    Args:
        kernel: a :class:`FeatureKernel`. x: (N, d) inputs. y: (N,) targets. noise: the noise variance.
        progress: optional callback with the number of rows of each chunk done (first pass).
    Raises:
        ValueError: the feature space is too large (see :func:`check_feature_size`).
    """
    check_feature_size(kernel)
    L, b = feature_factor(kernel, x, y, noise, progress)
    rows = max(1, kernel.chunk // kernel.weight_space_features_dim())
    noise = float(noise)
    N = x.shape[0]
    w = torch.cholesky_solve(b.unsqueeze(-1), L).squeeze(-1)
    for _ in range(REFINEMENT_STEPS):
        r = -noise * w
        for s in range(0, N, rows):
            f = kernel.weight_space_features(x[s : s + rows])
            r.addmv_(f.T, y[s : s + rows] - f @ w)
        w = w + torch.cholesky_solve(r.unsqueeze(-1), L).squeeze(-1)
    alpha = torch.empty_like(y)
    for s in range(0, N, rows):
        alpha[s : s + rows] = (y[s : s + rows] - kernel.weight_space_features(x[s : s + rows]) @ w) / noise
    remember_feature_factor(kernel, x, noise, L)
    return w, alpha
