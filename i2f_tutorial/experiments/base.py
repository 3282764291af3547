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

A *derived* experiment (:class:`DerivedExperiment`, the base of ``forward_use`` and ``uncertainty``) fits
nothing: it runs on the models other experiments fitted. Each of its settings names a source of models,
``"<experiment>:<setting>"`` (``"dof_sweep:3"``: the PANDA with 3 joints trained on the DoF
sweep's data; ``"data_efficiency:100"``: the UR10 trained on 100 s). :meth:`DerivedExperiment.before_run`
runs the source experiments first (cached; with their own workers and progress bars), and the
cache key holds the sources' configurations, so a change of the models recomputes what uses them.
A subclass says what it does with one setup (:meth:`Experiment.compute`,
given ``context[source name]``: the source's :class:`~i2f_tutorial.experiments.ExperimentRun`),
its options (a :class:`DerivedOptions` subclass as ``Options``, with the profile of the sources), and
how the setups are assembled.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Mapping, Sequence

import numpy as np

from ..estimators import get_estimator
from . import scoring
from .cache import FORMAT, save_model
from .profiles import ExperimentConfig, PROFILES, Profile, check_distinct, get_profile
from .options import ExperimentOptions
from .runner import ExperimentRun, RunRequest, run_experiment, setting_str

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..data import Dataset
    from ..robots import Robot

__all__ = ["Experiment", "EXPERIMENTS", "register_experiment", "get_experiment", "experiment_names",
           "DerivedExperiment", "DerivedOptions", "parse_setup"]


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

    @staticmethod
    def draw_figure(name: str, draw: Callable[..., Any], *args: Any,
                    figsize: tuple[float, float]) -> dict[str, "Figure"]:
        """``{name: fig}``: a new constrained-layout figure of ``figsize`` inches drawn by ``draw(*args, fig=fig)``
        (what :meth:`plot` returns for an experiment with one figure)."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize, layout="constrained")
        draw(*args, fig=fig)
        return {name: fig}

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


# -- experiments on the models other experiments fitted --------------------------------------------------------------

@dataclass(frozen=True)
class DerivedOptions(ExperimentOptions):
    """The options every derived experiment has: where its source runs come from.

    Attributes:
        profile: the profile of the source experiments.
        source_study: a study of that profile (:meth:`Profile.study
            <i2f_tutorial.experiments.Profile.study>`, e.g. ``"lagrangian"``) whose configurations the
            sources run; empty: the source experiments' own configurations.

    Raises:
        ValueError: an unknown profile or study.
    """

    profile: str = "paper"
    source_study: str = ""

    key_if_changed: ClassVar[tuple[str, ...]] = ("source_study",)  # added later: the cached runs' keys stay

    def __post_init__(self) -> None:
        prof = get_profile(self.profile)
        if self.source_study and self.source_study not in prof.studies:
            raise ValueError(f"options['source_study'] must be a study of profile {self.profile!r} "
                             f"({', '.join(prof.studies) or 'it has none'}), got {self.source_study!r}")


def parse_setup(setting: Any) -> tuple[str, Any]:
    """``"dof_sweep:3"`` -> ``("dof_sweep", 3)`` (the source experiment and its setting).

    Raises:
        ValueError: not ``"<registered experiment that fits models>:<setting>"``.
    """
    if not isinstance(setting, str) or ":" not in setting:
        raise ValueError(f"a setup is '<experiment>:<setting>' such as 'dof_sweep:3' or "
                         f"'data_efficiency:100', got {setting!r}")
    name, value = setting.split(":", 1)
    name = name.replace("-", "_")
    sources = [e for e, x in EXPERIMENTS.items() if not isinstance(x, DerivedExperiment)]
    if name not in sources:
        raise ValueError(f"unknown source experiment {name!r} in {setting!r}; known: {sources}")
    src = EXPERIMENTS[name]
    try:
        return name, src.normalize(src.setting_type(value))
    except (TypeError, ValueError) as err:
        raise ValueError(f"bad {name} setting {value!r} in {setting!r}: {err}") from err


class DerivedExperiment(Experiment):
    """Base of the experiments whose settings are setups ``"<experiment>:<setting>"`` of other experiments.

    ``Options`` (a :class:`DerivedOptions` subclass) holds the options and their defaults
    (``default_options``: the same, read-only); ``ExperimentConfig.options`` overrides any of them.
    The option ``"profile"`` names the profile of the source experiments.
    """

    setting_name = "setup"
    setting_flag = "--setups"
    setting_type = str
    keep_floor_errors = False
    fits_models = False
    Options: ClassVar[type[DerivedOptions]] = DerivedOptions
    default_options: ClassVar[Mapping[str, Any]] = DerivedOptions.defaults()

    def normalize(self, setting: Any) -> str:
        """``"dof-sweep:3.0"`` -> ``"dof_sweep:3"``."""
        name, value = parse_setup(setting)
        return f"{name}:{value:g}" if isinstance(value, float) else f"{name}:{value}"

    def label(self, setting: Any) -> str:
        """``"dof_sweep-3"``."""
        return self.normalize(setting).replace(":", "-")

    def validate(self, cfg: ExperimentConfig) -> None:
        """Settings, estimators and option names (subclasses check the option values).

        Raises:
            ValueError: empty, repeated or malformed settings, an unknown estimator, option or profile.
        """
        if not cfg.settings:
            raise ValueError("settings (the setups '<experiment>:<setting>') must not be empty")
        norm = [self.normalize(s) for s in cfg.settings]
        check_distinct("settings (the setups '<experiment>:<setting>')", norm, each="setup", given=cfg.settings)
        for name in cfg.estimators:
            get_estimator(name)
        self.options(cfg)
        if cfg.seeds:
            raise ValueError(f"{self.name} runs on the models of other experiments and has no seeds of its own; "
                             "run the source experiments over seeds instead")

    def _source_configs(self, cfg: ExperimentConfig, name: str, profile: str) -> list[ExperimentConfig]:
        """The source runs of experiment ``name``: the profile's own configuration and, if this experiment uses
        estimators that configuration does not fit (e.g. ``lip``), a second run of the same data with just those
        and this configuration's ``estimator_knobs`` of them (so the profile's models are not fitted again under
        another key)."""
        study = self.options(cfg).source_study
        prof = get_profile(profile)
        src_cfg = prof.study(study, name) if study else prof.experiment(name)
        extra = tuple(e for e in dict.fromkeys(cfg.estimators) if e not in src_cfg.estimators)
        if not extra:
            return [src_cfg]
        own = {e: dict(k) for e, k in cfg.estimator_knobs.items() if e in extra}  # this experiment's knobs of them
        # only the settings this experiment's setups use (the settings list is not part of the folder's key)
        used = tuple(dict.fromkeys(v for n, v in map(parse_setup, cfg.settings) if n == name))
        return [src_cfg, src_cfg.replace(estimators=extra, estimator_knobs={**src_cfg.estimator_knobs, **own},
                                         settings=used)]

    def cache_config(self, cfg: ExperimentConfig, device: str, *, threads: int | None = None) -> dict:
        """The base key, plus each source experiment's configuration (its models' identity)."""
        d = super().cache_config(cfg, device, threads=threads)
        d["knobs"] = {}  # nothing is fitted here; the sources' knobs enter below
        prof = self._profile(cfg)
        d["sources"] = {}
        for name in self._sources(cfg):
            for i, src_cfg in enumerate(self._source_configs(cfg, name, prof)):
                base = get_experiment(name).cache_config(src_cfg, device, threads=1)
                base.pop("torch_threads")
                d["sources"][name if i == 0 else f"{name}+" + "+".join(src_cfg.estimators)] = base
        return d

    def _profile(self, cfg: ExperimentConfig) -> str:
        return self.options(cfg).profile

    def _sources(self, cfg: ExperimentConfig) -> list[str]:
        return sorted({parse_setup(s)[0] for s in cfg.settings})

    def prepare(self, cfg: ExperimentConfig) -> dict:
        """The source runs (loaded from their caches; computed there first if missing), once per process:
        ``{name: the profile's run}`` and, under ``"<name>+"``, the runs of the extra estimators."""
        prof = self._profile(cfg)
        runs: dict = {}
        for name in self._sources(cfg):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a source computed in-process says so; fine here
                got = [get_experiment(name).run(prof, config=c, progress=False, figures=False)
                       for c in self._source_configs(cfg, name, prof)]
            runs[name], runs[f"{name}+"] = got[0], got[1:]
        return runs

    def source_runs(self, cfg: ExperimentConfig) -> list[tuple[str, str, ExperimentConfig]]:
        """``(experiment, profile, configuration)`` of every source run of ``cfg``, in the order they run."""
        prof = self._profile(cfg)
        return [(name, prof, c) for name in self._sources(cfg) for c in self._source_configs(cfg, name, prof)]

    def before_run(self, cfg: ExperimentConfig, request: RunRequest) -> None:
        """Run the source experiments first (in this process, with their own workers and progress
        bars, on the request's device; cached)."""
        for name, prof, c in self.source_runs(cfg):
            get_experiment(name).run(prof, config=c, progress=request.progress, figures=request.figures,
                                     device=request.device, workers=request.workers, scheduler=request.scheduler)

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """Nothing is fitted, so no models are saved."""
        return ()

    def source_models(self, context: dict, setup: Any, estimators: Sequence[str]) -> tuple[Any, Any, Any, dict]:
        """``(robot, train, test, {estimator: model})`` of one setup, from the loaded source runs."""
        src_name, src_setting = parse_setup(self.normalize(setup))
        src = context[src_name]
        robot = src.robot(src_setting)
        train, test = src.definition.datasets(src.config, robot, src_setting, None)
        runs = [src, *context.get(f"{src_name}+", [])]

        def owner(e: str) -> Any:
            return next((r for r in runs if e in r.config.estimators), src)  # src: its load_model names the problem

        return robot, train, test, {e: owner(e).load_model(e, src_setting, robot) for e in estimators}

    def assemble_blocks(self, cfg: ExperimentConfig, per: dict, blocks: Sequence[str]) -> dict:
        """``results.json`` from the per-setup numbers: ``{block: {setup: per[setup][block]}}`` for each of
        ``blocks`` a setup has, plus ``sources`` and ``timing`` (``wall_s``, ``phases_s``)."""
        res: dict = {b: {} for b in (*blocks, "sources", "timing")}
        for s in cfg.settings:
            p, key = per[s], self.normalize(s)
            for b in blocks:
                if b in p:
                    res[b][key] = p[b]
            res["sources"][key] = p["source"]
            res["timing"][key] = {"wall_s": p["wall_s"], "phases_s": p["phases_s"]}
        return res
