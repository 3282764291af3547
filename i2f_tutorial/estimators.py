"""The estimators the book compares: one registry of names, labels, colours and models.

An :class:`Estimator` says how to build a model of a robot's dynamics (an
:class:`~i2f_tutorial.models.InverseDynamicsGP` turned into forward dynamics by
Inverse2Forward, or a :class:`~i2f_tutorial.models.ForwardDynamicsGP` learned directly) and how
to show it (label and colour). Every chapter, figure, table and experiment reads this registry,
so an estimator has the same name and colour everywhere. The paper's three (section 4):

* ``se_fd``: SE kernel on the forward map directly (section 2.3), the baseline;
* ``se``: SE kernel on the inverse map, then Inverse2Forward (Algorithm 1);
* ``gip``: GIP kernel (eq. 6) on the inverse map, then Inverse2Forward.

``sp`` (semiparametric kernel, section 2.2) is registered too, and the estimators of chapter 7's
model-mismatch study: ``sp_prior`` (SP around the nominal rigid-body model), ``gip_friction``
(GIP with odd velocity terms, :class:`~i2f_tutorial.kernels.GIPFrictionKernel`), and two that
are not GPs: ``prior`` (the nominal rigid-body model alone, :class:`~i2f_tutorial.models.RigidBodyPrior`)
and ``ls`` (least-squares identification with friction, :class:`~i2f_tutorial.models.RigidBodyLS`); the
Lagrangian models ``lip`` and ``lse`` (chapter 9, :mod:`i2f_tutorial.lagrangian`). For the real Panda
(chapter 8), two fixed models with the friction Gaz et al. (2019) identified: ``prior_friction`` (the vendor
model) and ``panda_identified`` (their identified links, :func:`~i2f_tutorial.real_logs.panda_identified`).
Baselines for the real logs: ``knn`` and ``knn_fd`` (k nearest neighbours of the inverse and the forward map,
:class:`~i2f_tutorial.models.KNNInverseModel`, :class:`~i2f_tutorial.models.KNNForwardModel`) and ``pc_ls``
(physically consistent least squares, Wensing et al. 2017, :class:`~i2f_tutorial.models.PhysicallyConsistentLS`), and
``delan`` (Deep Lagrangian Networks, Lutter et al. 2019: :class:`~i2f_tutorial.lagrangian.DeLaNModel`, a positive-definite
B̂ by construction, for black-box robots too).

Every estimator follows one recipe (:class:`Estimator`): a ``build(robot, *, nominal_robot, device,
progress, **knobs)`` returns the unfitted model, ``knobs`` say what it is built with, and a saved model
loads back through :func:`~i2f_tutorial.protocols.load_model`, whichever family it is of. ``kernel=``
(with ``prior_mean=``) is the shorthand whose build is a per-joint GP (:class:`PerJointGPBuilder`).
Add your own with :func:`register_estimator`::

    from gpytorch.kernels import MaternKernel, ScaleKernel
    from i2f_tutorial import estimators

    estimators.register_estimator(estimators.Estimator(
        "matern", label="Matérn (I2F)", color="#9467bd", dynamics="inverse",
        kernel=lambda n: ScaleKernel(MaternKernel(nu=2.5, ard_num_dims=3 * n))))

    def my_model(robot, *, nominal_robot=None, device="cpu", progress=True, seed=0):
        return MyModel(robot, seed=seed)          # fit(dataset), predict; save(path) to be saved

    estimators.register_estimator(estimators.Estimator(
        "mine", label="mine", color="#8c564b", dynamics="inverse", build=my_model, build_knobs=("seed",)))
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Literal

from .models.baselines import FrictionPrior

if TYPE_CHECKING:
    from pathlib import Path

    from .data import Dataset
    from .lagrangian import DeLaNModel, LagrangianGP, LIPModel, LSEModel
    from .models import KNNForwardModel, KNNInverseModel, PhysicallyConsistentLS, RigidBodyLS, RigidBodyPrior
    from .protocols import ForwardDynamicsModel, InverseModel
    from .robots import Robot

__all__ = [
    "Estimator",
    "PerJointGPBuilder",
    "FactoryBuild",
    "SHARED_KNOBS",
    "ESTIMATORS",
    "PAPER_ESTIMATORS",
    "TRUTH_COLOR",
    "FLOOR_COLOR",
    "register_estimator",
    "get_estimator",
    "estimator_names",
    "labels",
    "colors",
    "FrictionPrior",
]

#: Colour of the true robot / the ground truth in every figure.
TRUTH_COLOR = "k"
#: Colour of the noise floor (the exact model fed with the measured torques).
FLOOR_COLOR = "0.45"

_DYNAMICS = ("inverse", "forward")

#: The experiment's shared training knobs (its ``inverse`` / ``forward`` dicts: the per-joint GPs' sizes) that a
#: model other than a per-joint GP takes: only the seed (a seed study moves it); its own come from ``estimator_knobs``.
SHARED_KNOBS = ("seed",)


def _name_of(fn: Any) -> str:
    """What a description calls a callable: its ``__qualname__`` (else its repr)."""
    return getattr(fn, "__qualname__", repr(fn))


@dataclass(frozen=True)
class PerJointGPBuilder:
    """The build of the ``kernel=`` / ``prior_mean=`` shorthand: a per-joint GP of the inverse or forward dynamics.

    Calling it returns an unfitted :class:`~i2f_tutorial.models.InverseDynamicsGP` (``dynamics="inverse"``) or
    :class:`~i2f_tutorial.models.ForwardDynamicsGP` (``"forward"``) with the kernel (a registered name, or a
    callable ``kernel(n_dof)`` called with the robot's DoF) and the prior mean; its knobs are the
    :class:`~i2f_tutorial.models.TrainingConfig` fields, and it takes every shared training knob of an experiment.

    Attributes:
        dynamics: ``"inverse"`` or ``"forward"``. kernel: a kernel name or ``kernel(n_dof)``.
        prior_mean: None, ``"rigid_body"`` (inverse) or ``"aba"`` (forward).
    """

    dynamics: Literal["inverse", "forward"]
    kernel: str | Callable[[int], Any]
    prior_mean: str | None = None

    def model_class(self) -> type:
        """:class:`~i2f_tutorial.models.InverseDynamicsGP` or :class:`~i2f_tutorial.models.ForwardDynamicsGP`."""
        from . import models

        return models.InverseDynamicsGP if self.dynamics == "inverse" else models.ForwardDynamicsGP

    def __call__(self, robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                 progress: bool = True, **knobs: Any) -> "InverseModel | ForwardDynamicsModel":
        """A new, unfitted per-joint GP of ``robot`` (``knobs``: :class:`~i2f_tutorial.models.TrainingConfig` fields)."""
        kernel = self.kernel if isinstance(self.kernel, str) else self.kernel(robot.dof)
        return self.model_class()(robot, kernel, prior_mean=self.prior_mean, nominal_robot=nominal_robot,
                                  device=device, progress=progress, **knobs)

    def resolve_knobs(self, knobs: dict) -> dict:
        """Every training knob the model will use: the models' defaults with ``knobs`` over them
        (:meth:`~i2f_tutorial.models.TrainingConfig.as_dict`; no robot needed).

        Raises:
            TypeError, ValueError: a knob the models do not accept, or a bad value.
        """
        return self.model_class().default_config().replace(**knobs).as_dict()

    def describe(self) -> dict:
        """The entries of :meth:`Estimator.describe` this build decides: the kernel (its name) and the prior mean."""
        kernel = self.kernel if isinstance(self.kernel, str) else _name_of(self.kernel)
        return {"kernel": kernel, "prior_mean": self.prior_mean}


@dataclass(frozen=True)
class FactoryBuild:
    """An old-style ``factory(robot, nominal_robot=None, **knobs)`` as a build (``Estimator(factory=...)``):
    the device and progress options a build is called with are not passed on."""

    factory: Callable[..., Any]

    def __call__(self, robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                 progress: bool = True, **knobs: Any) -> Any:
        """``factory(robot, nominal_robot=nominal_robot, **knobs)``."""
        return self.factory(robot, nominal_robot=nominal_robot, **knobs)


@dataclass(frozen=True, init=False)
class Estimator:
    """One estimator: how to build its model (and so fit, save and load it), and how to show it.

    **The recipe.** Every estimator builds its model the same way: ``build(robot, nominal_robot=...,
    device=..., progress=..., **knobs)`` returns an unfitted model with ``fit(dataset)`` (and ``predict``);
    ``knobs`` are the experiment's knobs for it (:meth:`experiment_knobs`) with the estimator's own
    :attr:`knobs` over them. A fitted model of an estimator with :attr:`saves_models` is saved with its
    ``save(path)`` and read back by :func:`~i2f_tutorial.protocols.load_model` (:meth:`load`). Two ways to say
    it, one recipe:

    * the shorthand ``kernel=`` (and ``prior_mean=``): ``build`` is a :class:`PerJointGPBuilder`, a per-joint GP
      (:class:`~i2f_tutorial.models.InverseDynamicsGP` or :class:`~i2f_tutorial.models.ForwardDynamicsGP`) that
      takes every training knob (:class:`~i2f_tutorial.models.TrainingConfig`) and is saved;
    * ``build=`` any callable of that signature (a Lagrangian model, a parametric baseline, your own), with
      ``build_knobs`` naming the knobs it takes (from the experiment's shared knobs only the seed,
      :data:`SHARED_KNOBS`) and ``saves=True`` when its models follow the save/load protocol
      (:class:`~i2f_tutorial.protocols.PersistentModel`).

    The older keywords still work: ``factory=`` (a ``factory(robot, nominal_robot=None, **knobs)``, called
    without ``device`` and ``progress``; read back as :attr:`factory`), ``factory_knobs=`` (= ``build_knobs``)
    and ``loader=`` (a ``loader(path, robot, device=...)`` used instead of ``load_model``; it implies ``saves``).

    Attributes:
        name: registry key, e.g. ``"gip"`` (lower case, no spaces).
        label: plain-text label for printed output and tables, e.g. ``"GIP (I2F)"``.
        color: matplotlib colour used by every figure and ghost robot.
        dynamics: ``"inverse"`` (learn tau = f(q, qd, qdd), then Inverse2Forward) or
            ``"forward"`` (learn qdd = f(q, qd, tau) directly).
        kernel: the shorthand's kernel: a registered kernel name (``"se"``, ``"gip"``, ``"sp"``, see
            :mod:`i2f_tutorial.kernels`) or a callable ``kernel(n_dof)`` returning a fresh
            ``gpytorch.kernels.Kernel`` for a robot with ``n_dof`` joints (None with ``build=``).
        math_label: label with matplotlib mathtext for figures (default: ``label``).
        prior_mean: the shorthand's prior mean: ``None``, ``"rigid_body"`` (inverse models) or ``"aba"``
            (forward models).
        knobs: the estimator's own knobs, over the experiment's (training knobs of a GP, see
            :class:`~i2f_tutorial.models.TrainingConfig`; a built model's own).
        build: how the model is built (see above): a :class:`PerJointGPBuilder` for the shorthand.
        build_knobs: the knob names ``build`` takes (None: every knob given, the per-joint GP's training knobs,
            checked by the model): ``seed`` from the experiment's knobs (a seed study then moves it), the others
            from the configuration's ``estimator_knobs`` entry of this estimator only (the GPs' knobs of the
            same names mean other sizes); they enter the cache key. Alias: ``factory_knobs``.
        saves: whether the experiments save its fitted models (and the derived experiments, k-step and MPC,
            reuse them): True for the shorthand and with a ``loader``, else as given (default False).
        loader: None (load with :func:`~i2f_tutorial.protocols.load_model`) or ``loader(path, robot, device)``.
    """

    name: str
    label: str
    color: str
    dynamics: Literal["inverse", "forward"]
    kernel: str | Callable[[int], Any] | None
    math_label: str
    prior_mean: str | None
    knobs: dict
    build: "Callable[..., InverseModel | ForwardDynamicsModel]"
    build_knobs: tuple[str, ...] | None
    saves: bool
    loader: "Callable[..., InverseModel | ForwardDynamicsModel] | None"

    def __init__(self, name: str, label: str, color: str, dynamics: Literal["inverse", "forward"],
                 kernel: str | Callable[[int], Any] | None = None, math_label: str = "", prior_mean: str | None = None,
                 knobs: dict | None = None, factory: "Callable[..., InverseModel | ForwardDynamicsModel] | None" = None,
                 factory_knobs: tuple[str, ...] = (), loader: "Callable[..., InverseModel | ForwardDynamicsModel] | None" = None,
                 *, build: "Callable[..., InverseModel | ForwardDynamicsModel] | None" = None,
                 build_knobs: tuple[str, ...] | None = None, saves: bool | None = None) -> None:
        knobs = {} if knobs is None else knobs
        if not isinstance(name, str) or not name or any(c.isspace() for c in name):
            raise ValueError(f"estimator name must be a non-empty string without spaces, got {name!r}")
        if dynamics not in _DYNAMICS:
            raise ValueError(f"estimator {name!r}: dynamics must be one of {_DYNAMICS}, got {dynamics!r}")
        if factory is not None and build is not None:
            raise ValueError(f"estimator {name!r}: give build= (or its older name factory=), not both")
        if factory_knobs and build_knobs is not None and tuple(factory_knobs) != tuple(build_knobs):
            raise ValueError(f"estimator {name!r}: give build_knobs= (or its older name factory_knobs=), not both")
        for what, fn in (("factory", factory), ("build", build)):
            if fn is not None and not callable(fn):
                raise TypeError(f"estimator {name!r}: {what} must be callable, got {type(fn).__name__}")
        if isinstance(build, PerJointGPBuilder):  # the shorthand spelt out (dataclasses.replace passes it back)
            if build.dynamics != dynamics or (kernel is not None and kernel != build.kernel) or \
                    (prior_mean is not None and prior_mean != build.prior_mean):
                raise ValueError(f"estimator {name!r}: its PerJointGPBuilder {build} disagrees with dynamics={dynamics!r}, "
                                 f"kernel={kernel!r}, prior_mean={prior_mean!r}")
            kernel, prior_mean = build.kernel, build.prior_mean
        elif factory is not None:
            build = FactoryBuild(factory)
        shorthand = isinstance(build, PerJointGPBuilder) or build is None
        if build is None:
            if not (isinstance(kernel, str) or callable(kernel)):
                raise TypeError(f"estimator {name!r}: kernel must be a kernel name or a callable kernel(n_dof) (or "
                                f"give build=), got {type(kernel).__name__}")
            build = PerJointGPBuilder(dynamics, kernel, prior_mean)
        takes = tuple(factory_knobs) if build_knobs is None else tuple(build_knobs)
        if shorthand and (takes or loader is not None):
            raise ValueError(f"estimator {name!r}: build_knobs (factory_knobs) and loader apply to a build= (factory=) "
                             "model only; a kernel= GP takes every training knob and loads with load_model")
        if not all(isinstance(k, str) for k in takes):
            raise TypeError(f"estimator {name!r}: build_knobs (factory_knobs) must be knob names, got {takes!r}")
        if loader is not None and not callable(loader):
            raise TypeError(f"estimator {name!r}: loader must be callable, got {type(loader).__name__}")
        if not isinstance(knobs, dict) or not all(isinstance(k, str) for k in knobs):
            raise TypeError(f"estimator {name!r}: knobs must be a dict of knob names, got {knobs!r}")
        if saves is not None and not isinstance(saves, bool):
            raise TypeError(f"estimator {name!r}: saves must be True or False, got {saves!r}")
        fields = {"name": name, "label": label, "color": color, "dynamics": dynamics, "kernel": kernel,
                  "math_label": math_label or label, "prior_mean": prior_mean, "knobs": knobs, "build": build,
                  "build_knobs": None if shorthand else takes,
                  "saves": shorthand or loader is not None or bool(saves), "loader": loader}
        for k, v in fields.items():
            object.__setattr__(self, k, v)

    # -- the older names ---------------------------------------------------------------------------------
    @property
    def factory(self) -> "Callable[..., InverseModel | ForwardDynamicsModel] | None":
        """The older name of :attr:`build` for a model that is not a per-joint GP (None for the shorthand);
        an old-style ``factory=`` is returned as given."""
        if self.is_gp:
            return None
        return self.build.factory if isinstance(self.build, FactoryBuild) else self.build

    @property
    def factory_knobs(self) -> tuple[str, ...]:
        """The older name of :attr:`build_knobs` (``()`` for the shorthand)."""
        return () if self.build_knobs is None else self.build_knobs

    # -- what it is --------------------------------------------------------------------------------------
    @property
    def is_inverse(self) -> bool:
        """Whether the estimator learns the inverse dynamics (and so has a B̂ and torque errors)."""
        return self.dynamics == "inverse"

    @property
    def is_gp(self) -> bool:
        """Whether the model is one of the library's per-joint GPs (the ``kernel=`` shorthand)."""
        return isinstance(self.build, PerJointGPBuilder)

    @property
    def saves_models(self) -> bool:
        """Whether the experiments save its fitted models (:attr:`saves`): every per-joint GP, the Lagrangian
        models, and any build whose models follow the save/load protocol."""
        return self.saves

    def model_class(self) -> type:
        """:class:`~i2f_tutorial.models.InverseDynamicsGP` or :class:`~i2f_tutorial.models.ForwardDynamicsGP`.

        Raises:
            TypeError: an estimator with its own ``build`` (not a per-joint GP).
        """
        if not self.is_gp:
            raise TypeError(f"estimator {self.name!r} is not a GP model (it has a factory); it has no model class")
        return self.build.model_class()

    # -- the recipe --------------------------------------------------------------------------------------
    def _takes(self, knob: str) -> bool:
        return self.build_knobs is None or knob in self.build_knobs

    def experiment_knobs(self, shared: dict, own: dict | None = None) -> dict:
        """The knobs an experiment gives :meth:`make`: of its shared training knobs (``inverse`` or ``forward``)
        all for a per-joint GP and only the seed (:data:`SHARED_KNOBS`) for another model, then ``own`` (the
        configuration's ``estimator_knobs`` entry of this estimator)."""
        base = dict(shared) if self.build_knobs is None else {k: v for k, v in shared.items() if k in SHARED_KNOBS}
        return {**base, **(own or {})}

    def model_knobs(self, shared: dict, own: dict | None = None) -> dict:
        """Every knob its model is built with, from an experiment's shared knobs and ``own`` (its
        ``estimator_knobs``), the estimator's :attr:`knobs` over them: what enters the experiments' cache keys.

        A per-joint GP's are its whole :class:`~i2f_tutorial.models.TrainingConfig` (defaults filled in); another
        model's the knobs of :attr:`build_knobs` given. No robot is loaded and no model is built.

        Raises:
            ValueError: ``own`` names a knob the build does not take. TypeError, ValueError: a knob or value the
                per-joint GP does not accept.
        """
        if self.build_knobs is not None:
            unknown = sorted(set(own or {}) - set(self.build_knobs))
            if unknown:
                raise ValueError(f"estimator {self.name!r} takes the knobs {list(self.build_knobs)}; "
                                 f"estimator_knobs gives {unknown}")
        given = {k: v for k, v in {**self.experiment_knobs(shared, own), **self.knobs}.items() if self._takes(k)}
        resolve = getattr(self.build, "resolve_knobs", None)
        return resolve(given) if resolve is not None else given

    def make(self, robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu", progress: bool = True,
             **knobs: Any) -> "InverseModel | ForwardDynamicsModel":
        """A new, unfitted model of ``robot``: ``build(robot, ...)`` with ``knobs`` and the estimator's own over them.

        Args:
            robot: the :class:`~i2f_tutorial.robots.Robot`.
            nominal_robot: the robot of the prior mean (default: ``robot``), e.g. one with wrong
                inertial parameters (:meth:`~i2f_tutorial.robots.Robot.with_parameters`).
            device: torch device. progress: show the per-joint progress bars.
            **knobs: knobs (:class:`~i2f_tutorial.models.TrainingConfig` fields for a per-joint GP; another
                build gets only its :attr:`build_knobs`).
        Returns:
            An unfitted model; call ``.fit(dataset)``.
        """
        given = {k: v for k, v in {**knobs, **self.knobs}.items() if self._takes(k)}
        return self.build(robot, nominal_robot=nominal_robot, device=device, progress=progress, **given)

    def fit(self, robot: "Robot", dataset: "Dataset", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
            progress: bool = True, **knobs: Any) -> "InverseModel | ForwardDynamicsModel":
        """The model of ``robot`` fitted on ``dataset``: ``make(robot, ...).fit(dataset)`` (arguments as :meth:`make`)."""
        return self.make(robot, nominal_robot=nominal_robot, device=device, progress=progress, **knobs).fit(dataset)

    def load(self, path: "str | Path", robot: "Robot", *, device: str = "cpu") -> "InverseModel | ForwardDynamicsModel":
        """A fitted model read back from ``path``: :func:`~i2f_tutorial.protocols.load_model` (or the ``loader``).

        Raises:
            TypeError: an estimator whose models are not saved (:attr:`saves_models` False).
            ValueError: the file holds a model of the other dynamics (inverse / forward) than the estimator's.
        """
        if not self.saves_models:
            raise TypeError(f"estimator {self.name!r} does not save its models (saves=False: a parametric baseline): its fitted models "
                            "are not saved; refit it with estimators.get_estimator(name).make(robot).fit(train)")
        if self.loader is not None:
            return self.loader(path, robot, device=device)
        from .protocols import load_model, model_kind

        model = load_model(path, robot, device=device)
        if model_kind(model) not in (None, self.dynamics):
            raise ValueError(f"{path} holds a {type(model).__name__}, a model of the {model_kind(model)} dynamics; "
                             f"estimator {self.name!r} learns the {self.dynamics} dynamics")
        return model

    def describe(self) -> dict:
        """JSON-friendly description (enters experiment cache keys): what changes the results.

        ``name``, ``dynamics``, ``kernel``, ``prior_mean`` and ``knobs``; for a model other than a per-joint GP
        also ``factory`` (the build's name) and, when it takes any, ``factory_knobs`` (the same keys as before
        the recipe was one, so the cached results keep their keys).
        """
        kernel = self.kernel if isinstance(self.kernel, str) or self.kernel is None else _name_of(self.kernel)
        d = {"name": self.name, "dynamics": self.dynamics, "kernel": kernel, "prior_mean": self.prior_mean,
             "knobs": dict(self.knobs)}
        own = getattr(self.build, "describe", None)
        if own is not None:
            d.update(own())
        else:
            d["factory"] = _name_of(self.factory)
            if self.build_knobs:  # absent otherwise: the keys of the older baselines stay as they were
                d["factory_knobs"] = list(self.build_knobs)
        return d


