"""The open registry of named kernels: name -> kernel class (one line per kernel)."""
from __future__ import annotations

import copy

import gpytorch
import torch

from .base import FastPaths
from .gip import GIPKernel
from .gip_envelope import GIPEnvelopeKernel
from .gip_friction import GIPFrictionKernel
from .se import SEKernel
from .semiparametric import SemiparametricKernel

__all__ = ["KERNELS", "register_kernel", "kernel_class", "kernel_names", "check_kernel_instance"]

#: Named kernels accepted by the models (``InverseDynamicsGP(robot, "gip")``): name -> class.
#: Each class implements :meth:`~i2f_tutorial.kernels.FastPaths.for_joint` (and, if its inputs
#: are not ``(q, qd, qdd)``, :meth:`~i2f_tutorial.kernels.FastPaths.joint_inputs`).
KERNELS: dict[str, type] = {
    "se": SEKernel,  # eq. 5
    "gip": GIPKernel,  # eq. 6
    "sp": SemiparametricKernel,  # section 2.2
    "gip_friction": GIPFrictionKernel,  # eq. 6 plus odd velocity terms (beyond the paper)
    "gip_env": GIPEnvelopeKernel,  # eq. 6 times a stationary envelope on q (beyond the paper: bounded off the data)
}


def register_kernel(name: str, cls: type, *, replace: bool = False) -> type:
    """Register a kernel class under ``name`` so that models accept ``kernel=name``.

    Args:
        name: the kernel's name (e.g. ``"matern"``).
        cls: a ``gpytorch.kernels.Kernel`` subclass deriving from :class:`~i2f_tutorial.kernels.FastPaths`
            that implements ``for_joint(robot, x, y, *, chunk)``.
        replace: allow redefining an existing name.
    Returns:
        ``cls``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"kernel name must be a non-empty string, got {name!r}")
    if not (isinstance(cls, type) and issubclass(cls, gpytorch.kernels.Kernel) and issubclass(cls, FastPaths)):
        raise TypeError(f"a registered kernel must be a class deriving from gpytorch.kernels.Kernel and "
                        f"i2f_tutorial.kernels.FastPaths, got {cls!r}")
    if cls.for_joint.__func__ is FastPaths.for_joint.__func__:
        raise TypeError(f"{cls.__name__} must implement the classmethod for_joint(robot, x, y, *, chunk)")
    if name in KERNELS and not replace:
        raise ValueError(f"a kernel named {name!r} is already registered; pass replace=True to redefine it")
    KERNELS[name] = cls
    return cls


def kernel_names() -> tuple[str, ...]:
    """Names of the registered kernels."""
    return tuple(KERNELS)


def kernel_class(name: str) -> type:
    """The kernel class registered as ``name``.

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if not isinstance(name, str) or name not in KERNELS:
        raise ValueError(f"unknown kernel {name!r}; known kernels: {kernel_names()}, or pass a "
                         "gpytorch.kernels.Kernel instance")
    return KERNELS[name]


def check_kernel_instance(kernel: gpytorch.kernels.Kernel, input_dim: int, what: str = "kernel") -> gpytorch.kernels.Kernel:
    """A float64 copy of a user's kernel instance, checked on ``input_dim``-column inputs.

    One small evaluation (3 random rows) at construction turns an input-dimension mismatch (an
    ``ard_num_dims`` or ``active_dims`` for another robot) into a clear error instead of a
    failure deep in a Cholesky.

    Raises:
        TypeError: not a ``gpytorch.kernels.Kernel``. ValueError: it cannot take ``input_dim`` columns.
    """
    if not isinstance(kernel, gpytorch.kernels.Kernel):
        raise TypeError(f"{what} must be a registered name {kernel_names()} or a gpytorch.kernels.Kernel instance, "
                        f"got {type(kernel).__name__}")
    k = copy.deepcopy(kernel).double()
    x = torch.randn(3, input_dim, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    try:
        with torch.no_grad():
            K = k.forward(x, x)
    except (RuntimeError, ValueError, IndexError) as err:
        raise ValueError(f"{what} {type(kernel).__name__} cannot take inputs of {input_dim} columns, which this "
                         f"model has (check ard_num_dims / active_dims): {err}") from err
    if tuple(K.shape) != (3, 3):
        raise ValueError(f"{what} {type(kernel).__name__} returned shape {tuple(K.shape)} for 3 x {input_dim} inputs; "
                         "expected a (3, 3) matrix (batched kernels are not supported)")
    return k


