"""Physically consistent least squares: the inertial parameters identified under linear matrix inequalities.

Wensing, Kim and Slotine, "Linear Matrix Inequalities for Physically Consistent Inertial Parameter
Identification: A Statistical Perspective on the Mass Distribution", IEEE Robotics and Automation Letters, 2017.
A rigid body's ten inertial parameters ``w_i = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]``
(Pinocchio's order, :meth:`pinocchio.Inertia.toDynamicParameters`; ``Ī`` the rotational inertia about the
body's joint frame) are those of a real mass distribution if and only if its **pseudo-inertia matrix**

    ``J_i = [[Σ_i, h_i], [h_iᵀ, m_i]]``,  ``Σ_i = ½ tr(Ī_i) 1₃ − Ī_i``,  ``h_i = m_i c_i``

(the second moments ``Σ = ∫ x xᵀ dm``, ``h = ∫ x dm``, ``m = ∫ dm``) is positive semidefinite: an LMI linear in
``w_i`` (Wensing et al.). :class:`PhysicallyConsistentLS` solves the least squares of eq. 2 with
friction, ``τ = Φ(q, q̇, q̈) w + F_v q̇ + F_c sign(q̇)``, over the stacked training samples, subject to
``J_i ⪰ ε 1₄`` for every body and ``F_v, F_c ≥ 0``, a semidefinite programme solved with cvxpy and the
Clarabel interior-point solver (or SCS). Every body's spatial inertia is then positive definite, so the
identified ``B(q)`` is positive definite at every ``q`` by construction (unlike plain least squares,
:class:`~i2f_tutorial.models.RigidBodyLS`, where parameters the data do not excite come out arbitrary).
"""
from __future__ import annotations

import time
import warnings
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import numpy.typing as npt

from .._checks import as_batches, check_dataset_robot, check_number, unbatch
from ..protocols import PersistentModel, affine_torques, check_saved_robot, robot_identity, keep_fit_sample
from .baselines import RigidBodyLS

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

__all__ = ["PhysicallyConsistentLS", "pseudo_inertia", "pseudo_inertia_basis", "parameters_from_pseudo_inertia",
           "project_consistent", "PC_LS_SOLVERS", "PC_LS_FORMAT"]

#: The cvxpy solvers :class:`PhysicallyConsistentLS` accepts (both handle semidefinite cones).
PC_LS_SOLVERS = ("CLARABEL", "SCS")
#: Version of a :class:`PhysicallyConsistentLS` file's fields.
PC_LS_FORMAT = 1


def pseudo_inertia_basis() -> np.ndarray:
    """The ten constant symmetric 4x4 matrices ``E_k`` with ``J(w) = Σ_k w_k E_k`` (Wensing et al. 2017).

    ``w`` in Pinocchio's order ``[m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]``; ``J = [[Σ, h], [hᵀ, m]]``
    with ``Σ = ½ tr(Ī) 1₃ − Ī``: ``Σ_xx = ½(−I_xx + I_yy + I_zz)``, ``Σ_xy = −I_xy``, and so on.

    Returns:
        ``(10, 4, 4)`` array.
    """
    E = np.zeros((10, 4, 4))
    E[0, 3, 3] = 1.0
    for k, r in ((1, 0), (2, 1), (3, 2)):
        E[k, r, 3] = E[k, 3, r] = 1.0
    diag = {4: (-0.5, 0.5, 0.5), 6: (0.5, -0.5, 0.5), 9: (0.5, 0.5, -0.5)}  # I_xx, I_yy, I_zz
    for k, d in diag.items():
        E[k, :3, :3] = np.diag(d)
    for k, (r, c) in ((5, (0, 1)), (7, (0, 2)), (8, (1, 2))):  # I_xy, I_xz, I_yz
        E[k, r, c] = E[k, c, r] = -1.0
    return E


def pseudo_inertia(w: npt.ArrayLike) -> np.ndarray:
    """Pseudo-inertia matrices ``J_i = [[Σ_i, h_i], [h_iᵀ, m_i]]`` (Wensing et al. 2017) of inertial parameters ``w``.

    Args:
        w: ``(10 b,)`` parameters of ``b`` bodies in Pinocchio's order (:meth:`~i2f_tutorial.robots.Robot.parameters`).
    Returns:
        ``(b, 4, 4)`` symmetric matrices; all positive semidefinite exactly when the parameters are physically
        consistent.
    Raises:
        TypeError: not numeric. ValueError: not a flat array of 10 b finite values.
    """
    from .._checks import as_real_array

    w = as_real_array("w", w, "(10 b,)")
    if w.ndim != 1 or w.size == 0 or w.size % 10 or not np.all(np.isfinite(w)):
        raise ValueError(f"w must be a flat array of 10 finite inertial parameters per body, got shape {w.shape}")
    return np.einsum("bk,kij->bij", w.reshape(-1, 10), pseudo_inertia_basis())


