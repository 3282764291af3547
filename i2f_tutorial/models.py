"""GP models of robot dynamics, one exact GP per joint (paper sections 2.2-2.3).

* :class:`InverseDynamicsGP`: ``(q, qd, qdd) -> tau`` with the SE, GIP or semiparametric kernel,
  optionally around a rigid-body prior mean; ``components(q, qd)`` gives ``g, B, n`` (eqs. 7-9)
  exploiting the kernel's structure, for :mod:`i2f_tutorial.inverse2forward`.
* :class:`ForwardDynamicsGP`: ``(q, qd, tau) -> qdd`` with the SE kernel (the paper's SE_FD
  baseline), optionally around the ABA prior mean (the residual model of section 2.3).

Training (both): the hyperparameters maximize the exact marginal likelihood on a **random subset**
of ``n_subset`` training samples (Adam, then L-BFGS); the posterior (eq. 4) then uses
**all** N samples with one exact Cholesky per joint.
"""
from __future__ import annotations

import numpy as np
import torch

from ._checks import as_batches, unbatch
from ._training import JointGP, PerJointGP
from .kernels import GIPKernel, SemiparametricKernel, se_factor_matmul, se_kernel

__all__ = ["InverseDynamicsGP", "ForwardDynamicsGP", "JointGP"]


class InverseDynamicsGP(PerJointGP):
    """Inverse dynamics ``tau = f(q, qd, qdd)`` learned with one exact GP per joint (section 2.2).

    Training (see :meth:`fit`): hyperparameters maximize the exact marginal likelihood on a random
    subset of ``n_subset`` samples, then the posterior (eq. 4) uses all N samples. Defaults: a
    1,000-sample subset, 100 Adam steps at lr 0.1 (log-space hyperparameters), then 50 L-BFGS
    iterations; on a 3-DoF PANDA (0.01 N m noise, N = 3,000) the L-BFGS stage lowered GIP's torque
    RMSE from 0.0052 to 0.0041 N m, where 100 more Adam steps did not.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` (DoF, joint types; its regressor for ``"sp"``).
        kernel: ``"se"`` (eq. 5), ``"gip"`` (eq. 6) or ``"sp"`` (semiparametric:
            ``phi^(i) Sigma phi^(i)T + SE`` with ``phi^(i)`` the i-th row of ``robot.regressor``, eq. 2).
        prior_mean: None (zero mean) or ``"rigid_body"``: ``m_i`` = i-th output of the nominal robot's
            RNEA (eq. 1), so that the GP models the residual.
        nominal_robot: robot of the prior mean (default: ``robot``).
        n_subset: size of the random subset used for the hyperparameters (default 1000).
        iterations, lr: Adam steps and learning rate on the marginal likelihood per sample.
        lbfgs_iterations: L-BFGS iterations after Adam (0: none).
        noise_floor: smallest noise std, N m (2e-4, as the authors' jitter; keeps GIP's Cholesky stable).
        noise_init: initial noise std as a fraction of the target's std (lengthscales start at 1,
            the SE output scale at the target's variance, GIP's scale so that mean k(x, x) equals it).
        min_samples: fewest training samples accepted.
        keep_cholesky: keep each joint's N x N Cholesky factor for posterior variances (None: if
            N <= 4000; else a variance request refactorizes, about as slow as the fit's posterior).
        chunk: largest kernel block (entries) held at once for variances and autograd.
        seed: fixes the subset and the optimization; the same seed gives an identical model.
        device: torch device. progress: show a tqdm bar per joint.

    Fitted attributes (set by :meth:`fit` and :meth:`load`):

    * ``gps_``: one :class:`JointGP` per joint (its ``kernel``, ``x_train``, ``alpha``, ``weight_space``);
    * ``loss_history``: per joint, the negative log marginal likelihood per sample at every step;
    * ``jitter_``: per joint, the jitter the posterior Cholesky needed (0 when none);
    * ``timings_``: seconds spent on ``"hyperparameters"`` and ``"posterior"``;
    * ``subset_``: indices of the hyperparameter subset.
    """

    _inputs = ("q", "qd", "qdd")
    _target = "tau"
    _kernels = ("se", "gip", "sp")
    _priors = ("rigid_body",)

    def _prior(self, arrays):
        return self.nominal_robot.inverse_dynamics(*arrays)

    def _joint_inputs(self, x, arrays):
        if self.kernel != "sp":
            return [x] * self.n
        phi = self.robot.regressor(*arrays)  # (N, n, p), once for all joints
        return [np.concatenate([x, phi[:, i, :]], axis=1) for i in range(self.n)]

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

    fit.__doc__ = PerJointGP.fit.__doc__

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
        contracted with alpha times training features; nothing T x N is ever held. For GIP with
        D <= N features in q (D = 5^n for n revolute joints), ``P @ (alpha * h(X))`` is evaluated
        as a linear model in those features (:meth:`GIPKernel.weight_space
        <i2f_tutorial.kernels.GIPKernel.weight_space>`, built once per model), so a query costs
        O(D) instead of O(N). The ``"generic"`` method stacks the n + 2 query sets and calls
        :meth:`predict` once.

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
                R = gp.gip_products(qt)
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


class ForwardDynamicsGP(PerJointGP):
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

    fit.__doc__ = PerJointGP.fit.__doc__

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
