"""The Lagrangian models' base: their files and their torques from the components (private; public through
:mod:`i2f_tutorial.lagrangian`).

:class:`EnergyModel` (the former ``EnergyModelIO``) follows the save/load protocol every saved model shares
(:class:`~i2f_tutorial.protocols.PersistentModel`). A model file (``torch.save``, read back with
``weights_only=True``: plain tensors, numbers, strings, lists and dicts only) begins with the shared header
(:func:`~i2f_tutorial.protocols.model_file_header`: class name, module, format number) and holds the robot's identity (name, DoF, joint
types, fingerprint where the robot has one), the constructor's keyword arguments and the fitted
state: every public attribute whose name ends in ``_`` (NumPy arrays are stored as tensors and
restored as arrays). An experiment saves the fitted models with it, so the k-step and MPC uses
(:mod:`i2f_tutorial.experiments.forward_use`) reuse them as they reuse the GPs.
"""
from __future__ import annotations

import inspect
from pathlib import Path
from typing import IO, Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch

from .._checks import as_batches, check_dataset_robot
from ..protocols import PersistentModel, affine_torques, check_saved_robot, robot_identity

__all__ = ["EnergyModel", "EnergyModelIO", "ENERGY_FORMAT", "load_energy_model", "robot_joints"]

#: Version of the fields' layout (``EnergyModel.file_format``); files of another version are refused with a clear error.
ENERGY_FORMAT = 1


def _pack(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(v))}
    if isinstance(v, torch.Tensor):
        return v.detach().cpu()
    if isinstance(v, dict):
        return {"__dict__": [[k, _pack(x)] for k, x in v.items()]}
    if isinstance(v, (list, tuple)):
        return [_pack(x) for x in v]
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"cannot save a fitted attribute of type {type(v).__name__}")


def _unpack(v: Any) -> Any:
    if isinstance(v, dict) and "__ndarray__" in v:
        return v["__ndarray__"].numpy()
    if isinstance(v, dict) and "__dict__" in v:
        return {k: _unpack(x) for k, x in v["__dict__"]}
    if isinstance(v, list):
        return [_unpack(x) for x in v]
    return v


def robot_joints(robot: Any) -> tuple[int, tuple[str, ...]]:
    """``(dof, joint_types)`` of what a Lagrangian model is built for (a robot or a black box).

    Raises:
        TypeError: no ``dof`` or ``joint_types``. ValueError: as many joint types as DoF they are not.
    """
    dof, types = getattr(robot, "dof", None), getattr(robot, "joint_types", None)
    if dof is None or types is None:
        raise TypeError(f"robot must have dof and joint_types (robots.load, robots.from_urdf or robots.black_box), "
                        f"got {type(robot).__name__}")
    if len(tuple(types)) != int(dof):
        raise ValueError(f"robot.joint_types has {len(tuple(types))} entries for {int(dof)} DoF")
    return int(dof), tuple(types)


def load_energy_model(path: str | Path | IO[bytes], robot: Any) -> Any:
    """The fitted Lagrangian model in ``path``, of whichever class wrote it (:class:`EnergyModel` subclasses):
    ``EnergyModel.load(path, robot)``; :func:`~i2f_tutorial.protocols.load_model` reads any model's file.

    Raises:
        ValueError: not such a model file, or a robot other than the model's.
    """
    return EnergyModel.load(path, robot)


