"""The cached runner behind every experiment (see :mod:`~i2f_tutorial.experiments.cache`).

:func:`run_experiment` takes an :class:`~i2f_tutorial.experiments.base.Experiment` and a
profile, computes the settings that are not cached yet (one file each, so an interrupted run
resumes), assembles ``results.json`` and draws the figures. What a run is asked, :class:`RunRequest`
(the keywords of :meth:`Experiment.run <i2f_tutorial.experiments.Experiment.run>`, checked once when it is
built), and what it returns, :class:`ExperimentRun` (the numbers, the error modules, and the way to the saved
models), are defined here too.

Before any work it checks the arguments (:mod:`~i2f_tutorial.experiments.profiles`) and removes what a killed
run left (:func:`~i2f_tutorial.experiments.cache.clean_stale`); the keys, checksums and per-setting locks it
relies on are :mod:`~i2f_tutorial.experiments.cache`'s.
"""
from __future__ import annotations

import io
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np
import torch

from ..estimators import get_estimator
from .cache import (SettingStore, atomic_write_bytes, cache_root, clean_stale, config_key, file_sha256, read_json,
                    read_npz, read_verified, seal, write_json, write_npz)
from .executors import Executor
from .jobs import ExperimentHooks, can_send, compute_and_save
from .profiles import DEVICES, ExperimentConfig, Profile, as_list, check_device, check_folder, check_seeds, get_profile
from .seeds import combine_seeds, seed_config

if TYPE_CHECKING:
    from ..robots import Robot

__all__ = ["ExperimentRun", "RunRequest", "run_experiment", "missing_jobs", "setting_str", "DEVICES"]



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



def _save_figures(folder: Path, figs: dict) -> dict:
    """Each figure saved as ``figures/<name>.png``, then closed: the runner's figures are files, so a
    notebook shows only the figures its own cells draw (an open pyplot figure would be shown as well)."""
    import matplotlib.pyplot as plt

    out = {}
    for name, fig in figs.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        plt.close(fig)
        out[name] = atomic_write_bytes(folder / "figures" / f"{name}.png", buf.getvalue())
    return out



def _cached_results(folder: Path, run_key: str) -> dict | None:
    """results.json if intact, for this configuration and with its errors.npz (else None; a warning if damaged)."""
    res, problem = read_verified(folder / "results.json", folder)
    if res is not None and "errors.npz" not in res["integrity"]["files"]:
        res, problem = None, f"{folder / 'results.json'}: does not vouch for errors.npz"
    if problem is not None:
        warnings.warn(f"experiment cache: {problem}; re-assembling results.json and errors.npz from the settings",
                      RuntimeWarning, stacklevel=3)
    return res if res is not None and res.get("key") == run_key else None



def _serial(experiment: ExperimentHooks, cfg: ExperimentConfig, bar: Any, hits: dict, store: SettingStore,
            model_dirs: dict, force: bool, device: str, progress: bool | str, computed: list,
            loaded: list) -> tuple[dict, dict]:
    """The settings in order: each one cached (``hits``) is read, the others computed here and saved."""
    per: dict = {}
    arrays: dict = {}
    context, prepared = None, False
    for s in bar:
        label = experiment.label(s)
        bar.set_postfix_str(label)
        hit = hits.get(s)
        if hit is None:
            def waiting(owner: dict | None, label: str = label) -> None:
                pid = "?" if owner is None else owner["pid"]
                bar.set_postfix_str(f"{label}: waiting for the run (pid {pid}) computing it")

            with store.lock(label, s, on_wait=waiting):
                # another run may have finished it meanwhile (damage was reported above)
                hit = None if force else store.load(label, s, warn=False, models=s in model_dirs)
                if hit is None:
                    if not prepared:
                        context, prepared = experiment.prepare(cfg), True

                    def status(stage: str, label: str = label) -> None:
                        bar.set_postfix_str(f"{label}: {stage}")

                    numbers, arr = compute_and_save(experiment, cfg, s, context, store, label, model_dirs.get(s),
                                                    device=device, progress=progress == "all", status=status)
                    per[s] = numbers
                    computed.append(s)
        if hit is not None:
            per[s], arr = hit
            if s not in computed:
                loaded.append(s)
        for k, v in arr.items():
            arrays[f"{k}_{setting_str(s)}"] = v
    bar.close()
    return per, arrays


@dataclass
class _Plan:
    """One single run (no seeds): its configuration, cache key content, folder and what is cached."""

    cfg: ExperimentConfig
    base: dict
    folder: Path
    store: SettingStore
    model_dirs: dict
    run_key: str
    threads: int
    hits: dict
    filed_as: str  # the profile the run is filed under (Profile.label: "paper" for a book run it shares)
    computed: list = field(default_factory=list)  # settings computed by the workers for this run


