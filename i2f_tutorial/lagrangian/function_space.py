"""LSE and LIP in function space: one GP on the robot's Lagrangian, its torque kernel in closed form
(Giacomuzzo et al., "A black-box physics-informed estimator based on Gaussian process regression for robot
inverse dynamics identification", T-RO 2024).

``L = T − V`` with ``T = 1/2 q̇ᵀ B(q) q̇``: every entry ``B_ac`` (a <= c) an independent GP ``s_b k_b(q, q')``
and V one more, ``s_V k_V``. The Euler-Lagrange equations (eq. 1, ``τ = d/dt ∂L/∂q̇ − ∂L/∂q``) are linear
in L, so the torques of all joints are one multi-output GP whose kernel is the energy kernel with the
operator applied to both arguments (:class:`~i2f_tutorial.lagrangian._kernel.LagrangianKernel`, closed
form). ``kernel="se"`` (LSE): SE position kernels with one lengthscale per joint; ``kernel="gip"``: GIP's
polynomial basis of eq. 6, the function-space form of :class:`~i2f_tutorial.lagrangian.LIPModel` (whose
P weights may be too many: 38,086 on the UR10), exact in N instead. Inverse2Forward reads the components
off the posterior mean energy: ``B̂_b = E[B_b | data]`` (symmetric by construction), ``ĝ = ∂V̂/∂q``,
``n̂ = τ̂(q, q̇, 0)`` (eqs. 7-9 without the n + 2 query sets).
"""
from __future__ import annotations

import copy
import math
import time
import warnings
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from .._checks import (as_batch, as_batches, check_alloc, check_bool, check_number, check_seed,
                      unbatch)
from ._base import EnergyModel, robot_joints
from ._kernel import JOINT_TYPES, KERNEL_NAMES, LagrangianKernel
from ._posterior import gaussian_nll, minimize_with_best
from ..gp import cho_solve, cholesky_with_jitter, flush_denormals, random_subset
from ..protocols import keep_fit_sample

__all__ = ["LagrangianGP", "LSEModel", "KERNEL_NAMES", "JOINT_TYPES", "JITTER"]

#: Variance added to every torque row, relative to the mean prior variance of the rows (evidence and posterior
#: alike). The kernel of ``"gip"`` has a finite rank (its weight count), so with tiny noise ``K + σ² I`` is
#: singular to round-off; a jitter added only when the Cholesky fails would let the evidence drive σ to the
#: floor while the jitter stands in for the noise.
JITTER = 1e-9


