"""GP kernels for robot inverse dynamics: SE, GIP and semiparametric (paper section 2.2).

All kernels are GPyTorch :class:`~gpytorch.kernels.Kernel` subclasses that work in float64 and
return dense tensors (``forward``), so that an exact Cholesky factorization is possible at any
size. Inputs are rows ``x = (q, qd, qdd)`` of size ``3n`` (rad, rad/s, rad/s^2 for revolute joints).
Positive hyperparameters live in log space.
"""
from __future__ import annotations

import math
from typing import Sequence

import gpytorch
import torch
from gpytorch.constraints import Positive

__all__ = ["se_kernel", "se_factor_matmul", "GIPKernel", "SemiparametricKernel", "dense_matrix", "kernel_matmul"]

#: Largest kernel block (number of entries) built at once; 2**22 entries = 32 MiB in float64.
DEFAULT_CHUNK = 2**22

#: Tile of a kernel matrix built at once without autograd (rows, columns): two such tiles fit in L2.
TILE = (256, 1024)


def _tiles(n1: int, n2: int, tile=TILE):
    """Yield (row slice, column slice) pairs covering an n1 x n2 matrix."""
    for r in range(0, n1, tile[0]):
        for c in range(0, n2, tile[1]):
            yield slice(r, min(r + tile[0], n1)), slice(c, min(c + tile[1], n2))


_JOINT_TYPES = ("revolute", "prismatic")


def _log_positive() -> Positive:
    """A positivity constraint whose raw value is the log of the hyperparameter."""
    return Positive(transform=torch.exp, inv_transform=torch.log)


def se_kernel(input_dim: int, *, target_std: float | None = None, lengthscale: float = 1.0) -> gpytorch.kernels.ScaleKernel:
    """ARD squared-exponential kernel with an output scale (eq. 5).

    ``k(x, x') = lambda * exp(-1/2 sum_d (x_d - x'_d)^2 / l_d^2)``. GPyTorch's ``RBFKernel`` has the
    factor 1/2 that the paper's eq. 5 does not, so ``l_d^2 = Sigma_dd / 2``: the same model
    class with rescaled lengthscales. Lengthscales and output scale are stored in log space.

    Args:
        input_dim: number of input columns d (3n for inverse dynamics).
        target_std: standard deviation of the training target; the output scale starts at its
            square (1 when None).
        lengthscale: initial value of every lengthscale (in input units).

    Returns:
        ``ScaleKernel(RBFKernel(ard_num_dims=input_dim))`` in float64.
    """
    if int(input_dim) < 1:
        raise ValueError(f"input_dim must be a positive integer, got {input_dim!r}")
    base = gpytorch.kernels.RBFKernel(ard_num_dims=int(input_dim), lengthscale_constraint=_log_positive())
    kernel = gpytorch.kernels.ScaleKernel(base, outputscale_constraint=_log_positive()).double()
    base.lengthscale = torch.full((1, int(input_dim)), float(lengthscale), dtype=torch.float64)
    scale = 1.0 if target_std is None or not target_std > 0 else float(target_std) ** 2
    kernel.outputscale = torch.tensor(scale, dtype=torch.float64)
    return kernel