def _plan(experiment: ExperimentHooks, prof: Profile, cfg: ExperimentConfig, request: RunRequest, threads: int,
          out: str | Path | None) -> _Plan:
    """The key, folder and store of one single run, a killed run's leftovers removed, the intact cached settings read."""
    base = experiment.cache_config(cfg, request.device, threads=threads)
    filed_as = prof.label(experiment.name, cfg)  # the profile whose configuration this is (book shares paper's)
    folder = Path(out) if out is not None else cache_root() / experiment.name / f"{filed_as}-{config_key(base)}"
    store = SettingStore(folder, base)
    model_dirs = {s: store.model_dir(experiment.label(s), s) for s in experiment.model_settings(cfg)}
    check_folder(folder, probe=False)
    clean_stale(folder)
    # results_version: bumped when assemble() writes a new block, so results.json is re-assembled from the
    # cached settings (the folder key, and so every setting's file, stays)
    version = getattr(experiment, "results_version", 0)
    run_key = config_key({**base, "settings": list(cfg.settings), **({"results_version": version} if version else {})})
    # what is cached and intact (reads only: a complete read-only cache still serves)
    hits = {} if request.force else {s: hit for s in cfg.settings
                                     if (hit := store.load(experiment.label(s), s, models=s in model_dirs)) is not None}
    return _Plan(cfg, base, folder, store, model_dirs, run_key, threads, hits, filed_as)


def _in_workers(experiment: ExperimentHooks, prof: Profile, executor: Executor, jobs: list, request: RunRequest,
                what: str = "") -> str | None:
    """Compute ``jobs`` on ``executor`` with a progress bar; returns why they could not be sent (None: sent)."""
    from tqdm import tqdm

    why = can_send(experiment, [get_estimator(n) for n in dict.fromkeys(n for j in jobs for n in j[0].estimators)])
    if why is not None:
        return why
    bar = tqdm(total=len(jobs), desc=f"{experiment.name} [{prof.name}]{what} {executor.where(len(jobs))}",
               unit="setting", disable=not request.progress)
    executor.map(experiment, jobs, force=request.force,
                 on_done=lambda label, sec: (bar.update(1), bar.set_postfix_str(f"{label} {sec:.0f} s")))
    bar.close()
    return None


def _read_back(experiment: ExperimentHooks, plan: _Plan, settings: list) -> None:
    """Read what the workers sealed into ``plan.hits`` (each one counts as computed by this call)."""
    for s in settings:
        if (hit := plan.store.load(experiment.label(s), s, models=s in plan.model_dirs)) is not None:
            plan.hits[s] = hit
            plan.computed.append(s)


def run_experiment(experiment: ExperimentHooks, profile: str | Profile | None = None, request: RunRequest | None = None,
                   **kwargs: Any) -> ExperimentRun:
    """Run (or load) one experiment under a profile; the engine behind every experiment.

    The configuration is resolved once (:meth:`RunRequest.resolve`), checked
    (``experiment.validate``), and ``experiment.before_run(cfg, request)`` is called (a derived
    experiment runs its sources there); the missing settings are computed where
    :meth:`RunRequest.executor` says (in this process, in worker processes or on Dask: every setting
    sealed in the cache as it finishes), then ``results.json`` is assembled and the figures drawn.
    With ``seeds`` (:mod:`~i2f_tutorial.experiments.seeds`): one cached run per seed (seed 0 is the
    single run), every seed's missing settings in one pool, then their numbers combined with the mean
    and 95 % interval over seeds.

    Args:
        experiment: the :class:`~i2f_tutorial.experiments.base.Experiment`.
        profile: a profile name (``"paper"``, ``"smoke"``), a :class:`Profile`, or None (the
            smoke switch decides, see :func:`~i2f_tutorial.experiments.profiles.get_profile`).
        request: a :class:`RunRequest`.
        **kwargs: the fields of a :class:`RunRequest` (``settings``,
            ``config``, ``estimators``, ``out``, ``device``, ``progress``, ``force``, ``figures``,
            ``workers``, ``seeds``, ``scheduler``, ``knobs``), instead of or over ``request``.
    Returns:
        An :class:`ExperimentRun`.
    Raises:
        TypeError: ``settings`` or ``estimators`` not a list (e.g. ``settings=2``), ``config``
            not an :class:`ExperimentConfig`, or an unknown keyword (nothing is written then).
        ValueError: a bad argument or configuration, e.g. ``device="cuda"`` on a torch without
            CUDA (nothing is written then).
        OSError: ``out`` is an existing file (``NotADirectoryError``) or a folder that cannot be
            written into (e.g. ``PermissionError``): found before anything is fitted.
    Warns:
        RuntimeWarning: a cached file is truncated, corrupt, missing or edited (one warning per
            damaged setting, naming the file); it is recomputed or re-assembled.
    """
    if request is None:
        request = RunRequest(**kwargs)
    elif kwargs:
        request = request.replace(**kwargs)
    prof = profile if isinstance(profile, Profile) else get_profile(profile)
    executor = request.executor(prof.workers)
    cfg = request.resolve(experiment, prof)
    experiment.validate(cfg)
    experiment.before_run(cfg, request)
    if cfg.seeds:
        return _run_seeds(experiment, prof, cfg, request, executor)
    return _finish(experiment, prof, _plan(experiment, prof, cfg, request, executor.threads, request.out), request,
                   executor)


