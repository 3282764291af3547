"""The abstract posterior: mean, components and the variance family written once (eq. 4).

A :class:`Posterior` is one fitted representation of a GP's posterior in standardized target units
(the :class:`~i2f_tutorial.gp.JointGP` that holds it maps to target units). Each representation
says how its covariance is reduced from the prior, as a list of *terms* (:meth:`Posterior.terms`):
``Sigma(x*, x*') = [k(x*, x*')] + sum_i c_i V_i(x*)^T V_i(x*')``. Exact: ``[-1, L^-1 K(X, x*)]``;
SGPR: ``[-1, L_Z^-1 k_Z*], [+1, L_B^-1 k_Z*]``; weight space (Woodbury): no prior and
``[sigma^2, L^-1 phi(x*)^T]``. :meth:`Posterior.variance`, :meth:`Posterior.covariance_blocks` and
:meth:`Posterior.functional_variance` are written once over those terms, chunked by ``chunk``.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Protocol

import gpytorch
import torch

from ...kernels import dense_matrix, posterior_mean
from .._linalg import kernel_rows

__all__ = ["Posterior", "Terms", "PosteriorHost", "FitKnobs", "block_prior", "kernel_columns"]


class PosteriorHost(Protocol):
    """What a posterior's fit reads of the GP it is fitted for (:class:`~i2f_tutorial.gp.JointGP`)."""

    kernel: gpytorch.kernels.Kernel

    @property
    def noise_var(self) -> float:
        """The noise variance sigma^2 (standardized units)."""


class FitKnobs(Protocol):
    """What a posterior's fit reads of :class:`~i2f_tutorial.models.TrainingConfig`."""

    n_subset: int
    n_inducing: int | None
    seed: int
    chunk: int
    svgp_batch_size: int
    svgp_epochs: int
    svgp_lr: float
    learn_inducing: bool
    svgp_optimal_q: bool


@dataclass(frozen=True)
class Terms:
    """How a posterior reduces the prior covariance, for one variance call.

    Attributes:
        reduce: ``reduce(xr, a)`` -> ``[(c_i, V_i)]`` for the query rows ``xr`` (R m, d): the
            covariance among them is ``[K(xr, xr)] + sum_i c_i V_i^T V_i``. With ``a`` (R, m) the
            columns of each block of m are combined first, ``V_i`` then (., R) (a functional).
        width: kernel entries per query row: ``chunk // width`` rows (``chunk // (width m)`` blocks) are
            reduced at once; None: all queries at once (the weight-space paths, whose memory is the features').
        prior: whether ``k(x*, x*')`` enters (else the terms are the whole covariance; no clamping).
        whole_variance: :meth:`Posterior.variance` reduces all queries at once even with a ``width`` (SGPR's
            variance, kept in its original single block: another blocking changes the last bits of BLAS results).
    """

    reduce: Callable[[torch.Tensor, "torch.Tensor | None"], list[tuple[float, torch.Tensor]]]
    width: int | None
    prior: bool = True
    whole_variance: bool = False

    def rows(self, chunk: int, total: int, m: int = 1, *, variance: bool = False) -> int:
        """Query rows (or blocks of m) reduced at once out of ``total``: ``chunk // (width m)``, or all of them."""
        if self.width is None or (variance and self.whole_variance):
            return max(1, total)
        return kernel_rows(chunk, self.width * m)


def block_prior(kernel: gpytorch.kernels.Kernel, xr: torch.Tensor, m: int) -> torch.Tensor:
    """The prior covariance ``K(x_t, x_t)`` of each block of m consecutive queries of ``xr``, (R, m, m)."""
    R = xr.shape[0] // m
    kss = dense_matrix(kernel, xr, xr).reshape(R, m, R, m)
    return torch.diagonal(kss, dim1=0, dim2=2).permute(2, 0, 1)


