"""Experiments on the models other experiments fitted: the base of ``forward_use`` and ``uncertainty``.

A *derived* experiment fits nothing. Each of its settings names a source of models,
``"<experiment>:<setting>"`` (``"dof_sweep:3"``: the PANDA with 3 joints trained on the DoF
sweep's data; ``"data_efficiency:100"``: the UR10 trained on 100 s). :meth:`DerivedExperiment.before_run`
runs the source experiments first (cached; with their own workers and progress bars), and the
cache key holds the sources' configurations, so a change of the models recomputes what uses them.
A subclass says what it does with one setup (:meth:`~i2f_tutorial.experiments.Experiment.compute`,
given ``context[source name]``: the source's :class:`~i2f_tutorial.experiments.ExperimentRun`),
its options (a :class:`DerivedOptions` subclass as ``Options``, with the profile of the sources), and
how the setups are assembled.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

from ..estimators import get_estimator
from .base import EXPERIMENTS, Experiment, get_experiment
from .options import ExperimentOptions
from .profiles import ExperimentConfig, check_distinct, get_profile
from .runner import RunRequest

__all__ = ["DerivedExperiment", "DerivedOptions", "parse_setup"]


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
