"""The exact posterior: ``alpha = (K + sigma^2 I)^-1 y`` by one N x N Cholesky (eq. 4).

Its variances reduce the prior by ``|L^-1 K(X, x*)|^2``; a kernel with explicit features fewer than
the data (GIP at few joints) gives the same numbers through its features instead (Woodbury,
:mod:`~i2f_tutorial.gp.posteriors.weight_space`), without the N x N factor.
"""
from __future__ import annotations

import os
from typing import Any

import gpytorch
import torch

from ...kernels import gram_upper
from .._linalg import cho_solve, cholesky_with_jitter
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

    def __init__(self, kernel: gpytorch.kernels.Kernel, x_train: torch.Tensor, alpha: torch.Tensor, *,
                 noise_var: float, jitter: float = 0.0, chol: torch.Tensor | None = None) -> None:
        super().__init__(kernel, x_train, alpha, noise_var=noise_var, jitter=jitter)
        self.chol = chol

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

    def terms(self, desc: str) -> Terms:
        """``[-1, L^-1 K(X, x*)]``; through the features where they are fewer than the data: no prior, ``[noise, V]``."""
        noise = self.noise_var + self.jitter
        if uses_feature_variance(self.kernel, self.x_train.shape[0]):
            L = feature_root(self.kernel, self.x_train, noise)

            def features(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
                V = torch.linalg.solve_triangular(L, self.kernel.weight_space_features(xr).T, upper=False)
                if a is not None:
                    V = torch.einsum("ftm,tm->ft", V.reshape(V.shape[0], *a.shape), a)
                return [(noise, V)]

            return Terms(features, None, prior=False)  # all queries at once, as the feature root always did
        L = self.factor(desc=desc)

        def kernel_space(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
            return [(-1.0, torch.linalg.solve_triangular(L, kernel_columns(self.kernel, self.x_train, xr, a), upper=False))]

        return Terms(kernel_space, self.x_train.shape[0])

    def keep_factor(self, keep: bool, desc: str) -> None:
        """Keep (or drop) the N x N factor; where variances go through the features, build their small factor instead."""
        if keep and uses_feature_variance(self.kernel, self.x_train.shape[0]):
            feature_root(self.kernel, self.x_train, self.noise_var + self.jitter)
        elif keep and self.chol is None:
            self.chol = self.factor(desc=desc)
        elif not keep:
            self.chol = None

    @classmethod
    def from_state(cls, kernel: gpytorch.kernels.Kernel, state: dict[str, Any], *, noise_var: float) -> "ExactPosterior":
        """The exact posterior of a model file (no factor saved: a variance request refactorizes)."""
        return cls(kernel, state["x_train"], state["alpha"], noise_var=noise_var, jitter=state["jitter"])
