"""The parametric baselines of the models: rigid-body least squares and the nominal prior (private module).

Public as :class:`i2f_tutorial.models.RigidBodyLS` and :class:`i2f_tutorial.models.RigidBodyPrior`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ._checks import as_batches, unbatch

if TYPE_CHECKING:
    from .data import Dataset
    from .robots import Robot

__all__ = ["RigidBodyLS", "RigidBodyPrior"]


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
    friction), and ``rank_`` the rank of the stacked regressor.
    """

    dynamics = "inverse"

    def __init__(self, robot: "Robot", *, friction: bool = True) -> None:
        for name in ("regressor", "dof"):
            if not hasattr(robot, name):
                raise TypeError(f"robot must be a Robot (with a regressor), got {type(robot).__name__}")
        self.robot = robot
        self.friction = bool(friction)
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
            ValueError: data of another DoF, or non-finite data.
        """
        (q, qd, qdd, tau), _ = as_batches(self.robot.dof, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        feats = self._features(q, qd, qdd)
        A = feats.reshape(-1, feats.shape[2])
        theta, _, rank, _ = np.linalg.lstsq(A, tau.reshape(-1), rcond=None)
        p = A.shape[1] - (2 * self.robot.dof if self.friction else 0)
        n = self.robot.dof
        self.parameters_ = theta[:p]
        self.viscous_ = theta[p:p + n] if self.friction else np.zeros(n)
        self.coulomb_ = theta[p + n:] if self.friction else np.zeros(n)
        self.rank_ = int(rank)
        return self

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
    """

    dynamics = "inverse"

    def __init__(self, nominal_robot: "Robot") -> None:
        if not callable(getattr(nominal_robot, "inverse_dynamics", None)) or not hasattr(nominal_robot, "dof"):
            raise TypeError(f"nominal_robot must be a Robot, got {type(nominal_robot).__name__}")
        self.nominal_robot = nominal_robot

    def fit(self, dataset: "Dataset") -> "RigidBodyPrior":
        """Nothing to learn; checks that ``dataset`` has the robot's DoF and finite values.

        Raises:
            ValueError: data of another DoF, or non-finite data.
        """
        as_batches(self.nominal_robot.dof, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        return self

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """The nominal robot's torques (RNEA), shape ``(T, n)`` (or ``(n,)``)."""
        (q, qd, qdd), one = as_batches(self.nominal_robot.dof, q=q, qd=qd, qdd=qdd)
        return unbatch(self.nominal_robot.inverse_dynamics(q, qd, qdd), one)

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Same as :meth:`predict`."""
        return self.predict(q, qd, qdd)