def parameters_from_pseudo_inertia(J: npt.ArrayLike) -> np.ndarray:
    """Inertial parameters ``w`` (Pinocchio's order) of pseudo-inertia matrices ``J``: the inverse of :func:`pseudo_inertia`.

    ``m = J_44``, ``h = J_{1:3,4}`` and, since ``tr Σ = ½ tr Ī``, ``Ī = tr(Σ) 1₃ − Σ`` (Wensing et al. 2017).

    Args:
        J: ``(b, 4, 4)`` symmetric matrices.
    Returns:
        ``(10 b,)`` parameters.
    Raises:
        ValueError: not of shape ``(b, 4, 4)`` with finite entries.
    """
    J = np.asarray(J, dtype=np.float64)
    if J.ndim != 3 or J.shape[1:] != (4, 4) or not np.all(np.isfinite(J)):
        raise ValueError(f"J must be finite pseudo-inertia matrices of shape (b, 4, 4), got shape {J.shape}")
    S = 0.5 * (J[:, :3, :3] + J[:, :3, :3].transpose(0, 2, 1))
    Ib = np.trace(S, axis1=1, axis2=2)[:, None, None] * np.eye(3) - S
    h = 0.5 * (J[:, :3, 3] + J[:, 3, :3])
    w = np.column_stack([J[:, 3, 3], h, Ib[:, 0, 0], Ib[:, 0, 1], Ib[:, 1, 1], Ib[:, 0, 2], Ib[:, 1, 2], Ib[:, 2, 2]])
    return w.reshape(-1)


def project_consistent(w: npt.ArrayLike, epsilon: float) -> tuple[np.ndarray, bool]:
    """``w`` with every body's pseudo-inertia eigenvalues raised to at least ``epsilon`` where any is below ``epsilon / 2``.

    The eigenvalue clip ``J ← V max(Λ, ε) Vᵀ`` is the Frobenius-nearest matrix with ``J ⪰ ε 1₄``; it moves a
    solver's answer, accurate to its tolerance, onto the margin of the LMIs (Wensing et al. 2017), so that the
    parameters are strictly consistent whatever that tolerance. Bodies already above the margin are untouched.

    Returns:
        ``(w', projected)``: the parameters and whether any body was moved.
    """
    epsilon = check_number("epsilon", epsilon, low=0.0)
    w = np.asarray(w, dtype=np.float64).copy()
    J = pseudo_inertia(w)
    lam, V = np.linalg.eigh(J)
    low = lam[:, 0] < 0.5 * epsilon  # a solver's round-off at the margin itself is left alone
    if not np.any(low):
        return w, False
    fixed = np.einsum("bij,bj,bkj->bik", V[low], np.maximum(lam[low], epsilon), V[low])
    wb = w.reshape(-1, 10)
    wb[low] = parameters_from_pseudo_inertia(fixed).reshape(-1, 10)
    return wb.reshape(-1), True


