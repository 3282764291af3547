"""The parametric baselines of the models: rigid-body least squares and the nominal prior (private module).

Public as :class:`i2f_tutorial.models.RigidBodyLS` and :class:`i2f_tutorial.models.RigidBodyPrior`.
"""
from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import numpy.typing as npt

from .._checks import as_batches, check_bool, check_dataset_robot, unbatch
from ..protocols import keep_fit_sample

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

__all__ = ["RigidBodyLS", "RigidBodyPrior", "FrictionPrior", "LS_CONDITION_WARN"]

#: :meth:`RigidBodyLS.fit` warns when the identifiable part of the stacked regressor is worse conditioned
LS_CONDITION_WARN = 1e8


def _dataset_fields(dataset, who: str) -> None:
    if not all(hasattr(dataset, k) for k in ("q", "qd", "qdd", "tau")):
        raise TypeError(f"{who}.fit takes a Dataset (attributes q, qd, qdd, tau; i2f_tutorial.data.Dataset), "
                        f"got {type(dataset).__name__}")


class RigidBodyLS:
    """The classic parametric baseline: inertial parameters (and friction) by least squares.

    Eq. 2 makes the rigid-body torques linear in the inertial parameters,
    ``τ = Φ(q, q̇, q̈) w``; with friction, ``τ = Φ w + F_v q̇ + F_c sign(q̇)``. :meth:`fit`
    solves ``min ‖[Φ, diag(q̇), diag(sign q̇)] θ − τ‖²`` over the stacked training samples
    (``numpy.linalg.lstsq``: the minimum-norm solution, since only the base parameters are
    identifiable). The model is an inverse-dynamics callable, so Inverse2Forward and the
    rollouts take it like the GP models.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` whose regressor (its kinematics) is used;
            its own inertial parameters are not.
        friction: also identify viscous and Coulomb coefficients per joint.

    After :meth:`fit`, ``parameters_`` holds the identified ``w``, shape ``(10 n,)`` (the
    minimum-norm solution: not each body's true parameters, but the same torques),
    ``viscous_`` and ``coulomb_`` the friction coefficients, shape ``(n,)`` (zeros without
    friction), ``rank_`` the rank of the stacked regressor, ``base_rank_`` the number of
    identifiable (base) parameters of the robot (the rank the regressor reaches on generic states)
    and ``condition_`` the condition number of its identifiable part.

    :meth:`fit` warns (``RuntimeWarning``) when ``rank_ < base_rank_`` (too few or too little exciting
    samples: some base parameters are not determined, the minimum-norm solution sets them
    arbitrarily) or when ``condition_ > LS_CONDITION_WARN`` (1e8): then a relative torque error of
    1e-8 (a float32 round-off, or far less than any sensor noise) can move the identified parameters
    by 100 %, so they, and the accelerations Inverse2Forward reads off them, are not trustworthy.
    The data must come from ``robot`` (its fingerprint, as the GP models check; clear
    ``dataset.robot_id`` for data whose origin you vouch for).
    """

    dynamics = "inverse"

    def __init__(self, robot: "Robot", *, friction: bool = True) -> None:
        for name in ("regressor", "dof"):
            if not hasattr(robot, name):
                raise TypeError(f"robot must be a Robot (with a regressor), got {type(robot).__name__}")
        self.robot = robot
        self.friction = check_bool("friction", friction)
        self.parameters_: np.ndarray | None = None

    def _features(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        phi = np.asarray(self.robot.regressor(q, qd, qdd)).reshape(len(q), self.robot.dof, -1)
        if not self.friction:
            return phi
        n = self.robot.dof
        eye = np.eye(n)
        return np.concatenate([phi, qd[:, :, None] * eye, np.sign(qd)[:, :, None] * eye], axis=2)

    def fit(self, dataset: "Dataset") -> "RigidBodyLS":
        """Identify the parameters from a :class:`~i2f_tutorial.data.Dataset` (its measured torques).

        Raises:
            TypeError: not a Dataset. ValueError: data of another DoF or recorded on another robot, or non-finite data.
        Warns:
            RuntimeWarning: a rank-deficient or ill-conditioned stacked regressor (see the class).
        """
        _dataset_fields(dataset, "RigidBodyLS")
        check_dataset_robot(self.robot, dataset, "RigidBodyLS")
        (q, qd, qdd, tau), _ = as_batches(self.robot.dof, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        feats = self._features(q, qd, qdd)
        A = feats.reshape(-1, feats.shape[2])
        theta, _, rank, sv = np.linalg.lstsq(A, tau.reshape(-1), rcond=None)
        self.base_rank_ = self._base_rank(A.shape[1])
        k = min(self.base_rank_, len(sv))
        self.condition_ = float(sv[0] / sv[k - 1]) if k and sv[k - 1] > 0 else float("inf")
        if rank < self.base_rank_ or self.condition_ > LS_CONDITION_WARN:
            warnings.warn(f"RigidBodyLS.fit: the stacked regressor ({A.shape[0]} equations from {len(q)} samples, "
                          f"{A.shape[1]} unknowns) has rank {int(rank)} of the robot's {self.base_rank_} identifiable "
                          f"parameters and condition number {self.condition_:.3g} (warned above {LS_CONDITION_WARN:g}): "
                          "the identified parameters are not determined by these data; use more, more exciting samples",
                          RuntimeWarning, stacklevel=2)
        p = A.shape[1] - (2 * self.robot.dof if self.friction else 0)
        n = self.robot.dof
        self.parameters_ = theta[:p]
        self.viscous_ = theta[p:p + n] if self.friction else np.zeros(n)
        self.coulomb_ = theta[p + n:] if self.friction else np.zeros(n)
        self.rank_ = int(rank)
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    def _base_rank(self, columns: int) -> int:
        # the rank on generic states: random positions within the limits, random velocities and accelerations
        n = self.robot.dof
        rng = np.random.default_rng(0)
        lo = np.where(np.isfinite(self.robot.q_lower), self.robot.q_lower, -np.pi)
        hi = np.where(np.isfinite(self.robot.q_upper), self.robot.q_upper, np.pi)
        T = max(2 * columns // n + 10, 20)
        q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), size=(T, n))
        qd, qdd = rng.standard_normal((2, T, n))
        feats = self._features(q, qd, qdd)
        return int(np.linalg.matrix_rank(feats.reshape(-1, feats.shape[2])))

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Torques ``Φ ŵ + F̂_v q̇ + F̂_c sign(q̇)``, shape ``(T, n)`` (or ``(n,)`` for one sample).

        Raises:
            RuntimeError: not fitted. ValueError: bad shapes or non-finite inputs.
        """
        if self.parameters_ is None:
            raise RuntimeError("RigidBodyLS is not fitted: call fit(dataset) first")
        (q, qd, qdd), one = as_batches(self.robot.dof, q=q, qd=qd, qdd=qdd)
        theta = np.concatenate([self.parameters_, self.viscous_, self.coulomb_]) if self.friction else self.parameters_
        return unbatch(self._features(q, qd, qdd) @ theta, one)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Same as :meth:`predict` (an inverse-dynamics callable for Inverse2Forward)."""
        return self.predict(q, qd, qdd)


class RigidBodyPrior:
    """The rigid-body model with nominal parameters, learned from nothing: the prior mean alone (eq. 1).

    The baseline a learned model must beat when the nominal parameters are off (wrong masses, an
    unknown payload, no friction). :meth:`fit` learns nothing (it checks the data's DoF), so the
    class fits where the estimators' models do.

    Args:
        nominal_robot: the :class:`~i2f_tutorial.robots.Robot` whose RNEA is the model.
        robot: the robot that records the data (as a GP model's ``robot``, whose nominal model is
            ``nominal_robot``): :meth:`fit` refuses data recorded on another one. None: the data's
            DoF only are checked (the nominal robot's parameters differ from the recording robot's
            by design, so its fingerprint cannot be asked of the data).
    """

    dynamics = "inverse"

    def __init__(self, nominal_robot: "Robot", *, robot: "Robot | None" = None) -> None:
        if not callable(getattr(nominal_robot, "inverse_dynamics", None)) or not hasattr(nominal_robot, "dof"):
            raise TypeError(f"nominal_robot must be a Robot, got {type(nominal_robot).__name__}")
        if robot is not None and (not hasattr(robot, "fingerprint") or int(robot.dof) != int(nominal_robot.dof)):
            raise ValueError(f"robot must be a Robot with the nominal robot's {nominal_robot.dof} DoF, got {robot!r}")
        self.nominal_robot = nominal_robot
        self.robot = robot
        self.dof = int(nominal_robot.dof)  # what forward_model and the rollouts read the DoF from

    def fit(self, dataset: "Dataset") -> "RigidBodyPrior":
        """Nothing to learn; checks that ``dataset`` has the robot's DoF and finite values.

        Raises:
            TypeError: not a Dataset. ValueError: data of another DoF (or, with ``robot``, recorded on
            another robot), or non-finite data.
        """
        _dataset_fields(dataset, "RigidBodyPrior")
        if self.robot is not None:
            check_dataset_robot(self.robot, dataset, "RigidBodyPrior")
        else:
            check_dataset_robot(self.nominal_robot, dataset, "RigidBodyPrior", fingerprint=False)
        as_batches(self.nominal_robot.dof, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """The nominal robot's torques (RNEA), shape ``(T, n)`` (or ``(n,)``)."""
        (q, qd, qdd), one = as_batches(self.nominal_robot.dof, q=q, qd=qd, qdd=qdd)
        return unbatch(self.nominal_robot.inverse_dynamics(q, qd, qdd), one)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Same as :meth:`predict`."""
        return self.predict(q, qd, qdd)


class FrictionPrior:
    """The nominal rigid-body model plus a known friction model, learned from nothing (eq. 1 plus friction).

    ``tau = RNEA(q, q̇, q̈) + friction(q̇)``: e.g. a vendor's model with the friction its makers
    identified (the Panda's, :func:`i2f_tutorial.real_logs.panda_friction`). :meth:`fit` learns
    nothing (it checks the data's DoF).

    Args:
        nominal_robot: the :class:`~i2f_tutorial.robots.Robot` whose RNEA is the rigid-body part.
        friction: ``friction(qd) -> (T, n)`` torques, N·m.
    """

    dynamics = "inverse"

    def __init__(self, nominal_robot: "Robot", friction: Callable[[Any], Any]) -> None:
        if not callable(friction):
            raise TypeError(f"friction must be a callable friction(qd) -> torques, got {type(friction).__name__}")
        self.rigid_body = RigidBodyPrior(nominal_robot)
        self.nominal_robot = nominal_robot
        self.robot = nominal_robot  # what forward_model and the rollouts read the DoF from
        self.friction = friction

    def fit(self, dataset: Any) -> "FrictionPrior":
        """Nothing to learn; checks that ``dataset`` has the robot's DoF and finite values."""
        self.rigid_body.fit(dataset)
        keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
        return self

    def predict(self, q: Any, qd: Any, qdd: Any) -> Any:
        """``RNEA(q, q̇, q̈) + friction(q̇)``, shape ``(T, n)`` (or ``(n,)``)."""
        tau = self.rigid_body.predict(q, qd, qdd)
        return tau + np.asarray(self.friction(np.asarray(qd, dtype=np.float64)), dtype=np.float64).reshape(tau.shape)

    def __call__(self, q: Any, qd: Any, qdd: Any) -> Any:
        """Same as :meth:`predict`."""
        return self.predict(q, qd, qdd)
