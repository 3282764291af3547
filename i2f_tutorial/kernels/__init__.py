"""GP kernels for robot inverse dynamics: SE, GIP and semiparametric (paper section 2.2).

All kernels are GPyTorch :class:`~gpytorch.kernels.Kernel` subclasses that work in float64 (or,
moved with ``.to(dtype=torch.float32)``, in float32: every tensor they create follows their
inputs' dtype and device) and return dense tensors, so that an exact Cholesky factorization is
possible at any size. Inputs are rows ``x = (q, qd, qdd)`` of ``3n`` columns (rad, rad/s, rad/s^2 for revolute joints).
Positive hyperparameters are GPyTorch raw parameters with a positivity constraint, read through
plain-named properties (``SEKernel.outputscale``, ``GIPKernel.sigma_acc``, ...).

Each kernel owns its fast paths (:class:`FastPaths`: tiled dense matrix, ``K @ m``, posterior mean,
the marginal likelihood's gradient contraction, structured Inverse2Forward components), one file per kernel:

* :mod:`~i2f_tutorial.kernels.se`: :class:`SEKernel` (eq. 5);
* :mod:`~i2f_tutorial.kernels.gip`: :class:`GIPKernel` (eq. 6), with its q-factor products (the mean
  and the components) in :mod:`~i2f_tutorial.kernels.gip_products` and its feature map (the q-factor
  as a finite inner product, the explicit features of the weight-space posterior) in
  :mod:`~i2f_tutorial.kernels.gip_weight_space`;
* :mod:`~i2f_tutorial.kernels.semiparametric`: :class:`SemiparametricKernel`;
* :mod:`~i2f_tutorial.kernels.gip_envelope`: :class:`GIPEnvelopeKernel`, GIP times a stationary envelope on
  the positions (bounded off the training data);
* :mod:`~i2f_tutorial.kernels.gip_friction`: :class:`GIPFrictionKernel`, GIP with odd velocity
  terms for friction (beyond the paper).

Models take a registered name (:data:`KERNELS`; add one with :func:`register_kernel`) or any
``gpytorch.kernels.Kernel`` instance, which then runs on the generic paths.
"""
from __future__ import annotations

from ._compiled import GIPMean, SEMean, compile_mean
from .base import DEFAULT_CHUNK, TILE, FastPaths, dense_matrix, gram_upper, gram_with_grad, kernel_matmul, posterior_mean
from .gip import GIPKernel
from .gip_envelope import GIPEnvelopeKernel
from .gip_friction import GIPFrictionKernel
from .registry import KERNELS, check_kernel_instance, kernel_class, kernel_names, register_kernel
from .se import SEKernel, se_factor_matmul, se_kernel
from .semiparametric import SemiparametricKernel

__all__ = [
    "SEKernel",
    "se_kernel",
    "se_factor_matmul",
    "GIPKernel",
    "GIPFrictionKernel",
    "GIPEnvelopeKernel",
    "SemiparametricKernel",
    "FastPaths",
    "dense_matrix",
    "gram_upper",
    "kernel_matmul",
    "posterior_mean",
    "gram_with_grad",
    "KERNELS",
    "register_kernel",
    "kernel_class",
    "kernel_names",
    "check_kernel_instance",
    "DEFAULT_CHUNK",
    "TILE",
    "GIPMean",
    "SEMean",
    "compile_mean",
]
