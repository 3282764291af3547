"""The Lagrangian GP's torque kernel in closed form (private; public through :mod:`i2f_tutorial.lse`).

With ``L = T − V``, ``T = 1/2 q̇ᵀ B(q) q̇ = Σ_{a <= c} c_ac q̇_a q̇_c B_ac(q)`` (``c_aa = 1/2``, else 1), every
entry ``B_b`` (``b = (a, c)``) an independent GP ``s_b k_b(q, q')`` and ``V`` one more, ``s_V k_V``
(Giacomuzzo et al., T-RO 2024, eqs. of LIP and LSE), the Euler-Lagrange torques (eq. 1)

    ``τ_i = Σ_j B_ij q̈_j + Σ_jk (∂_k B_ij − 1/2 ∂_i B_jk) q̇_j q̇_k + ∂_i V``

are linear in the blocks: ``τ_i(x) = Σ_b Σ_d C[x, i, b, d] ∂_d f_b(q)`` with ``d`` in {value, ∂_1 .. ∂_n}
(:meth:`LagrangianKernel.coefficients`). Hence ``cov(τ_i(x), τ_l(x')) = Σ_b s_b Σ_{d,d'} C[x,i,b,d]
∂_d ∂'_d' k_b(q, q') C[x',l,b,d']``. Blocks sharing a position kernel form a group: the derivatives of
its kernel are computed once (``(m + 1)²`` of them, m its joints) and each ``(d, d')`` costs one matrix
product over the group's blocks. Position kernels: ``"se"`` (one lengthscale per joint, shared by all blocks:
LSE) and ``"gip"`` (a product over the joints of ``k_j = Σ_k p_jk u_k(q_j) u_k(q'_j)``, GIP's basis of
eq. 6: LIP in function space, the kernel ``Φ S Φᵀ`` of the weight-space model). With ``chain=True``
the entry ``B_ac`` (a <= c) depends on the joints after a only (a serial chain), V on all.
"""
from __future__ import annotations

from typing import Sequence

import torch

__all__ = ["LagrangianKernel", "KERNEL_NAMES", "JOINT_TYPES"]

#: Position-kernel families of the energy blocks.
KERNEL_NAMES = ("se", "gip")
#: Joint types the energy kernels express (one coordinate each).
JOINT_TYPES = ("revolute", "prismatic")
_F64 = torch.float64


def _basis(q: torch.Tensor, joint_type: str) -> tuple[torch.Tensor, torch.Tensor]:
    """GIP's reduced basis ``u`` of one joint and its derivative ``u'``, ``q.shape + (d,)``."""
    if joint_type == "revolute":
        c, s = torch.cos(q), torch.sin(q)
        u = torch.stack([torch.ones_like(q), c, s, c * c, c * s], -1)
        du = torch.stack([torch.zeros_like(q), -s, c, -2 * c * s, c * c - s * s], -1)
    else:
        u = torch.stack([torch.ones_like(q), q, q * q], -1)
        du = torch.stack([torch.zeros_like(q), torch.ones_like(q), 2 * q], -1)
    return u, du


