"""The exact posterior: ``alpha = (K + sigma^2 I)^-1 y`` by one N x N Cholesky (eq. 4).

Its variances reduce the prior by ``|L^-1 K(X, x*)|^2``; a kernel with explicit features fewer than
the data (GIP at few joints) gives the same numbers through its features instead (Woodbury,
:mod:`~i2f_tutorial.gp.posteriors.weight_space`), without the N x N factor. While :attr:`ExactPosterior.root_request`
is set (:func:`~i2f_tutorial.gp.variance_roots.root_variances`), they reduce it by ``|R^T K(X, x*)|^2`` instead, ``R`` a cached
rank-k root of ``(K + sigma^2 I)^-1`` (:meth:`ExactPosterior.covariance_root`, LOVE-style: O(N k) per query), or by
``|R^T K(Z, x*)|^2`` on m pivoted rows ``Z`` (:meth:`ExactPosterior.nystrom_root`, DTC: O(m^2) per query).
"""
from __future__ import annotations

import os
from typing import Any

import gpytorch
import torch

from ...kernels import dense_matrix, gram_upper
from .._linalg import cho_solve, cholesky_with_jitter, kernel_rows
from ..variance_roots import CovarianceRoot, NystromRoot, build_nystrom, build_root, check_root_args
from .base import FitKnobs, Posterior, PosteriorHost, Terms, kernel_columns
from .weight_space import feature_root, has_features, uses_feature_variance

__all__ = ["ExactPosterior", "noisy_gram", "memory_bytes"]


