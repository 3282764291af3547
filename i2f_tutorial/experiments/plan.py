"""What the book runs, in one list: the chapters' experiment runs per profile, and ``make reproduce``.

Every experiment run a chapter makes comes from here or from the profile
(:mod:`~i2f_tutorial.experiments.profiles`), so that :func:`reproduce` can compute them all ahead
of the book, into the same cache, and ``I2F_PROFILE=paper make book`` then renders every chapter
from that cache:

* :func:`book_runs`: each experiment's configuration, its seed study, chapter 5's low-noise
  retraining and chapter 9's Lagrangian comparisons (:func:`lagrangian_configs`), sources first;
* :func:`with_lagrangian`: an experiment's configuration with the Lagrangian estimators (LIP, LSE,
  DeLaN) instead of its own, on the same data, with the profile's knobs for them
  (:data:`LAGRANGIAN_KNOBS`);
* :func:`prefetch`: the missing settings of many runs in one pool of workers (the sources, then the
  derived experiments' setups), so that no core waits for one run's last setting;
* :func:`reproduce`: compute (or load) every run of :func:`book_runs`, resumable, one progress line
  per run, on worker processes, a Dask cluster (``scheduler``) or a GPU (``device``); checks the
  scheduler and the device before anything is computed. ``make book`` calls it for the book
  profile before the chapters, which then load every run.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TextIO

from ..estimators import get_estimator
from .base import EXPERIMENTS, DerivedExperiment, get_experiment
from .jobs import can_send
from .profiles import ExperimentConfig, Profile, check_device, get_profile

__all__ = ["BookRun", "LAGRANGIAN", "LAGRANGIAN_KNOBS", "with_lagrangian", "lagrangian_configs", "book_runs",
           "check_where", "prefetch", "reproduce"]

#: The Lagrangian kernels of chapter 9 (DeLaN joins them in the DoF sweep).
LAGRANGIAN = ("lip", "lse")

#: Profile name -> the training knobs of the Lagrangian estimators in chapter 9's comparisons (an estimator
#: absent here keeps its defaults: an evidence subset of 200 samples for LIP and LSE, 2,000 Adam steps for DeLaN).
LAGRANGIAN_KNOBS: dict[str, dict[str, dict]] = {
    "paper": {},
    "book": {"delan": {"iterations": 500}},
    "smoke": {"lip": {"n_subset": 40, "lbfgs_iterations": 10}, "lse": {"n_subset": 40, "lbfgs_iterations": 10},
              "delan": {"iterations": 40, "hidden": (16, 16), "batch_size": 128}},
}


@dataclass(frozen=True)
class BookRun:
    """One experiment run of the book.

    Attributes:
        title: what it is, for the progress lines (``"dof_sweep"``, ``"dof_sweep seeds"``, ...).
        experiment: the registered experiment's name.
        config: its configuration.
        workers: the worker processes it runs with (None: the profile's; 1 where a chapter runs one
            setting in its own process with every core, which the cache key records as a thread count).
        chapter: the chapter that shows it.
    """

    title: str
    experiment: str
    config: ExperimentConfig
    workers: int | None = None
    chapter: int = 0


def _profile(profile: str | Profile | None) -> Profile:
    return profile if isinstance(profile, Profile) else get_profile(profile)


def with_lagrangian(cfg: ExperimentConfig, names: tuple[str, ...] = LAGRANGIAN, profile: str | Profile | None = None,
                    **changes: Any) -> ExperimentConfig:
    """``cfg`` with the estimators ``names`` instead of its own: the same data, the Lagrangian models.

    Args:
        cfg: an experiment's configuration.
        names: the estimators to run (``"lip"``, ``"lse"``, ``"delan"``, or any registered one).
        profile: whose :data:`LAGRANGIAN_KNOBS` the estimators get (None: the default profile).
        **changes: other fields of the configuration to change (``settings=...``, ``options=...``).
    Raises:
        ValueError: an unknown profile.
    """
    knobs = LAGRANGIAN_KNOBS.get(_profile(profile).name, {})
    own = {e: dict(knobs[e]) for e in names if e in knobs}
    return cfg.replace(estimators=tuple(names), estimator_knobs={**cfg.estimator_knobs, **own}, **changes)


def _names(prof: Profile, name: str) -> tuple[str, ...]:
    """The Lagrangian estimators of a comparison: the study's ``estimators`` where it sets them, else LIP and LSE."""
    return tuple(prof.studies.get("lagrangian", {}).get(name, {}).get("estimators", LAGRANGIAN))


