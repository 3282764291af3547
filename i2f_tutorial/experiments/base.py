"""The :class:`Experiment` base class and the registry of experiments.

An experiment sweeps one *setting* (the DoF, the seconds of training data, ...) and, for each
value, fits the configured estimators on a training set and scores them on a test set
(:meth:`Experiment.score_setting`, shared by every experiment). A subclass says only what is
its own: the setting's name and CLI flag, how a setting is checked and labelled, which robot and
data a setting uses, how the per-setting numbers are assembled into ``results.json``, and its
figures. The runner (:func:`~i2f_tutorial.experiments.runner.run_experiment`) does the rest:
caching, resumption, progress, saving. Add one with::

    class NoiseSweep(Experiment):  # accuracy against the torque noise, one setting per noise std
        name, setting_name, setting_flag = "noise_sweep", "noise", "--noise"

        def datasets(self, cfg, robot, setting=None, context=None):
            return cfg.replace(noise_std=setting).datasets(robot)

        def assemble(self, cfg, per):
            return {"median": {e: {str(s): per[s]["estimators"][e]["median"] for s in cfg.settings}
                               for e in cfg.estimators}, "timing": self.timing(cfg, per)}

    register_experiment(NoiseSweep(), configs={"paper": ExperimentConfig(...), "smoke": ...})

It then runs as ``experiments.run("noise_sweep")`` and ``python -m i2f_tutorial.experiments
noise-sweep --noise 0.01 0.02``.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Mapping

import numpy as np

from ..estimators import get_estimator
from . import scoring
from .cache import FORMAT, save_model
from .profiles import ExperimentConfig, PROFILES, Profile, check_distinct
from .options import ExperimentOptions
from .runner import ExperimentRun, RunRequest, run_experiment, setting_str

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..data import Dataset
    from ..robots import Robot

__all__ = ["Experiment", "EXPERIMENTS", "register_experiment", "get_experiment", "experiment_names"]


class Experiment:
    """One experiment of the paper (or yours): what distinguishes it; the runner does the rest.

    The class attributes, set by each subclass:

    * ``name``: registry key, e.g. ``"dof_sweep"`` (the CLI's subcommand is ``dof-sweep``);
    * ``setting_name``: what a setting is, e.g. ``"dof"``: the key of the setting in its record;
    * ``setting_flag``: the CLI flag of the settings besides ``--settings``, e.g. ``"--dof"``;
    * ``setting_type``: parses one setting from the command line (``int``, ``float``);
    * ``help``: one line for ``--help``; ``description``: the subcommand's description;
    * ``keep_floor_errors``: store the noise floor's error modules (``floor_<setting>`` in
      ``errors.npz``) besides the statistics;
    * ``results_version``: raise it when :meth:`assemble` writes new blocks: a cached
      ``results.json`` of an older version is re-assembled from the cached settings (nothing is refitted);
    * ``Options``: the experiment's options, a frozen :class:`~i2f_tutorial.experiments.options.ExperimentOptions`
      dataclass (None: the experiment has none); :meth:`options` builds it from ``cfg.options``;
    * ``fits_models``: False for an experiment that fits nothing (training knobs are refused).
    """

    name: ClassVar[str] = ""
    setting_name: ClassVar[str] = "setting"
    setting_flag: ClassVar[str] = "--settings"
    setting_type: ClassVar[Callable[[str], Any]] = float
    help: ClassVar[str] = ""
    description: ClassVar[str] = ""
    keep_floor_errors: ClassVar[bool] = True
    results_version: ClassVar[int] = 0
    Options: ClassVar[type[ExperimentOptions] | None] = None
    fits_models: ClassVar[bool] = True

    def __repr__(self) -> str:
        return f"<experiment {self.name!r}>"

    # -- settings -------------------------------------------------------------------------------
    def normalize(self, setting: Any) -> Any:
        """The canonical value of a setting (e.g. ``20.0 -> 20``), so equal settings share files.

        Raises:
            ValueError: not a valid setting value.
        """
        return setting

    def label(self, setting: Any) -> str:
        """File label of a setting, e.g. ``"dof3"`` (default: ``"<setting_name><value>"``)."""
        return f"{self.setting_name}{setting_str(setting)}"

    def validate(self, cfg: ExperimentConfig) -> None:
        """Check a configuration before anything is computed or written (subclasses add their checks).

        Raises:
            ValueError: empty or repeated settings, an unknown robot or estimator (the message lists
                the known ones), or bad data sizes (:meth:`ExperimentConfig.validate_data`).
        """
        if not cfg.settings:
            raise ValueError(f"settings (the {self.setting_name} values) must not be empty")
        check_distinct(f"settings (the {self.setting_name} values)", cfg.settings, each=f"{self.setting_name} value")
        cfg.robot_spec.check()
        if not cfg.estimators:
            raise ValueError("estimators must name at least one registered estimator")
        check_distinct("estimators", cfg.estimators, each="estimator")
        for name in cfg.estimators:
            get_estimator(name)
        cfg.validate_data()
        self.options(cfg)

    def options(self, cfg: ExperimentConfig) -> Any:
        """The experiment's :attr:`Options` from ``cfg.options`` over the defaults (None without ``Options``).

        Raises:
            ValueError: an unknown option or a bad value.
        """
        return None if self.Options is None else self.Options.of(self.name, cfg.options)

    def before_run(self, cfg: ExperimentConfig, request: RunRequest) -> None:
        """Called by the runner once the configuration is resolved and checked, before anything is
        planned (default: nothing; a derived experiment runs its source experiments here)."""

    def cache_config(self, cfg: ExperimentConfig, device: str, *, threads: int | None = None) -> dict:
        """The configuration every setting shares, with the library version: the cache key's content.

        Built from the configuration alone: no robot is loaded and no model built. The estimators
        enter by :meth:`~i2f_tutorial.estimators.Estimator.describe` and with every training knob
        their models will use (:func:`~i2f_tutorial.experiments.scoring.effective_knobs`); also the
        cache format (:data:`~i2f_tutorial.experiments.cache.FORMAT`) and torch's intra-op thread
        count (``torch_threads``: it changes a few figures at the 1e-9 level; ``threads``, default
        ``torch.get_num_threads()``: the count the settings are computed with).

        Raises:
            ValueError: an unknown estimator or training knob.
        """
        import torch

        from .. import __version__

        d = cfg.as_dict()
        d.pop("settings")
        d.pop("rollout_seconds")  # only the chapters use it
        d["estimators"] = [get_estimator(n).describe() for n in cfg.estimators]
        if self.Options is not None:  # every option with its default
            d["options"] = self.options(cfg).key()
        return {"experiment": self.name, "version": __version__, "cache_format": FORMAT, "device": device,
                "torch_threads": torch.get_num_threads() if threads is None else int(threads), **d,
                "knobs": scoring.effective_knobs(cfg)}

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """Relative cost of a setting: parallel workers take the costliest first (default: all equal)."""
        return 1.0

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """The settings whose fitted models are saved (default: all)."""
        return tuple(cfg.settings)

    # -- computing one setting ------------------------------------------------------------------
    def robot(self, cfg: ExperimentConfig, setting: Any = None) -> "Robot":
        """The robot of a setting (default: ``cfg.robot_spec.load()``, every joint active)."""
        return cfg.robot_spec.load()

    def datasets(self, cfg: ExperimentConfig, robot: "Robot", setting: Any = None,
                 context: Any = None) -> tuple["Dataset", "Dataset"]:
        """The ``(train, test)`` data of a setting (default: :meth:`ExperimentConfig.datasets`)."""
        return cfg.datasets(robot)

    def prepare(self, cfg: ExperimentConfig) -> Any:
        """Context shared by the settings, built once and only if something is computed (default: None)."""
        return None

    def compute(self, cfg: ExperimentConfig, setting: Any, context: Any, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Numbers and arrays of one setting: its robot and data, then :meth:`score_setting`.

        Returns:
            ``(numbers, arrays)``: ``{setting_name: setting, **score_setting numbers}`` and the
            error modules (``arrays`` names gain ``_<setting>`` in ``errors.npz``).
        """
        t0 = time.perf_counter()
        robot = self.robot(cfg, setting)
        train, test = self.datasets(cfg, robot, setting, context)
        data_s = time.perf_counter() - t0
        numbers, arrays = self.score_setting(robot, train, test, cfg, device=device, progress=progress, status=status,
                                             model_dir=model_dir)
        numbers["phases_s"]["data"] = data_s
        return {self.setting_name: setting, **numbers}, arrays

    def score_setting(self, robot: "Robot", train: "Dataset", test: "Dataset", cfg: ExperimentConfig, *,
                      device: str = "cpu", progress: bool = False, status: Callable[[str], Any] | None = None,
                      model_dir: Path | None = None, floor: np.ndarray | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Fit ``cfg.estimators`` on ``train``, score them on ``test`` and measure the noise floor.

        Args:
            robot: the robot the data come from. train, test: the data sets.
            cfg: the configuration (estimators, knobs, ``clean_torques``).
            device: torch device. progress: the models' per-joint bars.
            status: optional callback taking a stage name (``"fitting gip"``, ``"scoring"``).
            model_dir: save the fitted models there as ``<estimator>.pt`` (None: do not save).
            floor: the ``(T, n)`` noise-floor error modules if already computed for ``test``.
        Returns:
            ``(numbers, arrays)``: ``numbers`` has ``n_train``, ``n_test``, ``estimators`` (name ->
            :func:`~i2f_tutorial.experiments.scoring.score_estimators` entry), ``noise_floor``
            (:func:`~i2f_tutorial.experiments.scoring.error_stats`), ``fit_s`` (name -> s) and
            ``phases_s`` (seconds: ``data``, ``save``, ``floor`` and, under ``joints``, each
            estimator's per-joint ``hyperparameters`` and ``posterior``);
            ``arrays`` the ``(T, n)`` float32 error modules per estimator, and ``floor`` if
            :attr:`keep_floor_errors`.
        """
        report = status if status is not None else (lambda stage: None)
        fitted, fit_s = scoring.fit_estimators(robot, train, cfg, device=device, progress=progress,
                                               on_start=lambda name: report(f"fitting {name}"))
        report("scoring")
        numbers, errors = scoring.score_estimators(fitted, test, clean_torques=cfg.clean_torques)
        t0 = time.perf_counter()
        if model_dir is not None:
            for name, m in fitted.items():
                if get_estimator(name).saves_models:  # Estimator.saves: a parametric baseline has no file
                    save_model(m, Path(model_dir) / f"{name}.pt")
        t1 = time.perf_counter()
        floor = scoring.noise_floor_errors(robot, test) if floor is None else floor
        phases = {"save": t1 - t0, "floor": time.perf_counter() - t1, "data": 0.0,
                  "joints": {name: {k: list(v) for k, v in m.timings_.items()} for name, m in fitted.items()
                             if hasattr(m, "timings_")}}
        out = {"n_train": len(train), "n_test": len(test), "estimators": numbers,
               "noise_floor": scoring.error_stats(floor), "fit_s": fit_s, "phases_s": phases}
        arrays = {name: err.astype(np.float32) for name, err in errors.items()}
        if self.keep_floor_errors:
            arrays["floor"] = floor.astype(np.float32)
        return out, arrays

    # -- results --------------------------------------------------------------------------------
    def inverse_estimators(self, cfg: ExperimentConfig) -> list[str]:
        """The configured estimators that learn the inverse dynamics (they have a B̂ and torque RMSEs)."""
        return [e for e in cfg.estimators if get_estimator(e).is_inverse]

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` (without the bookkeeping keys) from ``per``: setting -> its numbers."""
        raise NotImplementedError(f"{type(self).__name__} must implement assemble(cfg, per)")

    def timing(self, cfg: ExperimentConfig, per: dict) -> dict:
        """The ``timing`` block: setting string -> ``{"wall_s", "phases_s", <estimator>: {...}}``.

        Each estimator has ``fit_s``, ``predict_s``, ``hyperparameters_s`` and ``posterior_s`` (per
        joint) and ``predict_phases_s``; ``phases_s`` has the setting's ``data``, ``save`` and
        ``floor`` seconds (settings cached before these were recorded lack the split).
        """
        return scoring.timing_block(cfg.settings, per, setting_str)

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """Figures written to ``figures/<name>.png`` (default: none)."""
        return {}

    def plot_seeds(self, results: dict) -> dict[str, "Figure"]:
        """Figures of a run over seeds (``results`` of :func:`~i2f_tutorial.experiments.seeds.combine_seeds`),
        written to ``figures/<name>.png`` of the combined run (default: none)."""
        return {}

    def summary(self, run: ExperimentRun) -> str:
        """A few lines for the command line: where the results are, what was computed."""
        r = run.results
        state = "loaded from cache" if run.from_cache else f"computed {run.computed}, loaded {run.loaded}"
        return (f"{run.experiment} [{run.profile}] -> {run.folder / 'results.json'}\n"
                f"  {state}; wall time of all settings {r.get('wall_s_total', float('nan')):.1f} s")

    # -- running --------------------------------------------------------------------------------
    def run(self, profile: str | Profile | None = None, request: RunRequest | None = None,
            **kwargs: Any) -> ExperimentRun:
        """Run (or load from the cache) this experiment under ``profile`` (a name, a :class:`Profile` or None)
        with a :class:`~i2f_tutorial.experiments.runner.RunRequest` or its fields as keywords (``settings``,
        ``config``, ``estimators``, ``out``, ``device``, ``progress``, ``force``, ``figures``, ``workers``,
        ``seeds``, ``scheduler``, ``knobs``): see :func:`~i2f_tutorial.experiments.runner.run_experiment`."""
        return run_experiment(self, profile, request, **kwargs)


#: The registry: experiment name -> :class:`Experiment`, read by :func:`~i2f_tutorial.experiments.run`,
#: the command line and the profiles.
EXPERIMENTS: dict[str, Experiment] = {}


def register_experiment(experiment: Experiment, *, configs: Mapping[str, ExperimentConfig] | None = None,
                        replace: bool = False) -> Experiment:
    """Add ``experiment`` to :data:`EXPERIMENTS` (and, optionally, its configuration to profiles).

    Args:
        experiment: an :class:`Experiment` instance with a ``name``.
        configs: profile name -> its :class:`ExperimentConfig` for this experiment, added to
            :attr:`Profile.experiments <i2f_tutorial.experiments.profiles.Profile.experiments>`. Without
            a ``"book"`` entry the book profile runs the ``"paper"`` one (and shares its cache folder).
        replace: allow redefining an existing name.
    Returns:
        The experiment.
    Raises:
        TypeError: not an :class:`Experiment`. ValueError: no name, a taken name, or an unknown profile.
    """
    if not isinstance(experiment, Experiment):
        raise TypeError(f"register_experiment takes an Experiment instance, got {type(experiment).__name__}")
    name = experiment.name
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"an experiment's name must be an identifier such as 'dof_sweep', got {name!r}")
    if name in EXPERIMENTS and not replace:
        raise ValueError(f"an experiment named {name!r} is already registered; pass replace=True to redefine it")
    for prof, cfg in (configs or {}).items():
        if prof not in PROFILES:
            raise ValueError(f"unknown profile {prof!r}; known profiles: {tuple(PROFILES)}")
        if not isinstance(cfg, ExperimentConfig):
            raise TypeError(f"configs[{prof!r}] must be an ExperimentConfig, got {type(cfg).__name__}")
    for prof, cfg in (configs or {}).items():
        PROFILES[prof].experiments[name] = cfg
    if configs and "paper" in configs and "book" not in configs:  # the book runs it at the paper's sizes
        PROFILES["book"].experiments[name] = configs["paper"]
    EXPERIMENTS[name] = experiment
    return experiment


def experiment_names() -> tuple[str, ...]:
    """Names of the registered experiments."""
    return tuple(EXPERIMENTS)


def get_experiment(name: str | Experiment) -> Experiment:
    """The registered experiment called ``name`` (``-`` accepted for ``_``; an instance is returned as is).

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if isinstance(name, Experiment):
        return name
    key = str(name).replace("-", "_")
    if key not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known experiments: {experiment_names()} "
                         "(add one with experiments.register_experiment)")
    return EXPERIMENTS[key]