class PhysicallyConsistentLS(RigidBodyLS, PersistentModel):
    """Least-squares identification of eq. 2 with friction under the LMIs of physical consistency (Wensing et al. 2017).

    :meth:`fit` solves the semidefinite programme

        ``min_θ  (1/M) ‖[Φ, diag(q̇), diag(sign q̇)] θ − τ‖² + λ ‖w − w₀‖²``
        ``s.t.  J_i(w) ⪰ ε 1₄ for every body i,  F_v ≥ 0,  F_c ≥ 0``

    over the ``M = N n`` stacked torque equations of the ``N`` training samples (``θ = [w, F_v, F_c]``; without
    friction ``θ = w``), with cvxpy (the data term is reduced to its ``(10 n + 2 n)``-square triangular factor by
    one QR decomposition, so the solver's size does not grow with ``N``). ``J_i`` is the pseudo-inertia matrix
    (:func:`pseudo_inertia`). The regularizer is a **plain quadratic** pull towards a nominal model's parameters
    ``w₀`` (the ``nominal_robot``'s, default the robot's own), not Wensing et al.'s entropic (Bregman) divergence:
    it only decides the directions the data leave undetermined (a weight of 1e-6 (N·m)² per squared SI unit by
    default, far below any torque residual), and keeps the problem strictly convex so that the interior-point
    solver converges where the feasible, optimal set is unbounded. ``ε`` (default 1e-6, kg and kg·m²) keeps every
    ``J_i`` strictly positive definite, so that the identified model is a robot Pinocchio can run; a body the solver
    leaves below ``ε / 2`` (its tolerance) is moved onto the margin (:func:`project_consistent`).

    The model is an inverse-dynamics callable like :class:`~i2f_tutorial.models.RigidBodyLS` whose
    :meth:`components` ``(g, B, n)`` (eqs. 7-9) come from Pinocchio with the identified parameters
    (:attr:`identified_robot`): ``B(q)`` is positive definite at every ``q`` by construction.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` whose kinematics (regressor) is used.
        friction: also identify non-negative viscous and Coulomb coefficients per joint.
        regularization: ``λ >= 0``, the weight of the quadratic pull towards ``w₀`` (0: none; the solution is then
            not unique where the data do not excite some parameters, and the solver may struggle).
        nominal_robot: the robot whose parameters are ``w₀`` (same DoF; default ``robot``).
        epsilon: ``ε > 0``, the margin of the LMIs (kg and kg·m²).
        solver: ``"CLARABEL"`` (default) or ``"SCS"`` (:data:`PC_LS_SOLVERS`).

    After :meth:`fit`: ``parameters_`` (``(10 n,)``, ``w``), ``viscous_``, ``coulomb_`` (``(n,)``), ``reference_``
    (``w₀``), ``pseudo_inertia_min_eig_`` (the smallest eigenvalue of every body's ``J_i``), ``projected_``
    (whether the solver's answer, accurate to its tolerance, had a body below the margin ``ε`` and was moved onto
    it by :func:`project_consistent`: SCS, a first-order solver, often does), ``rank_`` and
    ``base_rank_`` (the stacked regressor's rank and the robot's number of base parameters, as in RigidBodyLS),
    ``residual_rmse_`` (training torque RMSE, N·m), ``status_`` (cvxpy's), ``solve_time_`` (s).
    """

    dynamics = "inverse"
    file_format: ClassVar[int] = PC_LS_FORMAT
    #: Its torques are exactly ``B(q) q̈ + n(q, q̇)`` of the identified rigid body (eq. 1).
    affine_in_acceleration: bool = True

    def __init__(self, robot: "Robot", *, friction: bool = True, regularization: float = 1e-6,
                 nominal_robot: "Robot | None" = None, epsilon: float = 1e-6, solver: str = "CLARABEL") -> None:
        super().__init__(robot, friction=friction)
        if not getattr(robot, "has_rigid_body", False) or not hasattr(robot, "parameters"):
            raise TypeError(f"PhysicallyConsistentLS needs a robot with a rigid-body model (robots.load or "
                            f"robots.from_urdf), got {type(robot).__name__}")
        self.regularization = check_number("regularization", regularization, low=0.0, strict=False)
        self.epsilon = check_number("epsilon", epsilon, low=0.0)
        if not isinstance(solver, str) or solver.upper() not in PC_LS_SOLVERS:
            raise ValueError(f"solver must be one of {PC_LS_SOLVERS}, got {solver!r}")
        self.solver = solver.upper()
        if nominal_robot is not None:
            if not hasattr(nominal_robot, "parameters") or int(getattr(nominal_robot, "dof", -1)) != robot.dof:
                raise ValueError(f"nominal_robot must be a Robot with the robot's {robot.dof} DoF (its parameters are "
                                 f"the regularizer's w0), got {nominal_robot!r}")
            if np.shape(nominal_robot.parameters()) != np.shape(robot.parameters()):
                raise ValueError("nominal_robot has another number of bodies than the robot: its parameters cannot be w0")
        self.nominal_robot = nominal_robot
        self._identified: "Robot | None" = None

    # -- fitting -----------------------------------------------------------------------------------------------
    def fit(self, dataset: "Dataset") -> "PhysicallyConsistentLS":
        """Identify ``w`` (and friction) from a :class:`~i2f_tutorial.data.Dataset` under the LMIs (see the class).

        Raises:
            TypeError: not a Dataset. ValueError: another DoF or robot, non-finite data. RuntimeError: the solver
                failed (infeasible or not converged: its status is in the message).
        Warns:
            RuntimeWarning: the solver reports an inaccurate optimum.
        """
        import cvxpy as cp

        if not all(hasattr(dataset, k) for k in ("q", "qd", "qdd", "tau")):
            raise TypeError(f"PhysicallyConsistentLS.fit takes a Dataset (attributes q, qd, qdd, tau; "
                            f"i2f_tutorial.data.Dataset), got {type(dataset).__name__}")
        check_dataset_robot(self.robot, dataset, "PhysicallyConsistentLS")
        n = self.robot.dof
        (q, qd, qdd, tau), _ = as_batches(n, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        feats = self._features(q, qd, qdd)
        A, y = feats.reshape(-1, feats.shape[2]), tau.reshape(-1)
        M, P = A.shape
        p = P - (2 * n if self.friction else 0)
        Qf, R = np.linalg.qr(A)  # ‖Aθ − y‖² = ‖Rθ − Qᵀy‖² + const: the solver sees P x P, not M x P
        z = Qf.T @ y
        sv = np.linalg.svd(R, compute_uv=False)
        self.rank_ = int(np.sum(sv > sv[0] * max(M, P) * np.finfo(float).eps)) if sv[0] > 0 else 0
        self.base_rank_ = self._base_rank(P)
        w0 = (self.nominal_robot if self.nominal_robot is not None else self.robot).parameters()
        theta = cp.Variable(P)
        w = theta[:p]
        c = float(np.mean(y ** 2)) or 1.0  # the whole objective over one constant: O(1) for the solver, same minimizer
        objective = cp.sum_squares(R @ theta - z) / (M * c)
        if self.regularization > 0:
            objective = objective + (self.regularization / c) * cp.sum_squares(w - w0)
        basis = pseudo_inertia_basis()
        constraints = []
        for i in range(p // 10):
            J = sum(w[10 * i + k] * basis[k] for k in range(10))
            constraints.append(J >> self.epsilon * np.eye(4))
        if self.friction:
            constraints.append(theta[p:] >= 0)
        problem = cp.Problem(cp.Minimize(objective), constraints)
        start = time.perf_counter()
        options = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000} if self.solver == "SCS" else {}
        try:
            problem.solve(solver=getattr(cp, self.solver), **options)
        except cp.error.SolverError as err:
            raise RuntimeError(f"PhysicallyConsistentLS.fit: the {self.solver} solver failed: {err}") from err
        self.solve_time_ = time.perf_counter() - start
        self.status_ = str(problem.status)
        if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or theta.value is None:
            raise RuntimeError(f"PhysicallyConsistentLS.fit: the {self.solver} solver ended with status "
                               f"{problem.status!r} (no physically consistent optimum found)")
        if problem.status == cp.OPTIMAL_INACCURATE:
            warnings.warn(f"PhysicallyConsistentLS.fit: the {self.solver} solver reports an inaccurate optimum",
                          RuntimeWarning, stacklevel=2)
        th = np.asarray(theta.value, dtype=np.float64)
        self.parameters_, self.projected_ = project_consistent(th[:p], self.epsilon)
        self.viscous_ = np.maximum(th[p:p + n], 0.0) if self.friction else np.zeros(n)  # round-off below 0
        self.coulomb_ = np.maximum(th[p + n:], 0.0) if self.friction else np.zeros(n)
        self.reference_ = np.asarray(w0, dtype=np.float64).copy()
        self._finish()
        pred = A @ np.concatenate([self.parameters_, self.viscous_, self.coulomb_] if self.friction else [self.parameters_])
        self.residual_rmse_ = float(np.sqrt(np.mean((pred - y) ** 2)))
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    def _finish(self) -> None:
        """The identified robot and the consistency diagnostics from ``parameters_`` and the friction."""
        self.pseudo_inertia_min_eig_ = np.linalg.eigvalsh(pseudo_inertia(self.parameters_))[:, 0]
        try:
            self._identified = self.robot.with_parameters(self.parameters_).with_friction(self.viscous_, self.coulomb_)
        except ValueError as err:  # a solver tolerance beyond the margin epsilon
            raise RuntimeError(f"PhysicallyConsistentLS: the identified parameters are not strictly consistent "
                               f"(smallest pseudo-inertia eigenvalues {self.pseudo_inertia_min_eig_}); raise epsilon: "
                               f"{err}") from err

    # -- the model ---------------------------------------------------------------------------------------------
    @property
    def identified_robot(self) -> "Robot":
        """The robot with the identified inertial parameters and friction (a :class:`~i2f_tutorial.robots.Robot`).

        Raises:
            RuntimeError: not fitted.
        """
        if self._identified is None:
            raise RuntimeError("PhysicallyConsistentLS is not fitted: call fit(dataset) first")
        return self._identified

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Torques ``Φ ŵ + F̂_v q̇ + F̂_c sign(q̇)`` (eq. 2 with friction; Pinocchio's RNEA of the identified robot),
        shape ``(T, n)`` (or ``(n,)``).

        Raises:
            RuntimeError: not fitted. ValueError: bad shapes or non-finite inputs.
        """
        return self.identified_robot.inverse_dynamics(q, qd, qdd)

    def components(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gravity, inertia and nonlinear terms (eqs. 7-9) of the identified robot, from Pinocchio.

        Returns:
            ``(g (T, n), B (T, n, n), n (T, n))`` (friction inside ``n``); ``B`` positive definite by construction.
        Raises:
            RuntimeError: not fitted. ValueError: bad shapes or non-finite inputs.
        """
        rb = self.identified_robot
        (q, qd), one = as_batches(self.robot.dof, q=q, qd=qd)
        return unbatch(rb.gravity(q), one), unbatch(rb.inertia(q), one), unbatch(rb.nonlinear(q, qd), one)

    def torques_from_components(self, components: tuple[np.ndarray, np.ndarray, np.ndarray],
                                qdd: npt.ArrayLike) -> np.ndarray:
        """``B̂ q̈ + n̂`` from :meth:`components` at the same states, equal to :meth:`predict` to round-off (eq. 1)."""
        return affine_torques(components, qdd, self.robot.dof)

    # -- the files (PersistentModel) ---------------------------------------------------------------------------
    def _file_state(self) -> dict:
        import torch

        if self._identified is None:
            raise ValueError("this PhysicallyConsistentLS is not fitted yet: nothing to save (call fit(dataset) first)")
        t = lambda v: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float64))  # noqa: E731
        return {"robot": robot_identity(self.robot),
                "init": {"friction": self.friction, "regularization": self.regularization, "epsilon": self.epsilon,
                         "solver": self.solver},
                "parameters": t(self.parameters_), "viscous": t(self.viscous_), "coulomb": t(self.coulomb_),
                "reference": t(self.reference_),
                "diagnostics": {"projected": bool(self.projected_), "rank": self.rank_, "base_rank": self.base_rank_, "status": self.status_,
                                "solve_time": float(self.solve_time_), "residual_rmse": self.residual_rmse_}}

    def save(self, path: Any) -> None:
        """Write the fitted model to ``path`` (a file name or a binary file object): the shared header
        (:func:`~i2f_tutorial.protocols.model_file_header`), the robot's identity, the options, the identified
        parameters, friction and ``w₀``, and the fit's diagnostics.

        Raises:
            ValueError: the model is not fitted.
        """
        super().save(path)

    @classmethod
    def load(cls, path: Any, robot: "Robot", device: str = "cpu") -> "PhysicallyConsistentLS":
        """The fitted model in ``path`` for ``robot`` (``device`` accepted like the other loaders; CPU only).

        Raises:
            ValueError: not such a model file, another format, or another robot (DoF, joint types, fingerprint).
        """
        return super().load(path, robot, device=device)

    @classmethod
    def _from_file(cls, state: dict, path: Any, robot: Any, device: str = "cpu") -> "PhysicallyConsistentLS":
        if not hasattr(robot, "fingerprint") or not hasattr(robot, "joint_types"):
            raise TypeError(f"robot must be a Robot, got {type(robot).__name__}")
        check_saved_robot(state["robot"], robot, path)
        model = cls(robot, **state["init"])
        model.parameters_ = state["parameters"].numpy()
        model.viscous_, model.coulomb_ = state["viscous"].numpy(), state["coulomb"].numpy()
        model.reference_ = state["reference"].numpy()
        d = state["diagnostics"]
        model.rank_, model.base_rank_, model.status_ = d["rank"], d["base_rank"], d["status"]
        model.projected_ = bool(d["projected"])
        model.solve_time_, model.residual_rmse_ = d["solve_time"], d["residual_rmse"]
        model._finish()
        return model

