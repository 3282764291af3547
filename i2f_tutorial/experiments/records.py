"""What a run is asked and what it returns: :class:`RunRequest` and :class:`ExperimentRun`.

:class:`RunRequest` holds the keywords of :meth:`Experiment.run <i2f_tutorial.experiments.Experiment.run>`
once (checked when it is built); :class:`ExperimentRun` is the outcome of a run.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..estimators import get_estimator
from .executors import Executor
from .jobs import ExperimentHooks
from .profiles import ExperimentConfig, Profile, as_list, check_device, check_seeds

if TYPE_CHECKING:
    from ..robots import Robot

__all__ = ["ExperimentRun", "RunRequest", "setting_str"]


@dataclass(frozen=True)
class RunRequest:
    """The keywords of a run, checked once (:meth:`Experiment.run <i2f_tutorial.experiments.Experiment.run>`).

    Attributes:
        settings: override the profile's settings (DoFs, seconds, ...). config: override the whole
            :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig`. estimators: override the
            configuration's estimators (registered names).
        out: result folder (default: ``<cache root>/<experiment>/<profile>-<key>``).
        device: ``"cpu"`` or ``"cuda"``. progress: False, True (a bar over the settings) or ``"all"``
            (plus the models' per-joint bars). force: recompute even what is cached. figures: write the PNGs.
        workers: processes computing settings side by side (a positive integer, ``"auto"``, or None: the
            profile's). scheduler: ``None``/``"processes"``, ``"local:K"`` or ``"dask://HOST:PORT"``
            (:func:`~i2f_tutorial.experiments.executors.parse_scheduler`); with ``workers``, parsed once
            into an :class:`~i2f_tutorial.experiments.executors.Executor` (:meth:`executor`).
        seeds: repeat the experiment over these seeds (override ``config.seeds``).
        knobs: training knobs of every model the experiment fits (``{"dtype": "float32"}``), written into
            the configuration's ``inverse`` and ``forward`` knobs (they key the cache).
    Raises:
        TypeError: ``settings``, ``estimators`` or ``seeds`` not a list, ``config`` not an
            ``ExperimentConfig``, ``knobs`` not a mapping of names.
        ValueError: a bad ``progress``, ``device``, ``scheduler`` or seed.
    """

    settings: Sequence[Any] | None = None
    config: ExperimentConfig | None = None
    estimators: Sequence[str] | None = None
    out: str | Path | None = None
    device: str = "cpu"
    progress: bool | str = True
    force: bool = False
    figures: bool = True
    workers: int | str | None = None
    seeds: Sequence[int] | None = None
    scheduler: str | None = None
    knobs: Mapping[str, Any] | None = None
    _where: tuple = field(init=False, repr=False, compare=False, default=("processes", None))

    def __post_init__(self) -> None:
        if self.progress not in (False, True, "all"):
            raise ValueError(f"progress must be False, True or 'all', got {self.progress!r}")
        check_device(self.device)
        object.__setattr__(self, "_where", Executor.check(self.workers, self.scheduler))  # parsed once
        if self.config is not None and not isinstance(self.config, ExperimentConfig):
            raise TypeError(f"config must be an ExperimentConfig, got {type(self.config).__name__}")
        settings = as_list("settings", self.settings)
        estimators = as_list("estimators", self.estimators, "['se_fd', 'gip']")
        object.__setattr__(self, "settings", None if settings is None else tuple(settings))
        object.__setattr__(self, "estimators", None if estimators is None else tuple(estimators))
        if self.seeds is not None:
            object.__setattr__(self, "seeds", check_seeds(self.seeds))
        if self.knobs is not None:
            if not isinstance(self.knobs, Mapping) or not all(isinstance(k, str) for k in self.knobs):
                raise TypeError(f"knobs must map training-knob names to values, got {self.knobs!r}")
            object.__setattr__(self, "knobs", dict(self.knobs))

    def replace(self, **changes: Any) -> "RunRequest":
        """A copy with some fields changed."""
        import dataclasses

        return dataclasses.replace(self, **changes)

    def executor(self, profile_workers: int | str = 1) -> Executor:
        """Where the settings are computed: ``workers`` (else ``profile_workers``), ``scheduler`` and
        ``device`` parsed once (:meth:`Executor.parse <i2f_tutorial.experiments.executors.Executor.parse>`)."""
        return Executor.parse(profile_workers if self.workers is None else self.workers, self.scheduler, self.device,
                              parsed=self._where)

    def resolve(self, experiment: ExperimentHooks, profile: Profile) -> ExperimentConfig:
        """The configuration of this run: :attr:`config` (default: ``profile``'s for the experiment) with
        :attr:`settings` (normalized), :attr:`estimators`, :attr:`seeds` and :attr:`knobs`.

        Raises:
            ValueError: a profile without the experiment, a setting the experiment rejects, or knobs for
                an experiment that fits no model.
        """
        cfg = self.config if self.config is not None else profile.experiment(experiment.name)
        changes: dict[str, Any] = {} if self.estimators is None else {"estimators": self.estimators}
        if self.seeds is not None:
            changes["seeds"] = self.seeds
        if self.knobs:
            if not experiment.fits_models:
                raise ValueError(f"the training knobs {sorted(self.knobs)} (--knob, --dtype) set the models' knobs; "
                                 f"{experiment.name} fits no model (it uses the models of its source experiments: "
                                 "run those with them)")
            changes.update(inverse={**cfg.inverse, **self.knobs}, forward={**cfg.forward, **self.knobs})
        try:
            changes["settings"] = tuple(experiment.normalize(s) for s in
                                        (cfg.settings if self.settings is None else self.settings))
        except (TypeError, ValueError) as err:
            raise ValueError(f"bad settings {self.settings if self.settings is not None else cfg.settings!r} for "
                             f"{experiment.name}: {err}") from err
        return cfg.replace(**changes)


def setting_str(setting: Any) -> str:
    """A setting as it keys ``results.json`` and ``errors.npz``: ``3``, ``2.5`` (floats with ``:g``)."""
    return f"{setting:g}" if isinstance(setting, float) else str(setting)


@dataclass
class ExperimentRun:
    """The outcome of one runner call.

    Attributes:
        experiment: the experiment's name, e.g. ``"dof_sweep"``.
        profile: the profile's name.
        folder: where everything was written (``results.json``, ``errors.npz``, ``figures/``,
            ``settings/``, ``models/``).
        results: the content of ``results.json`` (see the experiment module for its schema).
        errors: ``"<estimator>_<setting>" -> (T, n)`` acceleration-error modules (rad/s²).
        computed: settings computed by this call; loaded: settings read from their files.
        from_cache: True if ``results.json`` matched the configuration and nothing was recomputed.
        figures: name -> PNG path.
        config: the :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig` used.
        model_dirs: setting -> folder of its fitted models (the settings whose models are saved).
        definition: the :class:`~i2f_tutorial.experiments.base.Experiment` that ran.
        seed_runs: for a run over seeds (``config.seeds``): seed -> that seed's own
            :class:`ExperimentRun` (its errors, models, figures); ``results`` then holds every seed's
            numbers and the statistics over them (:mod:`~i2f_tutorial.experiments.seeds`) and
            ``errors`` is empty. Empty for a single run.
    """

    experiment: str
    profile: str
    folder: Path
    results: dict
    errors: dict
    computed: list
    loaded: list
    from_cache: bool
    figures: dict
    config: ExperimentConfig
    model_dirs: dict = field(default_factory=dict)
    definition: "ExperimentHooks | None" = field(default=None, repr=False)
    seed_runs: dict = field(default_factory=dict)

    def _setting(self, setting: Any) -> Any:
        """The canonical setting; a string as ``results.json`` keys it (``"3"``) is parsed first."""
        if self.definition is None:
            return setting
        if isinstance(setting, str):
            setting = self.definition.setting_type(setting)
        return self.definition.normalize(setting)

    def error(self, estimator: str, setting: Any) -> np.ndarray:
        """The ``(T, n)`` error modules of one estimator and setting (a value, or its string ``"3"``)."""
        key = f"{estimator}_{setting_str(self._setting(setting))}"
        if key not in self.errors:
            raise KeyError(f"no errors for {key!r}; available: {sorted(self.errors)}")
        return self.errors[key]

    def robot(self, setting: Any = None) -> "Robot":
        """The robot of a setting (e.g. ``run.robot(3)``: the PANDA with 3 active joints)."""
        return self.definition.robot(self.config, None if setting is None else self._setting(setting))

    def model_path(self, estimator: str, setting: Any) -> Path:
        """File of a fitted model saved by the run (see :meth:`load_model`).

        Raises:
            ValueError: an estimator this run did not fit. FileNotFoundError: no models saved for ``setting``.
        """
        if not get_estimator(estimator).saves_models:
            raise ValueError(f"estimator {estimator!r} does not save its models (saves=False: a parametric baseline): its fitted models "
                             "are not saved; refit it with estimators.get_estimator(name).make(robot).fit(train)")
        if estimator not in self.config.estimators:
            raise ValueError(f"this run has no estimator {estimator!r}; it ran {self.config.estimators}")
        s = self._setting(setting)
        if s not in self.model_dirs:
            raise FileNotFoundError(f"no saved models for setting {setting!r}; the run saves models for the settings "
                                    f"{tuple(self.model_dirs)}")
        return Path(self.model_dirs[s]) / f"{estimator}.pt"

    def load_model(self, estimator: str, setting: Any, robot: "Robot | None" = None) -> Any:
        """Load a fitted model of this run (the estimator's model class, see :mod:`i2f_tutorial.estimators`).

        Args:
            estimator: a name among ``config.estimators``, e.g. ``"gip"``.
            setting: a DoF (DoF sweep) or a seconds value (data efficiency) whose models were saved.
            robot: the robot (default: :meth:`robot` of that setting).
        Raises:
            ValueError: an estimator this run did not fit.
            FileNotFoundError: the run did not save models for this setting.
        """
        path = self.model_path(estimator, setting)
        if not path.is_file():
            raise FileNotFoundError(f"no saved {estimator} model for setting {setting!r} at {path}")
        robot = robot if robot is not None else self.robot(setting)
        return get_estimator(estimator).load(path, robot, device=self.results.get("config", {}).get("device", "cpu"))
