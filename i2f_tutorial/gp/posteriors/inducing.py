"""The sparse posterior of Titsias (2009) on M inducing inputs (SGPR; DTC predictive)."""
from __future__ import annotations

import math
from typing import Any

import gpytorch
import torch
from tqdm import tqdm

from ...kernels import dense_matrix
from .._linalg import cholesky_with_jitter, kernel_rows, random_subset
from .base import FitKnobs, Posterior, PosteriorHost, Terms, kernel_columns

__all__ = ["InducingPosterior", "inducing_kzz", "inducing_inputs", "INDUCING_CHUNK"]

#: Kernel entries held at once by the inducing fit's row chunks, by default (``TrainingConfig.chunk``'s default).
INDUCING_CHUNK = 2**22


@torch.no_grad()
def inducing_kzz(kernel: gpytorch.kernels.Kernel, z: torch.Tensor) -> tuple[torch.Tensor, float]:
    """``(K_ZZ + j I, j)``, K_ZZ symmetrized and ``j = 1e-6 mean(diag K_ZZ)``: the jitter inducing inputs
    close together need (as GPflow's SGPR adds), also GPyTorch's ``jitter_val`` of the SVGP fit."""
    Kzz = dense_matrix(kernel, z, z)
    Kzz = 0.5 * (Kzz + Kzz.mT)
    jitter = 1e-6 * float(Kzz.diagonal().mean())
    Kzz.diagonal().add_(jitter)
    return Kzz, jitter


def inducing_inputs(x: torch.Tensor, knobs: FitKnobs) -> torch.Tensor:
    """The inducing inputs of ``method="inducing"`` and ``"svgp"``: ``n_inducing`` random rows of x
    (``n_subset`` where None), drawn with the config's ``seed``."""
    m = knobs.n_subset if knobs.n_inducing is None else knobs.n_inducing
    return x[torch.as_tensor(random_subset(x.shape[0], m, knobs.seed), device=x.device)]


class InducingPosterior(Posterior):
    """SGPR's posterior: ``x_train`` holds Z, ``alpha`` holds ``alpha_Z`` and ``inducing = (L_Z, L_B)``
    (``L_Z L_Z^T = K_ZZ``, ``L_B L_B^T = K_ZZ + K_ZX K_XZ / sigma^2``), so every fast path of the mean
    (Inverse2Forward's components included) runs on the M inducing inputs."""

    method = "inducing"
    no_factor = "an inducing-point posterior has no N x N factor (its variances use L_Z and L_B)"

    def __init__(self, kernel: gpytorch.kernels.Kernel, x_train: torch.Tensor, alpha: torch.Tensor, *,
                 noise_var: float, inducing: tuple[torch.Tensor, torch.Tensor], jitter: float = 0.0) -> None:
        super().__init__(kernel, x_train, alpha, noise_var=noise_var, jitter=jitter)
        self.inducing = inducing

    @classmethod
    def fit(cls, host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, knobs: FitKnobs, *, keep_factor: bool = False,
            desc: str = "", progress: bool = False) -> "InducingPosterior":
        """SGPR on all rows with :func:`inducing_inputs` (``keep_factor`` unused: its M x M factors are kept)."""
        return cls.fit_on(host, x, y, inducing_inputs(x, knobs), chunk=knobs.chunk, desc=desc, progress=progress)

    @classmethod
    @torch.no_grad()
    def fit_on(cls, host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, *,
               chunk: int = INDUCING_CHUNK, desc: str = "", progress: bool = False) -> "InducingPosterior":
        """The sparse posterior of Titsias (2009) (SGPR; DTC predictive) on all N rows with M inducing inputs z.

        For fixed inducing inputs and hyperparameters, SGPR's optimal posterior predicts
        ``mean(x*) = K(x*, Z) alpha_Z`` with ``alpha_Z = S^-1 K_ZX y``, ``S = sigma^2 K_ZZ + K_ZX K_XZ``, and
        ``var(x*) = k(x*, x*) - k_Z*^T K_ZZ^-1 k_Z* + sigma^2 k_Z*^T S^-1 k_Z*``. ``S`` and ``alpha_Z`` come
        from a QR of the stacked ``[sigma L_Z^T; K_XZ]`` updated over row chunks (the stable least-squares
        form): O(N M^2) time, O(M^2 + chunk) memory (``chunk`` kernel entries per row block), whatever N.
        """
        kernel, noise = host.kernel, host.noise_var
        sigma = math.sqrt(noise)
        M = z.shape[0]
        Lz, _ = cholesky_with_jitter(inducing_kzz(kernel, z)[0], desc=f"{desc} inducing K_ZZ", tril=True)
        # alpha_Z solves min |y - K_XZ a|^2 + sigma^2 a^T K_ZZ a: the least-squares problem of the stacked
        # [sigma L_Z^T; K_XZ] a = [0; y], by a QR updated chunk by chunk (TSQR). Its R gives S = R^T R without
        # forming K_ZX K_XZ, whose condition number is the square of K_XZ's (with the small noise of
        # nearly noise-free torques, a Cholesky of S itself fails).
        R = sigma * Lz.T.contiguous()
        qty = torch.zeros(M, dtype=x.dtype, device=x.device)
        rows = kernel_rows(chunk, M)
        bar = tqdm(total=x.shape[0], desc=f"{desc} inducing", unit="row", unit_scale=True, disable=not progress,
                   leave=False, mininterval=0.5)
        try:
            for r in range(0, x.shape[0], rows):
                kxz = dense_matrix(kernel, x[r : r + rows], z)
                Q, R = torch.linalg.qr(torch.cat([R, kxz]))
                qty = Q.T @ torch.cat([qty, y[r : r + rows]])
                bar.update(kxz.shape[0])
        finally:
            bar.close()
        sign = torch.where(R.diagonal() < 0, -1.0, 1.0).to(R.dtype)
        R, qty = sign.unsqueeze(-1) * R, sign * qty
        alpha = torch.linalg.solve_triangular(R, qty.unsqueeze(-1), upper=True)
        if not bool(torch.isfinite(alpha).all()):
            raise RuntimeError(f"{desc}: the inducing-point weights are not finite")
        Ls = R.T.contiguous()  # L_S L_S^T = S = sigma^2 K_ZZ + K_ZX K_XZ
        # variances: k** - |L_Z^-1 k|^2 + |L_B^-1 k|^2 with L_B = L_S / sigma
        return cls(kernel, z, alpha, noise_var=noise, inducing=(Lz, Ls / math.sqrt(noise)))

    def terms(self, desc: str) -> Terms:
        """``[-1, L_Z^-1 k_Z*], [+1, L_B^-1 k_Z*]``: the reduction ``V1^T V1 - V2^T V2``."""
        Lz, LB = self.inducing

        def reduce(xr: torch.Tensor, a: torch.Tensor | None) -> list[tuple[float, torch.Tensor]]:
            kzx = kernel_columns(self.kernel, self.x_train, xr, a)
            return [(-1.0, torch.linalg.solve_triangular(Lz, kzx, upper=False)),
                    (1.0, torch.linalg.solve_triangular(LB, kzx, upper=False))]

        return Terms(reduce, self.x_train.shape[0], whole_variance=True)

    @classmethod
    def from_state(cls, kernel: gpytorch.kernels.Kernel, state: dict[str, Any], *, noise_var: float) -> "InducingPosterior":
        """The inducing-point posterior of a model file."""
        return cls(kernel, state["x_train"], state["alpha"], noise_var=noise_var, inducing=tuple(state["inducing"]),
                   jitter=state["jitter"])