def memory_bytes() -> float | None:
    """This machine's physical memory in bytes (None where the OS does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


@torch.no_grad()
def noisy_gram(kernel: gpytorch.kernels.Kernel, x: torch.Tensor, noise_var: float, jitter: float = 0.0) -> torch.Tensor:
    """``K(x, x) + (sigma^2 + jitter) I``, upper triangle only (all the Cholesky reads: :func:`~i2f_tutorial.kernels.gram_upper`)."""
    K = gram_upper(kernel, x)
    K.diagonal().add_(noise_var + jitter)
    return K


class ExactPosterior(Posterior):
    """``alpha = (K(X, X) + sigma^2 I)^-1 y`` on all N training rows (eq. 4); ``chol`` the kept factor or None."""

    method = "exact"
    #: ``(method, rank, tol)`` while the variances go through an approximate root, ``method`` ``"root"``
    #: (:meth:`covariance_root`) or ``"nystrom"`` (:meth:`nystrom_root`); :func:`~i2f_tutorial.gp.variance_roots.root_variances`
    #: sets and restores it. None: the exact variances.
    root_request: tuple[str, int | None, float | None] | None = None

    def __init__(self, kernel: gpytorch.kernels.Kernel, x_train: torch.Tensor, alpha: torch.Tensor, *,
                 noise_var: float, jitter: float = 0.0, chol: torch.Tensor | None = None) -> None:
        super().__init__(kernel, x_train, alpha, noise_var=noise_var, jitter=jitter)
        self.chol = chol
        self.root: CovarianceRoot | None = None  # the cached root (one: a new request replaces it)
        self.nystrom: NystromRoot | None = None  # the cached Nystrom root (likewise; None also where it would not pay)
        self._nystrom_key: tuple | None = None  # (rank, tol) of the cached answer

    @classmethod
    @torch.no_grad()
    def fit(cls, host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, knobs: FitKnobs | None = None, *,
            keep_factor: bool, desc: str = "", progress: bool = False) -> "ExactPosterior":
        """One exact Cholesky of ``K + sigma^2 I`` (escalating jitter), ``alpha`` by two triangular solves."""
        kernel, noise = host.kernel, host.noise_var
        # the solve reads only the factor's triangle: zero the rest only for a factor that is kept
        L, jitter = cholesky_with_jitter(noisy_gram(kernel, x, noise), desc=desc, rebuild=lambda: noisy_gram(kernel, x, noise),
                                         tril=keep_factor)
        alpha = cho_solve(L, y.reshape(-1, 1))
        if not bool(torch.isfinite(alpha).all()):
            raise RuntimeError(f"{desc}: the posterior weights alpha are not finite")
        return cls(kernel, x, alpha, noise_var=noise, jitter=jitter, chol=L if keep_factor else None)

    @classmethod
    def check(cls, kernel: Any, n_samples: int, *, name: str) -> None:
        """Refuse N beyond this machine's memory for the N x N matrix (the message names what scales)."""
        need = 8.0 * n_samples**2  # the N x N kernel matrix (factorized in place)
        total = memory_bytes()
        if total is not None and need > 0.8 * total:
            hint = ("method='weight_space' (its memory does not grow with N) or method='inducing'" if has_features(kernel)
                    else "method='inducing' (inducing points) or method='svgp' (mini-batches)")
            raise ValueError(f"the exact posterior on N = {n_samples:,} samples needs an N x N matrix of "
                             f"{need / 2**30:.1f} GiB, more than this machine's {total / 2**30:.1f} GiB allow: use {hint}")

    @torch.no_grad()
    def factor(self, desc: str = "posterior") -> torch.Tensor:
        """The lower Cholesky factor of ``K(X, X) + (sigma^2 + jitter) I`` (the kept one, else computed anew)."""
        if self.chol is not None:
            return self.chol
        L, _ = cholesky_with_jitter(noisy_gram(self.kernel, self.x_train, self.noise_var, self.jitter), desc=desc,
                                    rebuild=lambda: noisy_gram(self.kernel, self.x_train, self.noise_var, self.jitter))
        return L

    @torch.no_grad()
    def covariance_root(self, rank: int | None = None, tol: float | None = None, *, chunk: int = 2**22) -> CovarianceRoot:
        """The rank-k root ``R`` of ``(K + (sigma^2 + jitter) I)^-1`` (:func:`~i2f_tutorial.gp.variance_roots.build_root`),
        built on the first call and cached on this posterior (a refit or a load makes a new posterior, so a new root;
        :meth:`keep_factor` ``(False)`` drops it). ``K V`` goes through the kept factor (``L L^T V - noise V``), else
        through the kernel in row blocks of ``chunk`` entries (no N x N matrix, no factorization).

        Args:
            rank: keep exactly ``rank`` columns, in [1, N]. tol: instead, the estimated largest relative error of a
                standard deviation, in (0, 1) (neither: 1 %). chunk: kernel entries held at once without a factor.
        Raises:
            ValueError: both, or either out of range.
        """
        N = self.x_train.shape[0]
        rank, tol = check_root_args(rank, tol, N)
        if self.root is not None and self.root.key() == (rank, tol):
            return self.root
        noise, L, X = self.noise_var + self.jitter, self.chol, self.x_train

        def kxx(V: torch.Tensor) -> torch.Tensor:
            if L is not None:
                return L @ (L.mT @ V) - noise * V
            rows = kernel_rows(chunk, N)
            return torch.cat([dense_matrix(self.kernel, X[r : r + rows], X) @ V for r in range(0, N, rows)])

        self.root = None  # free the old root before building the new one
        self.root = build_root(kxx, N, noise, rank=rank, tol=tol, dtype=X.dtype, device=X.device)
        return self.root

    @torch.no_grad()
    def nystrom_root(self, rank: int | None = None, tol: float | None = None) -> NystromRoot | None:
        """The DTC root on m pivoted training rows (:func:`~i2f_tutorial.gp.variance_roots.build_nystrom`), built from
        ``diag K`` and one kernel column per pivot (no N x N matrix, no factor) on the first call and cached on this
        posterior (a refit or a load makes a new posterior; a new request replaces it).

        Args:
            rank: exactly ``rank`` pivot rows, in [1, N]. tol: instead, the target relative error of a standard
                deviation, in (0, 1) (neither: 1 %): pivots until every training residual is below
                ``NYSTROM_RESIDUAL * tol * sigma^2`` and drops the root's columns with ``mu <= tol / 2``.
        Returns:
            the root, or None where ``tol`` needs more pivots than :data:`~i2f_tutorial.gp.variance_roots.NYSTROM_MAX_FRACTION`
            of the rows (the variances are then exact: cheaper there); the answer is cached either way.
        Raises:
            ValueError: both, or either out of range.
        """
        X = self.x_train
        rank, tol = check_root_args(rank, tol, X.shape[0])
        if self._nystrom_key == (rank, tol):
            return self.nystrom
        self.nystrom, self._nystrom_key = None, None
        self.nystrom = build_nystrom(X, self.kernel.forward(X, X, diag=True), lambda z: dense_matrix(self.kernel, X, z),
                                     self.noise_var + self.jitter, rank=rank, tol=tol)
        self._nystrom_key = (rank, tol)
        return self.nystrom

    def terms(self, desc: str) -> Terms:
        """``[-1, L^-1 K(X, x*)]``; through the features where they are fewer than the data: no prior, ``[noise, V]``;
        while :attr:`root_request` is set (and the variances do not go through the features): ``[-1, R^T K(X, x*)]``;
        for ``"nystrom"`` ``[-1, R^T K(Z, x*)]``, features or not (O(m^2) per query against the features' O(F^2): GIP at
        3 DoF has F = 1,250 and m ~ 150 on chapter 7's 10,000 rows)."""
        noise = self.noise_var + self.jitter
        nys = (self.nystrom_root(*self.root_request[1:])
               if self.root_request is not None and self.root_request[0] == "nystrom" else None)
        if nys is not None:

            def pivot_space(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
                return [(-1.0, nys.R.mT @ kernel_columns(self.kernel, nys.Z, xr, a))]

            # width 4 m: chunks of ~140 states at m = 1,000 (wider GEMMs than the exact terms' ~60; measured 1.5x
            # faster on chapter 7's SE, while the block priors, which grow with the chunk squared, stay small)
            return Terms(pivot_space, 4 * nys.k)
        if uses_feature_variance(self.kernel, self.x_train.shape[0], self.x_train.dtype):
            L = feature_root(self.kernel, self.x_train, noise)

            def features(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
                V = torch.linalg.solve_triangular(L, self.kernel.weight_space_features(xr).T, upper=False)
                if a is not None:
                    V = torch.einsum("ftm,tm->ft", V.reshape(V.shape[0], *a.shape), a)
                return [(noise, V)]

            return Terms(features, None, prior=False)  # all queries at once, as the feature root always did
        if self.root_request is not None and self.root_request[0] != "nystrom":
            R = self.covariance_root(*self.root_request[1:]).R

            def root_space(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
                return [(-1.0, R.mT @ kernel_columns(self.kernel, self.x_train, xr, a))]

            return Terms(root_space, self.x_train.shape[0])
        L = self.factor(desc=desc)

        def kernel_space(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
            return [(-1.0, torch.linalg.solve_triangular(L, kernel_columns(self.kernel, self.x_train, xr, a), upper=False))]

        return Terms(kernel_space, self.x_train.shape[0])

    def keep_factor(self, keep: bool, desc: str) -> None:
        """Keep (or drop) the N x N factor; where variances go through the features, build their small factor instead.
        Dropping also drops the cached covariance root (N x k), not the Nystrom root (m x (m + d), and built without
        the factor)."""
        if keep and uses_feature_variance(self.kernel, self.x_train.shape[0], self.x_train.dtype):
            feature_root(self.kernel, self.x_train, self.noise_var + self.jitter)
        elif keep and self.chol is None:
            self.chol = self.factor(desc=desc)
        elif not keep:
            self.chol, self.root = None, None

    @classmethod
    def from_state(cls, kernel: gpytorch.kernels.Kernel, state: dict[str, Any], *, noise_var: float) -> "ExactPosterior":
        """The exact posterior of a model file (no factor saved: a variance request refactorizes)."""
        return cls(kernel, state["x_train"], state["alpha"], noise_var=noise_var, jitter=state["jitter"])
