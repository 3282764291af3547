"""The base of the models: one :class:`~i2f_tutorial.gp.JointGP` per joint (private module).

:class:`PerJointGP` is the base of :class:`~i2f_tutorial.models.InverseDynamicsGP` and
:class:`~i2f_tutorial.models.ForwardDynamicsGP`: it validates inputs, picks each joint's kernel (a registered name or a user's
GPyTorch kernel), runs the training loop (:meth:`PerJointGP.fit_joint` per joint), predicts,
saves and loads.
"""
from __future__ import annotations

import copy
import math
import time
import warnings
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, ClassVar, Sequence, TypeVar

import gpytorch
import numpy as np
import numpy.typing as npt
import torch

from .._checks import as_batches, check_dataset_robot, check_finite_output, unbatch
from ._persist import FORMAT, file_state, model_from_state
from ._config import DTYPES, NOISE_FLOOR_WARN, TrainingConfig, dtype_name
from ._guard import GUARD_FOLDS, cached_hyperparameters, heldout_errors, hyper_key, keep_hyperparameters
from ..gp import JointGP, posterior_class, random_subset
from ..kernels import FastPaths, check_kernel_instance, kernel_class
from ..protocols import PersistentModel
from ..protocols import keep_fit_sample

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

_M = TypeVar("_M", bound="PerJointGP")

def torch_dtype(dtype: str | torch.dtype) -> torch.dtype:
    """The torch dtype of a name of :data:`DTYPES` (or of ``torch.float64`` / ``torch.float32`` themselves).

    Raises:
        ValueError: any other value (the message lists the valid names).
    """
    return getattr(torch, dtype_name(dtype))


def torch_device(device: str | torch.device) -> torch.device:
    """The torch device of ``device`` (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...), checked before any work.

    Raises:
        ValueError: not a torch device name, or ``"cuda"`` where torch sees no CUDA GPU (the message
            lists the valid names).
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as err:
        raise ValueError(f"unknown device {device!r}; valid devices: 'cpu', 'cuda' or 'cuda:<index>' "
                         f"(any torch device type): {err}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for, but this torch ({torch.__version__}) sees no CUDA GPU; "
                         "valid devices here: 'cpu'")
    return dev


def _lengthscale(kernel: Any) -> torch.Tensor | None:
    """A copy of an SE kernel's (1, d) lengthscales (None for other kernels)."""
    base = getattr(kernel, "base_kernel", None)
    ls = getattr(base, "lengthscale", None) if base is not None and getattr(base, "has_lengthscale", False) else None
    return None if ls is None else ls.detach().clone()


