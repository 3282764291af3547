"""GP models of robot dynamics, one exact GP per joint (paper sections 2.2-2.3).

* :class:`InverseDynamicsGP`: ``(q, qd, qdd) -> tau`` with the SE, GIP or semiparametric kernel,
  optionally around a rigid-body prior mean; ``components(q, qd)`` gives ``g, B, n`` (eqs. 7-9)
  exploiting the kernel's structure, for :mod:`i2f_tutorial.inverse2forward`.
* :class:`ForwardDynamicsGP`: ``(q, qd, tau) -> qdd`` with the SE kernel (the paper's SE_FD
  baseline), optionally around the ABA prior mean (the residual model of section 2.3).

Training (both): the hyperparameters maximize the exact marginal likelihood on a **random subset**
of ``n_subset`` training samples (Adam, then optionally L-BFGS); the posterior (eq. 4) then uses
**all** N samples with one exact Cholesky per joint.
"""
from __future__ import annotations

import math
import time
import warnings

import numpy as np
import torch

from ._checks import as_batch, as_batches, unbatch
from ._training import JointGP, random_subset
from .kernels import GIPKernel, SemiparametricKernel, se_factor_matmul, se_kernel

__all__ = ["InverseDynamicsGP", "ForwardDynamicsGP"]

_FORMAT = 1