class LagrangianGP(EnergyModel):
    """Inverse dynamics from a GP on the Lagrangian (see the module), exact posterior on N n torque rows.

    Args:
        robot: anything with ``dof`` and ``joint_types`` (every joint revolute or prismatic).
        kernel: ``"se"`` (LSE) or ``"gip"`` (LIP in function space), :data:`KERNEL_NAMES`.
        chain: the entry ``B_ac`` (a <= c) depends on the joints after a only (a serial chain); V on all.
        n_subset: samples of the evidence subset (hyperparameters; all n joints of each).
        lbfgs_iterations: L-BFGS iterations. noise_floor: smallest torque noise std, N·m. seed: of the subsets.
        max_samples: the most training samples of the exact posterior (``(max_samples n)²`` floats); more
            are subsampled (``n_used_``, a warning). chunk_bytes: the most bytes of kernel temporaries at once.

    Fitted attributes: ``scale_`` (n_pairs + 1,) block variances (entries of B, then V), ``lengthscale_`` (n,)
    (``"se"``) or ``position_scale_`` (per joint, its basis functions' scales; ``"gip"``), ``noise_std_`` (n,)
    (the learned std with the :data:`JITTER` variance),
    ``evidence_history_``, ``n_used_``, ``jitter_`` (the variance :data:`JITTER` adds to every row, (N·m)²),
    ``timings_`` (s, one entry each: all joints are fitted at once).
    """

    dynamics = "inverse"
    _not_saved = ("kernel_", "L_")  # the kernel is rebuilt by __init__, the (N n)² factor on the first covariance call

    def __init__(self, robot: Any, kernel: str = "se", *, chain: bool = True, n_subset: int = 200,
                 lbfgs_iterations: int = 50, noise_floor: float = 1e-4, seed: int = 0, max_samples: int = 3000,
                 chunk_bytes: int = 2 ** 29) -> None:
        dof, types = robot_joints(robot)
        if not isinstance(kernel, str) or kernel not in KERNEL_NAMES:
            raise ValueError(f"unknown Lagrangian kernel {kernel!r}; known kernels: {KERNEL_NAMES}")
        self.robot, self.dof, self.kernel = robot, int(dof), kernel
        self.chain = check_bool("chain", chain)
        self.n_subset = int(check_number("n_subset", n_subset, low=0, integer=True))
        self.lbfgs_iterations = int(check_number("lbfgs_iterations", lbfgs_iterations, low=0, strict=False, integer=True))
        self.noise_floor = check_number("noise_floor", noise_floor, low=0.0)
        self.seed = check_seed("seed", seed)
        self.max_samples = int(check_number("max_samples", max_samples, low=0, integer=True))
        check_alloc(f"the exact posterior of {type(self).__name__} (max_samples={self.max_samples}, {self.dof} joints)",
                    (self.max_samples * self.dof) ** 2)
        self.kernel_ = LagrangianKernel(types, kernel, chain=self.chain,
                                        chunk_bytes=int(check_number("chunk_bytes", chunk_bytes, low=0, integer=True)))

    # -- fitting -----------------------------------------------------------------------------------
    @staticmethod
    def _tensors(*arrays: np.ndarray) -> list[torch.Tensor]:
        return [torch.as_tensor(a, dtype=torch.float64) for a in arrays]

    def _hyper(self) -> tuple[torch.Tensor, list[torch.Tensor]]:
        pos = [self.lengthscale_] if self.kernel == "se" else self.position_scale_
        return torch.as_tensor(self.scale_), [torch.as_tensor(p) for p in pos]

    def _evidence(self, X: tuple[torch.Tensor, ...], y: torch.Tensor) -> None:
        """Block scales, position hyperparameters and noise stds maximizing the exact all-joints evidence of the subset."""
        kern, (M, n) = self.kernel_, y.shape
        yv, floor2 = y.reshape(-1), self.noise_floor ** 2
        var_y = y.var(0).clamp_min(floor2) if M > 1 else y.pow(2).mean(0).clamp_min(floor2)
        sizes = [n] if self.kernel == "se" else list(kern.basis_sizes)
        log_pos = [torch.zeros(d, dtype=torch.float64, requires_grad=True) for d in sizes]  # lengthscales 1, scales 1
        with torch.no_grad():
            unit = kern.diag(torch.ones(kern.n_blocks, dtype=torch.float64), [p.exp() for p in log_pos], X)
            mean_diag = unit.diagonal(dim1=1, dim2=2).mean().clamp_min(1e-300)
        log_s = torch.full((kern.n_blocks,), math.log(float(var_y.mean() / mean_diag)), dtype=torch.float64,
                           requires_grad=True)
        log_sig = (0.5 * torch.log(0.01 * var_y)).clone().requires_grad_(True)
        params = [log_s, log_sig, *log_pos]

        def nll() -> torch.Tensor:
            K = kern.cross(log_s.exp(), [p.exp() for p in log_pos], X, X)
            rel = JITTER * K.diagonal().mean()  # part of the model: the optimizer cannot hide behind a jitter
            K = 0.5 * (K + K.T) + torch.diag((torch.exp(2 * log_sig) + floor2 + rel).repeat(M))
            return gaussian_nll(K, yv)

        hist, best = minimize_with_best(params, nll, self.lbfgs_iterations)
        with torch.no_grad():
            s, sig, *pos = best
            self.evidence_history_ = hist
            self.scale_ = s.exp().numpy().copy()
            if self.kernel == "se":
                self.lengthscale_ = pos[0].exp().numpy().copy()
            else:
                self.position_scale_ = [p.exp().numpy().copy() for p in pos]
            self.noise_std_ = torch.sqrt(torch.exp(2 * sig) + floor2).numpy().copy()

    def fit(self, dataset: Any) -> "LagrangianGP":
        """Fit on ``dataset``: hyperparameters by the evidence of ``n_subset`` samples, then the exact posterior.

        The posterior weights ``α = (K + Σ)⁻¹ τ`` on the ``N n`` stacked torque rows (one Cholesky; jitter
        when round-off needs it). Memory: ``8 (N n)²`` bytes for K, factored in place, plus the kernel's row
        blocks (``chunk_bytes``). With N > ``max_samples`` a random subset of ``max_samples`` samples (seed ``seed``).

        Args:
            dataset: an :class:`~i2f_tutorial.data.Dataset` of this robot (``q, qd, qdd, tau``, (N, n)).
        Returns:
            self.
        Raises:
            ValueError: the data set's DoF or robot differ from the model's; NaN or inf in the data.
        """
        q, qd, qdd, tau = self._training_arrays(dataset)
        if len(q) > self.max_samples:
            warnings.warn(f"{type(self).__name__}: the exact posterior takes max_samples = {self.max_samples} of the "
                          f"{len(q)} samples (a random subset, seed {self.seed}); raise max_samples if the memory "
                          f"({8 * (len(q) * self.dof) ** 2 / 2 ** 30:.3g} GiB for all) is there", RuntimeWarning, stacklevel=2)
            keep = random_subset(len(q), self.max_samples, self.seed)
            q, qd, qdd, tau = q[keep], qd[keep], qdd[keep], tau[keep]
        q, qd, qdd, tau = self._tensors(q, qd, qdd, tau)
        self.n_used_ = N = q.shape[0]
        t0 = time.perf_counter()
        with flush_denormals():
            sub = torch.as_tensor(random_subset(N, self.n_subset, self.seed))
            self._evidence((q[sub], qd[sub], qdd[sub]), tau[sub])
            t1 = time.perf_counter()
            scale, pos = self._hyper()
            X = (q, qd, qdd)
            learned2 = torch.as_tensor(self.noise_std_) ** 2

            def build() -> torch.Tensor:
                K = self.kernel_.cross(scale, pos, X, X)
                self.jitter_ = JITTER * float(K.diagonal().mean())
                self.noise_std_ = (learned2 + self.jitter_).sqrt().numpy()  # the model's noise: JITTER included
                K.diagonal().add_(torch.as_tensor(self.noise_std_).repeat(N) ** 2)
                return K

            L, _ = cholesky_with_jitter(build(), desc=f"{type(self).__name__}.fit", rebuild=build)
            alpha = cho_solve(L, tau.reshape(-1, 1))[:, 0]
        self.X_, self.L_ = X, L
        self.beta_ = torch.einsum("ylbe,yl->ybe", self.kernel_.coefficients(qd, qdd), alpha.view(N, self.dof))
        self.timings_ = {"hyperparameters": [t1 - t0], "posterior": [time.perf_counter() - t1]}
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    def conditioned_on(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike,
                       tau: npt.ArrayLike) -> "LagrangianGP":
        """A copy whose posterior is on these rows only, the learned hyperparameters and noise kept (no evidence
        fit): the held-out check of :func:`~i2f_tutorial.inverse2forward.validated_identifiability`, as a per-joint
        GP's ``conditioned_on``. On the training rows themselves it is the fitted model's posterior.

        Raises:
            ValueError: the model is not fitted; rows of another DoF, of different lengths, with NaN or inf, or fewer
                than 2.
        """
        q, qd, qdd, tau = self._tensors(*self._conditioning_rows(q, qd, qdd, tau))
        N, (scale, pos), X = q.shape[0], self._hyper(), (q, qd, qdd)
        with flush_denormals():
            K = self.kernel_.cross(scale, pos, X, X)
            K.diagonal().add_(torch.as_tensor(self.noise_std_).repeat(N) ** 2)
            L, _ = cholesky_with_jitter(K, desc=f"{type(self).__name__}.conditioned_on")
            alpha = cho_solve(L, tau.reshape(-1, 1))[:, 0]
        sub = copy.copy(self)
        sub.X_, sub.L_, sub.n_used_ = X, L, N
        sub.beta_ = torch.einsum("ylbe,yl->ybe", self.kernel_.coefficients(qd, qdd), alpha.view(N, self.dof))
        return sub

    def _factor(self) -> torch.Tensor:
        """The Cholesky factor of ``K + Σ`` on the training rows (rebuilt once after :meth:`load`, which does not
        store its ``8 (N n)²`` bytes)."""
        self._check_fitted()
        if getattr(self, "L_", None) is None:
            scale, pos = self._hyper()
            with flush_denormals():
                K = self.kernel_.cross(scale, pos, self.X_, self.X_)
                K.diagonal().add_(torch.as_tensor(self.noise_std_).repeat(self.X_[0].shape[0]) ** 2)
                self.L_ = cholesky_with_jitter(K, desc=f"{type(self).__name__} factor")[0]
        return self.L_

    def _restore_extra(self, extra: dict) -> None:
        """After :meth:`load`: the training inputs as a tuple, the factor to be rebuilt."""
        self.X_, self.L_ = tuple(self.X_), None

    # -- prediction --------------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "beta_"):
            raise ValueError(f"this {type(self).__name__} is not fitted yet: call fit(dataset) first")

    def _means(self, q: torch.Tensor) -> torch.Tensor:
        """Posterior means of every block's value and gradient at q, ``(T, n_blocks, n + 1)``."""
        self._check_fitted()
        scale, pos = self._hyper()
        with flush_denormals():
            return self.kernel_.mean_derivatives(scale, pos, q, self.X_[0], self.beta_)

    def _torques(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        return torch.einsum("tibd,tbd->ti", self.kernel_.coefficients(qd, qdd), m)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Torques ``τ̂ = d/dt ∂L̂/∂q̇ − ∂L̂/∂q`` (eq. 1 from the posterior mean Lagrangian), N·m, ``(T, n)``."""
        (q, qd, qdd), one = as_batches(self.dof, q=q, qd=qd, qdd=qdd)
        q, qd, qdd = self._tensors(q, qd, qdd)
        return unbatch(self._torques(q, qd, qdd, self._means(q)).numpy(), one)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, return_var: bool = False
                ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """The torques, as :meth:`__call__`; with ``return_var`` also their posterior variances ``(T, n)`` (no noise)."""
        tau = self(q, qd, qdd)
        if not return_var:
            return tau
        var = np.diagonal(self.torque_covariance(q, qd, qdd), axis1=-2, axis2=-1).copy()
        return tau, var

    def torque_covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Posterior covariance of the n torque functions at each point (the joints correlate), ``(T, n, n)``, (N·m)².

        ``k(x, x) − k(x, X) (K + Σ)⁻¹ k(X, x)`` (eq. 4's variance for the stacked joints), without the noise.
        """
        (q, qd, qdd), one = as_batches(self.dof, q=q, qd=qd, qdd=qdd)
        self._check_fitted()
        x = self._tensors(q, qd, qdd)
        scale, pos = self._hyper()
        L = self._factor()
        n, Nn = self.dof, L.shape[0]
        R = max(1, self.kernel_.chunk_bytes // (8 * 3 * Nn * n))
        with flush_denormals():
            cov = self.kernel_.diag(scale, pos, x)
            for r in range(0, len(q), R):
                Ks = self.kernel_.cross(scale, pos, [a[r : r + R] for a in x], self.X_)  # (R n, N n)
                V = torch.linalg.solve_triangular(L, Ks.T, upper=False).view(Nn, -1, n)
                cov[r : r + R] -= torch.einsum("zri,zrl->ril", V, V)
        cov = 0.5 * (cov + cov.transpose(1, 2))
        return unbatch(cov.numpy(), one)

    def components(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ĝ, B̂, n̂)`` from the posterior mean energy (eqs. 7-9): ``ĝ = ∂V̂/∂q``, ``B̂_b = E[B_b]``, ``n̂ = τ̂(q, q̇, 0)``.

        Args:
            q, qd: positions and velocities, ``(T, n)``.
        Returns:
            ``(T, n)``, ``(T, n, n)`` (symmetric by construction), ``(T, n)``; the numbers of
            :func:`~i2f_tutorial.inverse2forward.components` on the model as a callable, to round-off.
        """
        (q, qd), _ = as_batches(self.dof, q=q, qd=qd)
        q, qd = self._tensors(q, qd)
        m = self._means(q)
        kern = self.kernel_
        B = torch.zeros(q.shape[0], self.dof, self.dof, dtype=torch.float64)
        B[:, kern.pair_rows, kern.pair_cols] = m[:, : kern.n_pairs, 0]
        B[:, kern.pair_cols, kern.pair_rows] = m[:, : kern.n_pairs, 0]
        nh = self._torques(q, qd, torch.zeros_like(q), m)
        return m[:, kern.n_pairs, 1:].numpy().copy(), B.numpy(), nh.numpy()

    def kinetic_energy(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """``T̂(q, q̇) = 1/2 q̇ᵀ B̂(q) q̇`` (posterior mean), J, ``(T,)``."""
        (q, qd), one = as_batches(self.dof, q=q, qd=qd)
        _, B, _ = self.components(q, qd)
        return unbatch(0.5 * np.einsum("ti,tij,tj->t", qd, B, qd), one)

    def potential_energy(self, q: npt.ArrayLike) -> np.ndarray:
        """``V̂(q)`` (posterior mean), J, ``(T,)``, up to a constant (the data do not determine it)."""
        q, one = as_batch("q", q, self.dof)
        m = self._means(self._tensors(q)[0])
        return unbatch(m[:, self.kernel_.n_pairs, 0].numpy().copy(), one)

    def acceleration_covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, *,
                                include_noise: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``q̈ = B̂⁻¹(τ − n̂)`` (eq. 3) and its first-order covariance ``B̂⁻¹ (C_τ + Σ) B̂⁻ᵀ``, ``(T, n)``, ``(T, n, n)``.

        Every posterior function is affine in q̈, ``τ = B q̈ + n``, so the perturbation ``B̂ δq̈ = ε − (δB q̈ + δn)``
        is the posterior error of the torques at the solved ``(q, q̇, q̈)``: ``C_τ`` is
        :meth:`torque_covariance` there (joints correlated), ``Σ = diag(noise_std_²)`` with ``include_noise``
        (the measured τ is noisy). B̂ must be invertible (``numpy.linalg.LinAlgError`` otherwise).
        """
        (q, qd, tau), one = as_batches(self.dof, q=q, qd=qd, tau=tau)
        include_noise = check_bool("include_noise", include_noise)
        _, B, nh = self.components(q, qd)
        qdd = np.linalg.solve(B, (tau - nh)[..., None])[..., 0]
        C = self.torque_covariance(q, qd, qdd)
        if include_noise:
            C = C + np.diag(np.asarray(self.noise_std_) ** 2)
        Binv = np.linalg.inv(B)
        cov = Binv @ C @ np.swapaxes(Binv, 1, 2)
        return unbatch(qdd, one), unbatch(0.5 * (cov + np.swapaxes(cov, 1, 2)), one)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({getattr(self.robot, 'name', '?')!r}, kernel={self.kernel!r}, dof={self.dof}, "
                f"chain={self.chain}, fitted={hasattr(self, 'beta_')})")


class LSEModel(LagrangianGP):
    """LSE: the Lagrangian GP with SE kernels on the energy blocks (:class:`LagrangianGP` with ``kernel="se"``)."""

    def __init__(self, robot: Any, *, chain: bool = True, n_subset: int = 200, lbfgs_iterations: int = 50,
                 noise_floor: float = 1e-4, seed: int = 0, max_samples: int = 3000, chunk_bytes: int = 2 ** 29) -> None:
        super().__init__(robot, "se", chain=chain, n_subset=n_subset, lbfgs_iterations=lbfgs_iterations,
                         noise_floor=noise_floor, seed=seed, max_samples=max_samples, chunk_bytes=chunk_bytes)