class PerJointGP(PersistentModel):
    """Base of the models: one :class:`~i2f_tutorial.gp.JointGP` per joint; validation, training, save/load.

    Subclasses set ``dynamics`` (``"inverse"`` or ``"forward"``), their input and target names and
    prior means, and implement ``_prior`` (the prior mean). Saving and loading follow the protocol every
    saved model shares (:class:`~i2f_tutorial.protocols.PersistentModel`): ``save(path)``,
    ``cls.load(path, robot, ...)`` and :func:`~i2f_tutorial.protocols.load_model`.
    """

    #: Version of the fields a per-joint GP's file holds beside the header (see ``models/_persist.py``).
    file_format: ClassVar[int] = FORMAT
    _abstract_model: ClassVar[bool] = True  # the file names InverseDynamicsGP or ForwardDynamicsGP
    dynamics: ClassVar[str] = "inverse"
    _inputs: ClassVar[tuple[str, ...]] = ("q", "qd", "qdd")
    _target: ClassVar[str] = "tau"
    _priors: ClassVar[tuple[str, ...]] = ()

    def __init__(self, robot: "Robot", kernel: str | gpytorch.kernels.Kernel = "se", *, prior_mean: str | None = None,
                 nominal_robot: "Robot | None" = None, config: TrainingConfig | None = None, device: str = "cpu",
                 progress: bool = True, **knobs: Any) -> None:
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
        #: The torch device every tensor of the fitted model lives on.
        self.device = torch_device(device)
        #: The torch dtype of every tensor of the fitted model (the ``dtype`` knob: ``torch.float64`` unless
        #: ``dtype="float32"``).
        self.dtype = torch_dtype(self.config.dtype)
        self.progress = bool(progress)
        self.gps_: list[JointGP] | None = None
        self.loss_history: list[list[float]] = []
        self.jitter_: list[float] = []
        self.timings_: dict[str, list[float]] = {"hyperparameters": [], "posterior": []}
        self.subset_: np.ndarray | None = None
        self.joint_kernels_: list[str] = []
        self.kernel_guard_: list[dict | None] = []

    @classmethod
    def default_config(cls) -> TrainingConfig:
        """The default training knobs (no robot needed: the experiments' cache keys use it)."""
        return TrainingConfig()

    def _check_method(self, n_samples: int) -> None:
        """Fail before any fit where the posterior method cannot serve ``n_samples`` rows (the posterior class says)."""
        kern = self._template if self._template is not None else self._kernel_cls
        posterior_class(self.method).check(kern, n_samples, name=self.kernel_name)

    @property
    def method(self) -> str:
        """How the posterior on all N samples is computed (:attr:`TrainingConfig.method <i2f_tutorial.models.TrainingConfig>`)."""
        return self.config.method

    # -- subclass hooks -------------------------------------------------------------------------
    def _prior(self, arrays: Sequence[np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def _joint_inputs(self, x: np.ndarray, arrays: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The GP input of every joint, (N, d_i) each (the kernel class decides, e.g. SP's regressor rows)."""
        if issubclass(self._kernel_cls, FastPaths):
            return self._kernel_cls.joint_inputs(self.robot, x, arrays)
        return [x] * self.n

    def _make_kernel(self, i: int, x_sub: torch.Tensor, y_sub: torch.Tensor, name: str | None = None
                     ) -> gpytorch.kernels.Kernel:
        """Joint ``i``'s kernel: the model's (a copy of its template, or its class's ``for_joint``), or the registered
        kernel ``name`` (the kernel guard's SE)."""
        if name is not None:
            return kernel_class(name).for_joint(self.robot, x_sub, y_sub, chunk=self.config.chunk)
        if self._template is not None:
            return copy.deepcopy(self._template).to(device=x_sub.device, dtype=x_sub.dtype)
        return self._kernel_cls.for_joint(self.robot, x_sub, y_sub, chunk=self.config.chunk)

    # -- helpers --------------------------------------------------------------------------------
    def _t(self, a) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=self.dtype, device=self.device)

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
        check_dataset_robot(self.robot, dataset, type(self).__name__)
        arrays, _ = self._validate({f"dataset.{k}": getattr(dataset, k) for k in names})
        std = arrays[-1].std(axis=0)  # the raw target's scale (before any prior mean), per joint
        for i in np.flatnonzero((self.config.noise_floor > NOISE_FLOOR_WARN * std) & (std > 0)):
            warnings.warn(f"{type(self).__name__}: noise_floor = {self.config.noise_floor:g} (in the target's units) is "
                          f"{self.config.noise_floor / std[i]:.3g} times joint {i + 1}'s target std {std[i]:.3g} (warned "
                          f"above {NOISE_FLOOR_WARN:g}): the learned noise cannot go below it and swamps the signal; lower "
                          f"noise_floor (e.g. to {2e-4 * std[i]:.3g}) or use other units", RuntimeWarning, stacklevel=3)
        if arrays[0].shape[0] < self.config.min_samples:
            raise ValueError(f"dataset has {arrays[0].shape[0]} samples; at least min_samples = "
                             f"{self.config.min_samples} are needed")
        return arrays[:-1], arrays[-1]

    # -- training -------------------------------------------------------------------------------
    def training_inputs(self, dataset: "Dataset") -> tuple[list[torch.Tensor], torch.Tensor]:
        """Each joint's GP inputs and all targets of ``dataset``, as :meth:`fit` uses them.

        Returns:
            ``(xs, y)``: ``xs[i]`` the (N, d_i) inputs of joint i, ``y`` the (N, n) targets minus the
            prior mean (tensors of the model's ``dtype`` on its ``device``).
        """
        inputs, target = self._dataset_arrays(dataset)
        x = np.concatenate(inputs, axis=1)
        y = target - self._prior(inputs) if self.prior_mean else target
        return [self._t(xi) for xi in self._joint_inputs(x, inputs)], self._t(y)

    def fit_joint(self, i: int, x: torch.Tensor, y: torch.Tensor, *, subset: np.ndarray | None = None,
                  keep_cholesky: bool | None = None, noise_floor: float | None = None, kernel: str | None = None
                  ) -> tuple[JointGP, list[float], tuple[float, float]]:
        """Fit joint ``i``'s GP: hyperparameters on ``x[subset]``, then the posterior on all rows (eq. 4).

        Args:
            i: joint index (0-based). x: (N, d_i) inputs. y: (N,) targets (prior mean removed).
            subset: row indices of the hyperparameter subset (default: :func:`~i2f_tutorial.gp.random_subset`
                of ``config.n_subset`` rows with ``config.seed``).
            keep_cholesky: keep the posterior's N x N factor (default: the ``keep_cholesky`` knob's rule,
                :meth:`TrainingConfig.keeps_cholesky <i2f_tutorial.models.TrainingConfig.keeps_cholesky>`).
            noise_floor: the smallest noise std in target units (default: the ``noise_floor`` knob).
            kernel: a registered kernel name for this joint instead of the model's (the kernel guard's ``"se"``).
        Returns:
            ``(gp, loss_history, (hyperparameter seconds, posterior seconds))``.
        """
        cfg = self.config
        N = x.shape[0]
        subset = random_subset(N, cfg.n_subset, cfg.seed) if subset is None else subset
        keep = cfg.keeps_cholesky(N) if keep_cholesky is None else bool(keep_cholesky)
        posterior = posterior_class(self.method)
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
        floor = cfg.noise_floor if noise_floor is None else max(float(noise_floor), cfg.noise_floor)
        gp = JointGP(self._make_kernel(i, xs, ys, kernel), noise_floor=floor / y_scale,
                     noise_std=cfg.noise_init * std).to(device=self.device, dtype=self.dtype)
        gp.y_mean, gp.y_scale = y_mean, y_scale
        posterior.check_kernel(gp.kernel)  # before the hyperparameters: fail fast
        ls0 = _lengthscale(gp.kernel)
        t0 = time.perf_counter()
        name = kernel if kernel is not None else (self.kernel_name if self._template is None else None)
        key = hyper_key(type(self).__name__, self.config, xs, ys, floor / y_scale) if name == "se" else None
        hist = cached_hyperparameters(key, gp)  # the same SE fit, already made in this process
        if hist is None:
            hist = gp.fit_hyperparameters(xs, ys, iterations=cfg.iterations, lr=cfg.lr,
                                          lbfgs_iterations=cfg.lbfgs_iterations, tolerance=cfg.tolerance,
                                          patience=cfg.patience, progress=self.progress, desc=desc)
            gp, hist = self._lengthscale_guard(i, gp, xs, ys, hist, desc, ls0, kernel)
            keep_hyperparameters(key, gp, hist)
        t1 = time.perf_counter()
        gp.fit_method(posterior, x, y, cfg, keep_factor=keep, desc=desc, progress=self.progress)
        return gp, hist, (t1 - t0, time.perf_counter() - t1)

    def _lengthscale_guard(self, i: int, gp: JointGP, xs: torch.Tensor, ys: torch.Tensor, hist: list[float],
                           desc: str, ls0: torch.Tensor | None = None, kernel: str | None = None
                           ) -> tuple[JointGP, list[float]]:
        """The ``min_lengthscale`` guard (:class:`TrainingConfig`): refit an SE kernel whose lengthscales fell short.

        Applies to a registered :class:`~i2f_tutorial.kernels.SEKernel` on all input columns. The floor is
        ``min_lengthscale`` times each column's std over the subset ``xs``. It fires where the likelihood
        pulled a lengthscale below it: below the floor and below its initial value ``ls0`` (a column whose std is
        far above the initial lengthscale, as SE_FD's torques after a short fit, has not been pulled). Where none was, ``gp`` is returned untouched (the simulated robots: bit-identical fits). Otherwise the
        hyperparameters are fitted again from a fresh kernel whose lengthscales start at ``max(1, 2 floor)``
        and are held above the floor (``floor + exp(raw)``), then copied into a kernel of the usual
        parametrization (the saved files keep their layout). ``gp.lengthscale_guard`` records whether it fired.
        ``kernel``: the joint's registered kernel name where it is not the model's (:meth:`fit_joint`).
        """
        from ..kernels import SEKernel

        cfg = self.config
        gp.lengthscale_guard = False
        k = gp.kernel
        if (cfg.min_lengthscale <= 0 or (self._template is not None and kernel is None) or type(k) is not SEKernel
                or k.base_kernel.lengthscale.shape[-1] != xs.shape[-1] or xs.shape[0] < 2):
            return gp, hist
        floor = cfg.min_lengthscale * xs.std(0, keepdim=True).clamp_min(torch.finfo(xs.dtype).tiny)
        ls = k.base_kernel.lengthscale.detach()
        pulled = (ls < floor) & (ls < ls0) if ls0 is not None else ls < floor
        if not bool(pulled.any()):
            return gp, hist
        bounded = self._make_kernel(i, xs, ys, kernel)
        bounded.base_kernel.register_constraint("raw_lengthscale", gpytorch.constraints.GreaterThan(
            floor, transform=torch.exp, inv_transform=torch.log, initial_value=None))
        bounded.base_kernel.lengthscale = torch.maximum(torch.ones_like(floor), 2.0 * floor)
        cfg_std = float(ys.std()) if ys.numel() > 1 else 1.0
        guarded = JointGP(bounded, noise_floor=gp.noise_floor, noise_std=cfg.noise_init * (cfg_std if cfg_std > 0 else 1.0)
                          ).to(device=self.device, dtype=self.dtype)
        guarded.y_mean, guarded.y_scale = gp.y_mean, gp.y_scale
        hist = hist + guarded.fit_hyperparameters(xs, ys, iterations=cfg.iterations, lr=cfg.lr,
                                                  lbfgs_iterations=cfg.lbfgs_iterations, tolerance=cfg.tolerance,
                                                  patience=cfg.patience, progress=self.progress, desc=desc + " (guard)")
        plain = self._make_kernel(i, xs, ys, kernel)
        with torch.no_grad():
            plain.outputscale = bounded.outputscale.detach().clone()
            plain.base_kernel.lengthscale = torch.maximum(bounded.base_kernel.lengthscale.detach(), floor)
        guarded.kernel = plain
        guarded.lengthscale_guard = True
        return guarded, hist

    def _guards(self, dataset: "Dataset") -> bool:
        """Whether :meth:`fit` holds each joint out (the ``kernel_guard`` knob): a guarded registered kernel
        (``guarded_kernels``) fitted on a data set without noise-free torques (a log: ``tau_true`` None)."""
        return (self.config.kernel_guard and self._template is None and self.config.method == "exact"
                and self.kernel_name in getattr(self, "guarded_kernels", ())
                and getattr(dataset, "tau_true", 0) is None)

    def _kernel_guard(self, i: int, x: torch.Tensor, y: torch.Tensor, gp: JointGP, hist: list[float],
                      times: tuple[float, float], floor: float | None) -> tuple:
        """The ``kernel_guard`` knob on joint ``i`` (:class:`TrainingConfig`): hold the fitted ``gp`` out in time
        blocks of the hyperparameter subset (:func:`heldout_errors`); where it loses to the blocks' training
        mean, fit ``guard_kernel`` (SE, eq. 5) on the same rows and keep whichever predicts the blocks better.

        Returns:
            ``(gp, loss_history, times, kernel name, check)`` of the joint as kept; ``check`` as in
            ``kernel_guard_``.
        """
        rows = np.sort(self.subset_)

        def held(g: JointGP) -> tuple[float, float]:
            return heldout_errors(g, x[rows], (y[rows] - g.y_mean) / g.y_scale)

        own, mean = held(gp)
        check = {"heldout": {self.kernel_name: own, "mean": mean}, "kernel": self.kernel_name}
        if not own > mean:  # NaN (too few rows) keeps the fit
            return gp, hist, times, self.kernel_name, check
        alt, h, t = self.fit_joint(i, x, y, subset=self.subset_, noise_floor=floor, kernel=self.guard_kernel)
        other, _ = held(alt)
        check["heldout"][self.guard_kernel] = other
        check["kernel"] = self.guard_kernel if other < own else self.kernel_name
        both = (times[0] + t[0], times[1] + t[1])
        return (alt if other < own else gp), hist + h, both, check["kernel"], check

    def target_noise_floors(self, dataset: "Dataset") -> np.ndarray | None:
        """``(n,)`` the noise floors :meth:`fit` gives each joint's GP beyond the ``noise_floor`` knob, or None.

        A forward model (target ``q̈``) fitted on a log whose ``q̈`` the library estimated
        (:meth:`Dataset.from_arrays <i2f_tutorial.data.Dataset.from_arrays>`: ``meta["qdd_noise_std"]``, the estimate's
        in-band noise std, :func:`~i2f_tutorial.logs.acceleration_snr`) with the ``qdd_noise_floor`` knob on (the
        default): that noise std, per joint. The estimate's error is correlated in time (it is filtered), so the
        marginal likelihood of one trajectory reads it as signal and drives the noise to the floor; the GP then
        interpolates the filter's error along the path and its weights grow without bound off it (the real UR10:
        learned noise 0.1-0.3 % of q̈'s std against an estimate whose own noise is 10-34 %). Simulated data sets and
        logs with a measured q̈ carry no such entry: their fits are unchanged.
        """
        if self.dynamics != "forward" or not self.config.qdd_noise_floor:
            return None
        meta = getattr(dataset, "meta", None)
        noise = meta.get("qdd_noise_std") if isinstance(meta, dict) else None
        if noise is None:
            return None
        noise = np.asarray(noise, dtype=np.float64).reshape(-1)
        if noise.shape != (self.n,) or not np.all(np.isfinite(noise)):
            return None
        return noise

    def fit(self: _M, dataset: "Dataset") -> _M:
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
        self._check_method(y.shape[0])
        self.subset_ = random_subset(y.shape[0], self.config.n_subset, self.config.seed)
        gps, hist, tim = [], [], {"hyperparameters": [], "posterior": []}
        torch.manual_seed(self.config.seed)
        floors = self.target_noise_floors(dataset)
        guarded = self._guards(dataset)
        names, checks = [], []
        for i, xi in enumerate(xs):
            floor = None if floors is None else floors[i]
            gp, h, (th, tp) = self.fit_joint(i, xi, y[:, i], subset=self.subset_, noise_floor=floor)
            name, check = self.kernel_name, None
            if guarded:
                gp, h, (th, tp), name, check = self._kernel_guard(i, xi, y[:, i], gp, h, (th, tp), floor)
            gps.append(gp)
            hist.append(h)
            names.append(name)
            checks.append(check)
            tim["hyperparameters"].append(th)
            tim["posterior"].append(tp)
        self.gps_, self.loss_history, self.timings_ = gps, hist, tim
        self.joint_kernels_, self.kernel_guard_ = names, checks
        self.jitter_ = [gp.jitter for gp in gps]
        served = [i + 1 for i, c in enumerate(checks) if c is not None and c["kernel"] != self.kernel_name]
        if served:
            warnings.warn(f"{type(self).__name__}[{self.kernel_name}]: held out in time blocks, the posterior predicts "
                          f"joint(s) {', '.join(map(str, served))} worse than their training mean ("
                          + "; ".join(f"joint {i}: nMSE {checks[i - 1]['heldout'][self.kernel_name]:.3g} against "
                                      f"{checks[i - 1]['heldout']['mean']:.3g}" for i in served)
                          + f"): those joints are fitted with {self.guard_kernel!r} (eq. 5), which predicts them "
                          "better held out; see kernel_guard_, kernel_guard=False for the plain fit", RuntimeWarning,
                          stacklevel=2)
        if getattr(self, "dynamics", "") == "inverse":
            keep_fit_sample(self, dataset)  # the rows forward_model checks Inverse2Forward on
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

    def conditioned_on(self: _M, *arrays: npt.ArrayLike) -> _M:
        """A copy with the same hyperparameters whose exact posterior (eq. 4) is conditioned on these rows only.

        The copy shares the kernel hyperparameters, the noise and the target standardization of this model and
        solves ``α = (K + σ² I)⁻¹ y`` on the rows given (one Cholesky of their size per joint), so it predicts what
        this model would have predicted had it been fitted on those rows with the hyperparameters it learned.
        :func:`~i2f_tutorial.inverse2forward.validated_identifiability` uses it for its held-out check (fit on all
        folds but one, test on that one), without refitting any hyperparameter.

        Args:
            arrays: the model's inputs then its target, ``(m, n)`` each: ``q, qd, qdd, tau`` for an inverse model,
                ``q, qd, tau, qdd`` for a forward one.
        Returns:
            A fitted model of the same class (``fit_sample_`` None: it was fitted on no data set).
        Raises:
            RuntimeError: the model is not fitted. TypeError: another number of arrays. ValueError: arrays of
                another DoF or with NaN or inf, or fewer than 2 rows.
        """
        self._check_fitted()
        names = self._inputs + (self._target,)
        if len(arrays) != len(names):
            raise TypeError(f"conditioned_on takes {len(names)} arrays {names}, got {len(arrays)}")
        batches, _ = self._validate(dict(zip(names, arrays)))
        inputs, target = batches[:-1], batches[-1]
        if len(target) < 2:
            raise ValueError(f"conditioned_on needs at least 2 rows, got {len(target)}")
        x = np.concatenate(inputs, axis=1)
        y = target - self._prior(inputs) if self.prior_mean else target
        gps = []
        for i, (gp, xi) in enumerate(zip(self.gps_, self._joint_inputs(x, inputs))):
            kept, gp.posterior = gp.posterior, None  # the copy must not duplicate the N-row posterior
            try:
                new = copy.deepcopy(gp)
            finally:
                gp.posterior = kept
            yi = self._t((y[:, i] - new.y_mean) / new.y_scale)
            new.fit_method("exact", self._t(xi), yi, self.config, keep_factor=False,
                           desc=f"{type(self).__name__}[{self.kernel_name}] joint {i + 1}/{self.n} (conditioned)")
            gps.append(new)
        out = copy.copy(self)
        out.gps_, out.fit_sample_ = gps, None
        return out

    def keep_cholesky(self, keep: bool = True) -> "PerJointGP":
        """Factorize (``keep=True``) or drop (``False``) each joint's posterior factor now: the
        :attr:`TrainingConfig.keep_cholesky <i2f_tutorial.models.TrainingConfig>` knob's choice made after the fit.

        Posterior variances and covariances (``predict(..., return_var=True)``,
        :meth:`InverseDynamicsGP.query_covariance <i2f_tutorial.models.InverseDynamicsGP.query_covariance>`)
        need the N x N factor of ``K + sigma^2 I``. A model fitted with ``keep_cholesky=False`` (the
        experiments' setting) or loaded from a file refactorizes it on every call (O(N^3), about 5 s
        per joint at N = 10,000 on 2 cores); after ``keep_cholesky()`` each call costs only its
        triangular solves. Memory: ``8 N^2`` bytes per joint (0.8 GB at N = 10,000). A kernel whose
        explicit features are fewer than N (GIP at up to 4 revolute joints at N = 10,000,
        :func:`~i2f_tutorial.gp.posteriors.weight_space.feature_root`) computes
        variances in weight space in float64: its much smaller factor is built instead.

        Returns:
            self.
        """
        self._check_fitted()
        for i, gp in enumerate(self.gps_):  # each posterior knows its factor (inducing points: none to build)
            gp.keep_factor(keep, desc=f"{type(self).__name__}[{self.kernel_name}] joint {i + 1}/{self.n}")
        return self

    @property
    def noise_std_(self) -> np.ndarray:
        """(n,) learned noise standard deviation per joint."""
        self._check_fitted()
        return np.array([gp.noise_std for gp in self.gps_])

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path: str | Path | IO[bytes]) -> None:
        """Save hyperparameters, alpha, training inputs, kernel, config and the robot's identity (``torch.save``).

        The file begins with the header every model file shares (:func:`~i2f_tutorial.protocols.model_file_header`),
        so :func:`~i2f_tutorial.protocols.load_model` reads it back without being told the class.

        A kernel instance (not a registered name) is stored pickled. The file records the model's
        ``dtype`` (tensors are stored in it, on the CPU); predictions of :meth:`load` are bit-identical.
        """
        self._check_fitted()
        super().save(path)

    def _file_state(self) -> dict:
        self._check_fitted()
        return file_state(self)

    @classmethod
    def _from_file(cls: type[_M], state: dict, path: Any, robot: "Robot", nominal_robot: "Robot | None" = None, *,
                   kernel: gpytorch.kernels.Kernel | None = None, device: str = "cpu", dtype: str | None = None) -> _M:
        return model_from_state(cls, state, path, robot, nominal_robot, kernel=kernel, device=device, dtype=dtype)

    @classmethod
    def load(cls: type[_M], path: str | Path, robot: "Robot", nominal_robot: "Robot | None" = None, *,
             kernel: gpytorch.kernels.Kernel | None = None, device: str = "cpu", dtype: str | None = None) -> _M:
        """Load a model saved by :meth:`save` for ``robot`` (the same robot: name, joints and parameters).

        Args:
            path: file written by :meth:`save`.
            robot: the robot the model was trained for.
            nominal_robot: the prior-mean robot if it was not ``robot`` (its inertial parameters
                and friction must equal the saved ones).
            kernel: for a model trained with a kernel instance: the same kernel (structure) to load
                the hyperparameters into; default: the pickled copy saved with the model.
            device: torch device for the loaded tensors.
            dtype: ``"float64"`` or ``"float32"`` (:data:`DTYPES`) for the loaded tensors; default: the
                dtype the model was saved in (float64 for files that do not record one). Another dtype
                converts the saved tensors (predictions then differ from the saved model's at that
                precision).

        Returns:
            The fitted model. Cholesky factors are not saved: a variance request refactorizes.
        Raises:
            ValueError: not a model file of this class, saved for another robot, or an unknown
                ``device`` / ``dtype``.
        """
        return super().load(path, robot, nominal_robot=nominal_robot, kernel=kernel, device=device, dtype=dtype)
