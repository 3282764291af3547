"""What a dynamics model can do: the capabilities Inverse2Forward, the rollouts and the controllers ask for.

A model is not asked for its class but for what it offers (``typing.Protocol``, checked at run time
with ``isinstance``):

* :class:`InverseModel`: a batched ``f(q, q̇, q̈) -> τ`` (eq. 1 learned): anything callable, e.g. a
  :class:`~i2f_tutorial.models.InverseDynamicsGP`, the robot's RNEA, a neural network;
* :class:`StructuredInverseModel`: also ``components(q, q̇) -> (ĝ, B̂, n̂)`` (eqs. 7-9) from the
  model's own structure, which Inverse2Forward then uses instead of the ``n + 2`` query sets;
  :class:`AffineInverseModel`: also ``torques_from_components`` where its torques are exactly
  ``B̂ q̈ + n̂`` (``affine_in_acceleration``: GIP, LIP, LSE; :func:`torques_follow_from_components`);
* :class:`PosteriorModel`: a posterior over the inverse dynamics, ``query_covariance(q, q̇)`` (the
  covariance of the ``n + 2`` queries of eqs. 7-9, :func:`~i2f_tutorial.inverse2forward.acceleration_covariance`),
  with the refinements :class:`FunctionalPosteriorModel` (``query_functional_variance``) and
  :class:`AffinePosteriorModel` (``affine_in_acceleration``, ``predict(..., return_var=True)``);
* :class:`ForwardDynamicsModel`: ``predict(q, q̇, τ) -> q̈`` (eq. 3 learned, e.g. SE_FD), and
  :class:`ForwardPosteriorModel`, one with a predictive variance and a learned noise ``noise_std_``.

Saving and loading, one protocol for every family: :class:`PersistentModel` is the base of the per-joint
GPs (:class:`~i2f_tutorial.models.InverseDynamicsGP`, :class:`~i2f_tutorial.models.ForwardDynamicsGP`) and of
the Lagrangian models (:class:`~i2f_tutorial.lagrangian.EnergyModel`): ``model.save(path)`` writes a file that
begins with one header (:func:`model_file_header`: the class, its module and the class's ``format``), and
:func:`load_model` ``(path, robot, **options)`` reads any such file back, whatever its class
(:class:`SavableModel`: anything with ``save``).

A model may say what it learns with a ``dynamics`` attribute (``"inverse"`` or ``"forward"``);
:func:`model_kind` is the one place that reads it. :data:`DynamicsModel` is what
:func:`~i2f_tutorial.rollout.as_accel` accepts: a robot, an inverse or a forward model, or an
acceleration function ``(q, q̇, τ) -> q̈``.
"""
from __future__ import annotations

from typing import IO, TYPE_CHECKING, Callable, ClassVar, Literal, Protocol, Union, runtime_checkable

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from pathlib import Path

    from .robots import Robot

__all__ = ["keep_fit_sample", "FIT_SAMPLE_ROWS", "InverseModel", "StructuredInverseModel", "PosteriorModel", "FunctionalPosteriorModel",
           "AffinePosteriorModel", "AffineInverseModel", "ForwardDynamicsModel", "ForwardPosteriorModel", "AccelerationFn", "DynamicsModel",
           "model_kind", "is_inverse", "is_affine_in_acceleration", "torques_follow_from_components", "model_dof", "check_posterior",
           "check_inverse_model", "affine_torques", "robot_identity", "check_saved_robot", "SavableModel", "PersistentModel", "load_model", "read_model_file",
           "model_file_header", "model_file_class", "MODEL_FILE_HEADER", "MODEL_CLASSES"]