class LagrangianKernel:
    """The torque kernel of the Lagrangian GP (see the module), vectorized over pairs and chunked by rows.

    Args:
        joint_types: ``("revolute" | "prismatic", ...)``, one per DoF n.
        kernel: ``"se"`` or ``"gip"`` (:data:`KERNEL_NAMES`). chain: B_ac depends on joints a+1..n-1 only.
        chunk_bytes: the most bytes of temporaries one row block may hold.

    Hyperparameters are passed to every method as ``(scale, pos)``: ``scale`` (n_blocks,) the block variances
    ``s_b`` (entries of B in ``torch.triu_indices`` order, then V); ``pos`` a list: ``[lengthscales (n,)]``
    for ``"se"``, the per-joint basis scales ``[p_0 (d_0,), ..., p_{n-1}]`` for ``"gip"``.
    """

    def __init__(self, joint_types: Sequence[str], kernel: str = "se", *, chain: bool = True,
                 chunk_bytes: int = 2 ** 29) -> None:
        types = (joint_types,) if isinstance(joint_types, str) else tuple(joint_types)
        bad = [t for t in types if t not in JOINT_TYPES]
        if not types or bad:
            raise ValueError(f"the Lagrangian kernels express joints of types {JOINT_TYPES} only (one coordinate "
                             f"each: no free-flyer, spherical or planar joint); got joint types {types!r}")
        if kernel not in KERNEL_NAMES:
            raise ValueError(f"unknown Lagrangian position kernel {kernel!r}; known: {KERNEL_NAMES}")
        self.joint_types, self.kernel, self.chain = types, kernel, bool(chain)
        self.n_dof = n = len(types)
        self.chunk_bytes = int(chunk_bytes)
        iu = torch.triu_indices(n, n)
        self.pairs = [(int(a), int(c)) for a, c in zip(iu[0], iu[1])]
        self.n_pairs = len(self.pairs)
        self.n_blocks = self.n_pairs + 1
        self._a, self._c = iu[0], iu[1]
        #: row and column of each entry block of B (``torch.triu_indices`` order)
        self.pair_rows, self.pair_cols = iu[0].clone(), iu[1].clone()
        self._half = torch.where(iu[0] == iu[1], 0.5, 1.0).to(_F64)
        if self.chain:  # B_ac (a <= c) on joints a+1..n-1, V on all
            groups = [(tuple(range(a + 1, n)), [b for b, p in enumerate(self.pairs) if p[0] == a]) for a in range(n)]
            groups.append((tuple(range(n)), [self.n_pairs]))
        else:
            groups = [(tuple(range(n)), list(range(self.n_blocks)))]
        #: (joints, blocks, derivative indices into C's last axis) per group of blocks sharing a position kernel
        self.groups = [(J, torch.tensor(bl), torch.tensor([0] + [1 + j for j in J])) for J, bl in groups]

    @property
    def basis_sizes(self) -> tuple[int, ...]:
        """Size of each joint's GIP basis: 5 (revolute) or 3 (prismatic)."""
        return tuple(5 if t == "revolute" else 3 for t in self.joint_types)

    # -- the operator's coefficients ------------------------------------------------------------------
    def coefficients(self, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """``C`` of ``τ_i = Σ_bd C[., i, b, d] ∂_d f_b``, ``(T, n, n_blocks, n + 1)`` (d = 0: the value).

        Block (a, c): value ``c_ac (δ_ia q̈_c + δ_ic q̈_a)``, ``∂_k``: ``c_ac (δ_ia q̇_c q̇_k + δ_ic q̇_a q̇_k −
        δ_ik q̇_a q̇_c)``; V: ``∂_k`` with ``δ_ik``.
        """
        T, n = qd.shape
        eye = torch.eye(n, dtype=qd.dtype, device=qd.device)
        Ia, Ic = eye[self._a].T[None], eye[self._c].T[None]  # (1, n_i, P): δ_ia, δ_ic
        h = self._half.to(qd)
        qa, qc = qd[:, self._a], qd[:, self._c]  # (T, P)
        val = (Ia * qdd[:, self._c][:, None] + Ic * qdd[:, self._a][:, None]) * h  # (T, n, P)
        der = (Ia[..., None] * (qc[:, None, :, None] * qd[:, None, None, :])
               + Ic[..., None] * (qa[:, None, :, None] * qd[:, None, None, :])
               - eye[None, :, None, :] * (qa * qc)[:, None, :, None]) * h[:, None]  # (T, n_i, P, n_k)
        cv = torch.cat([torch.zeros(n, 1, dtype=qd.dtype, device=qd.device), eye], 1).expand(T, n, n + 1)
        return torch.cat([torch.cat([val[..., None], der], -1), cv[:, :, None]], 2)

    # -- position kernels and their derivatives -----------------------------------------------------------
    def position(self, joints: tuple[int, ...], q1: torch.Tensor, q2: torch.Tensor, pos: list[torch.Tensor]
                 ) -> torch.Tensor:
        """``∂_d ∂'_d' k(q1, q2)`` over the broadcast shape S of ``q1[..., 0]``, ``q2[..., 0]``: ``S + (m+1, m+1)``.

        Index 0 is the value, ``1 + t`` the derivative along ``joints[t]`` (first argument in the row,
        second in the column); an empty joint set gives the constant kernel 1.
        """
        S = torch.broadcast_shapes(q1.shape[:-1], q2.shape[:-1])
        if not joints:
            return torch.ones(S + (1, 1), dtype=q1.dtype, device=q1.device)
        J = list(joints)
        if self.kernel == "se":
            w = pos[0][J] ** -2
            r = q1[..., J] - q2[..., J]
            k = torch.exp(-0.5 * (w * r * r).sum(-1))[..., None]
            wr = (w * r).expand(S + (len(J),))
            top = torch.cat([k, wr * k], -1)  # value row: k, ∂'_l k = w_l r_l k
            inner = (torch.diag_embed(w.expand_as(wr)) - wr[..., :, None] * wr[..., None, :]) * k[..., None]
            bottom = torch.cat([-(wr * k)[..., None], inner], -1)  # ∂_k k = −w_k r_k k
            return torch.cat([top[..., None, :], bottom], -2)
        vv, dv, vd, dd = [], [], [], []
        for j in J:
            u1, du1 = _basis(q1[..., j], self.joint_types[j])
            u2, du2 = _basis(q2[..., j], self.joint_types[j])
            p = pos[j]
            vv.append(((u1 * p) * u2).sum(-1).expand(S))
            dv.append(((du1 * p) * u2).sum(-1).expand(S))
            vd.append(((u1 * p) * du2).sum(-1).expand(S))
            dd.append(((du1 * p) * du2).sum(-1).expand(S))
        m = len(J)
        one = torch.ones(S, dtype=q1.dtype, device=q1.device)
        pre, suf = [one], [one]  # pre[t] = Π_{j<t} vv_j, suf[t] = Π_{j>=m-t} vv_j
        for t in range(m):
            pre.append(pre[-1] * vv[t])
            suf.append(suf[-1] * vv[m - 1 - t])
        loo = [pre[t] * suf[m - 1 - t] for t in range(m)]  # Π_{j≠t}
        rows = [[pre[m]] + [vd[t] * loo[t] for t in range(m)]]
        cells = {}
        for t in range(m):  # Π_{j≠t,u} for t < u by a running middle product
            mid = one
            for u in range(t + 1, m):
                cells[t, u] = pre[t] * mid * suf[m - 1 - u]
                mid = mid * vv[u]
        for t in range(m):
            row = [dv[t] * loo[t]]
            for u in range(m):
                if u == t:
                    row.append(dd[t] * loo[t])
                else:
                    row.append(dv[t] * vd[u] * cells[min(t, u), max(t, u)])
            rows.append(row)
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    # -- covariances -------------------------------------------------------------------------------------
    def _rows(self, width: int, grad: bool) -> int:
        n, m1 = self.n_dof, self.n_dof + 1
        per_pair = 8 * (m1 * m1 * (1 + (n * n if grad else 0)) + 3 * n * n)
        return max(1, self.chunk_bytes // max(1, per_pair * width))

    def cross(self, scale: torch.Tensor, pos: list[torch.Tensor], x1: Sequence[torch.Tensor],
              x2: Sequence[torch.Tensor]) -> torch.Tensor:
        """``cov(τ(x1), τ(x2))``, ``(T1 n, T2 n)`` (rows sample-major: ``t n + i``); differentiable in the hyperparameters."""
        (q1, qd1, qdd1), (q2, qd2, qdd2) = x1, x2
        n, T1, T2 = self.n_dof, q1.shape[0], q2.shape[0]
        C1, C2 = self.coefficients(qd1, qdd1), self.coefficients(qd2, qdd2)
        grad = torch.is_grad_enabled() and (scale.requires_grad or any(p.requires_grad for p in pos))
        R = self._rows(T2, grad)
        out = [] if grad else torch.zeros(T1 * n, T2 * n, dtype=q1.dtype, device=q1.device)
        for r in range(0, T1, R):
            blk = 0 if grad else out[r * n : (r + R) * n].view(-1, n, T2, n)
            for J, bl, idx in self.groups:
                P = self.position(J, q1[r : r + R, None], q2[None], pos)  # (R, T2, m+1, m+1)
                A = C1[r : r + R][:, :, bl][..., idx] * scale[bl, None]
                B = C2[:, :, bl][..., idx]
                nb = len(bl)
                for d in range(len(idx)):
                    Ad = A[..., d].reshape(-1, nb)
                    for e in range(len(idx)):
                        G = (Ad @ B[..., e].reshape(-1, nb).T).view(-1, n, T2, n)
                        Pde = P[..., d, e][:, None, :, None]
                        if grad:
                            blk = blk + G * Pde
                        else:
                            blk.addcmul_(G, Pde)
            if grad:
                out.append(blk.reshape(-1, T2 * n))
        return torch.cat(out) if grad else out

    def diag(self, scale: torch.Tensor, pos: list[torch.Tensor], x: Sequence[torch.Tensor]) -> torch.Tensor:
        """The prior covariance of the n torques at each point, ``(T, n, n)``."""
        q, qd, qdd = x
        C = self.coefficients(qd, qdd)
        out = torch.zeros(q.shape[0], self.n_dof, self.n_dof, dtype=q.dtype, device=q.device)
        for J, bl, idx in self.groups:
            P = self.position(J, q, q, pos)  # (T, m+1, m+1)
            A = C[:, :, bl][..., idx]
            out = out + torch.einsum("tibd,tde,tlbe,b->til", A, P, A, scale[bl])
        return out

    def mean_derivatives(self, scale: torch.Tensor, pos: list[torch.Tensor], q: torch.Tensor, Q: torch.Tensor,
                         beta: torch.Tensor) -> torch.Tensor:
        """``m[t, b, d] = s_b Σ_y Σ_e ∂_d ∂'_e k_b(q_t, Q_y) beta[y, b, e]``, ``(T, n_blocks, n + 1)``.

        With ``beta[y, b, e] = Σ_l C[y, l, b, e] α[y, l]`` (α the posterior weights) this is the posterior mean
        of ``∂_d f_b(q_t)``: B̂'s entries and their gradients, V̂ and ĝ = ∂V̂.
        """
        T = q.shape[0]
        out = torch.zeros(T, self.n_blocks, self.n_dof + 1, dtype=q.dtype, device=q.device)
        R = self._rows(Q.shape[0], False)
        for r in range(0, T, R):
            for J, bl, idx in self.groups:
                P = self.position(J, q[r : r + R, None], Q[None], pos)
                m = torch.einsum("xyde,ybe->xbd", P, beta[:, bl][..., idx]) * scale[bl, None]
                out[r : r + R, bl[:, None], idx[None, :]] = m
        return out