class Posterior(abc.ABC):
    """One fitted GP posterior (eq. 4) in standardized units: the mean ``K(x*, X) alpha`` and the
    covariance written once over the representation's :meth:`terms`.

    Args:
        kernel: the fitted kernel (shared with the GP). x_train: (N, d) the points alpha weights
            (training rows, or inducing inputs). alpha: (N, 1) the weights of the mean.
        noise_var: the noise variance the posterior was fitted with. jitter: what its factor needed.

    A new representation subclasses this, implements :meth:`terms` and a ``fit`` classmethod
    ``fit(host, x, y, knobs, *, keep_factor, desc, progress) -> Posterior``, and is registered with
    one line in :data:`~i2f_tutorial.gp.POSTERIORS` (then ``TrainingConfig(method=name)`` picks it).
    """

    #: The :attr:`TrainingConfig.method <i2f_tutorial.models.TrainingConfig>` name of this representation.
    method: ClassVar[str] = ""
    #: Representation fields read by save/load and the GP's attributes (None where a representation has none).
    chol: torch.Tensor | None = None
    inducing: tuple[torch.Tensor, torch.Tensor] | None = None
    weights: torch.Tensor | None = None

    def __init__(self, kernel: gpytorch.kernels.Kernel, x_train: torch.Tensor, alpha: torch.Tensor, *,
                 noise_var: float, jitter: float = 0.0) -> None:
        self.kernel, self.x_train, self.alpha = kernel, x_train, alpha
        self.noise_var, self.jitter = float(noise_var), float(jitter)

    @classmethod
    @abc.abstractmethod
    def fit(cls, host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, knobs: FitKnobs, *, keep_factor: bool,
            desc: str = "", progress: bool = False) -> "Posterior":
        """The posterior of ``host`` (its kernel and noise) on all rows ``(x, y)`` (standardized targets)."""

    @classmethod
    def check(cls, kernel: Any, n_samples: int, *, name: str) -> None:
        """Raise ``ValueError`` before any fit where this representation cannot serve ``n_samples`` rows
        with ``kernel`` (a kernel class or instance; ``name`` its name for the message). Default: any."""

    @classmethod
    def check_kernel(cls, kernel: gpytorch.kernels.Kernel) -> None:
        """Raise ``ValueError`` for a joint's kernel this representation cannot use (before its hyperparameters)."""

    @abc.abstractmethod
    def terms(self, desc: str) -> Terms:
        """The covariance reduction of this posterior (built once per variance call; ``desc`` labels warnings)."""

    def factor(self, desc: str = "posterior") -> torch.Tensor:
        """The lower Cholesky factor of ``K(X, X) + (sigma^2 + jitter) I``, where the representation has one."""
        raise RuntimeError(self.no_factor)

    #: The error of :meth:`factor` for a representation without an N x N factor.
    no_factor: ClassVar[str] = "this posterior has no N x N factor"

    def keep_factor(self, keep: bool, desc: str) -> None:
        """Build (``keep=True``) or drop the factor the variances need, where it is not kept anyway."""

    def state(self) -> dict[str, Any]:
        """What a model file holds of this posterior (format 2): x_train, alpha, jitter, inducing, weights."""
        return {"x_train": self.x_train, "alpha": self.alpha, "jitter": self.jitter, "inducing": self.inducing,
                "weights": self.weights}

    @classmethod
    def from_state(cls, kernel: gpytorch.kernels.Kernel, state: dict[str, Any], *, noise_var: float) -> "Posterior":
        """The posterior of :meth:`state` (tensors already on their device and dtype)."""
        return cls(kernel, state["x_train"], state["alpha"], noise_var=noise_var, jitter=state["jitter"])

    # -- the mean --------------------------------------------------------------------------------
    def mean(self, xs: torch.Tensor) -> torch.Tensor:
        """Posterior mean ``K(x*, X) alpha`` (eq. 4), (T,), through the kernel's fastest path."""
        return posterior_mean(self.kernel, xs, self.x_train, self.alpha)

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """This joint's ``(g_i, B_i, n_i)`` (eqs. 7-9) from the kernel's structured path."""
        return self.kernel.components(q, qd, self.x_train, self.alpha)

    # -- the variance family, over the terms -----------------------------------------------------
    def variance(self, xs: torch.Tensor, *, chunk: int, include_noise: bool = False) -> torch.Tensor:
        """Posterior variance at each query (T,), >= 0 (plus ``noise_var`` with ``include_noise``)."""
        t = self.terms("posterior variance")
        rows = t.rows(chunk, xs.shape[0], variance=True)
        out = torch.empty(xs.shape[0], dtype=xs.dtype, device=xs.device)
        for r in range(0, xs.shape[0], rows):
            xr = xs[r : r + rows]
            acc = self.kernel.forward(xr, xr, diag=True) if t.prior else None
            for c, V in t.reduce(xr, None):
                s = c * (V * V).sum(0)
                acc = s if acc is None else acc + s
            out[r : r + rows] = acc.clamp_min_(0.0) if t.prior else acc
        return out + self.noise_var if include_noise else out

    def covariance_blocks(self, xs: torch.Tensor, *, chunk: int) -> torch.Tensor:
        """Posterior covariance among the m queries of each of T blocks, xs (T, m, d) -> (T, m, m)."""
        T, m, d = xs.shape
        t = self.terms("posterior covariance")
        rows = t.rows(chunk, T, m)
        out = torch.empty(T, m, m, dtype=xs.dtype, device=xs.device)
        for r in range(0, T, rows):
            xr = xs[r : r + rows].reshape(-1, d)
            R = xr.shape[0] // m
            acc = block_prior(self.kernel, xr, m) if t.prior else None
            for c, V in t.reduce(xr, None):
                V = V.reshape(V.shape[0], R, m)
                e = c * torch.einsum("nra,nrb->rab", V, V)
                acc = e if acc is None else acc + e
            acc = 0.5 * (acc + acc.mT)
            if t.prior:
                acc.diagonal(dim1=1, dim2=2).clamp_min_(0.0)
            out[r : r + rows] = acc
        return out

    def functional_variance(self, xs: torch.Tensor, a: torch.Tensor, *, chunk: int) -> torch.Tensor:
        """Posterior variance of ``sum_k a_tk f(x_tk)`` per block, xs (T, m, d), a (T, m) -> (T,), >= 0.

        Each term's ``V`` comes with the block's columns combined by ``a`` (one solve per block, not m);
        the reductions are summed first and then taken off ``a^T K(x_t, x_t) a``.
        """
        T, m, d = xs.shape
        if a.shape != (T, m):
            raise ValueError(f"a must have shape {(T, m)} (one coefficient per query of each block), got {tuple(a.shape)}")
        t = self.terms("posterior variance")
        rows = t.rows(chunk, T, m)
        out = torch.empty(T, dtype=xs.dtype, device=xs.device)
        for r in range(0, T, rows):
            xr, ar = xs[r : r + rows].reshape(-1, d), a[r : r + rows]
            acc = None
            for c, V in t.reduce(xr, ar):
                s = (-c if t.prior else c) * (V * V).sum(0)
                acc = s if acc is None else acc + s
            if t.prior:
                kss = block_prior(self.kernel, xr, m)
                acc = (torch.einsum("ra,rab,rb->r", ar, kss, ar) - acc).clamp_min_(0.0)
            out[r : r + rows] = acc
        return out


def kernel_columns(kernel: gpytorch.kernels.Kernel, x_train: torch.Tensor, xr: torch.Tensor,
                   a: torch.Tensor | None) -> torch.Tensor:
    """``K(X, xr)`` (N, R m), or with ``a`` (R, m) each block's columns combined: ``K(X, x_t) a_t`` (N, R)."""
    kx = dense_matrix(kernel, x_train, xr)
    if a is None:
        return kx
    R, m = a.shape
    return torch.einsum("nrm,rm->nr", kx.reshape(-1, R, m), a)