def lagrangian_configs(profile: str | Profile | None = None) -> dict[str, ExperimentConfig]:
    """Chapter 9's comparisons of the Lagrangian models, each on the data of one experiment.

    Returns:
        A dict of configurations: ``"dof_sweep_base"``, the DoF sweep it compares with (the paper's
        estimators on the :meth:`Profile.study` ``"lagrangian"`` data); ``"dof_sweep"``, LIP, LSE and
        DeLaN on those data; ``"data_efficiency"``, LIP and LSE (the study's ``estimators`` where it sets them) on the study's UR10 lengths;
        ``"seeds"``, LIP over the DoF sweep's seed study; ``"forward_use"``, SE_FD, GIP, LIP and LSE in
        the forward-use checks of one DoF-sweep setup (k-step, closed loop, MPC with GIP and LIP), on the
        study's DoF-sweep data where the profile's study has them (the book: 10 s);
        ``"real_robots"``, LIP and LSE on the real logs.
    """
    prof = _profile(profile)
    base = prof.study("lagrangian", "dof_sweep")
    fu = prof.study("lagrangian", "forward_use")
    setup = fu.settings[0]
    options = {**fu.options, "closed_loop": (setup,), "mpc": (setup,), "mpc_estimators": ("gip", "lip")}
    if "dof_sweep" in prof.studies.get("lagrangian", {}):  # the DoF sweep's models of the study, not the profile's
        options.update(profile=prof.name, source_study="lagrangian")
    return {
        "dof_sweep_base": base,
        "dof_sweep": with_lagrangian(base, (*LAGRANGIAN, "delan"), prof),
        "data_efficiency": with_lagrangian(prof.study("lagrangian", "data_efficiency"), _names(prof, "data_efficiency"),
                                           prof),
        "seeds": with_lagrangian(prof.seed_study("dof_sweep"), ("lip",), prof),
        "forward_use": with_lagrangian(fu, ("se_fd", "gip", *LAGRANGIAN), prof, settings=(setup,), options=options),
        "real_robots": with_lagrangian(prof.study("lagrangian", "real_robots"), _names(prof, "real_robots"), prof),
    }


def book_runs(profile: str | Profile | None = None) -> list[BookRun]:
    """Every experiment run the chapters make under ``profile``, the sources of a derived experiment first.

    Chapters that teach a fit also fit small models of their own, at a teaching size, in their cells;
    those are not experiment runs and are not listed.
    """
    prof = _profile(profile)
    chapter = {"dof_sweep": 4, "data_efficiency": 5, "forward_use": 6, "uncertainty": 7, "model_mismatch": 7,
               "large_data": 7, "real_robots": 8}
    runs = [BookRun(name, name, prof.experiment(name), chapter=chapter.get(name, 0))
            for name in EXPERIMENTS if name in prof.experiments]
    runs.sort(key=lambda r: isinstance(get_experiment(r.experiment), DerivedExperiment))  # sources first (stable)
    for name in prof.seed_studies:
        runs.append(BookRun(f"{name} seeds", name, prof.seed_study(name), chapter=7))
    for name in prof.studies.get("low_noise", {}):
        runs.append(BookRun(f"{name} low noise", name, prof.study("low_noise", name), chapter=5))
    titles = {"dof_sweep_base": "dof_sweep on the Lagrangian data", "seeds": "dof_sweep seeds, Lagrangian"}
    for what, cfg in lagrangian_configs(prof).items():
        experiment = "dof_sweep" if what in ("dof_sweep_base", "seeds") else what
        runs.append(BookRun(titles.get(what, f"{what}, Lagrangian"), experiment, cfg, chapter=9))
    out, seen = [], set()
    for r in runs:  # a study that is the experiment's own configuration runs once
        key = (r.experiment, repr(r.config), r.workers)
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out