def missing_jobs(experiment: ExperimentHooks, profile: str | Profile | None, request: RunRequest) -> list:
    """The worker jobs of a run's settings that are not cached (each seed's, for a seed study); computes nothing.

    What :func:`~i2f_tutorial.experiments.plan.prefetch` hands one pool for many runs. A derived experiment's
    jobs need its sources cached first (its ``before_run`` is not called here).
    """
    prof = profile if isinstance(profile, Profile) else get_profile(profile)
    threads = request.executor(prof.workers).threads
    cfg = request.resolve(experiment, prof)
    experiment.validate(cfg)
    plans = _seed_plans(experiment, prof, cfg, request, threads) if cfg.seeds else \
        {None: _plan(experiment, prof, cfg, request, threads, request.out)}
    return [j for p in plans.values() for j in _missing(p)]


def _seed_plans(experiment: ExperimentHooks, prof: Profile, cfg: ExperimentConfig, request: RunRequest,
                threads: int) -> dict[int, _Plan]:
    """Each seed's single run planned (:func:`~i2f_tutorial.experiments.seeds.seed_config`; ``out/seed<s>``)."""
    plans = {}
    for s in cfg.seeds:
        scfg = seed_config(cfg, s)
        experiment.validate(scfg)
        plans[s] = _plan(experiment, prof, scfg, request, threads,
                         None if request.out is None else Path(request.out) / f"seed{s}")
    return plans


def _missing(plan: _Plan) -> list:
    """The worker jobs ``(cfg, setting, folder, base, model_dir)`` of a planned run's uncached settings (its folder
    checked writable when there are any)."""
    missing = [x for x in plan.cfg.settings if x not in plan.hits]
    if missing:
        check_folder(plan.folder)
    return [(plan.cfg, x, plan.folder, plan.base, plan.model_dirs.get(x)) for x in missing]


def _finish(experiment: ExperimentHooks, prof: Profile, plan: _Plan, request: RunRequest,
            executor: Executor) -> ExperimentRun:
    """A planned single run: served from the cache, or its missing settings computed and ``results.json`` written."""
    from tqdm import tqdm

    cfg, folder, hits, base = plan.cfg, plan.folder, plan.hits, plan.base
    filed_as = plan.filed_as
    kw = dict(experiment=experiment.name, profile=filed_as, folder=folder, config=cfg, model_dirs=plan.model_dirs,
              definition=experiment)
    if not request.force and not plan.computed:
        cached = _cached_results(folder, plan.run_key)
        if cached is not None and len(hits) == len(cfg.settings):
            figs = {p.stem: p for p in sorted((folder / "figures").glob("*.png"))}
            return ExperimentRun(results=cached, errors=read_npz(folder / "errors.npz"), computed=[],
                                 loaded=list(cfg.settings), from_cache=True, figures=figs, **kw)
    check_folder(folder)  # writable: found now, not after the first fit

    t_start = time.perf_counter()
    loaded: list = []
    pending = [s for s in cfg.settings if s not in hits]
    if executor.worth(len(pending)):
        why = _in_workers(experiment, prof, executor,
                          [(cfg, s, folder, base, plan.model_dirs.get(s)) for s in pending], request)
        if why is None:
            _read_back(experiment, plan, pending)
        else:
            warnings.warn(f"experiment {experiment.name}: computing the settings in this process, one after another "
                          f"(with {plan.threads} torch thread(s), as the cache key says): {why}", RuntimeWarning,
                          stacklevel=3)
    computed = plan.computed
    bar = tqdm(cfg.settings, desc=f"{experiment.name} [{prof.name}]", unit="setting",
               disable=not request.progress or len(computed) == len(cfg.settings))
    saved_threads = torch.get_num_threads()
    if plan.threads != saved_threads:
        torch.set_num_threads(plan.threads)
    try:
        per, arrays = _serial(experiment, cfg, bar, hits, plan.store, plan.model_dirs, request.force, request.device,
                              request.progress, computed, loaded)
    finally:
        if plan.threads != saved_threads:
            torch.set_num_threads(saved_threads)
    results = experiment.assemble(cfg, per)
    results.update(
        experiment=experiment.name, profile=filed_as, key=plan.run_key,
        config={**cfg.as_dict(), "device": request.device, "knobs": base["knobs"],
                "torch_threads": base["torch_threads"]},
        version=base["version"],
        wall_s_this_call=time.perf_counter() - t_start,
        wall_s_total=float(sum(per[s]["wall_s"] for s in cfg.settings)),
    )
    write_npz(folder / "errors.npz", arrays)
    figs = _figures(request, folder, lambda: experiment.plot(results, arrays))
    # last: its presence means the run completed; it vouches for errors.npz
    write_json(folder / "results.json", seal(results, {"errors.npz": file_sha256(folder / "errors.npz")}))
    return ExperimentRun(results=read_json(folder / "results.json"), errors=arrays, computed=computed, loaded=loaded,
                         from_cache=False, figures=figs, **kw)


