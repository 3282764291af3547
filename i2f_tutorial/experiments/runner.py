"""The cached runner behind every experiment (see :mod:`~i2f_tutorial.experiments.cache`).

:func:`run_experiment` takes an :class:`~i2f_tutorial.experiments.base.Experiment` and a
profile, computes the settings that are not cached yet (one file each, so an interrupted run
resumes), assembles ``results.json`` and draws the figures; :class:`ExperimentRun` is what it
returns: the numbers, the error modules, and the way to the saved models.

Before any work it checks the arguments (:mod:`~i2f_tutorial.experiments.checks`: list
arguments, the device, a result folder it can write into) and removes what a killed run left
(:func:`~i2f_tutorial.experiments.locks.clean_stale`). It then verifies every cached file it
uses (checksums): a damaged one is reported by a ``RuntimeWarning`` and recomputed or
re-assembled, never served. Each setting is computed under its lock file, so two runs into one
folder compute it once (the second waits and loads it). The cache key includes torch's thread
count (``torch.get_num_threads()``, recorded as ``config["torch_threads"]`` in ``results.json``):
it moves a few figures at the 1e-9 level, so a run with another thread count recomputes.
"""
from __future__ import annotations

import io
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import torch

from ..estimators import get_estimator
from .cache import (SettingStore, atomic_write_bytes, cache_root, config_key, file_sha256, read_json, read_npz,
                    read_verified, seal, write_json, write_npz)
from .checks import DEVICES, as_list, check_device, check_folder
from .locks import clean_stale
from .parallel import (WORKER_THREADS, can_send, compute_and_save, compute_in_workers, compute_jobs_in_workers,
                       parse_scheduler, resolve_workers)
from .profiles import ExperimentConfig, Profile, get_profile

if TYPE_CHECKING:
    from ..robots import Robot
    from .base import Experiment

__all__ = ["ExperimentRun", "run_experiment", "setting_str", "DEVICES"]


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
    definition: "Experiment | None" = field(default=None, repr=False)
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
        if not get_estimator(estimator).is_gp:
            raise ValueError(f"estimator {estimator!r} is a parametric baseline (no GP): its fitted models are not "
                             "saved; refit it with estimators.get_estimator(name).make(robot).fit(train)")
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
        cls = get_estimator(estimator).model_class()
        return cls.load(path, robot, device=self.results.get("config", {}).get("device", "cpu"))


def _save_figures(folder: Path, figs: dict) -> dict:
    out = {}
    for name, fig in figs.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        out[name] = atomic_write_bytes(folder / "figures" / f"{name}.png", buf.getvalue())
    return out


def _config(experiment: "Experiment", prof: Profile, config: ExperimentConfig | None, settings: Sequence[Any] | None,
            estimators: Sequence[str] | None, seeds: Sequence[int] | None = None) -> ExperimentConfig:
    cfg = config if config is not None else prof.experiment(experiment.name)
    if not isinstance(cfg, ExperimentConfig):
        raise TypeError(f"config must be an ExperimentConfig, got {type(cfg).__name__}")
    settings = as_list("settings", settings)
    estimators = as_list("estimators", estimators, "['se_fd', 'gip']")
    changes: dict[str, Any] = {} if estimators is None else {"estimators": tuple(estimators)}
    if seeds is not None:
        from .seeds import check_seeds

        changes["seeds"] = check_seeds(seeds)
    try:
        changes["settings"] = tuple(experiment.normalize(s) for s in (cfg.settings if settings is None else settings))
    except (TypeError, ValueError) as err:
        raise ValueError(f"bad settings {settings if settings is not None else cfg.settings!r} for "
                         f"{experiment.name}: {err}") from err
    return cfg.replace(**changes)


def _cached_results(folder: Path, run_key: str) -> dict | None:
    """results.json if intact, for this configuration and with its errors.npz (else None; a warning if damaged)."""
    res, problem = read_verified(folder / "results.json", folder)
    if res is not None and "errors.npz" not in res["integrity"]["files"]:
        res, problem = None, f"{folder / 'results.json'}: does not vouch for errors.npz"
    if problem is not None:
        warnings.warn(f"experiment cache: {problem}; re-assembling results.json and errors.npz from the settings",
                      RuntimeWarning, stacklevel=3)
    return res if res is not None and res.get("key") == run_key else None