class _PerJointGP:
    """Shared machinery: validation, per-joint training loop, prediction, save/load."""

    _inputs = ("q", "qd", "qdd")
    _target = "tau"
    _kernels: tuple[str, ...] = ("se",)
    _priors: tuple[str, ...] = ()

    def __init__(self, robot, kernel="se", *, prior_mean=None, nominal_robot=None, n_subset=1000,
                 iterations=150, lr=0.1, lbfgs_iterations=0, noise_floor=2e-4, min_samples=10,
                 keep_cholesky=None, chunk=2**22, seed=0, device="cpu", progress=True):
        if not hasattr(robot, "dof") or not hasattr(robot, "joint_types"):
            raise TypeError(f"robot must be an i2f_tutorial.robots.Robot, got {type(robot).__name__}")
        if kernel not in self._kernels:
            raise ValueError(f"kernel must be one of {self._kernels} for {type(self).__name__}, got {kernel!r}")
        if prior_mean is not None and prior_mean not in self._priors:
            raise ValueError(f"prior_mean must be None or one of {self._priors}, got {prior_mean!r}")
        if nominal_robot is not None and nominal_robot.dof != robot.dof:
            raise ValueError(f"nominal_robot has {nominal_robot.dof} DoF, robot has {robot.dof}")
        for name, val, lo in (("n_subset", n_subset, 1), ("iterations", iterations, 0),
                              ("lbfgs_iterations", lbfgs_iterations, 0), ("min_samples", min_samples, 1),
                              ("chunk", chunk, 1)):
            if not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
        if not (lr > 0 and math.isfinite(lr)) or not (noise_floor >= 0 and math.isfinite(noise_floor)):
            raise ValueError(f"lr must be > 0 and noise_floor >= 0, got lr={lr!r}, noise_floor={noise_floor!r}")
        self.robot = robot
        self.n = robot.dof
        self.kernel = kernel
        self.prior_mean = prior_mean
        self.nominal_robot = (nominal_robot or robot) if prior_mean else None
        self.config = dict(kernel=kernel, prior_mean=prior_mean, n_subset=int(n_subset), iterations=int(iterations),
                           lr=float(lr), lbfgs_iterations=int(lbfgs_iterations), noise_floor=float(noise_floor),
                           min_samples=int(min_samples), keep_cholesky=keep_cholesky, chunk=int(chunk), seed=int(seed))
        self.device = torch.device(device)
        self.progress = bool(progress)
        self.gps_: list[JointGP] | None = None
        self.loss_history: list[list[float]] = []
        self.jitter_: list[float] = []
        self.timings_: dict[str, list[float]] = {"hyperparameters": [], "posterior": []}
        self.subset_: np.ndarray | None = None

    # -- subclass hooks -------------------------------------------------------------------------
    def _prior(self, arrays) -> np.ndarray:
        raise NotImplementedError

    def _joint_inputs(self, x: np.ndarray, arrays, i: int) -> np.ndarray:
        return x

    def _make_kernel(self, i: int, x_sub: torch.Tensor, y_sub: torch.Tensor):
        return se_kernel(x_sub.shape[1], target_std=float(y_sub.std()))

    # -- helpers --------------------------------------------------------------------------------
    def _t(self, a) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64, device=self.device)

    def _check_fitted(self):
        if self.gps_ is None:
            raise RuntimeError(f"this {type(self).__name__} is not fitted yet: call fit(dataset) first")

    def _validate(self, arrays: dict) -> tuple[list[np.ndarray], bool]:
        return as_batches(self.n, **arrays)

    def _dataset_arrays(self, dataset):
        names = self._inputs + (self._target,)
        missing = [k for k in names if not hasattr(dataset, k)]
        if missing:
            raise TypeError(f"dataset must have attributes {names} (an i2f_tutorial.data.Dataset); missing {missing}")
        arrays, _ = self._validate({f"dataset.{k}": getattr(dataset, k) for k in names})
        if arrays[0].shape[0] < self.config["min_samples"]:
            raise ValueError(f"dataset has {arrays[0].shape[0]} samples; at least min_samples = "
                             f"{self.config['min_samples']} are needed")
        return arrays[:-1], arrays[-1]

    # -- training -------------------------------------------------------------------------------
    def fit(self, dataset) -> "_PerJointGP":
        """Fit one exact GP per joint on ``dataset`` (eq. 4).

        For each joint: hyperparameters by maximizing the exact marginal likelihood on a random
        subset of ``n_subset`` samples (the same subset for every joint, fixed by ``seed``) with
        ``iterations`` Adam steps at rate ``lr`` and ``lbfgs_iterations`` L-BFGS iterations; then
        ``alpha = (K + sigma^2 I)^-1 (y - m(X))`` on all N samples by one Cholesky. A failed
        Cholesky is retried with escalating jitter (a ``RuntimeWarning``; amounts in ``jitter_``).

        Args:
            dataset: an :class:`~i2f_tutorial.data.Dataset` (fields of shape (N, n)).

        Returns:
            self, with ``loss_history`` (per joint, per step), ``jitter_``, ``timings_`` (s) and
            ``subset_`` (indices of the hyperparameter subset).
        """
        inputs, target = self._dataset_arrays(dataset)
        x = np.concatenate(inputs, axis=1)
        y = target - self._prior(inputs) if self.prior_mean else target
        cfg = self.config
        self.subset_ = random_subset(x.shape[0], cfg["n_subset"], cfg["seed"])
        keep = cfg["keep_cholesky"]
        keep = x.shape[0] <= 4000 if keep is None else bool(keep)
        gps, hist, jit, tim = [], [], [], {"hyperparameters": [], "posterior": []}
        torch.manual_seed(cfg["seed"])
        for i in range(self.n):
            desc = f"{type(self).__name__}[{self.kernel}] joint {i + 1}/{self.n}"
            xi, yi = self._t(self._joint_inputs(x, inputs, i)), self._t(y[:, i])
            xs, ys = xi[self.subset_], yi[self.subset_]
            std = float(ys.std()) if ys.numel() > 1 else 1.0
            std = std if std > 0 else 1.0
            gp = JointGP(self._make_kernel(i, xs, ys), noise_floor=cfg["noise_floor"], noise_std=0.1 * std).to(self.device)
            t0 = time.perf_counter()
            hist.append(gp.fit_hyperparameters(xs, ys, iterations=cfg["iterations"], lr=cfg["lr"],
                                               lbfgs_iterations=cfg["lbfgs_iterations"], progress=self.progress,
                                               desc=desc))
            t1 = time.perf_counter()
            gp.fit_posterior(xi, yi, keep_cholesky=keep, desc=desc)
            tim["hyperparameters"].append(t1 - t0)
            tim["posterior"].append(time.perf_counter() - t1)
            jit.append(gp.jitter)
            gps.append(gp)
        self.gps_, self.loss_history, self.jitter_, self.timings_ = gps, hist, jit, tim
        return self

    # -- prediction -----------------------------------------------------------------------------
    def _predict(self, arrays: dict, return_var: bool, include_noise: bool):
        self._check_fitted()
        inputs, was_1d = self._validate(arrays)
        x = np.concatenate(inputs, axis=1)
        mean = np.empty((x.shape[0], self.n))
        var = np.empty((x.shape[0], self.n)) if return_var else None
        for i, gp in enumerate(self.gps_):
            xi = self._t(self._joint_inputs(x, inputs, i))
            mean[:, i] = gp.mean(xi).cpu().numpy()
            if return_var:
                var[:, i] = gp.variance(xi, chunk=self.config["chunk"], include_noise=include_noise).cpu().numpy()
        if self.prior_mean:
            mean += self._prior(inputs)
        if return_var:
            return unbatch(mean, was_1d), unbatch(var, was_1d)
        return unbatch(mean, was_1d)

    @property
    def noise_std_(self) -> np.ndarray:
        """(n,) learned noise standard deviation per joint."""
        self._check_fitted()
        return np.array([math.sqrt(gp.noise_var) for gp in self.gps_])

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path) -> None:
        """Save hyperparameters, alpha, training inputs and config with ``torch.save``.

        Args:
            path: file path. Predictions of :meth:`load` are bit-identical.
        """
        self._check_fitted()
        nominal = self.nominal_robot
        state = {
            "format": _FORMAT, "class": type(self).__name__, "config": dict(self.config),
            "robot": {"name": self.robot.name, "dof": self.n, "joint_types": list(self.robot.joint_types)},
            "nominal_parameters": None if nominal is None else torch.as_tensor(nominal.parameters()),
            "joints": [{"state": {k: v.cpu() for k, v in gp.state_dict().items()}, "x_train": gp.x_train.cpu(),
                        "alpha": gp.alpha.cpu(), "jitter": gp.jitter} for gp in self.gps_],
            "loss_history": self.loss_history, "timings": self.timings_,
            "subset": torch.as_tensor(self.subset_),
        }
        torch.save(state, path)

    @classmethod
    def load(cls, path, robot, nominal_robot=None, *, device="cpu"):
        """Load a model saved by :meth:`save` for ``robot`` (its DoF and joint types must match).

        Args:
            path: file written by :meth:`save`.
            robot: the robot the model was trained for.
            nominal_robot: the prior-mean robot if it was not ``robot`` (its inertial parameters
                must equal the saved ones).
            device: torch device for the loaded tensors.
        """
        state = torch.load(path, map_location="cpu", weights_only=True)
        if state.get("class") != cls.__name__ or state.get("format") != _FORMAT:
            raise ValueError(f"{path} holds a {state.get('class')!r} (format {state.get('format')}), not a {cls.__name__}")
        saved = state["robot"]
        if robot.dof != saved["dof"] or list(robot.joint_types) != saved["joint_types"]:
            raise ValueError(f"robot has {robot.dof} DoF {robot.joint_types}; the model was saved for "
                             f"{saved['name']!r} with {saved['dof']} DoF {tuple(saved['joint_types'])}")
        cfg = dict(state["config"])
        kernel, prior = cfg.pop("kernel"), cfg.pop("prior_mean")
        model = cls(robot, kernel, prior_mean=prior, nominal_robot=nominal_robot, device=device, progress=False, **cfg)
        if state["nominal_parameters"] is not None:
            w = model.nominal_robot.parameters()
            if not np.array_equal(w, state["nominal_parameters"].numpy()):
                raise ValueError("the nominal robot's inertial parameters differ from the saved ones: pass the "
                                 "nominal_robot the model was trained with")
        gps = []
        for i, js in enumerate(state["joints"]):
            x_train = js["x_train"].to(model.device)
            gp = JointGP(model._make_kernel(i, x_train[:2], x_train[:2, 0]), noise_floor=cfg["noise_floor"],
                         noise_std=1.0).to(model.device)
            gp.load_state_dict(js["state"])
            gp.x_train, gp.alpha, gp.jitter = x_train, js["alpha"].to(model.device), js["jitter"]
            gps.append(gp)
        model.gps_, model.loss_history, model.timings_ = gps, state["loss_history"], state["timings"]
        model.jitter_ = [gp.jitter for gp in gps]
        model.subset_ = state["subset"].numpy()
        return model


