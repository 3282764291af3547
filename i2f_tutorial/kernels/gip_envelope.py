"""GIP times a stationary envelope on the positions: GIP's structure near the data, the prior mean far from it.

GIP (eq. 6) is a finite polynomial in ``(cos q, sin q, q̇, q̈)``: a training trajectory is a thin curve in that
feature space, and off the curve the posterior mean is the polynomial continued, without bound (a real UR10
after 40 s of data: torque nMSE 0.09 on the test states nearest the training states, 2.6e5 on the farthest).
Multiplying by a squared-exponential kernel of the positions,

.. math:: k(x, x') = k_{GIP}(x, x') \\, \\exp\\Big(-\\tfrac12 \\sum_j (q_j - q'_j)^2 / \\ell_j^2\\Big),

keeps the torque affine in ``q̈`` and quadratic in ``q̇`` (so eqs. 7-9 read ``g, B, n`` off it exactly as off
GIP), is still a valid kernel (a product of kernels), and makes the prior covariance vanish between states far
apart in ``q``: far from the data the posterior mean returns to the prior mean (0, or the nominal model's
torque with a prior mean) instead of extrapolating the polynomial. The lengthscales ``ℓ_j`` start at three
times the spread of ``q_j`` on the hyperparameter subset and are learned with GIP's scales by the marginal
likelihood; where the data call for GIP's global polynomial (a simulated robot whose trajectory covers the
workspace) they grow, the envelope tends to 1, and the model tends to GIP. The envelope acts on the raw positions,
as SE does (eq. 5): it is not periodic in a revolute joint's angle.

Measured (``real_robots``' knobs, every 5th sample; torque nMSE per quartile of the test states' distance to the
training states, nearest first): the real UR10 after 40 s, GIP 0.11 / 0.99 / 3.7 / 1.9e7, GIP × envelope
0.11 / 0.73 / 1.3 / 45; the real Panda after 14 s, every joint better (0.001-0.093 against 0.003-0.34). On the
simulated 3-DoF PANDA (10 s, 500-sample subset) its torque RMSE is 0.15 / 0.088 / 0.036 N·m against GIP's
0.11 / 0.087 / 0.033: not exact as GIP is, which is why it is an estimator of its own (``"gip_env"``) and GIP
stays the paper's.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import gpytorch
import torch

from .base import DEFAULT_CHUNK, FastPaths, log_positive
from .gip import GIPKernel

if TYPE_CHECKING:
    from ..robots import Robot

__all__ = ["GIPEnvelopeKernel", "ENVELOPE_START"]

#: The envelope's lengthscales start at this many times the spread (std) of each position on the subset.
ENVELOPE_START = 3.0


class GIPEnvelopeKernel(FastPaths, gpytorch.kernels.Kernel):
    """``k_GIP(x, x') · exp(-½ Σ_j (q_j − q'_j)² / ℓ_j²)``: GIP (eq. 6) under a stationary envelope on the positions.

    Args:
        joint_types: the robot's joint types (GIP's feature map).
        chunk: GIP's largest kernel block (entries).
    Attributes:
        gip: the :class:`~i2f_tutorial.kernels.GIPKernel` factor. envelope: GPyTorch's ARD RBF kernel on the
            ``n`` position columns (``envelope.lengthscale``: ``ℓ``).
    """

    def __init__(self, joint_types: Sequence[str], *, chunk: int = DEFAULT_CHUNK, **kwargs) -> None:
        super().__init__(**kwargs)
        self.gip = GIPKernel(joint_types, chunk=chunk)
        self.n_dof = self.gip.n_dof
        self.joint_types = self.gip.joint_types
        self.envelope = gpytorch.kernels.RBFKernel(ard_num_dims=self.n_dof, lengthscale_constraint=log_positive())
        self.envelope.double()

    @classmethod
    def for_joint(cls, robot: "Robot", x: torch.Tensor, y: torch.Tensor, *,
                  chunk: int = DEFAULT_CHUNK) -> "GIPEnvelopeKernel":
        """GIP scaled as :meth:`GIPKernel.for_joint`, the envelope's lengthscales at :data:`ENVELOPE_START` times
        each position's spread on the subset (at least 0.1 rad)."""
        k = cls(robot.joint_types, chunk=chunk).to(device=x.device, dtype=x.dtype)
        k.gip = GIPKernel.for_joint(robot, x, y, chunk=chunk)
        n = robot.dof
        spread = x[:, :n].std(dim=0) if x.shape[0] > 1 else torch.ones(n, dtype=x.dtype, device=x.device)
        k.envelope.lengthscale = (ENVELOPE_START * spread.clamp_min(0.1 / ENVELOPE_START)).reshape(1, n)
        return k

    def forward(self, x1: torch.Tensor, x2: torch.Tensor, diag: bool = False, **params) -> torch.Tensor:
        """The product of GIP's matrix and the envelope's on the position columns (``(..., N, M)``, or the diagonal)."""
        n = self.n_dof
        k = self.gip.forward(x1, x2, diag=diag, **params)
        e = self.envelope.forward(x1[..., :n], x2[..., :n], diag=diag)
        return k * e