def _serial(experiment: "Experiment", cfg: ExperimentConfig, bar: Any, hits: dict, store: SettingStore,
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


def _plan(experiment: "Experiment", prof: Profile, cfg: ExperimentConfig, device: str, threads: int,
          out: str | Path | None) -> tuple[dict, Path, SettingStore, dict]:
    """``(cache config, folder, store, model folders)`` of one single run (no seeds)."""
    base = experiment.cache_config(cfg, device, threads=threads)
    folder = Path(out) if out is not None else cache_root() / experiment.name / f"{prof.name}-{config_key(base)}"
    store = SettingStore(folder, base)
    model_dirs = {s: store.model_dir(experiment.label(s), s) for s in experiment.model_settings(cfg)}
    return base, folder, store, model_dirs


def run_experiment(
    experiment: "Experiment",
    profile: str | Profile | None = None,
    *,
    settings: Sequence[Any] | None = None,
    config: ExperimentConfig | None = None,
    estimators: Sequence[str] | None = None,
    out: str | Path | None = None,
    device: str = "cpu",
    progress: bool | str = True,
    force: bool = False,
    figures: bool = True,
    workers: int | str | None = None,
    seeds: Sequence[int] | None = None,
    scheduler: str | None = None,
) -> ExperimentRun:
    """Run (or load) one experiment under a profile; the engine behind every experiment.

    Args:
        experiment: the :class:`~i2f_tutorial.experiments.base.Experiment`.
        profile: a profile name (``"paper"``, ``"smoke"``), a :class:`Profile`, or None (the
            smoke switch decides, see :func:`~i2f_tutorial.experiments.profiles.get_profile`).
        settings: override the profile's settings (DoFs or seconds).
        config: override the whole :class:`ExperimentConfig` (the profile then only names it).
        estimators: override the configuration's estimators (registered names).
        out: result folder (default: ``<cache root>/<experiment>/<profile>-<key>``).
        device: ``"cpu"`` or ``"cuda"`` (torch device of the GP models).
        progress: False (silent), True (one tqdm bar over the settings; its label says which
            setting and estimator is being fitted) or ``"all"`` (plus the models' per-joint bars).
        force: recompute even what is cached.
        figures: also write the PNG figures.
        workers: processes computing settings side by side (:mod:`~i2f_tutorial.experiments.parallel`):
            a positive integer, ``"auto"`` (one per core, as memory allows) or None (the profile's
            :attr:`~i2f_tutorial.experiments.profiles.Profile.workers`). With more than one, every
            setting is computed with one torch thread (recorded in the key, so the cache entries do
            not depend on the machine's core count).
        seeds: repeat the experiment over these seeds (override ``config.seeds``; see
            :mod:`~i2f_tutorial.experiments.seeds`): one cached run per seed (seed 0 is the single
            run), then their numbers combined with the mean and 95 % interval over seeds.
        scheduler: where the missing settings are computed (:func:`~i2f_tutorial.experiments.parallel.parse_scheduler`):
            None or ``"processes"`` (this process, or ``workers`` processes), ``"local:K"`` (a Dask
            ``LocalCluster`` of K single-threaded workers) or ``"dask://HOST:PORT"`` (a Dask
            cluster whose workers see the cache folder at the same path). On Dask every setting is a
            task computed with one torch thread, as in worker processes (same cache entries).
    Returns:
        An :class:`ExperimentRun`.
    Raises:
        TypeError: ``settings`` or ``estimators`` not a list (e.g. ``settings=2``), or ``config``
            not an :class:`ExperimentConfig` (nothing is written then).
        ValueError: a bad argument or configuration, e.g. ``device="cuda"`` on a torch without
            CUDA (nothing is written then).
        OSError: ``out`` is an existing file (``NotADirectoryError``) or a folder that cannot be
            written into (e.g. ``PermissionError``): found before anything is fitted.
    Warns:
        RuntimeWarning: a cached file is truncated, corrupt, missing or edited (one warning per
            damaged setting, naming the file); it is recomputed or re-assembled.
    """
    from tqdm import tqdm

    if progress not in (False, True, "all"):
        raise ValueError(f"progress must be False, True or 'all', got {progress!r}")
    prof = profile if isinstance(profile, Profile) else get_profile(profile)
    check_device(device)
    n_workers = resolve_workers(prof.workers if workers is None else workers, device)
    on_dask = parse_scheduler(scheduler)[0] != "processes"
    cfg = _config(experiment, prof, config, settings, estimators, seeds)
    experiment.validate(cfg)
    if cfg.seeds:
        return _run_seeds(experiment, prof, cfg, out=out, device=device, progress=progress, force=force,
                          figures=figures, workers=workers, scheduler=scheduler)
    threads = WORKER_THREADS if n_workers > 1 or on_dask else torch.get_num_threads()
    base, folder, store, model_dirs = _plan(experiment, prof, cfg, device, threads, out)
    check_folder(folder, probe=False)
    clean_stale(folder)
    # results_version: bumped when assemble() writes a new block, so results.json is re-assembled from the
    # cached settings (the folder key, and so every setting's file, stays)
    version = getattr(experiment, "results_version", 0)
    run_key = config_key({**base, "settings": list(cfg.settings), **({"results_version": version} if version else {})})
    kw = dict(experiment=experiment.name, profile=prof.name, folder=folder, config=cfg, model_dirs=model_dirs,
              definition=experiment)

    # what is cached and intact (reads only: a complete read-only cache still serves)
    hits = {} if force else {s: hit for s in cfg.settings
                             if (hit := store.load(experiment.label(s), s, models=s in model_dirs)) is not None}
    if not force:
        cached = _cached_results(folder, run_key)
        if cached is not None and len(hits) == len(cfg.settings):
            figs = {p.stem: p for p in sorted((folder / "figures").glob("*.png"))}
            return ExperimentRun(results=cached, errors=read_npz(folder / "errors.npz"), computed=[],
                                 loaded=list(cfg.settings), from_cache=True, figures=figs, **kw)
    check_folder(folder)  # writable: found now, not after the first fit

    t_start = time.perf_counter()
    per, arrays, computed, loaded = {}, {}, [], []
    pending = [s for s in cfg.settings if s not in hits]
    if (n_workers > 1 and len(pending) > 1) or (on_dask and pending):
        why = can_send(experiment, [get_estimator(n) for n in cfg.estimators])
        if why is None:
            where = f"on {scheduler}" if on_dask else f"in {min(n_workers, len(pending))} processes"
            wbar = tqdm(total=len(pending), desc=f"{experiment.name} [{prof.name}] {where}", unit="setting",
                        disable=not progress)
            compute_in_workers(experiment, cfg, pending, workers=n_workers, device=device, folder=folder, base=base,
                               model_dirs=model_dirs, force=force, scheduler=scheduler,
                               on_done=lambda label, sec: (wbar.update(1), wbar.set_postfix_str(f"{label} {sec:.0f} s")))
            wbar.close()
            for s in pending:  # read back what the workers sealed
                if (hit := store.load(experiment.label(s), s, models=s in model_dirs)) is not None:
                    hits[s] = hit
                    computed.append(s)
        else:
            warnings.warn(f"experiment {experiment.name}: computing the settings in this process, one after another "
                          f"(with {threads} torch thread(s), as the cache key says): {why}", RuntimeWarning, stacklevel=2)
    bar = tqdm(cfg.settings, desc=f"{experiment.name} [{prof.name}]", unit="setting",
               disable=not progress or len(computed) == len(cfg.settings))
    saved_threads = torch.get_num_threads()
    if threads != saved_threads:
        torch.set_num_threads(threads)
    try:
        per, arrays = _serial(experiment, cfg, bar, hits, store, model_dirs, force, device, progress, computed, loaded)
    finally:
        if threads != saved_threads:
            torch.set_num_threads(saved_threads)
    results = experiment.assemble(cfg, per)
    results.update(
        experiment=experiment.name, profile=prof.name, key=run_key,
        config={**cfg.as_dict(), "device": device, "knobs": base["knobs"], "torch_threads": base["torch_threads"]},
        version=base["version"],
        wall_s_this_call=time.perf_counter() - t_start,
        wall_s_total=float(sum(per[s]["wall_s"] for s in cfg.settings)),
    )
    write_npz(folder / "errors.npz", arrays)
    figs = {}
    if figures:
        import matplotlib

        with matplotlib.rc_context():
            figs = _save_figures(folder, experiment.plot(results, arrays))
    # last: its presence means the run completed; it vouches for errors.npz
    write_json(folder / "results.json", seal(results, {"errors.npz": file_sha256(folder / "errors.npz")}))
    return ExperimentRun(results=read_json(folder / "results.json"), errors=arrays, computed=computed, loaded=loaded,
                         from_cache=False, figures=figs, **kw)


def _run_seeds(experiment: "Experiment", prof: Profile, cfg: ExperimentConfig, *, out: str | Path | None, device: str,
               progress: bool | str, force: bool, figures: bool, workers: int | str | None,
               scheduler: str | None = None) -> ExperimentRun:
    """One cached run per seed (:func:`~i2f_tutorial.experiments.seeds.seed_config`), then their combination."""
    from .seeds import combine_seeds, seed_config

    n_workers = resolve_workers(prof.workers if workers is None else workers, device)
    on_dask = parse_scheduler(scheduler)[0] != "processes"
    pooled: list = []  # (seed, setting) computed by the pool below
    if n_workers > 1 or on_dask:  # every seed's missing settings in one pool: seeds side by side, not one after another
        jobs, owners = [], []
        for s in cfg.seeds:
            scfg = seed_config(cfg, s)
            experiment.validate(scfg)
            base, folder, store, model_dirs = _plan(experiment, prof, scfg, device, WORKER_THREADS,
                                                    None if out is None else Path(out) / f"seed{s}")
            check_folder(folder)
            clean_stale(folder)
            missing = [x for x in scfg.settings if force or store.load(experiment.label(x), x, models=x in model_dirs) is None]
            jobs += [(scfg, x, folder, base, model_dirs.get(x)) for x in missing]
            owners += [(s, x) for x in missing]
        why = (can_send(experiment, [get_estimator(n) for n in cfg.estimators]) if len(jobs) > 1 or (on_dask and jobs)
               else "one job")
        if why is None:
            from tqdm import tqdm

            where = f"on {scheduler}" if on_dask else f"in {min(n_workers, len(jobs))} processes"
            bar = tqdm(total=len(jobs), desc=f"{experiment.name} [{prof.name}] over seeds {where}", unit="setting",
                       disable=not progress)
            compute_jobs_in_workers(experiment, jobs, workers=n_workers, device=device, force=force, scheduler=scheduler,
                                    on_done=lambda label, sec: (bar.update(1), bar.set_postfix_str(f"{label} {sec:.0f} s")))
            bar.close()
            force = False  # computed just now: the runs below load them
            pooled = owners
    runs: dict[int, ExperimentRun] = {}
    for s in cfg.seeds:
        runs[s] = run_experiment(experiment, prof, config=seed_config(cfg, s),
                                 out=None if out is None else Path(out) / f"seed{s}", device=device, progress=progress,
                                 force=force, figures=figures, workers=workers,
                                 scheduler=scheduler)
    base = {"experiment": experiment.name, "seeds": list(cfg.seeds), "runs": [runs[s].results["key"] for s in cfg.seeds]}
    run_key = config_key(base)
    folder = Path(out) if out is not None else cache_root() / experiment.name / f"{prof.name}-seeds-{run_key}"
    check_folder(folder, probe=False)
    kw = dict(experiment=experiment.name, profile=prof.name, folder=folder, config=cfg, model_dirs={},
              definition=experiment, seed_runs=runs)
    computed = pooled + [(s, x) for s in cfg.seeds for x in runs[s].computed]
    loaded = [(s, x) for s in cfg.seeds for x in runs[s].loaded if (s, x) not in pooled]
    cached = None if force else _cached_results(folder, run_key)
    if cached is not None and not computed:
        figs = {p.stem: p for p in sorted((folder / "figures").glob("*.png"))}
        return ExperimentRun(results=cached, errors={}, computed=[], loaded=loaded, from_cache=True, figures=figs, **kw)
    check_folder(folder)
    results = combine_seeds({s: r.results for s, r in runs.items()})
    results.update(experiment=experiment.name, profile=prof.name, key=run_key,
                   config={**cfg.as_dict(), "device": device}, version=runs[cfg.seeds[0]].results["version"],
                   wall_s_total=float(sum(r.results.get("wall_s_total", 0.0) for r in runs.values())))
    write_npz(folder / "errors.npz", {})
    figs = {}
    if figures:
        import matplotlib

        with matplotlib.rc_context():
            figs = _save_figures(folder, experiment.plot_seeds(results))
    write_json(folder / "results.json", seal(results, {"errors.npz": file_sha256(folder / "errors.npz")}))
    return ExperimentRun(results=read_json(folder / "results.json"), errors={}, computed=computed, loaded=loaded,
                         from_cache=False, figures=figs, **kw)