class InverseDynamicsGP(_PerJointGP):
    """Inverse dynamics ``tau = f(q, qd, qdd)`` learned with one exact GP per joint (section 2.2).

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` (DoF, joint types; its regressor for ``"sp"``).
        kernel: ``"se"`` (eq. 5), ``"gip"`` (eq. 6) or ``"sp"`` (semiparametric: ``phi^(i) Sigma phi^(i)T + SE``).
        prior_mean: None (zero mean) or ``"rigid_body"``: ``m_i = `` i-th output of the nominal robot's
            RNEA (eq. 1), the GP models the residual.
        nominal_robot: robot of the prior mean (default: ``robot``).
        n_subset: samples of the random subset used for the hyperparameters (the posterior uses all).
        iterations, lr: Adam steps and learning rate on the marginal likelihood (per sample).
        lbfgs_iterations: L-BFGS iterations after Adam (0: none).
        noise_floor: smallest noise std, N m (2e-4 as the authors; stabilizes the Cholesky of GIP).
        min_samples: fewest training samples accepted.
        keep_cholesky: keep each joint's N x N Cholesky factor for fast variances (None: if N <= 4000).
        chunk: largest kernel block (entries) held at once in variance computations.
        seed: fixes the subset and the optimization; the same seed gives an identical model.
        device: torch device. progress: show tqdm bars.
    """

    _inputs = ("q", "qd", "qdd")
    _target = "tau"
    _kernels = ("se", "gip", "sp")
    _priors = ("rigid_body",)

    def _prior(self, arrays):
        return self.nominal_robot.inverse_dynamics(*arrays)

    def _joint_inputs(self, x, arrays, i):
        if self.kernel != "sp":
            return x
        return np.concatenate([x, self.robot.regressor(*arrays)[:, i, :]], axis=1)

    def _make_kernel(self, i, x_sub, y_sub):
        std = float(y_sub.std()) if y_sub.numel() > 1 else 1.0
        if self.kernel == "gip":
            k = GIPKernel(self.robot.joint_types, chunk=self.config["chunk"]).to(x_sub.device)
            k.scale_to(x_sub, std**2 if std > 0 else 1.0)
            return k
        if self.kernel == "sp":
            return SemiparametricKernel(3 * self.n, 10 * self.n, target_std=std, chunk=self.config["chunk"]).to(x_sub.device)
        return se_kernel(3 * self.n, target_std=std).to(x_sub.device)

    def fit(self, dataset) -> "InverseDynamicsGP":
        return super().fit(dataset)

    fit.__doc__ = _PerJointGP.fit.__doc__

    def predict(self, q, qd, qdd, return_var=False, include_noise=False):
        """Predicted joint torques, the posterior mean of eq. 4 plus the prior mean.

        Args:
            q, qd, qdd: (T, n) positions (rad), velocities (rad/s), accelerations (rad/s^2), or (n,).
            return_var: also return the posterior variance of each joint's torque, N^2 m^2.
            include_noise: add the learned noise variance (predictive variance of a measurement).

        Returns:
            tau (T, n) in N m [, var (T, n)] as numpy arrays.
        """
        return self._predict({"q": q, "qd": qd, "qdd": qdd}, return_var, include_noise)

    def __call__(self, q, qd, qdd):
        """Posterior mean torques (T, n): ``predict(q, qd, qdd)``."""
        return self.predict(q, qd, qdd)

    def components(self, q, qd, method="auto"):
        """Gravity, inertia and nonlinear terms read off the model (eqs. 7-9, Algorithm 1).

        ``g = f(q, 0, 0)``, ``B_ij = f_i(q, 0, 1_j) - g_i`` and ``n = f(q, qd, 0)``, computed
        exploiting the kernel's structure (``method="structured"``, the default for SE and GIP):
        GIP's q-factor ``P = prod_j k_pos,j(q*, Q)`` and SE's q-factor are built once per query and
        contracted with alpha times training features; nothing T x N is ever held. The
        ``"generic"`` method stacks the n + 2 query sets and calls :meth:`predict` once.

        Args:
            q, qd: (T, n) positions and velocities (or (n,)).
            method: ``"auto"``, ``"structured"`` (SE and GIP only) or ``"generic"``.

        Returns:
            (g (T, n), B (T, n, n), n_hat (T, n)) in N m and kg m^2 as numpy arrays.
        """
        self._check_fitted()
        if method not in ("auto", "structured", "generic"):
            raise ValueError(f"method must be 'auto', 'structured' or 'generic', got {method!r}")
        (q, qd), was_1d = as_batches(self.n, q=q, qd=qd)
        if method == "auto":
            method = "generic" if self.kernel == "sp" else "structured"
        if method == "structured" and self.kernel == "sp":
            raise ValueError("method='structured' is available for the 'se' and 'gip' kernels, not 'sp'")
        if method == "generic":
            g, B, nh = self._components_generic(q, qd)
        else:
            g, B, nh = self._components_structured(q, qd)
            if self.prior_mean:
                g = g + self.nominal_robot.gravity(q)
                B = B + self.nominal_robot.inertia(q)
                nh = nh + self.nominal_robot.nonlinear(q, qd)
        return unbatch(g, was_1d), unbatch(B, was_1d), unbatch(nh, was_1d)

    def _components_generic(self, q, qd):
        T, n = q.shape
        zeros = np.zeros_like(q)
        eye = np.eye(n)
        Q = np.tile(q, (n + 2, 1))
        QD = np.concatenate([np.tile(zeros, (n + 1, 1)), qd])
        QDD = np.concatenate([zeros] + [np.broadcast_to(eye[j], (T, n)) for j in range(n)] + [zeros])
        tau = self.predict(Q, QD, QDD).reshape(n + 2, T, n)
        g = tau[0]
        return g, np.ascontiguousarray(np.transpose(tau[1 : n + 1] - g, (1, 2, 0))), tau[n + 1]

    @torch.no_grad()
    def _components_structured(self, q, qd):
        T, n = q.shape
        qt, qdt = self._t(q), self._t(qd)
        g, nh, B = np.empty((T, n)), np.empty((T, n)), np.empty((T, n, n))
        for i, gp in enumerate(self.gps_):
            X, a = gp.x_train, gp.alpha
            Q, QD, QDD = X[:, :n], X[:, n : 2 * n], X[:, 2 * n : 3 * n]
            k = gp.kernel
            if self.kernel == "gip":
                # f(x*) = sum_f h_f(x*) w_f [P @ (alpha * H)]_f with h = [qdd, 1, qd (x) qd]
                w = k.motion_weights()
                R = k.position_matmul(qt, Q, a * k.motion_features(X))
                gi = R[:, n] * w[n]
                bi = R[:, :n] * w[:n]
                vv = (qdt.unsqueeze(-1) * qdt.unsqueeze(-2)).flatten(-2)
                ni = gi + (R[:, n + 1 :] * (vv * w[n + 1 :])).sum(-1)
            else:
                # k = lambda * E_q * E_qd * E_qdd; at qd* = 0 / qdd* in {0, 1_j} the last two are N-vectors
                lam = k.outputscale
                ls = k.base_kernel.lengthscale[0]
                e_qd0 = torch.exp(-0.5 * ((QD / ls[n : 2 * n]) ** 2).sum(-1))
                targets = torch.cat([torch.zeros(1, n, dtype=X.dtype, device=X.device), torch.eye(n, dtype=X.dtype, device=X.device)])
                e_qdd = torch.exp(-0.5 * (((targets[:, None, :] - QDD[None]) / ls[2 * n :]) ** 2).sum(-1)).T  # (N, n+1)
                R = se_factor_matmul(k, qt, Q, slice(0, n), lam * a * e_qd0[:, None] * e_qdd)
                gi, bi = R[:, 0], R[:, 1:] - R[:, :1]
                ni = se_factor_matmul(k, torch.cat([qt, qdt], 1), X[:, : 2 * n], slice(0, 2 * n), lam * a * e_qdd[:, :1])[:, 0]
            g[:, i], B[:, i, :], nh[:, i] = gi.cpu().numpy(), bi.cpu().numpy(), ni.cpu().numpy()
        return g, B, nh