#: The registry: name -> :class:`Estimator`, in the order figures and tables show them.
ESTIMATORS: dict[str, Estimator] = {}

#: The paper's three estimators (section 4), in the order of its figures.
PAPER_ESTIMATORS: tuple[str, ...] = ("se_fd", "se", "gip")


def register_estimator(estimator: Estimator, *, replace: bool = False) -> Estimator:
    """Add ``estimator`` to :data:`ESTIMATORS` (``replace=True`` to redefine an existing name).

    Returns:
        The estimator (so the call can be used as an expression).
    Raises:
        TypeError: not an :class:`Estimator`. ValueError: the name is taken and ``replace`` is False.
    """
    if not isinstance(estimator, Estimator):
        raise TypeError(f"register_estimator takes an Estimator, got {type(estimator).__name__}")
    if estimator.name in ESTIMATORS and not replace:
        raise ValueError(f"an estimator named {estimator.name!r} is already registered; pass replace=True to redefine it")
    ESTIMATORS[estimator.name] = estimator
    return estimator


def get_estimator(name: str | Estimator) -> Estimator:
    """The registered estimator called ``name`` (an :class:`Estimator` is returned as is).

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if isinstance(name, Estimator):
        return name
    if not isinstance(name, str) or name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; known estimators: {estimator_names()} "
                         "(add one with estimators.register_estimator)")
    return ESTIMATORS[name]


def estimator_names() -> tuple[str, ...]:
    """Names of the registered estimators, in registry order."""
    return tuple(ESTIMATORS)


def labels(math: bool = False) -> dict[str, str]:
    """name -> label of every registered estimator (``math=True``: the mathtext labels)."""
    return {k: (e.math_label if math else e.label) for k, e in ESTIMATORS.items()}


def colors() -> dict[str, str]:
    """name -> colour of every registered estimator."""
    return {k: e.color for k, e in ESTIMATORS.items()}


register_estimator(Estimator("se_fd", label="SE_FD", math_label="SE$_{FD}$", color="#ff7f0e", dynamics="forward",
                             kernel="se"))
register_estimator(Estimator("se", label="SE (I2F)", color="#d62728", dynamics="inverse", kernel="se"))
register_estimator(Estimator("gip", label="GIP (I2F)", color="#2ca02c", dynamics="inverse", kernel="gip"))
register_estimator(Estimator("sp", label="SP (I2F)", color="#1f77b4", dynamics="inverse", kernel="sp"))
# beyond the paper (chapter 7): a model-mismatch study's estimators
register_estimator(Estimator("sp_prior", label="SP + prior (I2F)", math_label="SP + prior (I2F)", color="#9467bd",
                             dynamics="inverse", kernel="sp", prior_mean="rigid_body"))
register_estimator(Estimator("gip_friction", label="GIP + friction (I2F)", color="#bcbd22", dynamics="inverse",
                             kernel="gip_friction"))
# large data sets: the posterior on all N samples without an N x N matrix (models' ``method``)
register_estimator(Estimator("gip_env", label="GIP × SE envelope (I2F)", color="#98df8a", dynamics="inverse",
                             kernel="gip_env"))
register_estimator(Estimator("gip_ws", label="GIP, weight space (I2F)", color="#17becf", dynamics="inverse",
                             kernel="gip", knobs={"method": "weight_space"}))
register_estimator(Estimator("se_sgpr", label="SE, inducing points (I2F)", color="#e377c2", dynamics="inverse",
                             kernel="se", knobs={"method": "inducing"}))
register_estimator(Estimator("se_fd_sgpr", label="SE_FD, inducing points", math_label="SE$_{FD}$, inducing points",
                             color="#ffbb78", dynamics="forward", kernel="se", knobs={"method": "inducing"}))
register_estimator(Estimator("se_svgp", label="SE, SVGP mini-batches (I2F)", color="#c5b0d5", dynamics="inverse",
                             kernel="se", knobs={"method": "svgp"}))


# -- the estimators that are not per-joint GPs: one build each, build(robot, *, nominal_robot, device, progress, **knobs)
def _prior_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                 progress: bool = True) -> "RigidBodyPrior":
    from .models import RigidBodyPrior

    return RigidBodyPrior(nominal_robot if nominal_robot is not None else robot, robot=robot)


def _ls_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
              progress: bool = True) -> "RigidBodyLS":
    from .models import RigidBodyLS

    return RigidBodyLS(robot, friction=True)


#: What the Lagrangian models take from an experiment (their evidence subset and iterations: ``estimator_knobs``).
_ENERGY_KNOBS = ("seed", "n_subset", "lbfgs_iterations")


def _lip_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu", progress: bool = True,
               **knobs: Any) -> "LIPModel | LagrangianGP":
    from .lagrangian.weight_space import lip_model

    return lip_model(robot, **knobs)


def _lse_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu", progress: bool = True,
               **knobs: Any) -> "LSEModel":
    from .lagrangian.function_space import LSEModel

    return LSEModel(robot, **knobs)


register_estimator(Estimator("prior", label="rigid-body prior", color="#7f7f7f", dynamics="inverse",
                             build=_prior_model))
register_estimator(Estimator("ls", label="LS (rigid body + friction)", color="#8c564b", dynamics="inverse",
                             build=_ls_model))
# LIP (Giacomuzzo et al. 2024): one Bayesian linear model of the energy for all joints (i2f_tutorial.lagrangian);
# its models save and load as the GPs' do (protocols.load_model).
register_estimator(Estimator("lip", label="LIP (I2F)", color="#006d2c", dynamics="inverse", build=_lip_model,
                             build_knobs=_ENERGY_KNOBS, saves=True))
# LSE (Giacomuzzo et al. 2024): SE kernels on the energy, the exact function-space posterior (i2f_tutorial.lse).
register_estimator(Estimator("lse", label="LSE (I2F)", color="#843c39", dynamics="inverse", build=_lse_model,
                             build_knobs=_ENERGY_KNOBS, saves=True))


def _panda_friction_prior(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                          progress: bool = True) -> FrictionPrior:
    from .real_logs import panda_friction

    nominal = nominal_robot if nominal_robot is not None else robot
    if nominal.dof != 7:
        raise ValueError(f"prior_friction is the Panda's nominal model with its identified friction (7 joints); "
                         f"the robot {nominal.name!r} has {nominal.dof}")
    return FrictionPrior(nominal, panda_friction)


# real robots (chapter 8): the Panda's vendor model with the friction identified by Gaz et al. (2019)
register_estimator(Estimator("prior_friction", label="rigid-body prior + identified friction", color="#aec7e8",
                             dynamics="inverse", build=_panda_friction_prior))


def _panda_identified_prior(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                            progress: bool = True) -> FrictionPrior:
    from .real_logs import check_panda, panda_friction, panda_identified

    check_panda(robot, "the robot of panda_identified")
    return FrictionPrior(panda_identified(), panda_friction)


# real robots (chapter 8): the Panda identified on the real robot by Gaz et al. (2019), links and friction
# (real_logs.panda_identified + real_logs.panda_friction): a fixed model, fit learns nothing
register_estimator(Estimator("panda_identified", label="identified Panda + friction (Gaz et al. 2019)",
                             color="#393b79", dynamics="inverse", build=_panda_identified_prior))
# -- baselines for the real logs: kNN of either map and physically consistent least squares ----------------------
def _knn_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
               progress: bool = True) -> "KNNInverseModel":
    from .models import KNNInverseModel

    return KNNInverseModel(robot)


def _knn_fd_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                  progress: bool = True) -> "KNNForwardModel":
    from .models import KNNForwardModel

    return KNNForwardModel(robot)


def _pc_ls_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu",
                 progress: bool = True) -> "PhysicallyConsistentLS":
    from .models import PhysicallyConsistentLS

    return PhysicallyConsistentLS(robot, friction=True, nominal_robot=nominal_robot)


# k nearest neighbours (scikit-learn), k and the weighting by blocked cross-validation on the training split only
register_estimator(Estimator("knn", label="kNN (I2F)", color="#ad494a", dynamics="inverse", build=_knn_model,
                             saves=True))
register_estimator(Estimator("knn_fd", label="kNN_FD", math_label="kNN$_{FD}$", color="#e7969c", dynamics="forward",
                             build=_knn_fd_model, saves=True))
# least squares under the LMIs of physical consistency (Wensing, Kim and Slotine 2017): B(q) positive definite
register_estimator(Estimator("pc_ls", label="PC-LS (rigid body + friction, LMI)", color="#c49c94", dynamics="inverse",
                             build=_pc_ls_model, saves=True))


# -- DeLaN (Lutter, Ritter and Peters, ICLR 2019): Deep Lagrangian Networks, a learned inverse model whose inertia
# B = L Lᵀ + εI is positive definite by construction (i2f_tutorial.lagrangian.DeLaNModel); black-box robots too.
#: The knobs of ``"delan"``: the seed from an experiment, the others from its ``estimator_knobs``.
_DELAN_KNOBS = ("seed", "hidden", "activation", "epsilon", "iterations", "lr", "batch_size", "weight_decay", "friction")


def _delan_model(robot: "Robot", *, nominal_robot: "Robot | None" = None, device: str = "cpu", progress: bool = True,
                 **knobs: Any) -> "DeLaNModel":
    from .lagrangian.delan import DeLaNModel

    return DeLaNModel(robot, device=device, progress=progress, **knobs)


register_estimator(Estimator("delan", label="DeLaN (I2F)", color="#637939", dynamics="inverse", build=_delan_model,
                             build_knobs=_DELAN_KNOBS, saves=True))
