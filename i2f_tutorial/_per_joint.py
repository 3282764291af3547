"""The base of the models: one :class:`~i2f_tutorial.gp.JointGP` per joint (private module).

:class:`TrainingConfig` holds every training knob (public through :mod:`i2f_tutorial.models`);
:class:`PerJointGP` validates inputs, picks each joint's kernel (a registered name or a user's
GPyTorch kernel), runs the training loop (:meth:`PerJointGP.fit_joint` per joint), predicts,
saves and loads.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import pickle
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Sequence, TypeVar

import gpytorch
import numpy as np
import torch

from ._checks import as_batches, check_finite_output, unbatch
from .gp import JointGP, random_subset
from .kernels import FastPaths, check_kernel_instance, kernel_class

_FORMAT = 2
_M = TypeVar("_M", bound="PerJointGP")


@dataclass(frozen=True)
class TrainingConfig:
    """Every training knob of a per-joint GP model (validated on construction).

    Attributes:
        n_subset: size of the random subset used for the hyperparameters (default 1000).
        iterations: Adam steps on the marginal likelihood per sample. lr: Adam learning rate.
        lbfgs_iterations: L-BFGS iterations after Adam (0: none).
        noise_floor: smallest noise std in target units (2e-4, as the authors' jitter; keeps
            GIP's Cholesky stable).
        noise_init: initial noise std as a fraction of the target's std.
        min_samples: fewest training samples accepted.
        keep_cholesky: keep each joint's N x N Cholesky factor for posterior variances (None: if
            N <= 4000; else a variance request refactorizes).
        chunk: largest kernel block (entries) held at once for variances and autograd.
        seed: fixes the subset and the optimization; the same seed gives an identical model.
        standardize: fit each joint's GP to its targets minus their mean, divided by their std
            (over all N samples), and map predictions back. A constant offset or a change of units
            of the torques then leaves the errors unchanged (a zero-mean GP on raw targets does not:
            an offset of 1e6 N m multiplies GIP's error by about 1e5). ``noise_floor`` stays in target units.
    """

    n_subset: int = 1000
    iterations: int = 100
    lr: float = 0.1
    lbfgs_iterations: int = 50
    noise_floor: float = 2e-4
    noise_init: float = 0.01
    min_samples: int = 10
    keep_cholesky: bool | None = None
    chunk: int = 2**22
    seed: int = 0
    standardize: bool = True

    def __post_init__(self) -> None:
        for name, lo in (("n_subset", 1), ("iterations", 0), ("lbfgs_iterations", 0), ("min_samples", 1), ("chunk", 1),
                         ("seed", 0)):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
            object.__setattr__(self, name, int(val))
        for name in ("lr", "noise_init"):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {val!r}")
            object.__setattr__(self, name, float(val))
        nf = self.noise_floor
        if isinstance(nf, bool) or not (isinstance(nf, (int, float)) and math.isfinite(nf) and nf >= 0):
            raise ValueError(f"noise_floor must be a finite number >= 0, got {nf!r}")
        object.__setattr__(self, "noise_floor", float(nf))
        if not isinstance(self.standardize, (bool, np.bool_)):
            raise ValueError(f"standardize must be True or False, got {self.standardize!r}")
        if self.keep_cholesky not in (None, True, False):
            raise ValueError(f"keep_cholesky must be None, True or False, got {self.keep_cholesky!r}")

    @classmethod
    def knob_names(cls) -> tuple[str, ...]:
        """Names of every knob."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: Any) -> "TrainingConfig":
        """A copy with some knobs changed; an unknown knob is a ValueError naming the valid ones."""
        unknown = sorted(set(changes) - set(self.knob_names()))
        if unknown:
            raise ValueError(f"unknown training knob(s) {unknown}; valid knobs: {self.knob_names()}")
        return dataclasses.replace(self, **changes) if changes else self

    def as_dict(self) -> dict:
        """JSON-friendly dict of every knob (the experiments' cache keys use it)."""
        return dataclasses.asdict(self)


def _robot_signature(robot) -> dict:
    """What a prior mean depends on: inertial parameters and friction coefficients."""
    return {"parameters": torch.as_tensor(robot.parameters()), "viscous": torch.as_tensor(robot.viscous, dtype=torch.float64),
            "coulomb": torch.as_tensor(robot.coulomb, dtype=torch.float64)}


class PerJointGP:
    """Base of the models: one :class:`~i2f_tutorial.gp.JointGP` per joint; validation, training, save/load.

    Subclasses set ``dynamics`` (``"inverse"`` or ``"forward"``), their input and target names and
    prior means, and implement ``_prior`` (the prior mean).
    """

    dynamics: ClassVar[str] = "inverse"
    _inputs: ClassVar[tuple[str, ...]] = ("q", "qd", "qdd")
    _target: ClassVar[str] = "tau"
    _priors: ClassVar[tuple[str, ...]] = ()

    def __init__(self, robot, kernel: str | gpytorch.kernels.Kernel = "se", *, prior_mean: str | None = None,
                 nominal_robot=None, config: TrainingConfig | None = None, device: str = "cpu",
                 progress: bool = True, **knobs: Any):
        if not hasattr(robot, "dof") or not hasattr(robot, "joint_types"):
            raise TypeError(f"robot must be an i2f_tutorial.robots.Robot, got {type(robot).__name__}")
        self.robot = robot
        self.n = robot.dof
        if isinstance(kernel, str):
            self._kernel_cls, self._template = kernel_class(kernel), None
            self.kernel_name = kernel
        else:
            self._template = check_kernel_instance(kernel, 3 * self.n, what=f"{type(self).__name__} kernel")
            self._kernel_cls, self.kernel_name = type(kernel), type(kernel).__name__
        supported = getattr(self._kernel_cls, "supported_dynamics", ("inverse", "forward"))
        if self.dynamics not in supported:
            raise ValueError(f"kernel {self.kernel_name!r} cannot model {self.dynamics} dynamics (section 2.3): use 'se', "
                             "or learn the inverse dynamics with InverseDynamicsGP and apply inverse2forward")
        #: The kernel as given: a registered name (str) or the user's kernel instance.
        self.kernel = kernel
        if prior_mean is not None and prior_mean not in self._priors:
            raise ValueError(f"prior_mean must be None or one of {self._priors}, got {prior_mean!r}")
        if nominal_robot is not None and nominal_robot.dof != robot.dof:
            raise ValueError(f"nominal_robot has {nominal_robot.dof} DoF, robot has {robot.dof}")
        if config is not None and not isinstance(config, TrainingConfig):
            raise TypeError(f"config must be a TrainingConfig, got {type(config).__name__}")
        self.prior_mean = prior_mean
        self.nominal_robot = (nominal_robot or robot) if prior_mean else None
        #: The training knobs (:class:`TrainingConfig`).
        self.config: TrainingConfig = (config or TrainingConfig()).replace(**knobs)
        self.device = torch.device(device)
        self.progress = bool(progress)
        self.gps_: list[JointGP] | None = None
        self.loss_history: list[list[float]] = []
        self.jitter_: list[float] = []
        self.timings_: dict[str, list[float]] = {"hyperparameters": [], "posterior": []}
        self.subset_: np.ndarray | None = None

    @classmethod
    def default_config(cls) -> TrainingConfig:
        """The default training knobs (no robot needed: the experiments' cache keys use it)."""
        return TrainingConfig()

    # -- subclass hooks -------------------------------------------------------------------------
    def _prior(self, arrays: Sequence[np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def _joint_inputs(self, x: np.ndarray, arrays: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The GP input of every joint, (N, d_i) each (the kernel class decides, e.g. SP's regressor rows)."""
        if issubclass(self._kernel_cls, FastPaths):
            return self._kernel_cls.joint_inputs(self.robot, x, arrays)
        return [x] * self.n

    def _make_kernel(self, i: int, x_sub: torch.Tensor, y_sub: torch.Tensor) -> gpytorch.kernels.Kernel:
        if self._template is not None:
            return copy.deepcopy(self._template).to(x_sub.device)
        return self._kernel_cls.for_joint(self.robot, x_sub, y_sub, chunk=self.config.chunk)

    # -- helpers --------------------------------------------------------------------------------
    def _t(self, a) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64, device=self.device)

    def _check_fitted(self) -> None:
        if self.gps_ is None:
            raise RuntimeError(f"this {type(self).__name__} is not fitted yet: call fit(dataset) first")

    def _validate(self, arrays: dict) -> tuple[list[np.ndarray], bool]:
        return as_batches(self.n, **arrays)

    def _dataset_arrays(self, dataset) -> tuple[list[np.ndarray], np.ndarray]:
        names = self._inputs + (self._target,)
        missing = [k for k in names if not hasattr(dataset, k)]
        if missing:
            raise TypeError(f"dataset must have attributes {names} (an i2f_tutorial.data.Dataset); missing {missing}")
        recorded = getattr(dataset, "robot_id", "")
        if recorded and recorded != getattr(self.robot, "fingerprint", recorded):
            raise ValueError(f"the dataset was recorded on another robot (robot {getattr(dataset, 'robot_name', '?')!r}, "
                             f"fingerprint {recorded}) than this model's {self.robot.name!r} (fingerprint "
                             f"{self.robot.fingerprint}): same DoF but other joints or parameters. Pass the robot that "
                             "made the data (a nominal model goes to nominal_robot=), or clear dataset.robot_id for "
                             "data whose origin you vouch for")
        arrays, _ = self._validate({f"dataset.{k}": getattr(dataset, k) for k in names})
        if arrays[0].shape[0] < self.config.min_samples:
            raise ValueError(f"dataset has {arrays[0].shape[0]} samples; at least min_samples = "
                             f"{self.config.min_samples} are needed")
        return arrays[:-1], arrays[-1]

    # -- training -------------------------------------------------------------------------------
    def training_inputs(self, dataset) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Each joint's GP inputs and all targets of ``dataset``, as :meth:`fit` uses them.

        Returns:
            ``(xs, y)``: ``xs[i]`` the (N, d_i) inputs of joint i, ``y`` the (N, n) targets minus the
            prior mean (float64 tensors on the model's device).
        """
        inputs, target = self._dataset_arrays(dataset)
        x = np.concatenate(inputs, axis=1)
        y = target - self._prior(inputs) if self.prior_mean else target
        return [self._t(xi) for xi in self._joint_inputs(x, inputs)], self._t(y)

    def fit_joint(self, i: int, x: torch.Tensor, y: torch.Tensor, *, subset: np.ndarray | None = None,
                  keep_cholesky: bool | None = None) -> tuple[JointGP, list[float], tuple[float, float]]:
        """Fit joint ``i``'s GP: hyperparameters on ``x[subset]``, then the posterior on all rows (eq. 4).

        Args:
            i: joint index (0-based). x: (N, d_i) inputs. y: (N,) targets (prior mean removed).
            subset: row indices of the hyperparameter subset (default: :func:`~i2f_tutorial.gp.random_subset`
                of ``config.n_subset`` rows with ``config.seed``).
            keep_cholesky: keep the posterior's Cholesky factor (default: the config's rule).
        Returns:
            ``(gp, loss_history, (hyperparameter seconds, posterior seconds))``.
        """
        cfg = self.config
        N = x.shape[0]
        subset = random_subset(N, cfg.n_subset, cfg.seed) if subset is None else subset
        keep = cfg.keep_cholesky if keep_cholesky is None else keep_cholesky
        keep = N <= 4000 if keep is None else bool(keep)
        desc = f"{type(self).__name__}[{self.kernel_name}] joint {i + 1}/{self.n}"
        y_mean, y_scale = 0.0, 1.0
        if cfg.standardize:
            y_mean = float(y.mean())
            y_scale = float(y.std()) if N > 1 else 1.0
            y_scale = y_scale if y_scale > 0 and math.isfinite(y_scale) else 1.0
            y = (y - y_mean) / y_scale
        xs, ys = x[subset], y[subset]
        std = float(ys.std()) if ys.numel() > 1 else 1.0
        std = std if std > 0 else 1.0
        gp = JointGP(self._make_kernel(i, xs, ys), noise_floor=cfg.noise_floor / y_scale,
                     noise_std=cfg.noise_init * std).to(self.device)
        gp.y_mean, gp.y_scale = y_mean, y_scale
        t0 = time.perf_counter()
        hist = gp.fit_hyperparameters(xs, ys, iterations=cfg.iterations, lr=cfg.lr,
                                      lbfgs_iterations=cfg.lbfgs_iterations, progress=self.progress, desc=desc)
        t1 = time.perf_counter()
        gp.fit_posterior(x, y, keep_cholesky=keep, desc=desc)
        return gp, hist, (t1 - t0, time.perf_counter() - t1)

    def fit(self: _M, dataset) -> _M:
        """Fit one exact GP per joint on ``dataset`` (eq. 4).

        For each joint (:meth:`fit_joint`): hyperparameters by maximizing the exact marginal
        likelihood on a random subset of ``n_subset`` samples (the same subset for every joint,
        fixed by ``seed``) with ``iterations`` Adam steps at rate ``lr`` and ``lbfgs_iterations``
        L-BFGS iterations; then ``alpha = (K + sigma^2 I)^-1 (y - m(X))`` on all N samples by one
        Cholesky. A failed Cholesky is retried with escalating jitter (a ``RuntimeWarning``;
        amounts in ``jitter_``).

        Args:
            dataset: an :class:`~i2f_tutorial.data.Dataset` (fields of shape (N, n)).

        Returns:
            self, with ``gps_``, ``loss_history`` (per joint, per step), ``jitter_``, ``timings_`` (s)
            and ``subset_`` (indices of the hyperparameter subset).
        """
        xs, y = self.training_inputs(dataset)
        self.subset_ = random_subset(y.shape[0], self.config.n_subset, self.config.seed)
        gps, hist, tim = [], [], {"hyperparameters": [], "posterior": []}
        torch.manual_seed(self.config.seed)
        for i, xi in enumerate(xs):
            gp, h, (th, tp) = self.fit_joint(i, xi, y[:, i], subset=self.subset_)
            gps.append(gp)
            hist.append(h)
            tim["hyperparameters"].append(th)
            tim["posterior"].append(tp)
        self.gps_, self.loss_history, self.timings_ = gps, hist, tim
        self.jitter_ = [gp.jitter for gp in gps]
        return self

    # -- prediction -----------------------------------------------------------------------------
    def _predict(self, arrays: dict, return_var: bool, include_noise: bool):
        self._check_fitted()
        inputs, was_1d = self._validate(arrays)
        x = np.concatenate(inputs, axis=1)
        mean = np.empty((x.shape[0], self.n))
        var = np.empty((x.shape[0], self.n)) if return_var else None
        for i, (gp, xi) in enumerate(zip(self.gps_, self._joint_inputs(x, inputs))):
            xi = self._t(xi)
            mean[:, i] = gp.mean(xi).cpu().numpy()
            check_finite_output(f"{type(self).__name__}.predict (joint {i + 1})", mean[:, i],
                                "the inputs are far outside the training data (overflow); check their units and size")
            if return_var:
                var[:, i] = gp.variance(xi, chunk=self.config.chunk, include_noise=include_noise).cpu().numpy()
        if self.prior_mean:
            mean += self._prior(inputs)
        if return_var:
            return unbatch(mean, was_1d), unbatch(var, was_1d)
        return unbatch(mean, was_1d)

    @property
    def noise_std_(self) -> np.ndarray:
        """(n,) learned noise standard deviation per joint."""
        self._check_fitted()
        return np.array([gp.noise_std for gp in self.gps_])

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path) -> None:
        """Save hyperparameters, alpha, training inputs, kernel and config with ``torch.save``.

        A kernel instance (not a registered name) is stored pickled. Predictions of :meth:`load`
        are bit-identical.
        """
        self._check_fitted()
        nominal = self.nominal_robot
        state = {
            "format": _FORMAT, "class": type(self).__name__, "config": self.config.as_dict(),
            "kernel": self.kernel_name if self._template is None else None,
            "kernel_pickle": None if self._template is None else pickle.dumps(self._template),
            "prior_mean": self.prior_mean,
            "robot": {"name": self.robot.name, "dof": self.n, "joint_types": list(self.robot.joint_types),
                      "joint_names": list(self.robot.joint_names), "fingerprint": self.robot.fingerprint},
            "nominal": None if nominal is None else _robot_signature(nominal),
            "joints": [{"state": {k: v.cpu() for k, v in gp.state_dict().items()}, "x_train": gp.x_train.cpu(),
                        "alpha": gp.alpha.cpu(), "jitter": gp.jitter, "y_mean": gp.y_mean, "y_scale": gp.y_scale}
                       for gp in self.gps_],
            "loss_history": self.loss_history, "timings": self.timings_,
            "subset": torch.as_tensor(self.subset_),
        }
        torch.save(state, path)

    @classmethod
    def load(cls, path, robot, nominal_robot=None, *, kernel: gpytorch.kernels.Kernel | None = None,
             device: str = "cpu") -> "PerJointGP":
        """Load a model saved by :meth:`save` for ``robot`` (its DoF and joint types must match).

        Args:
            path: file written by :meth:`save`.
            robot: the robot the model was trained for.
            nominal_robot: the prior-mean robot if it was not ``robot`` (its inertial parameters
                and friction must equal the saved ones).
            kernel: for a model trained with a kernel instance: the same kernel (structure) to load
                the hyperparameters into; default: the pickled copy saved with the model.
            device: torch device for the loaded tensors.

        Returns:
            The fitted model. Cholesky factors are not saved: a variance request refactorizes.
        """
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as err:  # truncated, not a torch file, or pickled objects beyond plain tensors
            raise ValueError(f"{path} is not a valid i2f_tutorial model file (written by {cls.__name__}.save): {err}") from err
        if not isinstance(state, dict) or state.get("class") != cls.__name__ or state.get("format") != _FORMAT:
            state = state if isinstance(state, dict) else {}
            raise ValueError(f"{path} holds a {state.get('class')!r} (format {state.get('format')}), not a "
                             f"{cls.__name__} of format {_FORMAT}")
        saved = state["robot"]
        if robot.dof != saved["dof"] or list(robot.joint_types) != saved["joint_types"]:
            raise ValueError(f"robot has {robot.dof} DoF {robot.joint_types}; the model was saved for "
                             f"{saved['name']!r} with {saved['dof']} DoF {tuple(saved['joint_types'])}")
        if robot.fingerprint != saved["fingerprint"]:
            raise ValueError(f"{path} holds a model of robot {saved['name']!r} (joints {saved['joint_names']}, fingerprint "
                             f"{saved['fingerprint']}); the robot given is {robot.name!r} (joints {robot.joint_names}, "
                             f"fingerprint {robot.fingerprint}): same DoF but other joints or parameters")
        if state["kernel"] is not None:
            spec = state["kernel"]
        else:
            spec = kernel if kernel is not None else pickle.loads(state["kernel_pickle"])
        model = cls(robot, spec, prior_mean=state["prior_mean"], nominal_robot=nominal_robot,
                    config=TrainingConfig(**state["config"]), device=device, progress=False)
        if state["nominal"] is not None:
            now = _robot_signature(model.nominal_robot)
            if any(not torch.equal(now[k], state["nominal"][k]) for k in now):
                raise ValueError("the nominal robot's inertial parameters or friction differ from the saved ones: "
                                 "pass the nominal_robot the model was trained with")
        gps = []
        for i, js in enumerate(state["joints"]):
            x_train = js["x_train"].to(model.device)
            gp = JointGP(model._make_kernel(i, x_train[:2], x_train[:2, 0]),
                         noise_floor=model.config.noise_floor / js["y_scale"], noise_std=1.0).to(model.device)
            gp.load_state_dict(js["state"])
            gp.x_train, gp.alpha, gp.jitter = x_train, js["alpha"].to(model.device), js["jitter"]
            gp.y_mean, gp.y_scale = js["y_mean"], js["y_scale"]
            gps.append(gp)
        model.gps_, model.loss_history, model.timings_ = gps, state["loss_history"], state["timings"]
        model.jitter_ = [gp.jitter for gp in gps]
        model.subset_ = state["subset"].numpy()
        return model