class ForwardDynamicsGP(_PerJointGP):
    """Forward dynamics ``qdd = f_FD(q, qd, tau)`` learned directly, one exact SE GP per joint (section 2.3).

    The paper's SE_FD baseline (``prior_mean=None``), or the residual model with ``prior_mean="aba"``
    (mean: the nominal robot's ABA, eq. 3). GIP and semiparametric kernels do not apply to the
    forward map (section 2.3). Training knobs as in :class:`InverseDynamicsGP`.
    """

    _inputs = ("q", "qd", "tau")
    _target = "qdd"
    _kernels = ("se",)
    _priors = ("aba",)

    def __init__(self, robot, kernel="se", **kwargs):
        if kernel in ("gip", "sp"):
            raise ValueError(f"kernel={kernel!r} cannot model forward dynamics (section 2.3): use 'se', or learn "
                             "the inverse dynamics with InverseDynamicsGP and apply inverse2forward")
        super().__init__(robot, kernel, **kwargs)

    def _prior(self, arrays):
        return self.nominal_robot.forward_dynamics(*arrays)

    def fit(self, dataset) -> "ForwardDynamicsGP":
        return super().fit(dataset)

    fit.__doc__ = _PerJointGP.fit.__doc__

    def predict(self, q, qd, tau, return_var=False, include_noise=False):
        """Predicted joint accelerations (posterior mean of eq. 4 plus the prior mean).

        Args:
            q, qd, tau: (T, n) positions (rad), velocities (rad/s), torques (N m), or (n,).
            return_var: also return the posterior variance, (rad/s^2)^2.
            include_noise: add the learned noise variance.

        Returns:
            qdd (T, n) in rad/s^2 [, var (T, n)] as numpy arrays.
        """
        return self._predict({"q": q, "qd": qd, "tau": tau}, return_var, include_noise)

    def __call__(self, q, qd, tau):
        """Posterior mean accelerations (T, n): ``predict(q, qd, tau)``."""
        return self.predict(q, qd, tau)