@torch.no_grad()
def se_factor_matmul(kernel: gpytorch.kernels.ScaleKernel, x1: torch.Tensor, x2: torch.Tensor, dims: slice,
                     m: torch.Tensor) -> torch.Tensor:
    """``E(x1, x2) @ m`` for one separable factor E of an ARD SE kernel, never holding E.

    The ARD exponent is a sum over input columns, so ``k_SE = lambda * prod_blocks E_block`` with
    ``E_block(x, x') = exp(-1/2 sum_{d in block} (x_d - x'_d)^2 / l_d^2)``. Used by the fast path of
    Inverse2Forward (eqs. 7-9), where the q-block is shared by all query sets.

    Args:
        kernel: a kernel built by :func:`se_kernel`.
        x1: ``(T, len(dims))`` query rows, restricted to the input columns ``dims``.
        x2: ``(N, len(dims))`` training rows, restricted to the same columns.
        dims: the slice of input columns (selects the lengthscales).
        m: (N, k) matrix.

    Returns:
        (T, k) tensor (without the output scale lambda).
    """
    ls = kernel.base_kernel.lengthscale[0, dims]
    shift = x2.mean(0, keepdim=True)  # centring keeps the expansion below accurate (as GPyTorch does)
    a, b = (x1 - shift) / ls, (x2 - shift) / ls
    # -1/2 |a - b|^2 = a.b - |a|^2/2 - |b|^2/2 as one matmul of augmented rows
    a = torch.cat([a, -0.5 * (a * a).sum(-1, keepdim=True), torch.ones_like(a[:, :1])], dim=-1)
    b = torch.cat([b, torch.ones_like(b[:, :1]), -0.5 * (b * b).sum(-1, keepdim=True)], dim=-1)
    out = torch.zeros(a.shape[0], m.shape[-1], dtype=m.dtype, device=m.device)
    buf = torch.empty(TILE, dtype=m.dtype, device=m.device)
    for r, c in _tiles(a.shape[0], b.shape[0]):
        e = buf.view(-1)[: (r.stop - r.start) * (c.stop - c.start)].view(r.stop - r.start, c.stop - c.start)
        torch.matmul(a[r], b[c].T, out=e)
        out[r].addmm_(e.exp_(), m[c])  # the exponent is <= 0 up to rounding
    return out


