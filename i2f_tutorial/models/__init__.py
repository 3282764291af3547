"""GP models of robot dynamics, one exact GP per joint (paper sections 2.2-2.3).

* :class:`InverseDynamicsGP`: ``(q, qd, qdd) -> tau`` with the SE, GIP or semiparametric kernel,
  optionally around a rigid-body prior mean; ``components(q, qd)`` gives ``g, B, n`` (eqs. 7-9)
  exploiting the kernel's structure, for :mod:`i2f_tutorial.inverse2forward`.
* :class:`ForwardDynamicsGP`: ``(q, qd, tau) -> qdd`` with the SE kernel (the paper's SE_FD
  baseline), optionally around the ABA prior mean (the residual model of section 2.3).
* :class:`RigidBodyLS`: not a GP: the classic parametric baseline, eq. 2's inertial parameters
  (and friction) identified by least squares, an inverse-dynamics callable like the GP models.
* :class:`PhysicallyConsistentLS`: the same least squares under the LMIs of physical consistency (every
  body's pseudo-inertia positive semidefinite, Wensing, Kim and Slotine 2017), so B(q) is positive definite.
* :class:`KNNInverseModel`, :class:`KNNForwardModel`: k-nearest-neighbour regressors of the inverse and the
  forward map, k chosen by blocked cross-validation on the training data (:mod:`i2f_tutorial.models.knn`).

Training (both): the hyperparameters maximize the exact marginal likelihood on a **random subset**
of ``n_subset`` training samples (Adam, then L-BFGS); the posterior (eq. 4) then uses
**all** N samples with one exact Cholesky per joint.

Saving: ``model.save(path)``; ``InverseDynamicsGP.load(path, robot)`` or, for a model of any class (the
Lagrangian models too), :func:`i2f_tutorial.protocols.load_model` ``(path, robot)``.
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch

from .. import inverse2forward
from ..protocols import affine_torques
from .baselines import LS_CONDITION_WARN, RigidBodyLS, RigidBodyPrior
from .consistent_ls import PhysicallyConsistentLS
from .knn import KNNForwardModel, KNNInverseModel
from .._checks import as_batch, as_batches, unbatch
from ._guard import GUARD_FOLDS, heldout_errors
from ._per_joint import DTYPES, PerJointGP
from ._config import POSTERIOR_METHODS, TrainingConfig
from ..gp import flush_denormals

__all__ = ["InverseDynamicsGP", "ForwardDynamicsGP", "RigidBodyLS", "RigidBodyPrior", "TrainingConfig", "DTYPES",
           "POSTERIOR_METHODS", "LS_CONDITION_WARN", "KNNInverseModel", "KNNForwardModel", "PhysicallyConsistentLS",
           "knn_fallback", "se_fd_fallback", "ReachForward", "REACH_QUANTILE", "heldout_errors", "GUARD_FOLDS"]


class InverseDynamicsGP(PerJointGP):
    """Inverse dynamics ``tau = f(q, qd, qdd)`` learned with one exact GP per joint (section 2.2).

    Training (see :meth:`fit`): hyperparameters maximize the exact marginal likelihood on a random
    subset of ``n_subset`` samples, then the posterior (eq. 4) uses all N samples. Defaults: a
    1,000-sample subset, 100 Adam steps at lr 0.1 (log-space hyperparameters), then 50 L-BFGS
    iterations; on a 3-DoF PANDA (0.01 N m noise, N = 3,000) the L-BFGS stage lowered GIP's torque
    RMSE from 0.0052 to 0.0041 N m, where 100 more Adam steps did not.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` (DoF, joint types; its regressor for ``"sp"``).
        kernel: a registered name, ``"se"`` (eq. 5), ``"gip"`` (eq. 6) or ``"sp"`` (semiparametric:
            ``phi^(i) Sigma phi^(i)T + SE`` with ``phi^(i)`` the i-th row of ``robot.regressor``, eq. 2),
            see :data:`~i2f_tutorial.kernels.KERNELS`; or any ``gpytorch.kernels.Kernel`` instance on
            the 3n inputs (e.g. ``ScaleKernel(MaternKernel(nu=2.5, ard_num_dims=3 * n))``), copied
            once per joint and run on the generic paths.
        prior_mean: None (zero mean) or ``"rigid_body"``: ``m_i`` = i-th output of the nominal robot's
            RNEA (eq. 1), so that the GP models the residual.
        nominal_robot: robot of the prior mean (default: ``robot``).
        config: the training knobs, a :class:`TrainingConfig` (default ``TrainingConfig()``).
        device: torch device (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...): every tensor of the fitted model
            (training inputs, ``alpha``, hyperparameters, Cholesky and inducing factors) lives there, and
            nothing is moved to the CPU until results are handed back as numpy arrays. An unknown name,
            or ``"cuda"`` where torch sees no GPU, is a ``ValueError`` listing the valid ones.
        dtype: a training knob (:attr:`TrainingConfig.dtype`), ``"float64"`` (default) or ``"float32"``
            (:data:`DTYPES`): the floating-point type of every tensor of the model and of its
            computations; predictions are returned as float64 numpy
            arrays either way. float32 halves the memory, but its round-off (about 1e-7 of the kernel
            matrix's largest eigenvalue) exceeds the noise variance of nearly noise-free torques: the
            Choleskys need jitter (added automatically, with a ``RuntimeWarning``) and the model is
            less accurate. Measured on a 3-DoF PANDA, 0.01 N m noise, N = 2,000-5,000, one CPU thread
            (``benchmarks/bench_dtype.py``): fits 1.2-2x faster, torque RMSE 5-10x higher (GIP 0.036
            against 0.0041 N m at N = 5,000); with more noise (0.05 N m, 2 DoF, Adam only) the two agree to a few
            percent. ``method="weight_space"`` squares the features' condition number and generally needs
            float64 (a failure says so). An unknown name is a ``ValueError`` listing the valid ones.
        progress: show a tqdm bar per joint.
        **knobs: individual :class:`TrainingConfig` fields overriding ``config`` (``n_subset``,
            ``iterations``, ``lr``, ``lbfgs_iterations``, ``noise_floor``, ``noise_init``,
            ``min_samples``, ``keep_cholesky``, ``chunk``, ``seed``, ``method``: ``"exact"``,
            ``"weight_space"`` (GIP, any N), ``"inducing"`` (SGPR, any kernel, with ``n_inducing``
            inducing inputs) or ``"svgp"`` (GPyTorch's SVGP on mini-batches, ``svgp_batch_size``,
            ``svgp_epochs``, ``svgp_lr``, ``learn_inducing``), see :class:`TrainingConfig`). Lengthscales start at 1, the
            SE output scale at the target's variance, GIP's scale so that mean k(x, x) equals it.

    Fitted attributes (set by :meth:`fit` and :meth:`load`):

    * ``gps_``: one :class:`JointGP` per joint (its ``kernel``, ``x_train``, ``alpha``);
    * ``loss_history``: per joint, the negative log marginal likelihood per sample at every step
      (NaN where an L-BFGS line-search probe could not be evaluated; use ``np.nanmin``);
    * ``jitter_``: per joint, the jitter the posterior Cholesky needed (0 when none);
    * ``timings_``: seconds spent on ``"hyperparameters"`` and ``"posterior"``;
    * ``subset_``: indices of the hyperparameter subset;
    * ``joint_kernels_``: each joint's kernel name (the model's, or ``"se"`` where the kernel guard served SE);
    * ``kernel_guard_``: per joint, None (no held-out check: not a guarded kernel, a simulated data set, or the
      ``kernel_guard`` knob off) or the check's ``{"heldout": {kernel: nMSE, "mean": nMSE}, "kernel": served}``.
    """

    dynamics: ClassVar[str] = "inverse"
    _inputs = ("q", "qd", "qdd")
    _target = "tau"
    _priors = ("rigid_body",)
    #: The kernels the ``kernel_guard`` knob holds out on a log, and the one it falls back to.
    guarded_kernels: ClassVar[tuple[str, ...]] = ("gip", "gip_friction")
    guard_kernel: ClassVar[str] = "se"

    def _prior(self, arrays):
        return self.nominal_robot.inverse_dynamics(*arrays)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, return_var: bool = False,
                include_noise: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Predicted joint torques, the posterior mean of eq. 4 plus the prior mean.

        Args:
            q, qd, qdd: (T, n) positions (rad), velocities (rad/s), accelerations (rad/s^2), or (n,).
            return_var: also return the posterior variance of each joint's torque, N^2 m^2.
            include_noise: add the learned noise variance (predictive variance of a measurement).

        Returns:
            tau (T, n) in N m [, var (T, n)] as numpy arrays.
        """
        return self._predict({"q": q, "qd": qd, "qdd": qdd}, return_var, include_noise)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Posterior mean torques (T, n): ``predict(q, qd, qdd)``."""
        return self.predict(q, qd, qdd)

    def components(self, q: npt.ArrayLike, qd: npt.ArrayLike, method: str = "auto") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gravity, inertia and nonlinear terms read off the model (eqs. 7-9, Algorithm 1).

        ``g = f(q, 0, 0)``, ``B_ij = f_i(q, 0, 1_j) - g_i`` and ``n = f(q, qd, 0)``, computed
        exploiting the kernel's structure (``method="structured"``, the default when every joint's
        kernel has a structured path, :meth:`FastPaths.components <i2f_tutorial.kernels.FastPaths.components>`: SE and GIP):
        GIP's q-factor ``P = prod_j k_pos,j(q*, Q)`` and SE's q-factor are built once per query and
        contracted with alpha times training features; nothing T x N is ever held. For GIP with
        D <= N features in q (D = 5^n for n revolute joints), ``P @ (alpha * h(X))`` is evaluated
        as a linear model in those features (:meth:`GIPKernel.weight_space_weights
        <i2f_tutorial.kernels.GIPKernel.weight_space_weights>`, built once per model), so a query costs
        O(D) instead of O(N). The ``"generic"`` method stacks the n + 2 query sets and calls
        :meth:`predict` once.

        Args:
            q, qd: (T, n) positions and velocities (or (n,)).
            method: ``"auto"``, ``"structured"`` (kernels with a structured path) or ``"generic"``
                (the n + 2 query sets of :func:`~i2f_tutorial.inverse2forward.query_sets` through :meth:`predict`).

        Returns:
            (g (T, n), B (T, n, n), n_hat (T, n)) in N m and kg m^2 as numpy arrays.
        """
        self._check_fitted()
        if method not in ("auto", "structured", "generic"):
            raise ValueError(f"method must be 'auto', 'structured' or 'generic', got {method!r}")
        (q, qd), was_1d = as_batches(self.n, q=q, qd=qd)
        structured = all(getattr(gp.kernel, "has_components", False) for gp in self.gps_)
        if method == "auto":
            method = "structured" if structured else "generic"
        if method == "structured" and not structured:
            raise ValueError(f"method='structured' needs a kernel with a structured Inverse2Forward path "
                             f"(FastPaths.components); {self.kernel_name!r} has none: use method='generic'")
        if method == "generic":
            g, B, nh = inverse2forward.components(self.predict, q, qd)
        else:
            g, B, nh = self._components_structured(q, qd)
            if self.prior_mean:
                g = g + self.nominal_robot.gravity(q)
                B = B + self.nominal_robot.inertia(q)
                nh = nh + self.nominal_robot.nonlinear(q, qd)
        return unbatch(g, was_1d), unbatch(B, was_1d), unbatch(nh, was_1d)

    @flush_denormals()
    @torch.no_grad()
    def query_covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """Posterior covariance of each joint's torques at the n + 2 Inverse2Forward queries of a state.

        For state t and joint i the queries of eqs. 7-9 are ``(q_t, 0, 0)``, ``(q_t, 0, 1_1)`` ...
        ``(q_t, 0, 1_n)`` and ``(q_t, qd_t, 0)`` (the blocks of
        :func:`~i2f_tutorial.inverse2forward.query_sets`). They share ``q_t``, so their posterior
        values are correlated; this returns their joint covariance (eq. 4's posterior covariance,
        :meth:`JointGP.covariance_blocks <i2f_tutorial.gp.JointGP.covariance_blocks>`). Joints are
        independent GPs, so joints do not covary. The prior mean (a deterministic function) adds no
        covariance. Cost: ``n + 2`` triangular solves of size N per state and joint, O(N^2) each.

        Args:
            q, qd: (T, n) positions and velocities (or (n,)).
        Returns:
            (T, n, n + 2, n + 2) covariances in N^2 m^2 (or (n, n + 2, n + 2) for one state).
        """
        self._check_fitted()
        (q, qd), was_1d = as_batches(self.n, q=q, qd=qd)
        T, n = q.shape
        Q, QD, QDD = inverse2forward.query_sets(q, qd)  # ((n + 2) T, n), block-major
        x = np.concatenate([Q, QD, QDD], axis=1)
        out = np.empty((T, n, n + 2, n + 2))
        for i, (gp, xi) in enumerate(zip(self.gps_, self._joint_inputs(x, [Q, QD, QDD]))):
            xb = self._t(xi).reshape(n + 2, T, -1).transpose(0, 1).contiguous()  # (T, n + 2, d_i)
            out[:, i] = gp.covariance_blocks(xb, chunk=self.config.chunk).cpu().numpy()
        return unbatch(out, was_1d)

    def query_functional_variance(self, q: npt.ArrayLike, qd: npt.ArrayLike, a: npt.ArrayLike) -> np.ndarray:
        """Posterior variance of ``sum_k a_tk f_i(x_tk)`` over the n + 2 Inverse2Forward queries of each state.

        The same queries as :meth:`query_covariance` (eqs. 7-9, order ``[g, B_1 .. B_n, n]``), but
        only the variance of one linear combination per state and joint, ``a_t^T Sigma_ti a_t``: all the
        delta method of :func:`~i2f_tutorial.inverse2forward.acceleration_covariance` needs, at one
        triangular solve of size N per state and joint instead of n + 2
        (:meth:`JointGP.functional_variance <i2f_tutorial.gp.JointGP.functional_variance>`).

        Args:
            q, qd: (T, n) positions and velocities. a: (T, n + 2) the coefficients of each state's queries.
        Returns:
            (T, n) variances in N^2 m^2.
        """
        self._check_fitted()
        (q, qd), was_1d = as_batches(self.n, q=q, qd=qd)
        T, n = q.shape
        if np.shape(a) != (T, n + 2) and not (was_1d and np.shape(a) == (n + 2,)):
            raise ValueError(f"a must have shape {(T, n + 2)} (one coefficient per Inverse2Forward query of each "
                             f"state), got {np.shape(a)}")
        a, _ = as_batch("a", a)
        Q, QD, QDD = inverse2forward.query_sets(q, qd)  # ((n + 2) T, n), block-major
        x = np.concatenate([Q, QD, QDD], axis=1)
        at = self._t(a)
        out = np.empty((T, n))
        for i, (gp, xi) in enumerate(zip(self.gps_, self._joint_inputs(x, [Q, QD, QDD]))):
            xb = self._t(xi).reshape(n + 2, T, -1).transpose(0, 1).contiguous()  # (T, n + 2, d_i)
            out[:, i] = gp.functional_variance(xb, at, chunk=self.config.chunk).cpu().numpy()
        return unbatch(out, was_1d)

    @property
    def affine_in_acceleration(self) -> bool:
        """Whether the posterior mean is exactly ``B(q) qdd + n(q, qd)``: every joint's kernel is
        (:attr:`FastPaths.affine_in_acceleration <i2f_tutorial.kernels.FastPaths.affine_in_acceleration>`, GIP),
        and so is the prior mean (the rigid-body model, eq. 1)."""
        self._check_fitted()
        return all(getattr(gp.kernel, "affine_in_acceleration", False) for gp in self.gps_)

    def torques_from_components(self, components: tuple[np.ndarray, np.ndarray, np.ndarray],
                                qdd: npt.ArrayLike) -> np.ndarray:
        """Predicted torques ``B_hat qdd + n_hat`` from :meth:`components` at the same (q, qd), (T, n).

        Equal to :meth:`predict` (to round-off) when :attr:`affine_in_acceleration`, with no pass
        over the training data: scoring a model's torques after its accelerations costs nothing more.

        Raises:
            ValueError: the model is not affine in qdd (SE, SP: use :meth:`predict`), or shapes disagree.
        """
        if not self.affine_in_acceleration:
            raise ValueError(f"torques_from_components needs a model affine in qdd (kernel {self.kernel_name!r} "
                             "is not): use predict(q, qd, qdd)")
        return affine_torques(components, qdd, self.n)

    @flush_denormals()
    @torch.no_grad()
    def _components_structured(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T, n = q.shape
        qt, qdt = self._t(q), self._t(qd)
        g, nh, B = np.empty((T, n)), np.empty((T, n)), np.empty((T, n, n))
        for i, gp in enumerate(self.gps_):
            gi, bi, ni = gp.components(qt, qdt)  # standardized units
            m, s = gp.y_mean, gp.y_scale  # B_ij = f_i(q, 0, 1_j) - g_i: the offset cancels
            g[:, i], B[:, i, :], nh[:, i] = m + s * gi.cpu().numpy(), s * bi.cpu().numpy(), m + s * ni.cpu().numpy()
        return g, B, nh


class ForwardDynamicsGP(PerJointGP):
    """Forward dynamics ``qdd = f_FD(q, qd, tau)`` learned directly, one exact SE GP per joint (section 2.3).

    The paper's SE_FD baseline (``prior_mean=None``), or the residual model with ``prior_mean="aba"``
    (mean: the nominal robot's ABA, eq. 3). GIP and semiparametric kernels do not apply to the
    forward map (section 2.3). Training knobs, ``device`` and ``dtype`` as in :class:`InverseDynamicsGP`;
    ``method`` is ``"exact"``, ``"inducing"`` or ``"svgp"`` (an SE kernel has no finite feature space, so
    ``"weight_space"`` is refused).
    """

    dynamics: ClassVar[str] = "forward"
    _inputs = ("q", "qd", "tau")
    _target = "qdd"
    _priors = ("aba",)

    def _prior(self, arrays):
        return self.nominal_robot.forward_dynamics(*arrays)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, return_var: bool = False,
                include_noise: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Predicted joint accelerations (posterior mean of eq. 4 plus the prior mean).

        Args:
            q, qd, tau: (T, n) positions (rad), velocities (rad/s), torques (N m), or (n,).
            return_var: also return the posterior variance, (rad/s^2)^2.
            include_noise: add the learned noise variance.

        Returns:
            qdd (T, n) in rad/s^2 [, var (T, n)] as numpy arrays.
        """
        return self._predict({"q": q, "qd": qd, "tau": tau}, return_var, include_noise)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """Posterior mean accelerations (T, n): ``predict(q, qd, tau)``."""
        return self.predict(q, qd, tau)


#: The share of held-out rows whose nearest-neighbour distance sets :class:`ReachForward`'s reach.
REACH_QUANTILE = 0.95


class ReachForward:
    """A forward model that answers only within its reach: q̈ = 0 at a query farther from every training row
    than the held-out rows of its own cross-validation were (the fallbacks of
    :func:`~i2f_tutorial.inverse2forward.forward_model`: :func:`knn_fallback`, :func:`se_fd_fallback`).

    On a log a regressor is validated on blocks of time whose states lie near other blocks' (a trajectory); at a
    state far from all of them (the novel split: at least 0.5 standardized units away) a kNN's average of distant
    neighbours' q̈ is worse than predicting none (nMSE 1.4-5 on the real logs' novel split), and SE_FD, long in its
    torque lengthscales, continues its slope in τ (the real UR10 after 8 s: 29 on the wrist, q̈ three times the
    training range), so it fails soft there. The reach is the :data:`REACH_QUANTILE` quantile of the validation
    rows' distance to their fold's training rows, in standardized ``(q, q̇, τ)``.

    Args:
        model: the fitted forward model (``predict(q, qd, tau)``; a :class:`KNNForwardModel` measures distance in
            its own standardized inputs). reach: the distance (standardized units).
        mean, scale, rows: for another model, the standardization of ``(q, q̇, τ)`` and the standardized training
            rows ``(m, 3n)`` the distance is measured to.
        bounds: ``(low, high)``, ``(n,)`` each, or None: the q̈ the model may answer, per joint (the training q̈'s
            range: a kNN never leaves it, a GP continuing a slope may); answers beyond are clipped.
    Attributes:
        model, reach; dof, robot: the model's.
    """

    dynamics = "forward"

    def __init__(self, model: Any, reach: float, *, mean: np.ndarray | None = None, scale: np.ndarray | None = None,
                 rows: np.ndarray | None = None, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.model, self.reach, self.bounds = model, float(reach), bounds
        self.dof = int(getattr(model, "n", None) or getattr(model, "dof"))
        self.robot = getattr(model, "robot", None)
        self._own = rows is None
        if rows is not None:
            from sklearn.neighbors import NearestNeighbors

            self._mean, self._scale = np.asarray(mean, dtype=np.float64), np.asarray(scale, dtype=np.float64)
            self._nn = NearestNeighbors(n_neighbors=1).fit(np.asarray(rows, dtype=np.float64))

    def distance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """``(T,)`` each query's distance to its nearest training row (standardized inputs)."""
        (a, b, c), _ = as_batches(self.dof, q=q, qd=qd, tau=tau)
        x = np.hstack([a, b, c])
        if self._own:
            m = self.model
            return m._knn.kneighbors((x - m.x_mean_) / m.x_scale_, n_neighbors=1)[0][:, 0]
        return self._nn.kneighbors((x - self._mean) / self._scale, n_neighbors=1)[0][:, 0]

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """The model's q̈, ``(T, n)`` (within :attr:`bounds`), zero on the rows beyond :attr:`reach`."""
        out = np.asarray(self.model.predict(q, qd, tau), dtype=np.float64).reshape(-1, self.dof)
        if self.bounds is not None:
            out = np.clip(out, self.bounds[0], self.bounds[1])
        out[self.distance(q, qd, tau) > self.reach] = 0.0
        return out

    __call__ = predict

    def conditioned_on(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, qdd: np.ndarray) -> "ReachForward":
        """The model conditioned on these rows (its ``conditioned_on``: a GP's posterior on them, hyperparameters
        kept), answering within the same reach of these rows (the held-out check of a fallback,
        :meth:`FallbackFactory.heldout <i2f_tutorial.inverse2forward.FallbackFactory.heldout>`).

        Raises:
            TypeError: the model cannot be conditioned, or measures distance in its own inputs (a kNN).
        """
        if self._own or not callable(getattr(self.model, "conditioned_on", None)):
            raise TypeError(f"{type(self.model).__name__} in its reach cannot be conditioned on other rows")
        rows = (np.hstack([q, qd, tau]) - self._mean) / self._scale
        bounds = None if self.bounds is None else (np.min(qdd, axis=0), np.max(qdd, axis=0))
        return ReachForward(self.model.conditioned_on(q, qd, tau, qdd), self.reach, mean=self._mean,
                            scale=self._scale, rows=rows, bounds=bounds)


def _reach(x: np.ndarray, n_folds: int, gap: int) -> float:
    """The :data:`REACH_QUANTILE` quantile of each blocked fold's validation rows' distance to its training rows."""
    from ..data import blocked_folds

    dist = [_nearest(x[tr], x[va]) for tr, va in blocked_folds(len(x), n_folds, gap)]
    return float(np.quantile(np.concatenate(dist), REACH_QUANTILE))


def knn_fallback(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray) -> ReachForward:
    """The default fallback of :func:`~i2f_tutorial.inverse2forward.forward_model` (``fallback="auto"``): a
    :class:`KNNForwardModel` of ``q̈`` on standardized ``(q, q̇, τ)`` fitted on these time-ordered rows (``k`` by
    blocked cross-validation with a purge gap of 1 % of the rows; a black box of their DoF, no robot checked),
    answering within its reach (:class:`ReachForward`: the distances at which its own cross-validation tested it).

    Args:
        q, qd, qdd, tau: ``(m, n)`` rows (at least 5: the cross-validation's folds).
    Returns:
        The fitted fallback.
    """
    from ..data import Dataset
    from ..robots import black_box

    ds = Dataset(q=q, qd=qd, qdd=qdd, tau=tau, rate=1.0)
    model = KNNForwardModel(black_box(ds.dof), gap_seconds=max(1, len(q) // 100), check_robot=False).fit(ds)
    x = (np.hstack([ds.q, ds.qd, ds.tau]) - model.x_mean_) / model.x_scale_
    return ReachForward(model, _reach(x, model.n_folds, model.folds_gap_))


def _nearest(train: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Each query row's Euclidean distance to its nearest training row (scikit-learn's tree)."""
    from sklearn.neighbors import NearestNeighbors

    return NearestNeighbors(n_neighbors=1).fit(train).kneighbors(query)[0][:, 0]


def se_fd_fallback(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray, *,
                   qdd_noise_std: np.ndarray | None = None, config: TrainingConfig | None = None) -> ReachForward:
    """A serving fallback of :func:`~i2f_tutorial.inverse2forward.forward_model` (``fallback="auto"``, on the joints
    handed over where it predicts their held-out q̈ better than the kNN and q̈ = 0): SE_FD (section 2.3, a
    :class:`ForwardDynamicsGP` with the SE kernel and the served model's knobs, ``config``; default knobs where
    None) fitted on these rows, a black box of their DoF,
    answering within its reach (:class:`ReachForward`: q̈ = 0 farther from the rows, in standardized ``(q, q̇, τ)``,
    than its blocked cross-validation's rows were) and within the rows' q̈ range.

    Args:
        q, qd, qdd, tau: ``(m, n)`` time-ordered rows.
        qdd_noise_std: ``(n,)`` the q̈ estimate's noise std, where the rows come from a log whose q̈ the library
            estimated (the fit sample keeps it): each joint's noise is held at least there
            (``TrainingConfig.qdd_noise_floor``).
        config: the served model's training knobs (its hyperparameter subset, optimizer steps, seed, dtype,
            posterior method); None: the defaults. The fallback never keeps its Cholesky factor.
    Returns:
        The fitted model in its reach (its ``conditioned_on`` gives the held-out check without refitting
        hyperparameters; it keeps no Cholesky factor, so a fallback kept for reuse holds its weights only).
    """
    from ..data import Dataset
    from ..robots import black_box

    meta = {} if qdd_noise_std is None else {"qdd_noise_std": [float(v) for v in np.asarray(qdd_noise_std).reshape(-1)]}
    ds = Dataset(q=q, qd=qd, qdd=qdd, tau=tau, rate=1.0, meta=meta)
    if config is not None and not isinstance(config, TrainingConfig):
        raise TypeError(f"config must be a TrainingConfig or None, got {type(config).__name__}")
    cfg = (config or TrainingConfig()).replace(keep_cholesky=False)  # no variances: lean
    gp = ForwardDynamicsGP(black_box(ds.dof), "se", progress=False, config=cfg).fit(ds)
    x = np.hstack([ds.q, ds.qd, ds.tau])
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    rows = (x - mean) / scale
    return ReachForward(gp, _reach(rows, 5, max(1, len(x) // 100)), mean=mean, scale=scale, rows=rows,
                        bounds=(ds.qdd.min(axis=0), ds.qdd.max(axis=0)))


inverse2forward.register_fallback("knn", knn_fallback)
inverse2forward.register_fallback("se_fd", se_fd_fallback, config_type=TrainingConfig)