def check_where(scheduler: str | None = None, device: str = "cpu", workers: int | str | None = None) -> None:
    """Check where a run would compute, before anything is computed.

    A Dask address is probed (it must answer Dask's handshake within
    :data:`~i2f_tutorial.experiments.executors.CONNECT_TIMEOUT_S`).

    Raises:
        ValueError: an unknown device or CUDA unavailable, a malformed ``workers`` or ``scheduler``,
            or a scheduler that cannot be reached (the message names it and how to start one).
    """
    from .executors import CONNECT_TIMEOUT_S, Executor, probe_scheduler

    check_device(device)
    kind, arg = Executor.check(workers, scheduler)
    if kind == "dask":
        probe_scheduler(arg, CONNECT_TIMEOUT_S, scheduler)


def prefetch(runs: list[BookRun], profile: str | Profile | None = None, *, scheduler: str | None = None,
             device: str = "cpu", workers: int | str | None = None, progress: bool = True,
             out: TextIO | None = None) -> int:
    """Compute the missing settings of many runs in one pool of workers, so that no core waits for a run's
    last setting: the sources first (every experiment that fits models, the derived runs' sources among
    them), then the derived experiments' setups. Each setting is computed and sealed exactly as its own run
    would (one torch thread per worker, the same cache key), so the runs then only load and assemble.

    Runs that compute in their own process (``BookRun.workers`` set) or that cannot be sent to workers are left
    to their own call. Nothing happens without workers (``workers=1``, or a GPU).

    Args:
        runs: the runs (:func:`book_runs`, or any list of :class:`BookRun`).
        profile: their profile. scheduler, device, workers: where they compute (as for :func:`reproduce`).
        progress: a progress bar over the settings. out: where the lines go (default: standard output).
    Returns:
        The number of settings computed (0: every one was cached).
    Raises:
        ValueError: a malformed ``workers`` or ``scheduler``; whatever a setting's computation raised.
    """
    from .executors import Executor
    from .runner import RunRequest
    from .runner import missing_jobs

    prof = _profile(profile)
    executor = Executor.parse(workers if workers is not None else prof.workers, scheduler, device)
    if not executor.parallel:
        return 0
    sources: list = []
    derived: list = []
    for r in runs:
        if r.workers is not None:
            continue
        exp = get_experiment(r.experiment)
        if isinstance(exp, DerivedExperiment):
            derived.append((exp, prof, r.config))
            sources += [(get_experiment(n), get_profile(p), c) for n, p, c in exp.source_runs(r.config)]
        else:
            sources.append((exp, prof, r.config))
    out = sys.stdout if out is None else out
    done, t0 = 0, time.perf_counter()
    for wave in (sources, derived):
        if wave is derived and derived:  # the sources' results.json and figures, as before_run would write them
            assembled = set()
            for exp, p, cfg in sources:
                if (key := (exp.name, p.name, repr(cfg))) not in assembled:
                    assembled.add(key)
                    exp.run(p, config=cfg, device=device, workers=workers, scheduler=scheduler, progress=False)
        groups, seen = [], set()
        for exp, p, cfg in wave:
            request = RunRequest(config=cfg, device=device, workers=workers, scheduler=scheduler, progress=False)
            jobs = [j for j in missing_jobs(exp, p, request) if (str(j[2]), exp.label(j[1])) not in seen]
            seen.update((str(j[2]), exp.label(j[1])) for j in jobs)
            if jobs and can_send(exp, [get_estimator(n) for n in dict.fromkeys(n for j in jobs
                                                                             for n in j[0].estimators)]) is None:
                groups.append((exp, jobs))
        n = sum(len(j) for _, j in groups)
        if not n:
            continue
        from tqdm import tqdm

        print(f"prefetch [{prof.name}]: {n} settings of {len(groups)} runs {executor.where(n)}", file=out, flush=True)
        bar = tqdm(total=n, unit="setting", disable=not progress, file=out)
        # the derived wave: a few runs of a few long setups each; round robin, so no run's longest setup comes last
        executor.map_many(groups, interleave=wave is derived,
                          on_done=lambda label, sec: (bar.update(1), bar.set_postfix_str(f"{label} {sec:.0f} s")))
        bar.close()
        for folder in {j[2] for _, jobs in groups for j in jobs}:  # re-assembled by the run's own call
            (Path(folder) / "results.json").unlink(missing_ok=True)
        done += n
    if done:
        print(f"prefetch [{prof.name}]: {done} settings in {time.perf_counter() - t0:.0f} s", file=out, flush=True)
    return done