#: A batched acceleration function ``(q, q̇, τ) -> q̈``, arrays of shape ``(T, n)``.
AccelerationFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@runtime_checkable
class InverseModel(Protocol):
    """A batched inverse-dynamics callable ``τ = f(q, q̇, q̈)`` (eq. 1), arrays of shape ``(T, n)``."""

    def __call__(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Torques ``(T, n)`` at the ``(T, n)`` states and accelerations."""


@runtime_checkable
class StructuredInverseModel(Protocol):
    """An inverse model that gives its dynamics components directly (eqs. 7-9)."""

    def components(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ĝ, B̂, n̂)`` of shapes ``(T, n)``, ``(T, n, n)``, ``(T, n)``: the numbers of the n + 2 query sets."""


@runtime_checkable
class PosteriorModel(Protocol):
    """An inverse model with a posterior: the covariance of its n + 2 queries of eqs. 7-9.

    The torque-noise terms also read its learned noise ``noise_std_`` (shape ``(n,)``).
    """

    def query_covariance(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Posterior covariances ``(T, n, n + 2, n + 2)`` of each joint's n + 2 queries."""


@runtime_checkable
class FunctionalPosteriorModel(PosteriorModel, Protocol):
    """A posterior that gives the variance of one linear functional of the n + 2 queries directly."""

    def query_functional_variance(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``a_tᵀ Σ_ti a_t`` per state and joint, shape ``(T, n)``, for coefficients ``a`` of shape ``(T, n + 2)``."""


@runtime_checkable
class AffinePosteriorModel(PosteriorModel, Protocol):
    """A posterior whose functions may be affine in q̈ (GIP, the rigid-body prior): one predictive variance suffices."""

    affine_in_acceleration: bool

    def predict(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, return_var: bool = False
                ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Torques ``(T, n)`` and, with ``return_var``, their posterior variances ``(T, n)``."""


@runtime_checkable
class AffineInverseModel(StructuredInverseModel, Protocol):
    """A structured inverse model whose torques may be affine in q̈ (GIP, LIP, LSE): ``τ̂ = B̂ q̈ + n̂`` from its components."""

    affine_in_acceleration: bool

    def torques_from_components(self, components: tuple[np.ndarray, np.ndarray, np.ndarray],
                                qdd: np.ndarray) -> np.ndarray:
        """``B̂ q̈ + n̂`` ``(T, n)`` from :meth:`components` at the same ``(q, q̇)``."""


@runtime_checkable
class ForwardDynamicsModel(Protocol):
    """A learned forward model ``q̈ = f_FD(q, q̇, τ)`` (eq. 3), e.g. SE_FD; every
    :class:`~i2f_tutorial.inverse2forward.ForwardModel` (the composed object of
    :func:`~i2f_tutorial.inverse2forward.forward_model`) is one too. Formerly ``protocols.ForwardModel``."""

    def predict(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, return_var: bool = False
                ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Accelerations ``(T, n)`` and, with ``return_var``, their posterior variances ``(T, n)``."""


#: The former name of :class:`ForwardDynamicsModel` (kept as an alias; ``inverse2forward.ForwardModel`` is the
#: composed forward-model object).
ForwardModel = ForwardDynamicsModel


@runtime_checkable
class ForwardPosteriorModel(ForwardDynamicsModel, Protocol):
    """A forward model with a predictive variance and a learned noise (what an uncertainty band needs)."""

    noise_std_: np.ndarray


#: What :func:`~i2f_tutorial.rollout.as_accel` accepts (and so every rollout, closed loop and MPC).
DynamicsModel = Union["Robot", InverseModel, StructuredInverseModel, ForwardDynamicsModel, AccelerationFn]


def model_kind(model: object) -> Literal["inverse", "forward"] | None:
    """What a model learns: its declared ``dynamics`` (``"inverse"``/``"forward"``), else ``"inverse"``
    for a :class:`StructuredInverseModel`, else None (a plain callable: an acceleration function).

    Args:
        model: any object.
    Returns:
        ``"inverse"``, ``"forward"`` or None.
    """
    declared = getattr(model, "dynamics", None)
    if declared in ("inverse", "forward"):
        return declared  # the models say what they learn (InverseDynamicsGP, ForwardDynamicsGP)
    return "inverse" if isinstance(model, StructuredInverseModel) else None


def is_affine_in_acceleration(model: object) -> bool:
    """Whether ``model`` is a posterior whose torques are affine in q̈ (:class:`AffinePosteriorModel` with
    ``affine_in_acceleration`` true: GIP), so that ``τ̂ = ĝ + B̂ q̈ + (n̂ − ĝ)`` follows from its components."""
    return isinstance(model, AffinePosteriorModel) and bool(model.affine_in_acceleration)


def torques_follow_from_components(model: object) -> bool:
    """Whether ``model``'s torques follow from its components (:class:`AffineInverseModel` with
    ``affine_in_acceleration`` true: GIP, LIP, LSE): ``τ̂ = B̂ q̈ + n̂``, no second prediction pass."""
    return isinstance(model, AffineInverseModel) and bool(model.affine_in_acceleration)


def is_inverse(model: object) -> bool:
    """Whether ``model`` is an inverse-dynamics model (:func:`model_kind` is ``"inverse"``)."""
    return model_kind(model) == "inverse"


def model_dof(model: object) -> int | None:
    """The DoF of a robot or a learned model (its ``dof``, or its ``robot``'s); None for a plain callable.

    Args:
        model: a :class:`~i2f_tutorial.robots.Robot`, a learned model, a controller or a callable.
    Returns:
        the number of joints, or None where the object does not say.
    """
    dof = getattr(model, "dof", None)
    if dof is None:
        dof = getattr(getattr(model, "robot", None), "dof", None)
    return None if dof is None else int(dof)


def check_posterior(model: object) -> PosteriorModel:
    """``model`` itself if it is a :class:`PosteriorModel`.

    Args:
        model: the model a covariance is asked of.
    Returns:
        ``model``.
    Raises:
        TypeError: a model without ``query_covariance``.
    """
    if not isinstance(model, PosteriorModel):
        raise TypeError(f"return_cov needs a model with a posterior (a query_covariance(q, qd) method, as "
                        f"InverseDynamicsGP has); {type(model).__name__} has none")
    return model



def check_inverse_model(name: str, model: object, where: str) -> None:
    """Refuse a forward model (:func:`model_kind` ``"forward"``, e.g. ForwardDynamicsGP) where an inverse one is needed.

    A robot, an inverse model and a plain callable pass (a plain callable is taken as ``f(q, q̇, q̈) -> τ``).

    Args:
        name: the argument's name. model: what was given. where: the function asking, for the message.
    Raises:
        TypeError: a forward model.
    """
    if model_kind(model) == "forward":
        raise TypeError(f"{where} needs an inverse-dynamics model f(q, qd, qdd) -> tau for {name}; "
                        f"{type(model).__name__} is a forward model (q, qd, tau) -> qdd: use its predict (or "
                        "rollout.as_accel) directly, or pass an inverse model such as InverseDynamicsGP")


# -- torques of a model affine in q̈ from its components ----------------------------------------------------
def affine_torques(components: tuple[np.ndarray, np.ndarray, np.ndarray], qdd: npt.ArrayLike, n: int) -> np.ndarray:
    """``B̂ q̈ + n̂`` (eq. 1) from the components ``(ĝ, B̂, n̂)`` at the same states, ``(T, n)``.

    Raises:
        ValueError: the components or ``qdd`` are not of shapes ``(T, n)``, ``(T, n, n)``, ``(T, n)`` and ``(T, n)``.
    """
    _, B, nh = (np.asarray(c, dtype=np.float64) for c in components)
    qdd = np.asarray(qdd, dtype=np.float64)
    if B.ndim != 3 or nh.shape != B.shape[:2] or qdd.shape != nh.shape or B.shape[1:] != (n, n):
        raise ValueError(f"expected components (g (T, {n}), B (T, {n}, {n}), n (T, {n})) and "
                         f"qdd (T, {n}); got B {B.shape}, n {nh.shape}, qdd {qdd.shape}")
    return np.einsum("tij,tj->ti", B, qdd) + nh


# -- saving and loading: one protocol, one file header, one loader -----------------------------------------------
#: Version of the header every model file begins with (the ``i2f_model`` entry). Files written before the header
#: (per-joint GPs of file format 2, Lagrangian models of file format 1) have no such entry and load as before.
MODEL_FILE_HEADER = 1

#: The module of each class whose files predate the header's ``module`` entry (they name their class only).
_HEADERLESS_MODULES = {"InverseDynamicsGP": "i2f_tutorial.models", "ForwardDynamicsGP": "i2f_tutorial.models",
                       "LIPModel": "i2f_tutorial.lagrangian.weight_space",
                       "LagrangianGP": "i2f_tutorial.lagrangian.function_space",
                       "LSEModel": "i2f_tutorial.lagrangian.function_space"}

#: Every :class:`PersistentModel` subclass by class name: what :func:`load_model` dispatches on.
MODEL_CLASSES: dict[str, type] = {}


@runtime_checkable
class SavableModel(Protocol):
    """A model that writes itself to a file (``save``) that :func:`load_model` reads back."""

    def save(self, path: "str | Path | IO[bytes]") -> None:
        """Write the fitted model to ``path`` (a file name or a binary file object)."""


def model_file_header(cls: type) -> dict:
    """The entries a model file of class ``cls`` begins with.

    ``i2f_model`` (the header's version, :data:`MODEL_FILE_HEADER`), ``class`` (the class name),
    ``module`` (where the class lives) and ``format`` (the version of the class's own layout,
    :attr:`PersistentModel.file_format`).
    """
    return {"i2f_model": MODEL_FILE_HEADER, "class": cls.__name__, "module": cls.__module__,
            "format": int(cls.file_format)}


def read_model_file(path: "str | Path | IO[bytes]", what: str = "PersistentModel") -> dict:
    """The dict a model file holds (``torch.load`` with ``weights_only=True``: tensors and plain values only).

    Args:
        path: a file name or a binary file object. what: who wrote it, for the message (``"InverseDynamicsGP"``).
    Raises:
        FileNotFoundError: no such file. ValueError: not a model file (truncated, not a torch file, or holding
            pickled objects beyond plain tensors).
    """
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as err:  # truncated, not a torch file, or objects beyond plain tensors
        raise ValueError(f"{path} is not a valid i2f_tutorial model file (written by {what}.save): {err}") from err
    return state if isinstance(state, dict) else {}


def model_file_class(state: dict, path: object = "the file") -> type:
    """The :class:`PersistentModel` subclass that wrote ``state`` (:func:`read_model_file`), by its ``class`` entry.

    A class not yet defined is imported from the header's ``module`` (or, for a file without the header, from
    where the library's class of that name lives) when that module is the library's own; a model class of
    your own must be imported before its files are loaded.

    Raises:
        ValueError: no ``class`` entry, or a class no imported module defines.
    """
    name = state.get("class")
    if not isinstance(name, str):
        raise ValueError(f"{path} is not an i2f_tutorial model file: it names no model class")
    if name not in MODEL_CLASSES:
        module = state.get("module", _HEADERLESS_MODULES.get(name))
        if isinstance(module, str) and (module == "i2f_tutorial" or module.startswith("i2f_tutorial.")):
            import importlib

            try:
                importlib.import_module(module)  # the class registers itself on import (PersistentModel)
            except ImportError:
                pass
    if name not in MODEL_CLASSES:
        where = f" (module {state['module']!r}: import it first)" if isinstance(state.get("module"), str) else ""
        raise ValueError(f"{path} holds a {name!r}, not a model class known here{where}; "
                         f"known: {sorted(n for n, c in MODEL_CLASSES.items() if not c._abstract_model)}")
    return MODEL_CLASSES[name]


def robot_identity(robot: object) -> dict:
    """What a saved model records of its robot: name, DoF, joint types, fingerprint (None for a black box)."""
    dof = int(getattr(robot, "dof"))
    return {"name": str(getattr(robot, "name", "?")), "dof": dof,
            "joint_types": [str(t) for t in getattr(robot, "joint_types", ["revolute"] * dof)],
            "fingerprint": getattr(robot, "fingerprint", None)}


def check_saved_robot(saved: dict, robot: object, path: object) -> None:
    """Refuse loading a model saved for another robot (:func:`robot_identity` of both; a missing fingerprint on
    either side, a black box, is not compared).

    Raises:
        ValueError: another DoF or joint types (naming both), or another fingerprint.
    """
    now = robot_identity(robot)
    if (now["dof"], now["joint_types"]) != (saved["dof"], saved["joint_types"]):
        raise ValueError(f"robot has {now['dof']} DoF {tuple(now['joint_types'])}; the model in {path} was saved for "
                         f"{saved['name']!r} with {saved['dof']} DoF {tuple(saved['joint_types'])}")
    if saved["fingerprint"] is not None and now["fingerprint"] is not None and saved["fingerprint"] != now["fingerprint"]:
        raise ValueError(f"{path} holds a model of robot {saved['name']!r} (fingerprint {saved['fingerprint']}); the "
                         f"robot given is {now['name']!r} (fingerprint {now['fingerprint']})")


#: At most this many training rows a fitted inverse model keeps (:func:`keep_fit_sample`), evenly spaced in time.
FIT_SAMPLE_ROWS = 2000


def keep_fit_sample(model: object, dataset: object, rows: int = FIT_SAMPLE_ROWS) -> None:
    """Keep on ``model`` (``model.fit_sample_``) at most ``rows`` of the training rows it was fitted on, evenly
    spaced over the data set: ``{"q", "qd", "qdd", "tau"}``, float64 ``(m, n)`` arrays (q̈ and τ as measured), and
    ``"qdd_noise_std"`` ``(n,)`` where the data set's ``meta`` has the q̈ estimate's noise.

    :func:`~i2f_tutorial.inverse2forward.forward_model` checks Inverse2Forward on them (its default
    ``trust="auto"``: which joints the data determine, :func:`~i2f_tutorial.inverse2forward.identifiability`), so
    that decision is made from the data the model saw, with no data passed again; :meth:`PersistentModel.save`
    writes them with the model. A data set without ``q̈`` or ``τ`` keeps nothing (``fit_sample_`` None).
    """
    fields = {k: getattr(dataset, k, None) for k in ("q", "qd", "qdd", "tau")}
    if any(v is None for v in fields.values()):
        model.fit_sample_ = None  # type: ignore[attr-defined]
        return
    N = len(fields["q"])
    idx = np.unique(np.linspace(0, N - 1, min(int(rows), N)).round().astype(int)) if N else np.zeros(0, dtype=int)
    sample = {k: np.array(np.asarray(v, dtype=np.float64)[idx]) for k, v in fields.items()}
    meta = getattr(dataset, "meta", None)
    noise = meta.get("qdd_noise_std") if isinstance(meta, dict) else None
    if noise is not None:  # the q̈ estimate's noise (a log's): forward_model's SE_FD fallback holds its noise there
        sample["qdd_noise_std"] = np.asarray(noise, dtype=np.float64).reshape(-1)
    model.fit_sample_ = sample  # type: ignore[attr-defined]


class PersistentModel:
    """The base of every model the library saves: per-joint GPs and Lagrangian models alike.

    One protocol, whichever family: ``model.save(path)`` writes one file, :meth:`load` (``cls.load(path,
    robot, **options)``) or :func:`load_model` (``load_model(path, robot, **options)``, whatever the class)
    reads it back for ``robot``. Every file is a ``torch.save`` dict readable with ``weights_only=True``; it
    begins with :func:`model_file_header` (the class, its module, the class's own ``format``) and goes on
    with the fields the class writes. A subclass sets :attr:`file_format` and implements two hooks:

    * ``_file_state(self) -> dict``: the fields beside the header (raise ``ValueError`` when not fitted);
    * ``_from_file(cls, state, path, robot, **options)``: the fitted model from the file's dict (checked to be
      of this class and format), for ``robot``; ``options`` are the class's own load options (a GP's
      ``nominal_robot``, ``kernel``, ``device``, ``dtype``; a Lagrangian model's ``device``).

    Subclasses register themselves by class name (:data:`MODEL_CLASSES`), so a file names its class and
    :func:`load_model` finds it.
    """

    #: Version of the class's own layout (the fields beside the header); files of another version are refused.
    file_format: ClassVar[int] = 0
    #: A base class no file is written by (it has no fields of its own): left out of the known classes' list.
    _abstract_model: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        cls._abstract_model = cls.__dict__.get("_abstract_model", False)
        MODEL_CLASSES[cls.__name__] = cls

    def _file_state(self) -> dict:
        raise NotImplementedError(f"{type(self).__name__} does not say what its files hold (_file_state)")

    @classmethod
    def _from_file(cls, state: dict, path: object, robot: object, **options: object) -> object:
        raise NotImplementedError(f"{cls.__name__} does not say how it reads its files (_from_file)")

    def save(self, path: "str | Path | IO[bytes]") -> None:
        """Write the fitted model to ``path`` (a file name or a binary file object): the header, then its fields.
        A missing parent folder is created (a fit that took minutes is never lost to it).

        Raises:
            ValueError, RuntimeError: the model is not fitted (the class says which).
        """
        import os

        import torch

        body = self._file_state()
        sample = getattr(self, "fit_sample_", None)
        if sample is not None:  # the rows forward_model checks Inverse2Forward on (keep_fit_sample)
            body = {**body, "fit_sample": {k: torch.as_tensor(v) for k, v in sample.items()}}
        if isinstance(path, (str, os.PathLike)):
            from pathlib import Path as _Path

            _Path(path).parent.mkdir(parents=True, exist_ok=True)
        torch.save({**model_file_header(type(self)), **body}, path)

    @classmethod
    def load(cls, path: "str | Path | IO[bytes]", robot: object, **options: object) -> object:
        """The fitted model in ``path`` for ``robot``: a ``cls``, or a subclass's model when ``cls`` is a base.

        Args:
            path: a file written by :meth:`save` (a name or a binary file object).
            robot: the robot the model was fitted for (checked against the file).
            **options: the class's own load options (see the class's ``load``).
        Raises:
            ValueError: not a model file, a model of another class (not ``cls`` or one of its subclasses), another
                format, or another robot.
        """
        state = read_model_file(path, cls.__name__)
        try:
            found = model_file_class(state, path)
        except ValueError:
            if cls._abstract_model:
                raise  # load_model, or a family's base: the message lists the classes known
            found = None
        if found is None or not issubclass(found, cls):
            if cls._abstract_model:
                known = sorted(n for n, c in MODEL_CLASSES.items() if issubclass(c, cls) and not c._abstract_model)
                raise ValueError(f"{path} holds a {state.get('class')!r}, not one of the {cls.__name__} models {known}")
            raise ValueError(f"{path} holds a {state.get('class')!r} (format {state.get('format')}), not a "
                             f"{cls.__name__} of format {cls.file_format}")
        if state.get("format") != found.file_format:
            raise ValueError(f"{path} holds a {found.__name__} of format {state.get('format')}, not a {found.__name__} "
                             f"of format {found.file_format} (the layout this version of the library reads)")
        model = found._from_file(state, path, robot, **options)
        sample = state.get("fit_sample")
        if sample is not None:
            model.fit_sample_ = {k: v.detach().cpu().numpy().astype(np.float64) for k, v in sample.items()}
        return model


def load_model(path: "str | Path | IO[bytes]", robot: object, **options: object) -> object:
    """The fitted model in ``path``, of whichever class wrote it (either family), for ``robot``.

    The file says its class (:func:`model_file_header`; files without the header name it too), so one call
    reads an :class:`~i2f_tutorial.models.InverseDynamicsGP`, a :class:`~i2f_tutorial.models.ForwardDynamicsGP`,
    a :class:`~i2f_tutorial.lagrangian.LIPModel`, a :class:`~i2f_tutorial.lagrangian.LagrangianGP` or an
    :class:`~i2f_tutorial.lagrangian.LSEModel` alike. Equal to ``PersistentModel.load(path, robot, **options)``.

    Args:
        path: a file written by a model's ``save`` (a name or a binary file object).
        robot: the robot the model was fitted for.
        **options: passed to the class's loader: ``device`` for every class; ``nominal_robot``, ``kernel`` and
            ``dtype`` for the per-joint GPs (:meth:`~i2f_tutorial.models.InverseDynamicsGP.load`).
    Raises:
        ValueError: not a model file, an unknown class or format, or another robot.
    """
    return PersistentModel.load(path, robot, **options)
