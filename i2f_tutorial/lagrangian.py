"""LIP: inverse dynamics from a learned Lagrangian (Giacomuzzo et al., T-RO 2024), any chain of revolute and
prismatic joints.

The kinetic energy ``T = 1/2 q̇ᵀ B(q) q̇`` (each entry of B in GIP's position space of eq. 6) and the
potential energy ``V(q)`` (the same space) make the torques of eq. 1 linear in one weight vector shared
by all joints, ``τ = Φ(q, q̇, q̈) w`` (the Euler-Lagrange operator on the energy features,
:class:`LagrangianFeatures`). The prior ``w ~ N(0, S)``, S diagonal with GIP's structure (one scale per
block, each entry of B and V, times per-joint scales of the position basis functions, a Kronecker product
as eq. 6's per-joint factors), and a noise variance per joint make the posterior Bayesian linear regression on the stacked rows of
all joints; the hyperparameters maximize that linear model's evidence on a random subset (L-BFGS, fixed
seed). Inverse2Forward then reads the components off the energy: ``B̂ = ∂²T̂/∂q̇²`` (symmetric by
construction), ``ĝ = ∂V̂/∂q``, ``n̂ = τ̂(q, q̇, 0)`` (eqs. 7-9 without the n + 2 query sets).
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from ._checks import as_batch, as_batches, check_dataset_robot, check_number, check_seed, unbatch
from ._lagrangian_features import JOINT_TYPES, LagrangianFeatures
from .gp import random_subset

__all__ = ["LIPModel", "LagrangianFeatures", "JOINT_TYPES", "MAX_FEATURES"]

#: Largest feature space P the weight-space posterior accepts: its P x P precision is ``8 P²`` bytes (0.8 GB).
MAX_FEATURES = 10_000


def _solve_identity_plus(H: torch.Tensor, b: torch.Tensor, refine: int = 2) -> torch.Tensor | None:
    """``H⁻¹ b`` for ``H = I + AᵀA`` (eigenvalues >= 1): Cholesky of the Jacobi-scaled ``D H D`` (unit
    diagonal; nearly noise-free data make ``AᵀA`` huge and badly scaled) with ``refine`` steps of
    iterative refinement; None where the Cholesky fails (the caller then takes the QR path)."""
    d = H.diagonal().rsqrt()
    L, info = torch.linalg.cholesky_ex(d[:, None] * H * d)
    if int(info) != 0:
        return None
    x = d * torch.cholesky_solve((d * b)[:, None], L)[:, 0]
    for _ in range(refine):
        x = x + d * torch.cholesky_solve((d * (b - H @ x))[:, None], L)[:, 0]
    return x


class LIPModel:
    """Inverse dynamics ``τ = Φ(q, q̇, q̈) w`` from a Lagrangian in GIP's position space (LIP, see the module).

    Args:
        robot: anything with ``dof`` and ``joint_types`` (a :class:`~i2f_tutorial.robots.Robot` or a
            :func:`~i2f_tutorial.robots.black_box` robot); every joint revolute or prismatic.
        n_subset: rows of the evidence subset (hyperparameters). lbfgs_iterations: L-BFGS iterations.
        noise_floor: smallest torque noise std, N·m. seed: the subset's seed.
        max_features: the largest P accepted (see :data:`MAX_FEATURES`). chunk: samples per vectorized block.

    Fitted attributes: ``w_`` (P,) posterior mean weights, ``prior_scale_`` (n_pairs + 1,) prior variances per
    block, ``position_scale_`` (per joint, its basis functions' prior factors), ``prior_variance_`` (P,) their
    products (the prior's diagonal covariance), ``noise_std_`` (n,), ``evidence_history_`` (negative log evidence per L-BFGS step), ``timings_`` (s, one entry each: all joints are fitted at once, as the per-joint GPs list theirs).
    """

    dynamics = "inverse"

    def __init__(self, robot: Any, *, n_subset: int = 200, lbfgs_iterations: int = 50, noise_floor: float = 1e-4,
                 seed: int = 0, max_features: int = MAX_FEATURES, chunk: int = 256) -> None:
        dof = getattr(robot, "dof", None)
        types = getattr(robot, "joint_types", None)
        if dof is None or types is None:
            raise TypeError(f"robot must have dof and joint_types (robots.load, robots.from_urdf or robots.black_box), "
                            f"got {type(robot).__name__}")
        if len(tuple(types)) != int(dof):
            raise ValueError(f"robot.joint_types has {len(tuple(types))} entries for {int(dof)} DoF")
        self.robot = robot
        self.dof = int(dof)
        self.features = LagrangianFeatures(types, chunk=int(check_number("chunk", chunk, low=0, integer=True)))
        self.n_subset = int(check_number("n_subset", n_subset, low=0, integer=True))
        self.lbfgs_iterations = int(check_number("lbfgs_iterations", lbfgs_iterations, low=0, strict=False, integer=True))
        self.noise_floor = check_number("noise_floor", noise_floor, low=0.0)
        self.seed = check_seed("seed", seed)
        self.max_features = int(check_number("max_features", max_features, low=0, integer=True))
        P = self.features.n_features
        if P > self.max_features:
            f = self.features
            raise ValueError(
                f"the LIP feature space of this robot ({self.dof} joints {tuple(types)}) has P = {P} weights "
                f"(D = {f.n_position} position features x ({f.n_pairs} entries of B + V)); the weight-space posterior "
                f"holds a P x P matrix ({8 * P * P / 2 ** 30:.3g} GiB) and accepts P <= max_features = {self.max_features}. "
                "Way out: raise max_features= if the memory is there, model fewer joints, or use a kernel-space "
                "(function-space) estimator such as InverseDynamicsGP(robot, 'gip')")

    # -- fitting -----------------------------------------------------------------------------------
    def _tensors(self, *arrays: np.ndarray) -> list[torch.Tensor]:
        return [torch.as_tensor(a, dtype=torch.float64) for a in arrays]

    def _evidence(self, Phi: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Prior variances ``(P,)`` and noise stds ``(n,)`` maximizing the evidence of ``y = Φ w + e`` on the subset.

        The prior variance of a weight is GIP's structure on the energy: its block's scale (an entry of B,
        or V) times one scale per joint and basis function of that weight's position feature (a
        Kronecker product, as the per-joint factors of eq. 6). Dual form: ``K = Φ S Φᵀ + Σ`` (M n x M n).
        """
        f = self.features
        M, n, _ = Phi.shape
        A = Phi.reshape(M * n, -1)
        yv = y.reshape(-1)
        blocks, basis = f.block_of_feature(), f.basis_index()
        var_y = y.var(0).clamp_min(self.noise_floor ** 2)
        mean_diag = (A * A).sum(1).mean().clamp_min(1e-300)
        log_s = torch.full((f.n_pairs + 1,), math.log(float(var_y.mean() / mean_diag)), dtype=torch.float64,
                           requires_grad=True)
        log_pos = [torch.zeros(d, dtype=torch.float64, requires_grad=True) for d in f.basis_sizes]
        log_sig = (0.5 * torch.log(0.01 * var_y)).clone().requires_grad_(True)
        params = [log_s, log_sig, *log_pos]
        floor2 = self.noise_floor ** 2

        def variances() -> torch.Tensor:
            lp = sum(lj[basis[:, j]] for j, lj in enumerate(log_pos))  # (D,)
            return torch.exp(log_s[blocks] + lp.repeat(f.n_pairs + 1))

        def nll() -> torch.Tensor:
            noise = (torch.exp(2 * log_sig) + floor2).repeat(M)
            K = (A * variances()) @ A.T + torch.diag(noise)
            L, info = torch.linalg.cholesky_ex(K)
            jitter = 1e-12 * float(K.diagonal().mean().detach())
            while int(info) != 0 and jitter < float(K.diagonal().mean().detach()):  # round-off at tiny noise
                L, info = torch.linalg.cholesky_ex(K + jitter * torch.eye(K.shape[0], dtype=K.dtype))
                jitter *= 100.0
            a = torch.cholesky_solve(yv[:, None], L)[:, 0]
            return 0.5 * (yv @ a) + torch.log(torch.diagonal(L)).sum() + 0.5 * yv.numel() * math.log(2 * math.pi)

        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=max(self.lbfgs_iterations, 1), line_search_fn="strong_wolfe")
        hist: list[float] = []
        best = [math.inf, [p.detach().clone() for p in params]]

        def closure() -> torch.Tensor:
            opt.zero_grad()
            loss = nll()
            loss.backward()
            hist.append(float(loss.detach()))
            if hist[-1] < best[0]:
                best[0], best[1] = hist[-1], [p.detach().clone() for p in params]
            return loss

        if self.lbfgs_iterations:
            try:
                opt.step(closure)
            except torch.linalg.LinAlgError:
                pass  # a step into a non-PD K: the best hyperparameters evaluated are restored below
        with torch.no_grad():
            for p, v in zip(params, best[1]):
                p.copy_(v)
            self.evidence_history_ = hist
            self.prior_scale_ = torch.exp(log_s).numpy().copy()
            self.position_scale_ = [torch.exp(lj).numpy().copy() for lj in log_pos]
            return variances(), torch.sqrt(torch.exp(2 * log_sig) + floor2)

    def fit(self, dataset: Any) -> "LIPModel":
        """Fit the weights on ``dataset`` (Bayesian linear regression on the stacked joints' rows).

        Hyperparameters (the prior's block and per-joint basis scales, noise std per joint) by the evidence on
        ``n_subset`` random rows (seed ``seed``); then the posterior mean on all N rows,
        ``w = S^½ (I + S^½ Φᵀ Σ⁻¹ Φ S^½)⁻¹ S^½ Φᵀ Σ⁻¹ τ`` (or its dual form when N n < P; a
        streaming QR where round-off defeats the Cholesky). Memory: the P x P precision (``8 P²`` bytes, whatever
        N) and Φ in chunks of ``chunk`` samples (``8 chunk n P`` bytes); the dual form holds ``8 (N n)²``.

        Args:
            dataset: an :class:`~i2f_tutorial.data.Dataset` of this robot (``q, qd, qdd, tau``, (N, n)).
        Returns:
            self.
        Raises:
            ValueError: the data set's DoF or robot differ from the model's.
        """
        check_dataset_robot(self.robot, dataset, type(self).__name__)
        (q, qd, qdd, tau), _ = as_batches(self.dof, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        q, qd, qdd, tau = self._tensors(q, qd, qdd, tau)
        N = q.shape[0]
        t0 = time.perf_counter()
        sub = torch.as_tensor(random_subset(N, self.n_subset, self.seed))
        Phi_s = self.features.regressor(q[sub], qd[sub], qdd[sub])
        s, noise = self._evidence(Phi_s, tau[sub])
        t1 = time.perf_counter()
        self.w_ = self._posterior(q, qd, qdd, tau, s, noise).numpy()
        self.prior_variance_ = s.numpy()
        self.noise_std_ = noise.numpy()
        self.timings_ = {"hyperparameters": [t1 - t0], "posterior": [time.perf_counter() - t1]}  # one entry: all joints
        return self

    def _posterior(self, q, qd, qdd, tau, s: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        P, n, N = self.features.n_features, self.dof, q.shape[0]
        root = s.sqrt()
        if N * n < P:  # dual: (N n) x (N n)
            A = (self.features.regressor(q, qd, qdd) / noise[:, None]).reshape(N * n, P) * root
            K = A @ A.T
            K.diagonal().add_(1.0)
            u = _solve_identity_plus(K, (tau / noise).reshape(-1))
            return self._posterior_qr(q, qd, qdd, tau, root, noise) if u is None else root * (A.T @ u)
        H = torch.eye(P, dtype=torch.float64)
        b = torch.zeros(P, dtype=torch.float64)
        step = max(1, self.features.chunk)
        for r in range(0, N, step):
            A = (self.features.regressor(q[r : r + step], qd[r : r + step], qdd[r : r + step])
                 / noise[:, None]).reshape(-1, P) * root
            H.addmm_(A.T, A)
            b.addmv_(A.T, (tau[r : r + step] / noise).reshape(-1))
        x = _solve_identity_plus(H, b)
        return self._posterior_qr(q, qd, qdd, tau, root, noise) if x is None else root * x

    def _posterior_qr(self, q, qd, qdd, tau, root: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """The same weights by a streaming QR of ``[I; A]`` (never forming ``AᵀA``: its condition number is
        the square root of the normal equations'), for nearly noise-free torques; about 5x slower."""
        P = self.features.n_features
        R = torch.cat([torch.eye(P, dtype=torch.float64), torch.zeros(P, 1, dtype=torch.float64)], 1)
        step = max(1, -(-P // self.dof))  # about P rows per update
        for r in range(0, q.shape[0], step):
            A = (self.features.regressor(q[r : r + step], qd[r : r + step], qdd[r : r + step])
                 / noise[:, None]).reshape(-1, P) * root
            R = torch.linalg.qr(torch.cat([R, torch.cat([A, (tau[r : r + step] / noise).reshape(-1, 1)], 1)]),
                                mode="r")[1][: P + 1]
        x = torch.linalg.solve_triangular(R[:P, :P], R[:P, P:], upper=True)[:, 0]
        return root * x

    # -- prediction --------------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "w_"):
            raise ValueError("this LIPModel is not fitted yet: call fit(dataset) first")

    def _w(self) -> torch.Tensor:
        self._check_fitted()
        return torch.as_tensor(self.w_, dtype=torch.float64)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Torques ``τ̂ = d/dt ∂L̂/∂q̇ − ∂L̂/∂q`` (eq. 1 from the learned Lagrangian), ``(T, n)``."""
        (q, qd, qdd), one = as_batches(self.dof, q=q, qd=qd, qdd=qdd)
        w = self._w()
        return unbatch(self.features.torques(w, *self._tensors(q, qd, qdd)).numpy(), one)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """The torques, as :meth:`__call__` (the name the experiments' scoring uses for every inverse model)."""
        return self(q, qd, qdd)

    def regressor(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Φ(q, q̇, q̈), ``(T, n, P)``, with ``τ̂ = Φ w_`` (the Euler-Lagrange operator on the energy features)."""
        (q, qd, qdd), _ = as_batches(self.dof, q=q, qd=qd, qdd=qdd)
        return self.features.regressor(*self._tensors(q, qd, qdd)).numpy()

    def components(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ĝ, B̂, n̂)`` from the energy (eqs. 7-9): ``ĝ = ∂V̂/∂q``, ``B̂ = ∂²T̂/∂q̇²``, ``n̂ = τ̂(q, q̇, 0)``.

        Args:
            q, qd: positions and velocities, ``(T, n)``.
        Returns:
            ``(T, n)``, ``(T, n, n)`` (symmetric), ``(T, n)``; the same numbers as
            :func:`~i2f_tutorial.inverse2forward.components` on the model as a callable, to round-off.
        """
        (q, qd), _ = as_batches(self.dof, q=q, qd=qd)
        w = self._w()
        qt, qdt = self._tensors(q, qd)
        g = self.features.gravity(w, qt)
        B = self.features.inertia(w, qt)
        nh = self.features.torques(w, qt, qdt, torch.zeros_like(qt))
        return g.numpy(), B.numpy(), nh.numpy()

    def kinetic_energy(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """``T̂(q, q̇) = 1/2 q̇ᵀ B̂(q) q̇``, J, ``(T,)``."""
        (q, qd), one = as_batches(self.dof, q=q, qd=qd)
        return unbatch(self.features.kinetic_energy(self._w(), *self._tensors(q, qd)).numpy(), one)

    def potential_energy(self, q: npt.ArrayLike) -> np.ndarray:
        """``V̂(q)``, J, ``(T,)``, up to a constant (the data do not determine it: 0 weight on the constant feature)."""
        q, one = as_batch("q", q, self.dof)
        return unbatch(self.features.potential_energy(self._w(), self._tensors(q)[0]).numpy(), one)

    def __repr__(self) -> str:
        f = self.features
        return f"LIPModel({getattr(self.robot, 'name', '?')!r}, dof={self.dof}, P={f.n_features}, fitted={hasattr(self, 'w_')})"