def reproduce(profile: str | Profile | None = "paper", *, scheduler: str | None = None, device: str = "cpu",
              workers: int | str | None = None, only: tuple[str, ...] | None = None, force: bool = False,
              progress: bool = True, out: TextIO | None = None, pack: bool = True,
              run: Callable[..., Any] | None = None) -> list[tuple[BookRun, Any]]:
    """Compute (or load) every run of :func:`book_runs` into the cache; a second call loads them all.

    Each run's finished settings are sealed in the cache as they finish, so an interrupted call resumes
    where it stopped. One line per run goes to ``out`` (default: standard output) when it starts and
    when it ends (cached or computed, its wall time and folder).

    Args:
        profile: the profile (default ``"paper"``: every experiment at the paper's sizes and statistics).
        scheduler: None (worker processes), ``"local:K"`` or ``"dask://HOST:PORT"``.
        device: ``"cpu"`` or ``"cuda"`` (the GP algebra on a GPU; it keys the cache).
        workers: worker processes (None: each run's own, else the profile's).
        only: run just the runs whose experiment is one of these names (None: all).
        force: recompute what is cached.
        progress: the runner's progress bars (the lines are printed either way).
        pack: first compute every run's missing settings in one pool (:func:`prefetch`), so that the
            cores stay busy across runs; False (and with ``force``): each run with its own pool, one after another.
        run: the function that runs one experiment (default: the registered experiment's ``run``; tests pass
            a recorder).
    Returns:
        ``[(BookRun, its ExperimentRun), ...]`` in order.
    Raises:
        ValueError: an unknown profile, experiment name in ``only``, device or scheduler form, or a
            scheduler that cannot be reached: all found before anything is computed.
    """
    prof = _profile(profile)
    check_where(scheduler, device, workers)
    plan = book_runs(prof)
    if only is not None:
        names = {str(n).replace("-", "_") for n in only}
        unknown = sorted(names - {r.experiment for r in plan})
        if unknown:
            raise ValueError(f"only names experiments the {prof.name} profile does not run: {unknown}; it runs "
                             f"{sorted({r.experiment for r in plan})}")
        plan = [r for r in plan if r.experiment in names]
    out = sys.stdout if out is None else out
    t0 = time.perf_counter()
    if run is None and pack and not force:
        prefetch(plan, prof, scheduler=scheduler, device=device, workers=workers, progress=progress, out=out)
    done = []
    for i, r in enumerate(plan, 1):
        print(f"[{i}/{len(plan)}] {r.title} (chapter {r.chapter}): running", file=out, flush=True)
        t = time.perf_counter()
        call = run if run is not None else get_experiment(r.experiment).run
        result = call(prof, config=r.config, scheduler=scheduler, device=device,
                      workers=r.workers if r.workers is not None else workers, force=force, progress=progress)
        how = "cached" if getattr(result, "from_cache", False) else "computed"
        print(f"[{i}/{len(plan)}] {r.title}: {how} in {time.perf_counter() - t:.0f} s -> "
              f"{getattr(result, 'folder', '?')}", file=out, flush=True)
        done.append((r, result))
    print(f"reproduce [{prof.name}]: {len(plan)} runs in {time.perf_counter() - t0:.0f} s", file=out, flush=True)
    return done