class EnergyModel(PersistentModel):
    """The base of the Lagrangian models: ``save`` / ``load`` (:class:`~i2f_tutorial.protocols.PersistentModel`)
    and the torques from the components.

    For a model built as ``cls(robot, *args, **keywords)`` that keeps its constructor's arguments as attributes
    of the same names and whose fitted state is its public ``*_`` attributes (a class lists others in
    ``_not_saved``: what its constructor rebuilds). ``EnergyModel.load(path, robot)`` (and
    :func:`load_energy_model`) read a file of any of its subclasses.
    """

    file_format: ClassVar[int] = ENERGY_FORMAT
    _abstract_model: ClassVar[bool] = True  # the file names LIPModel, LagrangianGP or LSEModel
    _not_saved: tuple[str, ...] = ()
    #: The posterior-mean torques of an energy model are exactly ``B̂(q) q̈ + n̂(q, q̇)`` (the Euler-Lagrange
    #: equations of one mean Lagrangian, eq. 1): :meth:`torques_from_components` gives them.
    affine_in_acceleration: bool = True

    def torques_from_components(self, components: tuple[np.ndarray, np.ndarray, np.ndarray],
                                qdd: npt.ArrayLike) -> np.ndarray:
        """The model's torques ``B̂ q̈ + n̂`` from its ``components(q, qd)`` at the same states, ``(T, n)``.

        Equal to ``predict(q, qd, qdd)`` to round-off (eq. 1 holds for the mean energy), without a second
        pass over the training data.

        Raises:
            ValueError: the shapes of the components and ``qdd`` disagree (or with the model's DoF).
        """
        return affine_torques(components, qdd, self.dof)

    def _init_keywords(self) -> dict:
        sig = inspect.signature(type(self).__init__)
        names = [p.name for p in list(sig.parameters.values())[2:]  # past self and robot
                 if p.kind in (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        return {k: getattr(self, k) for k in names if hasattr(self, k)}

    def _conditioning_rows(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike,
                           tau: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows of a ``conditioned_on`` (LIP, the Lagrangian GP), checked: a fitted model, this DoF, rows of
        equal lengths, finite, at least 2."""
        self._check_fitted()
        (q, qd, qdd, tau), _ = as_batches(self.dof, q=q, qd=qd, qdd=qdd, tau=tau)
        if len(q) < 2:
            raise ValueError(f"conditioned_on needs at least 2 rows, got {len(q)}")
        return q, qd, qdd, tau

    def refitted_on(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike, tau: npt.ArrayLike) -> Any:
        """A new model of this class, built with this one's keywords (no progress bar), fitted on these rows only.

        The held-out check of :func:`~i2f_tutorial.inverse2forward.validated_identifiability`: a model with no
        posterior to condition (a network, DeLaN) is checked on rows it was not fitted on by refitting it without
        them (this model is left as it is).

        Raises:
            ValueError: rows of another DoF, of different lengths, or with NaN or inf.
        """
        from ..data import Dataset

        (q, qd, qdd, tau), _ = as_batches(self.dof, q=q, qd=qd, qdd=qdd, tau=tau)
        keywords = self._init_keywords()
        if "progress" in keywords:
            keywords["progress"] = False
        return type(self)(self.robot, **keywords).fit(Dataset(q=q, qd=qd, qdd=qdd, tau=tau, dof=self.dof))

    def save(self, path: str | Path | IO[bytes]) -> None:
        """Write the fitted model to ``path`` (a file name or a binary file object): the shared header, the robot's
        identity, the constructor's keywords and the fitted ``*_`` attributes.

        Raises:
            ValueError: the model is not fitted.
        """
        super().save(path)

    def _file_state(self) -> dict:
        fitted = {k: v for k, v in vars(self).items()  # fit_sample_: PersistentModel.save writes it, once
                  if k.endswith("_") and not k.startswith("_") and k not in self._not_saved and k != "fit_sample_"}
        if not fitted:
            raise ValueError(f"this {type(self).__name__} is not fitted yet: nothing to save (call fit(dataset) first)")
        return {"robot": robot_identity(self.robot), "init": _pack(self._init_keywords()), "fitted": _pack(fitted),
                "extra": _pack(self._extra_state())}

    def _training_arrays(self, dataset: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, q̇, q̈, τ)`` of ``dataset``, checked to be this model's robot's (DoF, finite values), (N, n) each."""
        check_dataset_robot(self.robot, dataset, type(self).__name__)
        (q, qd, qdd, tau), _ = as_batches(self.dof, q=dataset.q, qd=dataset.qd, qdd=dataset.qdd, tau=dataset.tau)
        return q, qd, qdd, tau

    def _extra_state(self) -> dict:
        """What the file holds beside the ``*_`` attributes (a subclass's own fields; none by default)."""
        return {}

    def _restore_extra(self, extra: dict) -> None:
        """Set the fields :meth:`_extra_state` wrote (nothing by default)."""

    @classmethod
    def load(cls, path: str | Path | IO[bytes], robot: Any, device: str = "cpu") -> Any:
        """The fitted model read back from ``path`` for ``robot`` (``device``: accepted for the experiments'
        loaders; the Lagrangian models compute on the CPU). On :class:`EnergyModel` itself: a model of any
        Lagrangian class.

        Raises:
            ValueError: not such a model file, another class or format, or another robot (DoF, joint types or
                fingerprint).
        """
        return super().load(path, robot, device=device)

    @classmethod
    def _from_file(cls, state: dict, path: Any, robot: Any, device: str = "cpu") -> Any:
        check_saved_robot(state["robot"], robot, path)
        model = cls(robot, **_unpack(state["init"]))
        for k, v in _unpack(state["fitted"]).items():
            setattr(model, k, v)
        model._restore_extra(_unpack(state.get("extra", {"__dict__": []})))
        return model


#: The former name of :class:`EnergyModel` (when the class held only the save/load half).
EnergyModelIO = EnergyModel