def _row_chunked(fn, x1: torch.Tensor, x2: torch.Tensor, chunk: int) -> torch.Tensor:
    """Evaluate ``fn(x1_rows, x2)`` in row blocks of at most ``chunk`` entries and concatenate."""
    rows = max(1, chunk // max(x2.shape[-2], 1))
    if x1.shape[-2] <= rows:
        return fn(x1, x2)
    return torch.cat([fn(x1[..., r : r + rows, :], x2) for r in range(0, x1.shape[-2], rows)], dim=-2)


def _needs_graph(*tensors) -> bool:
    return torch.is_grad_enabled() and any(t.requires_grad for t in tensors)


@torch.no_grad()
def dense_matrix(kernel: gpytorch.kernels.Kernel, x1: torch.Tensor, x2: torch.Tensor, *, tile=TILE) -> torch.Tensor:
    """The dense kernel matrix ``K(x1, x2)`` built tile by tile, without autograd.

    Peak memory is the output plus a few tiles, whatever the kernel (GPyTorch's own evaluation of
    an RBF kernel at N = 10,000 holds several N x N temporaries).

    Args:
        kernel: any GPyTorch kernel.
        x1: (T, d) rows.
        x2: (N, d) rows.
        tile: (rows, columns) of one tile.

    Returns:
        (T, N) float tensor.
    """
    if isinstance(kernel, (GIPKernel, SemiparametricKernel)):
        return kernel.forward(x1, x2)  # tiles internally
    out = torch.empty(x1.shape[-2], x2.shape[-2], dtype=x1.dtype, device=x1.device)
    for r, c in _tiles(x1.shape[-2], x2.shape[-2], tile):
        out[r, c] = kernel.forward(x1[r], x2[c])
    return out


@torch.no_grad()
def kernel_matmul(kernel: gpytorch.kernels.Kernel, x1: torch.Tensor, x2: torch.Tensor, m: torch.Tensor,
                  *, tile=TILE) -> torch.Tensor:
    """``K(x1, x2) @ m`` computed tile by tile, never holding K (eq. 4's ``K(x*, X) alpha``).

    Args:
        kernel: any GPyTorch kernel.
        x1: (T, d) query rows.
        x2: (N, d) training rows.
        m: (N, k) matrix (e.g. alpha with k = 1).

    Returns:
        (T, k) tensor.
    """
    out = torch.zeros(x1.shape[-2], m.shape[-1], dtype=m.dtype, device=m.device)
    if isinstance(kernel, GIPKernel):
        blocks = kernel._blocks(kernel.split(x1)[0], x1, kernel.prepare(x2))
    else:
        blocks = ((r, c, kernel.forward(x1[r], x2[c])) for r, c in _tiles(x1.shape[-2], x2.shape[-2], tile))
    for r, c, kb in blocks:
        out[r].addmm_(kb, m[c])
    return out


class GIPKernel(gpytorch.kernels.Kernel):
    """Geometrically Inspired Polynomial kernel (eq. 6, from Dalla Libera & Carli 2020).

    ``k(x, x') = (k_acc(qdd, qdd') + k_vel(qd, qd')) * prod_j k_pos,j(q_j, q'_j)`` with

    * ``k_acc = [qdd, 1] diag(sigma_acc) [qdd', 1]^T`` (n + 1 entries): degree 1 in qdd plus a constant;
    * ``k_vel = (qd diag(sigma_v1) qd'^T) (qd diag(sigma_v2) qd'^T)``: a degree-2 multiplicative
      polynomial kernel (MPK) that spans every product ``qd_k qd_l``;
    * revolute ``k_pos,j = [c, s, 1] diag(sigma_1j) [c', s', 1]^T + ([c, s] diag(sigma_2j) [c', s']^T)
      ([c, s] diag(sigma_3j) [c', s']^T)`` with ``c = cos q_j, s = sin q_j`` (every monomial of degree
      <= 2 in cos and sin); prismatic joints use ``[q_j, 1]`` and ``[q_j]`` in the same form (their
      unused entries of ``sigma_1j, sigma_2j, sigma_3j`` have no effect).

    There is no separate output scale: it is absorbed in ``sigma_acc, sigma_v1``. Every sigma is
    positive and stored as its log (parameters ``log_sigma_*``). The kernel is finite-dimensional
    (low rank): use float64 and a noise floor for a stable Cholesky.

    Implementation: each factor is a weighted inner product of small feature vectors,
    ``k_acc + k_vel = h(x) diag(w_h) h(x')^T`` with ``h = [qdd, 1, qd (x) qd]`` (n + 1 + n^2 entries,
    ``w_h = [sigma_acc, sigma_v1 (x) sigma_v2]``) and ``k_pos,j = f_j(q) diag(w_j) f_j(q')^T`` with 7
    features (:meth:`position_features`). A kernel matrix is then one matmul per factor and n
    elementwise products, built in cache-sized tiles without autograd (rows of at most ``chunk``
    entries with autograd), so ``N = 10,000`` needs about one N x N matrix of memory.

    Args:
        joint_types: ``("revolute" | "prismatic", ...)``, one per DoF n; inputs have 3n columns
            ``(q, qd, qdd)``.
        chunk: largest block (entries) built at once when autograd records the computation.
    """

    has_lengthscale = False

    def __init__(self, joint_types: Sequence[str], *, chunk: int = DEFAULT_CHUNK, **kwargs):
        super().__init__(**kwargs)
        joint_types = tuple(joint_types)
        if not joint_types or any(t not in _JOINT_TYPES for t in joint_types):
            raise ValueError(f"joint_types must be a non-empty sequence of {_JOINT_TYPES}, got {joint_types!r}")
        n = len(joint_types)
        self.joint_types = joint_types
        self.n_dof = n
        self.chunk = int(chunk)
        self.register_buffer("_revolute", torch.tensor([t == "revolute" for t in joint_types]), persistent=False)
        z = lambda *shape: torch.nn.Parameter(torch.zeros(*shape, dtype=torch.float64))  # noqa: E731
        self.register_parameter("log_sigma_acc", z(n + 1))
        self.register_parameter("log_sigma_vel1", z(n))
        self.register_parameter("log_sigma_vel2", z(n))
        self.register_parameter("log_sigma_pos1", z(n, 3))
        self.register_parameter("log_sigma_pos2", z(n, 2))
        self.register_parameter("log_sigma_pos3", z(n, 2))

    # -- feature maps -----------------------------------------------------------------------------
    def split(self, x: torch.Tensor):
        """Split (..., N, 3n) rows into (q, qd, qdd), each (..., N, n)."""
        n = self.n_dof
        if x.shape[-1] != 3 * n:
            raise ValueError(f"GIPKernel inputs must have 3n = {3 * n} columns (q, qd, qdd), got {x.shape[-1]}")
        return x[..., :n], x[..., n : 2 * n], x[..., 2 * n :]

    def motion_features(self, x: torch.Tensor) -> torch.Tensor:
        """``h(x) = [qdd, 1, qd (x) qd]``: (..., N, n + 1 + n^2), so ``k_acc + k_vel = h diag(w_h) h'^T``."""
        _, qd, qdd = self.split(x)
        vv = (qd.unsqueeze(-1) * qd.unsqueeze(-2)).flatten(-2)
        return torch.cat([qdd, torch.ones_like(qdd[..., :1]), vv], dim=-1)

    def motion_weights(self) -> torch.Tensor:
        """``w_h = [sigma_acc (n + 1), sigma_v1 (x) sigma_v2 (n^2)]``."""
        v = (self.log_sigma_vel1.exp().unsqueeze(-1) * self.log_sigma_vel2.exp().unsqueeze(-2)).flatten()
        return torch.cat([self.log_sigma_acc.exp(), v])

    def position_features(self, q: torch.Tensor) -> torch.Tensor:
        """Per-joint features of ``k_pos,j``: (n, ..., N, 7) = [a (3), b (x) b (4)].

        ``a = [c, s, 1]`` and ``b = [c, s]`` for revolute joints, ``a = [q, 0, 1]`` and ``b = [q, 0]``
        for prismatic ones; ``k_pos,j = sum_k sigma_1k a_k a'_k + sum_kl sigma_2k sigma_3l
        (b_k b_l)(b'_k b'_l)`` is then a weighted inner product of these 7 features.
        """
        rev = self._revolute
        c = torch.where(rev, torch.cos(q), q)
        s = torch.where(rev, torch.sin(q), torch.zeros_like(q))
        a = torch.stack([c, s, torch.ones_like(q)], dim=-1)
        b = torch.stack([c, s], dim=-1)
        bb = (b.unsqueeze(-1) * b.unsqueeze(-2)).flatten(-2)
        return torch.cat([a, bb], dim=-1).movedim(-2, 0).contiguous()

    def position_weights(self) -> torch.Tensor:
        """(n, 7) weights of the position features: [sigma_1 (3), sigma_2 (x) sigma_3 (4)]."""
        s2, s3 = self.log_sigma_pos2.exp(), self.log_sigma_pos3.exp()
        return torch.cat([self.log_sigma_pos1.exp(), (s2.unsqueeze(-1) * s3.unsqueeze(-2)).flatten(-2)], dim=-1)

    @property
    def sigma_acc(self) -> torch.Tensor:
        """(n + 1,) diagonal of Sigma_acc; the last entry is the constant (offset) weight."""
        return self.log_sigma_acc.exp()

    # -- evaluation -------------------------------------------------------------------------------
    def prepare(self, x2: torch.Tensor) -> dict:
        """Features of the right-hand rows, computed once for many tiles (no autograd)."""
        return {"h": self.motion_features(x2), "f": self.position_features(self.split(x2)[0])}

    def _blocks(self, q1: torch.Tensor, x1: torch.Tensor | None, pre: dict):
        """Yield ``(rows, cols, tile)`` covering ``K(x1, x2)`` (or the q-factor P when ``x1`` is None).

        No autograd; the row features are computed once per row block and each tile is built in
        place in a reused buffer (valid until the next tile is yielded).
        """
        w = self.position_weights().unsqueeze(-2)
        wh = self.motion_weights() if x1 is not None else None
        f2, h2 = pre["f"], pre.get("h")
        n1, n2 = q1.shape[0], f2.shape[1]
        out = torch.empty(TILE, dtype=f2.dtype, device=f2.device).view(-1)
        tmp = torch.empty_like(out)
        for r0 in range(0, n1, TILE[0]):
            r = slice(r0, min(r0 + TILE[0], n1))
            f1 = self.position_features(q1[r]) * w
            h1 = None if x1 is None else self.motion_features(x1[r]) * wh
            for c0 in range(0, n2, TILE[1]):
                c = slice(c0, min(c0 + TILE[1], n2))
                shape = (r.stop - r.start, c.stop - c.start)
                o, t = out[: shape[0] * shape[1]].view(shape), tmp[: shape[0] * shape[1]].view(shape)
                if h1 is not None:
                    torch.matmul(h1, h2[c].T, out=o)
                    start = 0
                else:
                    torch.matmul(f1[0], f2[0, c].T, out=o)
                    start = 1
                for j in range(start, self.n_dof):
                    torch.matmul(f1[j], f2[j, c].T, out=t)
                    o.mul_(t)
                yield r, c, o

    def _graph_block(self, x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
        """Out-of-place evaluation that autograd can differentiate."""
        t = lambda m: m.transpose(-1, -2)  # noqa: E731
        out = (self.motion_features(x1) * self.motion_weights()) @ t(self.motion_features(x2))
        f1 = self.position_features(self.split(x1)[0]) * self.position_weights().unsqueeze(-2)
        f2 = self.position_features(self.split(x2)[0])
        for j in range(self.n_dof):
            out = out * (f1[j] @ t(f2[j]))
        return out

    def forward(self, x1: torch.Tensor, x2: torch.Tensor, diag: bool = False, **params) -> torch.Tensor:
        """Dense GIP kernel matrix (eq. 6).

        Args:
            x1: (..., T, 3n) rows (q, qd, qdd).
            x2: (..., N, 3n) rows (q, qd, qdd).
            diag: return only ``k(x1_t, x2_t)`` (requires T == N).

        Returns:
            (..., T, N) kernel matrix, or (..., T) when ``diag``.
        """
        if diag:
            if x1.shape[-2] != x2.shape[-2]:
                raise ValueError(f"diag=True needs x1 and x2 with the same rows, got {x1.shape[-2]} and {x2.shape[-2]}")
            hm = (self.motion_features(x1) * self.motion_weights() * self.motion_features(x2)).sum(-1)
            f1, f2 = self.position_features(self.split(x1)[0]), self.position_features(self.split(x2)[0])
            return hm * (f1 * self.position_weights().unsqueeze(-2) * f2).sum(-1).prod(0)
        if _needs_graph(x1, x2, *self.parameters()) or x1.dim() != 2 or x2.dim() != 2:
            return _row_chunked(self._graph_block, x1, x2, self.chunk)
        with torch.no_grad():
            out = torch.empty(x1.shape[-2], x2.shape[-2], dtype=x1.dtype, device=x1.device)
            for r, c, tile in self._blocks(self.split(x1)[0], x1, self.prepare(x2)):
                out[r, c] = tile
            return out

    @torch.no_grad()
    def position_matmul(self, q1: torch.Tensor, q2: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        """``P(q1, q2) @ m`` with the q-factor ``P = prod_j k_pos,j`` (eq. 6), never holding P.

        This is the fast path of Inverse2Forward (eqs. 7-9): P is the only T x N quantity, and every
        component is a contraction of it with ``alpha`` times training features.

        Args:
            q1: (T, n) joint positions of the queries.
            q2: (N, n) joint positions of the training rows.
            m: (N, k) matrix.

        Returns:
            (T, k) tensor.
        """
        out = torch.zeros(q1.shape[-2], m.shape[-1], dtype=m.dtype, device=m.device)
        for r, c, tile in self._blocks(q1, None, {"f": self.position_features(q2)}):
            out[r].addmm_(tile, m[c])
        return out

    def position_factor(self, q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
        """The q-factor ``P = prod_j k_pos,j(q1_j, q2_j)`` of the GIP kernel (eq. 6).

        Args:
            q1: (T, n) joint positions (rad or m).
            q2: (N, n) joint positions.

        Returns:
            (T, N) tensor P.
        """
        f1 = self.position_features(q1) * self.position_weights().unsqueeze(-2)
        f2 = self.position_features(q2)
        out = f1[0] @ f2[0].transpose(-1, -2)
        for j in range(1, self.n_dof):
            out = out * (f1[j] @ f2[j].transpose(-1, -2))
        return out

    # -- weight space: the kernel is finite-dimensional ---------------------------------------------
    def _basis_map(self, joint: int) -> torch.Tensor:
        """(7, d) matrix A with ``position_features = A @ position_basis`` for one joint.

        Revolute: the 7 features ``[c, s, 1, cc, cs, sc, ss]`` span only the 5 functions
        ``u = [1, c, s, cc, cs]`` (``sc = cs`` and ``ss = 1 - cc``). Prismatic: ``[q, 0, 1, qq, 0, 0, 0]``
        span ``u = [1, q, qq]``.
        """
        if self.joint_types[joint] == "revolute":
            rows = [[0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [1, 0, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1],
                    [0, 0, 0, 0, 1], [1, 0, 0, -1, 0]]
        else:
            rows = [[0, 1, 0], [0, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 0], [0, 0, 0], [0, 0, 0]]
        return torch.tensor(rows, dtype=torch.float64, device=self.log_sigma_acc.device)

    @property
    def weight_space_dim(self) -> int:
        """Dimension D of the q-factor's feature space: ``prod_j d_j`` (5 per revolute, 3 per prismatic joint)."""
        return math.prod(5 if t == "revolute" else 3 for t in self.joint_types)

    def position_basis_weights(self) -> list[torch.Tensor]:
        """Per-joint (d_j, d_j) matrices ``M_j = A_j^T diag(w_j) A_j``, so ``k_pos,j = u_j(q)^T M_j u_j(q')``."""
        w = self.position_weights()
        out = []
        for j in range(self.n_dof):
            A = self._basis_map(j)
            out.append(A.T @ (w[j].unsqueeze(-1) * A))
        return out

    def position_kron(self, q: torch.Tensor) -> torch.Tensor:
        """Rows ``U(q) = u_1(q_1) (x) ... (x) u_n(q_n)`` of the reduced position basis, (T, D).

        ``P(q, q') = U(q) (M_1 (x) ... (x) M_n) U(q')^T`` (eq. 6): the q-factor as a finite inner product.
        """
        rev = self._revolute
        c = torch.where(rev, torch.cos(q), q)  # revolute: cos q; prismatic: q
        s = torch.where(rev, torch.sin(q), q * q)  # revolute: sin q; prismatic: q^2
        one = torch.ones_like(q)
        U = None
        for j in range(self.n_dof):
            if self.joint_types[j] == "revolute":
                u = torch.stack([one[:, j], c[:, j], s[:, j], c[:, j] * c[:, j], c[:, j] * s[:, j]], dim=-1)
            else:
                u = torch.stack([one[:, j], c[:, j], s[:, j]], dim=-1)
            U = u if U is None else (U.unsqueeze(-1) * u.unsqueeze(-2)).flatten(-2)
        return U

    @torch.no_grad()
    def weight_space(self, q2: torch.Tensor, m: torch.Tensor, *, rows: int | None = None) -> torch.Tensor:
        """Weights ``W = (M_1 (x) ... (x) M_n) U(q2)^T m``, (D, k), so that ``P(q1, q2) @ m = U(q1) @ W``.

        With ``m = alpha * h(X)`` this turns the posterior mean (eq. 4) into a linear model in the
        kernel's features: a query then costs O(D k) instead of O(N k), and nothing depends on N
        (worth it when D < N, e.g. D = 3,125 for 5 revolute joints against N = 10,000).

        Args:
            q2: (N, n) joint positions of the training rows.
            m: (N, k) matrix (e.g. alpha times the motion features).
            rows: training rows expanded at once (memory ``rows * D`` floats; default: ``chunk / D``).

        Returns:
            (D, k) tensor.
        """
        D, k = self.weight_space_dim, m.shape[-1]
        rows = rows or max(1, self.chunk // D)
        C = torch.zeros(D, k, dtype=m.dtype, device=m.device)
        for r in range(0, q2.shape[0], rows):
            C.addmm_(self.position_kron(q2[r : r + rows]).T, m[r : r + rows])
        dims = [5 if t == "revolute" else 3 for t in self.joint_types]
        C = C.reshape(*dims, k)
        for j, M in enumerate(self.position_basis_weights()):
            C = (C.movedim(j, -1) @ M.T).movedim(-1, j)  # mode-j product with M_j
        return C.reshape(D, k).contiguous()

    @torch.no_grad()
    def weight_space_matmul(self, q1: torch.Tensor, W: torch.Tensor, *, rows: int | None = None) -> torch.Tensor:
        """``U(q1) @ W`` for weights from :meth:`weight_space`: (T, k), equal to ``P(q1, q2) @ m``.

        ``rows`` queries are expanded at once (default: ``min(1024, chunk / D)``).
        """
        rows = rows or max(1, min(1024, self.chunk // self.weight_space_dim))
        out = torch.empty(q1.shape[0], W.shape[-1], dtype=W.dtype, device=W.device)
        for r in range(0, q1.shape[0], rows):
            torch.matmul(self.position_kron(q1[r : r + rows]), W, out=out[r : r + rows])
        return out

    @torch.no_grad()
    def scale_to(self, x: torch.Tensor, target_var: float) -> None:
        """Rescale ``sigma_acc`` and ``sigma_v1`` so that the mean of ``k(x, x)`` equals ``target_var``.

        Used to initialize the kernel from the target's variance (the kernel has no output scale).

        Args:
            x: (N, 3n) training rows.
            target_var: variance of the training target.
        """
        mean_diag = float(self.forward(x, x, diag=True).mean())
        if target_var > 0 and mean_diag > 0 and math.isfinite(mean_diag):
            shift = math.log(target_var / mean_diag)
            self.log_sigma_acc.add_(shift)
            self.log_sigma_vel1.add_(shift)


class SemiparametricKernel(gpytorch.kernels.Kernel):
    """Semiparametric kernel ``k_SP^(i)(x, x') = phi^(i)(x) Sigma phi^(i)(x')^T + k_SE(x, x')`` (section 2.2).

    ``phi^(i)`` is the i-th row of the rigid-body regressor ``Phi(q, qd, qdd)`` (eq. 2), so the
    first term is the covariance of ``phi^(i) w`` under the prior ``w ~ N(0, Sigma)``, Sigma diagonal
    (log space). The regressor is a robot computation (Pinocchio), not a torch function, so this kernel
    takes **augmented inputs**: each row is ``[x, phi^(i)(x)]`` with ``x = (q, qd, qdd)`` of
    ``input_dim`` columns followed by the ``n_params`` regressor entries. The SE part sees only ``x``.
    :class:`~i2f_tutorial.models.InverseDynamicsGP` (``kernel="sp"``) builds these rows with
    ``robot.regressor``; to use the kernel directly, concatenate them yourself.

    Args:
        input_dim: columns of x (3n).
        n_params: number of regressor columns p (10n for Pinocchio's regressor).
        target_std: initial SE output scale is its square.
        chunk: largest kernel block (entries) built at once.
    """

    has_lengthscale = False

    def __init__(self, input_dim: int, n_params: int, *, target_std: float | None = None,
                 chunk: int = DEFAULT_CHUNK, **kwargs):
        super().__init__(**kwargs)
        self.chunk = int(chunk)
        if int(input_dim) < 1 or int(n_params) < 1:
            raise ValueError(f"input_dim and n_params must be positive, got {input_dim!r}, {n_params!r}")
        self.input_dim = int(input_dim)
        self.n_params = int(n_params)
        self.se = se_kernel(self.input_dim, target_std=target_std)
        self.register_parameter("log_sigma_w", torch.nn.Parameter(torch.zeros(self.n_params, dtype=torch.float64)))

    @property
    def sigma_w(self) -> torch.Tensor:
        """(p,) diagonal of Sigma, the prior covariance of the inertial parameters w."""
        return self.log_sigma_w.exp()

    def forward(self, x1: torch.Tensor, x2: torch.Tensor, diag: bool = False, **params) -> torch.Tensor:
        """Dense semiparametric kernel matrix.

        Args:
            x1: (..., T, input_dim + n_params) augmented rows ``[x, phi^(i)(x)]``.
            x2: (..., N, input_dim + n_params) augmented rows.
            diag: return only the diagonal (requires T == N).

        Returns:
            (..., T, N) kernel matrix, or (..., T) when ``diag``.
        """
        d, p = self.input_dim, self.n_params
        for name, x in (("x1", x1), ("x2", x2)):
            if x.shape[-1] != d + p:
                raise ValueError(f"{name} must have input_dim + n_params = {d + p} columns [x, phi], got {x.shape[-1]}")
        sw = self.log_sigma_w.exp()
        if diag:
            a, b = x1[..., d:], x2[..., d:]
            return (a * sw * b).sum(-1) + self.se.forward(x1[..., :d], x2[..., :d], diag=True)

        def block(r, c):
            return (r[..., d:] * sw) @ c[..., d:].transpose(-1, -2) + self.se.forward(r[..., :d], c[..., :d])

        if _needs_graph(x1, x2, *self.parameters()) or x1.dim() != 2 or x2.dim() != 2:
            return _row_chunked(block, x1, x2, self.chunk)
        with torch.no_grad():
            out = torch.empty(x1.shape[-2], x2.shape[-2], dtype=x1.dtype, device=x1.device)
            for r, c in _tiles(x1.shape[-2], x2.shape[-2]):
                out[r, c] = block(x1[r], x2[c])
            return out
