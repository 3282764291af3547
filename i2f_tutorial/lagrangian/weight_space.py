"""LIP: inverse dynamics from a learned Lagrangian (Giacomuzzo et al., T-RO 2024), any chain of revolute and
prismatic joints.

The kinetic energy ``T = 1/2 q̇ᵀ B(q) q̇`` (each entry of B in GIP's position space of eq. 6, over the joints
after ``min(a, c)`` for a serial chain) and the potential energy ``V(q)`` (the same space, all joints) make the
torques of eq. 1 linear in one weight vector shared by all joints, ``τ = Φ(q, q̇, q̈) w`` (the Euler-Lagrange
operator on the energy features, :class:`LagrangianFeatures`). A diagonal Gaussian prior on w with GIP's
structure and a noise variance per joint make the posterior Bayesian linear regression on the stacked rows of
all joints; the hyperparameters maximize that linear model's evidence on a random subset (L-BFGS, fixed seed).
Inverse2Forward then reads the components off the energy: ``B̂ = ∂²T̂/∂q̇²`` (symmetric by construction),
``ĝ = ∂V̂/∂q``, ``n̂ = τ̂(q, q̇, 0)`` (eqs. 7-9 without the n + 2 query sets); the posterior covariance of the
weights gives the torques' and, to first order, the accelerations' covariances.
"""
from __future__ import annotations

import copy
import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from ._base import EnergyModel, load_energy_model, robot_joints
from .._checks import as_batch, as_batches, check_bool, check_number, check_seed, unbatch
from ._features import JOINT_TYPES, LagrangianFeatures
from ._posterior import (WeightPosterior, accumulate_precision, dual_mean, evidence_hyperparameters,
                                    factor_precision, qr_posterior)
from ..gp import random_subset
from ..protocols import keep_fit_sample

__all__ = ["LIPModel", "LagrangianFeatures", "JOINT_TYPES", "MAX_FEATURES", "lip_model", "load_energy_model",
           "evidence_subset_size", "EVIDENCE_BUDGET"]

#: Largest feature space P the weight-space posterior accepts: its P x P precision is ``8 P²`` bytes (0.8 GB).
MAX_FEATURES = 10_000


#: The dual evidence's budget, ``(M n)² P``: 200 samples of the 5-DoF chain (P = 6,836).
EVIDENCE_BUDGET = (200 * 5) ** 2 * 6836


def evidence_subset_size(n_features: int, dof: int, *, low: int = 200, high: int = 1000) -> int:
    """Samples M of LIP's evidence subset: the most in ``[low, high]`` with ``(M n)² P <=`` :data:`EVIDENCE_BUDGET`.

    On the 2-DoF PANDA (P = 36) the 200 samples that suit 5 DoF set prior scales of needed weights near zero
    (a torque RMSE of 0.0027 N·m whatever N); 1,000 samples give 0.00034. The price is the dual evidence's cost
    at 2-4 DoF (``LIPModel(n_subset="auto")``; the default stays 200).
    """
    m = int(math.sqrt(EVIDENCE_BUDGET / max(int(n_features), 1)) / max(int(dof), 1))
    return max(low, min(high, m))


def lip_model(robot: Any, *, chain: bool = True, max_features: int | None = None, **kwargs: Any) -> Any:
    """An unfitted LIP model of ``robot`` in the cheaper of its two exact forms, chosen once here.

    The weight space (:class:`LIPModel`: a ``P x P`` precision, whatever N) where its P weights are at most
    ``max_features`` (:data:`MAX_FEATURES`), else the function space (:class:`~i2f_tutorial.lse.LagrangianGP` with
    GIP's kernel: the ``N n x N n`` Gram matrix, exact up to its ``max_samples``), as on the UR10 (P = 38,086).
    The estimator ``"lip"`` of :mod:`i2f_tutorial.estimators` builds its models here; ``kwargs`` (``seed``,
    ``n_subset``, ``lbfgs_iterations``, ...) go to the class chosen.
    """
    from .function_space import LagrangianGP

    limit = MAX_FEATURES if max_features is None else max_features
    P = LagrangianFeatures(getattr(robot, "joint_types", ()), chain=chain).n_features
    if P <= limit:
        return LIPModel(robot, chain=chain, max_features=limit, **kwargs)
    return LagrangianGP(robot, "gip", chain=chain, **kwargs)


