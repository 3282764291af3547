"""The energy features of LIP and the Euler-Lagrange operator applied to them (private; public through
:mod:`i2f_tutorial.lagrangian`).

LIP (Giacomuzzo et al., T-RO 2024) writes the kinetic energy as ``T = 1/2 q̇ᵀ B(q) q̇`` with every
entry of ``B(q)`` in GIP's position space (eq. 6's q-factor: the reduced basis ``U(q) = u_1(q_1) (x) ...
(x) u_n(q_n)`` of :meth:`~i2f_tutorial.kernels.GIPKernel.position_kron`, ``u = [1, cos, sin, cos², cos sin]``
for a revolute joint and ``[1, q, q²]`` for a prismatic one), and the potential energy ``V(q)`` in the
same space. With the weights ``w = [w_T (n(n + 1)/2 blocks of D), w_V (D)]``,

    ``T(q, q̇) = sum_{k <= l} c_kl q̇_k q̇_l U(q) w_kl`` (``c_kk = 1/2``, ``c_kl = 1``), ``V(q) = U(q) w_V``,

and the torques of eq. 1 come from the Euler-Lagrange equations ``τ = d/dt ∂L/∂q̇ − ∂L/∂q``, ``L = T − V``,
which are linear in L and so in w: ``τ(q, q̇, q̈) = Φ(q, q̇, q̈) w``, one weight vector for all joints.
Φ is computed by ``torch.func`` (``grad``, ``jvp``, ``jacrev``, ``vmap``) of the scalar Lagrangian: no
per-robot code generation.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch.func import grad, jacrev, jvp, vmap

from .kernels import GIPKernel

__all__ = ["LagrangianFeatures", "JOINT_TYPES"]

#: Joint types whose energy the position basis can express (one coordinate each).
JOINT_TYPES = ("revolute", "prismatic")


class LagrangianFeatures:
    """LIP's energy features and their image under the Euler-Lagrange operator.

    Args:
        joint_types: ``("revolute" | "prismatic", ...)``, one per DoF n.
        chunk: samples per vectorized block when building Φ.

    Attributes:
        n_dof: n. n_position: D, the size of the position basis (5 per revolute, 3 per prismatic joint,
            multiplied). n_pairs: n(n + 1)/2 entries of the symmetric B. n_features: P = D (n_pairs + 1).
    """

    def __init__(self, joint_types: Sequence[str], *, chunk: int = 256) -> None:
        types = tuple(joint_types) if not isinstance(joint_types, str) else (joint_types,)
        bad = [t for t in types if t not in JOINT_TYPES]
        if not types or bad:
            raise ValueError(f"the Lagrangian (LIP) features express joints of types {JOINT_TYPES} only (one "
                             f"coordinate each: no free-flyer, spherical or planar joint); got joint types {types!r}")
        self.joint_types = types
        self.n_dof = n = len(types)
        self.chunk = int(chunk)
        self._gip = GIPKernel(types)  # owner of the position basis (its hyperparameters are not used)
        self.n_position = self._gip.weight_space_dim
        iu = torch.triu_indices(n, n)
        self._iu = (iu[0], iu[1])
        self._half = torch.where(iu[0] == iu[1], 0.5, 1.0).to(torch.float64)
        self.n_pairs = int(iu.shape[1])
        self.n_features = self.n_position * (self.n_pairs + 1)

    # -- energies of one sample (vmap-friendly) ------------------------------------------------------
    def position(self, q: torch.Tensor) -> torch.Tensor:
        """The position basis ``U(q)`` of GIP (eq. 6's q-factor), ``(T, D)`` for ``(T, n)`` positions."""
        return self._gip.position_kron(q)

    def _split(self, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        D = self.n_position
        return w[: D * self.n_pairs].reshape(self.n_pairs, D), w[D * self.n_pairs :]

    def _one(self, q: torch.Tensor) -> torch.Tensor:
        return self._gip.position_kron(q.unsqueeze(0))[0]

    def _kinetic(self, w: torch.Tensor, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        wT, _ = self._split(w)
        v = qd[self._iu[0]] * qd[self._iu[1]] * self._half.to(qd)
        return v @ (wT @ self._one(q))

    def _potential(self, w: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        return self._split(w)[1] @ self._one(q)

    def _lagrangian(self, w: torch.Tensor, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        return self._kinetic(w, q, qd) - self._potential(w, q)

    def _euler_lagrange(self, w: torch.Tensor, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """``τ = d/dt ∂L/∂q̇ − ∂L/∂q`` for one sample: the time derivative as a jvp along ``(q̇, q̈)``."""
        def momentum(q_: torch.Tensor, qd_: torch.Tensor) -> torch.Tensor:
            return grad(self._lagrangian, argnums=2)(w, q_, qd_)

        _, ddt = jvp(momentum, (q, qd), (qd, qdd))
        return ddt - grad(self._lagrangian, argnums=1)(w, q, qd)

    # -- batched ---------------------------------------------------------------------------------------
    def _chunks(self, fn, *arrays: torch.Tensor) -> torch.Tensor:
        return torch.cat([fn(*(a[r : r + self.chunk] for a in arrays)) for r in range(0, arrays[0].shape[0], self.chunk)])

    def regressor(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """Φ(q, q̇, q̈), ``(T, n, P)``: ``τ_t = Φ_t w`` for every w (the Euler-Lagrange operator on the features).

        The operator is linear in w, so Φ is its Jacobian in w (``jacrev``: n reverse passes per sample).
        """
        w0 = torch.zeros(self.n_features, dtype=q.dtype, device=q.device)
        fn = vmap(jacrev(self._euler_lagrange, argnums=0), in_dims=(None, 0, 0, 0))
        return self._chunks(lambda a, b, c: fn(w0, a, b, c), q, qd, qdd)

    def torques(self, w: torch.Tensor, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """``τ = Φ w`` without forming Φ: the Euler-Lagrange operator of the Lagrangian of weights w, ``(T, n)``."""
        fn = vmap(self._euler_lagrange, in_dims=(None, 0, 0, 0))
        return self._chunks(lambda a, b, c: fn(w, a, b, c), q, qd, qdd)

    def kinetic_energy(self, w: torch.Tensor, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """``T(q, q̇) = 1/2 q̇ᵀ B(q) q̇`` of weights w, ``(T,)``."""
        return vmap(self._kinetic, in_dims=(None, 0, 0))(w, q, qd)

    def potential_energy(self, w: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """``V(q)`` of weights w, ``(T,)`` (defined up to a constant: the constant feature has no torque)."""
        return vmap(self._potential, in_dims=(None, 0))(w, q)

    def inertia(self, w: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """``B(q) = ∂²T/∂q̇²``, ``(T, n, n)``: the quadratic form's matrix, symmetric by construction."""
        wT, _ = self._split(w)
        vals = self.position(q) @ wT.T  # (T, n_pairs)
        n = self.n_dof
        B = torch.zeros(q.shape[0], n, n, dtype=q.dtype, device=q.device)
        B[:, self._iu[0], self._iu[1]] = vals
        B[:, self._iu[1], self._iu[0]] = vals
        return B

    def gravity(self, w: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """``g(q) = ∂V/∂q``, ``(T, n)``."""
        return vmap(grad(self._potential, argnums=1), in_dims=(None, 0))(w, q)

    @property
    def basis_sizes(self) -> tuple[int, ...]:
        """Size of each joint's position basis: 5 (revolute) or 3 (prismatic)."""
        return tuple(5 if t == "revolute" else 3 for t in self.joint_types)

    def basis_index(self) -> torch.Tensor:
        """``(D, n)``: which basis function of each joint every position feature of ``U(q)`` multiplies."""
        grids = torch.meshgrid(*[torch.arange(d) for d in self.basis_sizes], indexing="ij")
        return torch.stack(grids, -1).reshape(self.n_position, self.n_dof)

    def block_of_feature(self) -> torch.Tensor:
        """``(P,)`` index of the prior block of each weight: ``0 .. n_pairs - 1`` for the entries of B, ``n_pairs`` for V."""
        return torch.arange(self.n_pairs + 1).repeat_interleave(self.n_position)