def _figures(request: RunRequest, folder: Path, draw: Any) -> dict:
    """``draw()``'s figures saved as PNGs (none if the request has ``figures=False``)."""
    if not request.figures:
        return {}
    import matplotlib

    with matplotlib.rc_context():
        return _save_figures(folder, draw())


def _run_seeds(experiment: ExperimentHooks, prof: Profile, cfg: ExperimentConfig, request: RunRequest,
               executor: Executor) -> ExperimentRun:
    """One cached run per seed (:func:`~i2f_tutorial.experiments.seeds.seed_config`), then their combination.

    Every seed is planned once (its configuration, key and cached settings); with workers, every seed's
    missing settings go to one pool (seeds side by side, not one after another)."""
    out = request.out
    plans = _seed_plans(experiment, prof, cfg, request, executor.threads)
    if executor.parallel:
        jobs, owners = [], []
        for s, p in plans.items():
            mine = _missing(p)
            jobs += mine
            owners += [(s, j[1]) for j in mine]
        # a run that cannot be sent says so below, once per seed, and computes here
        if executor.worth(len(jobs)) and _in_workers(experiment, prof, executor, jobs, request, " over seeds") is None:
            for s, p in plans.items():
                _read_back(experiment, p, [x for o, x in owners if o == s])
    runs = {s: _finish(experiment, prof, plans[s], request, executor) for s in cfg.seeds}
    base = {"experiment": experiment.name, "seeds": list(cfg.seeds), "runs": [runs[s].results["key"] for s in cfg.seeds]}
    run_key = config_key(base)
    filed_as = prof.label(experiment.name, cfg)
    folder = Path(out) if out is not None else cache_root() / experiment.name / f"{filed_as}-seeds-{run_key}"
    check_folder(folder, probe=False)
    kw = dict(experiment=experiment.name, profile=filed_as, folder=folder, config=cfg, model_dirs={},
              definition=experiment, seed_runs=runs)
    computed = [(s, x) for s in cfg.seeds for x in runs[s].computed]
    loaded = [(s, x) for s in cfg.seeds for x in runs[s].loaded]
    cached = None if request.force else _cached_results(folder, run_key)
    if cached is not None and not computed:
        figs = {p.stem: p for p in sorted((folder / "figures").glob("*.png"))}
        return ExperimentRun(results=cached, errors={}, computed=[], loaded=loaded, from_cache=True, figures=figs, **kw)
    check_folder(folder)
    results = combine_seeds({s: r.results for s, r in runs.items()})
    results.update(experiment=experiment.name, profile=filed_as, key=run_key,
                   config={**cfg.as_dict(), "device": request.device}, version=runs[cfg.seeds[0]].results["version"],
                   wall_s_total=float(sum(r.results.get("wall_s_total", 0.0) for r in runs.values())))
    write_npz(folder / "errors.npz", {})
    figs = _figures(request, folder, lambda: experiment.plot_seeds(results))
    write_json(folder / "results.json", seal(results, {"errors.npz": file_sha256(folder / "errors.npz")}))
    return ExperimentRun(results=read_json(folder / "results.json"), errors={}, computed=computed, loaded=loaded,
                         from_cache=False, figures=figs, **kw)