class LIPModel(EnergyModel):
    """Inverse dynamics ``τ = Φ(q, q̇, q̈) w`` from a Lagrangian in GIP's position space (LIP, see the module).

    Prior (the convention a function-space twin of this model shares): the weights are independent,
    ``w ~ N(0, S)``; the weight of block b (an entry ``B_ac``, ``a <= c``, in ``triu`` order, then V; see
    :meth:`LagrangianFeatures.block_joints`) with multi-index m over its joints ``J_b`` has the variance
    ``S_bm = s_b prod_{j in J_b} p_j[m_j]``: one scale ``s_b`` per block (``prior_scale_``, n_pairs + 1 entries)
    times per-joint scales ``p_j`` of the basis functions ``[1, cos, sin, cos², cos sin]`` (revolute) or
    ``[1, q, q²]`` (prismatic), shared by all blocks (``position_scale_``). Noise: independent, std
    ``noise_std_[i]`` on joint i. With ``chain=True``, ``J_ac = (a + 1, ..., n - 1)`` and ``J_V`` = all joints.

    Memory of the exact posterior, whatever N: the factor of the P x P precision (``8 P²`` bytes, kept after
    :meth:`fit` for the covariances; 0.37 GB at P = 6,836, the 5-DoF chain), the precision itself while fitting
    (another ``8 P²``), one chunk of Φ (``8 chunk n P``: 70 MB) and the training rows (``32 N n``, for a lazy
    factor): ``16 P² + 8 chunk n P + 32 N n`` bytes at the peak, 0.8 GB at 5 DoF; its function-space form would hold the
    ``N n x N n`` Gram matrix, ``8 (N n)²`` bytes (20 GB at N = 10,000 and 5 DoF). For ``N n < P`` the mean
    comes from that dual form (``8 (N n)²``) and the factor is computed on the first covariance call.

    Args:
        robot: anything with ``dof`` and ``joint_types`` (a :class:`~i2f_tutorial.robots.Robot` or a
            :func:`~i2f_tutorial.robots.black_box` robot); every joint revolute or prismatic.
        chain: True (a serial chain: B's entries on the joints after ``min(a, c)``) or False (all joints).
        n_subset: samples of the evidence subset (hyperparameters); ``"auto"``: :func:`evidence_subset_size` (the
            most, up to 1,000, whose dual Gram costs no more than 200 samples of the 5-DoF chain; 200 samples
            over-prune a small feature space, see there). lbfgs_iterations: L-BFGS iterations.
        noise_floor: smallest torque noise std, N·m. seed: the subset's seed.
        max_features: the largest P accepted (see :data:`MAX_FEATURES`). chunk: samples per vectorized block.

    Fitted attributes: ``w_`` (P,) posterior mean weights, ``prior_scale_``, ``position_scale_`` (above),
    ``prior_variance_`` (P,) the diagonal of S, ``noise_std_`` (n,), ``posterior_`` (the weights' posterior:
    ``mean``, ``root`` = S^½, ``factor``), ``evidence_history_`` (negative log evidence per L-BFGS step),
    ``timings_`` (s, one entry each: all joints are fitted at once, as the per-joint GPs list theirs).
    """

    dynamics = "inverse"
    _not_saved = ("posterior_",)  # saved without its P x P factor (rebuilt from the training rows when needed)

    def __init__(self, robot: Any, *, chain: bool = True, n_subset: int | str = 200, lbfgs_iterations: int = 50,
                 noise_floor: float = 1e-4, seed: int = 0, max_features: int = MAX_FEATURES, chunk: int = 256) -> None:
        dof, types = robot_joints(robot)
        self.robot = robot
        self.dof = int(dof)
        self.chain = check_bool("chain", chain)
        self.features = LagrangianFeatures(types, chain=self.chain,
                                           chunk=int(check_number("chunk", chunk, low=0, integer=True)))
        self.n_subset = (evidence_subset_size(self.features.n_features, self.dof) if n_subset == "auto"
                         else int(check_number("n_subset", n_subset, low=0, integer=True)))
        self.lbfgs_iterations = int(check_number("lbfgs_iterations", lbfgs_iterations, low=0, strict=False, integer=True))
        self.noise_floor = check_number("noise_floor", noise_floor, low=0.0)
        self.seed = check_seed("seed", seed)
        self.max_features = int(check_number("max_features", max_features, low=0, integer=True))
        f = self.features
        P = f.n_features
        if P > self.max_features:
            nT = P - f.block_sizes[-1]
            raise ValueError(
                f"the LIP feature space of this robot ({self.dof} joints {tuple(types)}, chain={self.chain}) has "
                f"P = {P} weights ({nT} for the {f.n_pairs} entries of B + {f.block_sizes[-1]} for V); the weight-space "
                f"posterior holds a P x P matrix ({8 * P * P / 2 ** 30:.3g} GiB) and accepts P <= max_features = "
                f"{self.max_features}. Way out: a function-space (kernel-space) estimator, whose cost grows with the "
                "samples N instead of P, such as InverseDynamicsGP(robot, 'gip'); or raise max_features= if the memory "
                "is there" + ("; or chain=True" if not self.chain else "") + ". lagrangian.lip_model(robot) picks the "
                "function-space LIP (lse.LagrangianGP(robot, 'gip')) for such robots")

    # -- fitting -----------------------------------------------------------------------------------
    def _tensors(self, *arrays: np.ndarray) -> list[torch.Tensor]:
        return [torch.as_tensor(a, dtype=torch.float64) for a in arrays]

    def fit(self, dataset: Any) -> "LIPModel":
        """Fit the weights on ``dataset`` (Bayesian linear regression on the stacked joints' rows).

        Hyperparameters (the prior's block and per-joint basis scales, noise std per joint) by the evidence on
        ``n_subset`` random rows (seed ``seed``); then the posterior on all N rows, mean
        ``w = S^½ (I + S^½ Φᵀ Σ⁻¹ Φ S^½)⁻¹ S^½ Φᵀ Σ⁻¹ τ`` and the Cholesky factor of that precision (or the dual
        form of the mean when N n < P; a streaming QR where round-off defeats the Cholesky). Memory: see the class.

        Args:
            dataset: an :class:`~i2f_tutorial.data.Dataset` of this robot (``q, qd, qdd, tau``, (N, n)).
        Returns:
            self.
        Raises:
            ValueError: the data set's DoF or robot differ from the model's, or it holds NaN or inf.
        """
        q, qd, qdd, tau = self._training_arrays(dataset)
        q, qd, qdd, tau = self._tensors(q, qd, qdd, tau)
        N = q.shape[0]
        t0 = time.perf_counter()
        sub = torch.as_tensor(random_subset(N, self.n_subset, self.seed))
        hyper = evidence_hyperparameters(self.features, self.features.regressor(q[sub], qd[sub], qdd[sub]), tau[sub],
                                         self.noise_floor, self.lbfgs_iterations)
        t1 = time.perf_counter()
        self.evidence_history_ = hyper["history"]
        self.prior_scale_, self.position_scale_ = hyper["prior_scale"], hyper["position_scale"]
        s, noise = hyper["variances"], hyper["noise"]
        self._train = (q, qd, qdd, tau)
        self.posterior_ = self._posterior(q, qd, qdd, tau, s, noise)
        self.w_ = self.posterior_.mean.numpy()
        self.prior_variance_ = s.numpy()
        self.noise_std_ = noise.numpy()
        self.timings_ = {"hyperparameters": [t1 - t0], "posterior": [time.perf_counter() - t1]}  # one entry: all joints
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    def conditioned_on(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, tau: npt.ArrayLike) -> "LIPModel":
        """A copy whose weight posterior is on these rows only, the learned prior variances and noise kept (no
        evidence fit): the held-out check of :func:`~i2f_tutorial.inverse2forward.validated_identifiability`, as a
        per-joint GP's ``conditioned_on``. On the training rows themselves it is the fitted model's posterior.

        Raises:
            ValueError: the model is not fitted; rows of another DoF, of different lengths, with NaN or inf, or fewer
                than 2.
        """
        q, qd, qdd, tau = self._tensors(*self._conditioning_rows(q, qd, qdd, tau))
        sub = copy.copy(self)
        sub._train = (q, qd, qdd, tau)
        sub.posterior_ = self._posterior(q, qd, qdd, tau, torch.as_tensor(self.prior_variance_),
                                         torch.as_tensor(self.noise_std_))
        sub.w_ = sub.posterior_.mean.numpy()
        return sub

    def _posterior(self, q, qd, qdd, tau, s: torch.Tensor, noise: torch.Tensor) -> WeightPosterior:
        f, root = self.features, s.sqrt()
        if q.shape[0] * self.dof < f.n_features:  # dual: (N n) x (N n); the factor waits for a covariance call
            return WeightPosterior(root * dual_mean(f, q, qd, qdd, tau, root, noise), root)
        H, b = accumulate_precision(f, q, qd, qdd, tau, root, noise)
        out = factor_precision(H, b)
        del H
        if out is not None:
            return WeightPosterior(root * out[0], root, out[1], out[2])
        x, R = qr_posterior(f, q, qd, qdd, tau, root, noise)
        return WeightPosterior(root * x, root, R.T)

    def _extra_state(self) -> dict:
        post = self.posterior_
        return {"posterior": [post.mean, post.root, post.scale], "train": list(self._train)}

    def _restore_extra(self, extra: dict) -> None:
        mean, root, scale = extra["posterior"]
        self.posterior_, self._train = WeightPosterior(mean, root, None, scale), tuple(extra["train"])

    def _factored(self) -> WeightPosterior:
        """The posterior with its factor (computed now from the training rows if the dual form skipped it)."""
        self._check_fitted()
        post = self.posterior_
        if post.factor is None:
            noise = torch.as_tensor(self.noise_std_)
            H, b = accumulate_precision(self.features, *self._train, post.root, noise)
            out = factor_precision(H, b)
            del H
            if out is None:
                post.factor = qr_posterior(self.features, *self._train, post.root, noise)[1].T
                post.scale = torch.ones_like(post.root)
            else:
                post.factor, post.scale = out[1], out[2]
        return post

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

    def _torque_cov(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, include_noise: bool) -> torch.Tensor:
        """``(T, n, n)``: ``Φ Σ_w Φᵀ`` per sample (plus ``diag(noise_std_²)``), in chunks of ``chunk`` samples."""
        post, n, step = self._factored(), self.dof, max(1, self.features.chunk)
        out = []
        for r in range(0, q.shape[0], step):
            Phi = self.features.regressor(q[r : r + step], qd[r : r + step], qdd[r : r + step])
            X = post.whiten(Phi.reshape(-1, Phi.shape[-1])).reshape(-1, Phi.shape[0], n)  # (P, T, n)
            out.append(torch.einsum("ptn,ptm->tnm", X, X))
        cov = torch.cat(out)
        if include_noise:
            cov = cov + torch.diag(torch.as_tensor(self.noise_std_) ** 2)
        return cov

    def torque_covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, *,
                          include_noise: bool = False) -> np.ndarray:
        """Posterior covariance of the joint torques of eq. 1, ``Φ(q, q̇, q̈) Σ_w Φᵀ``, ``(T, n, n)`` (N·m)².

        The joints are correlated (one weight vector for all). Cost: one triangular solve with the P x P factor
        per row, ``P² n`` flops per sample.

        Args:
            q, qd, qdd: ``(T, n)`` states and accelerations.
            include_noise: add the learned noise variances ``diag(noise_std_²)`` (the covariance of a new
                measurement instead of the noise-free function's).
        """
        (q, qd, qdd), one = as_batches(self.dof, q=q, qd=qd, qdd=qdd)
        cov = self._torque_cov(*self._tensors(q, qd, qdd), check_bool("include_noise", include_noise))
        return unbatch(cov.numpy(), one)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, return_var: bool = False, *,
                include_noise: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """The torques, as :meth:`__call__` (the name the experiments' scoring uses for every inverse model).

        Args:
            q, qd, qdd: ``(T, n)``.
            return_var: also return the torques' posterior variances, ``(T, n)``, the diagonal of
                :meth:`torque_covariance`: the noise-free function's, unless ``include_noise``.
            include_noise: add the learned noise variances ``noise_std_²`` (with ``return_var``).
        Returns:
            ``τ̂`` ``(T, n)``, or ``(τ̂, var)``.
        """
        tau = self(q, qd, qdd)
        if not check_bool("return_var", return_var):
            return tau
        cov = self.torque_covariance(q, qd, qdd, include_noise=include_noise)
        return tau, np.diagonal(cov, axis1=-2, axis2=-1).copy()

    def acceleration_covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, *,
                                include_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Forward dynamics ``q̈ = B̂⁻¹ (τ − n̂)`` (eq. 7 with the components of eqs. 8-9 from the energy) and its
        first-order posterior covariance.

        ``B(w) q̈ + n(w) = Φ(q, q̇, q̈) w`` is linear in w, so a weight perturbation ``δw`` moves ``q̈`` by
        ``−B̂⁻¹ Φ δw``: ``cov(q̈) = B̂⁻¹ Φ(q, q̇, q̈) Σ_w Φᵀ B̂⁻ᵀ``, plus ``B̂⁻¹ Σ_noise B̂⁻ᵀ`` with ``include_noise``
        (τ is a measurement carrying the learned noise, ``Σ_noise = diag(noise_std_²)``).

        Args:
            q, qd, tau: ``(T, n)`` states and torques.
            include_noise: add the torque noise's share (default True).
        Returns:
            ``q̈`` ``(T, n)`` rad/s² and its covariance ``(T, n, n)``.
        Raises:
            ValueError: B̂ is singular at some state.
        """
        (q, qd, tau), one = as_batches(self.dof, q=q, qd=qd, tau=tau)
        q, qd, tau = self._tensors(q, qd, tau)
        w = self._w()
        B = self.features.inertia(w, q)
        nh = self.features.torques(w, q, qd, torch.zeros_like(q))
        qdd = torch.linalg.solve_ex(B, (tau - nh).unsqueeze(-1))[0][..., 0]
        if not bool(torch.isfinite(qdd).all()):
            raise ValueError("the learned inertia B̂ is singular at some of these states: no acceleration")
        S = self._torque_cov(q, qd, qdd, check_bool("include_noise", include_noise))
        X = torch.linalg.solve(B, S)  # B̂⁻¹ Σ_τ
        cov = torch.linalg.solve(B, X.transpose(1, 2))
        return unbatch(qdd.numpy(), one), unbatch((0.5 * (cov + cov.transpose(1, 2))).numpy(), one)

    def weight_samples(self, n_samples: int, seed: int = 0) -> np.ndarray:
        """``(n_samples, P)`` draws from the weights' posterior ``N(w_, Σ_w)`` (a fixed seed)."""
        k = int(check_number("n_samples", n_samples, low=0, integer=True))
        gen = torch.Generator().manual_seed(check_seed("seed", seed))
        return self._factored().sample(k, gen).numpy()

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
        return (f"LIPModel({getattr(self.robot, 'name', '?')!r}, dof={self.dof}, chain={self.chain}, P={f.n_features}, "
                f"fitted={hasattr(self, 'w_')})")
