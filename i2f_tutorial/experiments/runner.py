"""The cached runner behind every experiment (see :mod:`~i2f_tutorial.experiments.cache`).

:func:`run_experiment` takes an :class:`~i2f_tutorial.experiments.base.Experiment` and a
profile, computes the settings that are not cached yet (one file each, so an interrupted run
resumes), assembles ``results.json`` and draws the figures; :class:`ExperimentRun` is what it
returns: the numbers, the error modules, and the way to the saved models.

Before any work it checks the arguments (:mod:`~i2f_tutorial.experiments.profiles`: list
arguments, the device, a result folder it can write into) and removes what a killed run left
(:func:`~i2f_tutorial.experiments.cache.clean_stale`). It then verifies every cached file it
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
from typing import Any

import torch

from ..estimators import get_estimator
from .cache import (SettingStore, atomic_write_bytes, cache_root, clean_stale, config_key, file_sha256, read_json,
                    read_npz, read_verified, seal, write_json, write_npz)
from .executors import Executor
from .jobs import ExperimentHooks, can_send, compute_and_save
from .profiles import DEVICES, ExperimentConfig, Profile, check_folder, get_profile
from .records import ExperimentRun, RunRequest, setting_str
from .seeds import combine_seeds, seed_config

__all__ = ["ExperimentRun", "RunRequest", "run_experiment", "missing_jobs", "setting_str", "DEVICES"]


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
        request: a :class:`~i2f_tutorial.experiments.records.RunRequest`.
        **kwargs: the fields of a :class:`~i2f_tutorial.experiments.records.RunRequest` (``settings``,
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
