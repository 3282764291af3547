"""The weight-space posterior (``method="weight_space"``): eq. 4 as Bayesian linear regression on a
kernel's explicit features, memory independent of N (:func:`~i2f_tutorial.gp.posteriors.weight_space.solve_weights`).
"""
from __future__ import annotations

from typing import Any

import gpytorch
import torch
from tqdm import tqdm

from .base import FitKnobs, PosteriorHost
from .exact import ExactPosterior
from .weight_space import check_feature_size, has_features, solve_weights

__all__ = ["FeaturePosterior"]


class FeaturePosterior(ExactPosterior):
    """The exact posterior computed in the kernel's feature space: the mean and the components come
    from the weight-space mean ``weights`` (``w``, (F,)); ``alpha = (y - Phi w) / sigma^2`` serves the
    variances (through the features where they are fewer than the data, else an N x N factor).

    Any kernel exposing ``weight_space_features``, ``weight_space_features_dim``,
    ``uses_weight_space_variance``, ``weight_space_mean`` and ``weight_space_components``
    (:class:`~i2f_tutorial.gp.posteriors.weight_space.FeatureKernel`: GIP, GIP with friction) can use it.
    """

    method = "weight_space"

    def __init__(self, kernel: gpytorch.kernels.Kernel, x_train: torch.Tensor, alpha: torch.Tensor, *,
                 noise_var: float, weights: torch.Tensor, jitter: float = 0.0) -> None:
        super().__init__(kernel, x_train, alpha, noise_var=noise_var, jitter=jitter)
        self.weights = weights

    @classmethod
    def check(cls, kernel: Any, n_samples: int, *, name: str) -> None:
        """Refuse a kernel without explicit features."""
        if not has_features(kernel):
            raise ValueError(f"method='weight_space' needs a kernel with a finite feature space (GIP, "
                             f"'gip_friction'); {name!r} has none: use method='exact'")

    @classmethod
    def check_kernel(cls, kernel: gpytorch.kernels.Kernel) -> None:
        """Refuse a joint's kernel without features, or whose feature space is too large, before its hyperparameters are fitted."""
        cls.check(kernel, 0, name=type(kernel).__name__)
        check_feature_size(kernel)

    @classmethod
    @torch.no_grad()
    def fit(cls, host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, knobs: FitKnobs | None = None, *,
            keep_factor: bool = False, desc: str = "", progress: bool = False) -> "FeaturePosterior":
        """Bayesian linear regression with chunked sufficient statistics, no N x N matrix (``keep_factor`` unused)."""
        kernel = host.kernel
        if not has_features(kernel):
            raise ValueError(f"method='weight_space' needs a kernel with a finite feature space (GIP, GIP with "
                             f"friction); {type(kernel).__name__} has none: use method='exact'")
        bar = tqdm(total=x.shape[0], desc=f"{desc} weight space", unit="row", unit_scale=True, disable=not progress,
                   leave=False, mininterval=0.5)
        try:
            w, alpha = solve_weights(kernel, x, y, host.noise_var, progress=bar.update)
        finally:
            bar.close()
        if not (bool(torch.isfinite(alpha).all()) and bool(torch.isfinite(w).all())):
            raise RuntimeError(f"{desc}: the weight-space posterior weights are not finite")
        return cls(kernel, x, alpha.reshape(-1, 1), noise_var=host.noise_var, weights=w)

    def mean(self, xs: torch.Tensor) -> torch.Tensor:
        """``phi(x*)^T w`` from the weight-space mean (at 10^6 rows the sum over alpha cancels to a few per cent)."""
        return self.kernel.weight_space_mean(xs, self.weights)

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(g_i, B_i, n_i)`` (eqs. 7-9) from the weight-space mean."""
        return self.kernel.weight_space_components(q, qd, self.weights)

    @classmethod
    def from_state(cls, kernel: gpytorch.kernels.Kernel, state: dict[str, Any], *, noise_var: float) -> "FeaturePosterior":
        """The weight-space posterior of a model file."""
        return cls(kernel, state["x_train"], state["alpha"], noise_var=noise_var, weights=state["weights"],
                   jitter=state["jitter"])
