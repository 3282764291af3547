"""Settings computed in parallel worker processes, one BLAS thread each (used by the runner).

On few cores, independent settings run faster side by side in processes than one after another
with every thread on one setting: the hyperparameter fits are sequences of small factorizations
whose threading overhead rivals their work (measured on 2 cores: two processes with one thread
each fit 1.46x faster than one process with two threads). Each worker computes whole settings
through the same path as the serial runner (:meth:`Experiment.compute
<i2f_tutorial.experiments.base.Experiment.compute>`) under the setting's lock and saves it in the
cache before taking the next, so a killed run keeps every finished setting, and the parent only
reads the sealed files back. A worker ends with its parent (Linux ``PR_SET_PDEATHSIG``): killing
a run leaves no process computing on.

Numbers depend (at the 1e-9 level) on the thread count, which is part of the cache key: every
worker uses one thread, whatever the machine, so a parallel run on any number of cores fills the
same cache entries.

The same jobs run on a Dask (``dask.distributed``) cluster with ``scheduler="local:K"``
(a ``distributed.LocalCluster`` of K single-threaded worker processes on this machine) or
``scheduler="dask://HOST:PORT"`` (a running ``dask-scheduler``; its ``dask-worker`` processes, on
any machines, need this library installed and the cache folder at the same path, e.g. a shared
file system). Each task is one setting, computed and sealed in the cache by the worker exactly as
here; a worker that dies while it holds a task has it rescheduled by Dask on another worker (its
stale lock is taken over on the same host, see :mod:`~i2f_tutorial.experiments.locks`), so a study
loses nothing but the killed setting's partial work.
"""
from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import re
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

if TYPE_CHECKING:
    from .base import Experiment
    from .profiles import ExperimentConfig

__all__ = ["WORKER_THREADS", "SCHEDULER_FORMS", "CONNECT_TIMEOUT_S", "parse_scheduler", "dask_client",
           "resolve_workers", "can_send", "compute_in_workers", "compute_jobs_in_workers", "compute_and_save"]

#: torch threads of each worker process (part of the cache key of a parallel run).
WORKER_THREADS = 1
#: Memory a worker may need at the paper's sizes (one N = 10,000 kernel matrix and its factor).
_WORKER_GIB = 2.5

_CONTEXTS: dict[str, Any] = {}  # per worker: the experiment's prepared context, by cache key


#: The accepted forms of ``scheduler`` (:func:`parse_scheduler`).
SCHEDULER_FORMS = ("processes", "local:K", "dask://HOST:PORT", "tcp://HOST:PORT")
#: Seconds to wait for a Dask scheduler to answer before the run fails.
CONNECT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"^(?:dask|tcp)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def parse_scheduler(scheduler: str | None) -> tuple[str, Any]:
    """Where the settings are computed: ``("processes", None)``, ``("local", K)`` or ``("dask", "tcp://HOST:PORT")``.

    Args:
        scheduler: None or ``"processes"`` (this process, or a pool of ``workers`` processes: today's
            default), ``"local:K"`` (a Dask ``LocalCluster`` of K single-threaded workers here),
            ``"dask://HOST:PORT"`` or ``"tcp://HOST:PORT"`` (a running Dask scheduler).
    Raises:
        ValueError: any other value, naming the accepted forms.
    """
    if scheduler is None or scheduler == "processes":
        return "processes", None
    if not isinstance(scheduler, str):
        raise ValueError(f"scheduler must be one of {', '.join(SCHEDULER_FORMS)}, got {scheduler!r}")
    m = re.fullmatch(r"local:(\d+)", scheduler)
    if m:
        k = int(m.group(1))
        if k < 1:
            raise ValueError(f"scheduler 'local:K' needs K >= 1 workers, got {scheduler!r}")
        return "local", k
    m = _ADDRESS.match(scheduler)
    if m and 0 < int(m.group(2)) < 65536:
        return "dask", f"tcp://{m.group(1)}:{m.group(2)}"
    raise ValueError(f"scheduler must be one of {', '.join(SCHEDULER_FORMS)} (e.g. 'local:2' or "
                     f"'dask://10.0.0.5:8786'), got {scheduler!r}")


@contextlib.contextmanager
def dask_client(scheduler: str) -> Iterator[Any]:
    """A ``distributed.Client`` for ``scheduler`` (``"local:K"`` or a scheduler's address), closed on exit.

    ``local:K`` starts a ``LocalCluster`` of K worker processes with one thread each (and one BLAS
    thread: ``OMP_NUM_THREADS=1``), no dashboard, and shuts it down afterwards.

    Raises:
        ValueError: a malformed ``scheduler``, or a scheduler that does not answer within
            :data:`CONNECT_TIMEOUT_S` (the message names the address).
    """
    from distributed import Client, LocalCluster

    kind, arg = parse_scheduler(scheduler)
    if kind == "processes":
        raise ValueError(f"dask_client needs 'local:K' or a scheduler address, got {scheduler!r}")
    cluster = None
    if kind == "local":
        env = {var: str(WORKER_THREADS) for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        cluster = LocalCluster(n_workers=arg, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, env=env)
        client = Client(cluster)
    else:
        try:
            client = Client(arg, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError) as err:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler} ({arg}) within {CONNECT_TIMEOUT_S:.0f} s: "
                             f"{' '.join(str(err).split()) or type(err).__name__}; start one with `dask-scheduler` "
                             f"and `dask-worker {arg}`, or use scheduler='local:K'") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _memory_gib() -> float | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def resolve_workers(workers: int | str, device: str) -> int:
    """How many processes compute settings: ``workers`` itself, or for ``"auto"`` one per CPU core
    (as many as memory allows at about 2.5 GiB each); always 1 on a GPU.

    Raises:
        ValueError: not a positive integer or ``"auto"``.
    """
    if workers == "auto":
        n = os.cpu_count() or 1
        mem = _memory_gib()
        if mem is not None:
            n = min(n, max(1, int(mem // _WORKER_GIB)))
    elif isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer or 'auto', got {workers!r}")
    else:
        n = workers
    return 1 if device != "cpu" else n


def can_send(experiment: "Experiment", estimators: list) -> str | None:
    """Why the experiment cannot be sent to worker processes (None: it can).

    A spawned worker imports the library afresh: an experiment or estimator defined in a
    notebook or a script's ``__main__`` does not exist there, and a lambda kernel cannot be pickled.
    """
    objs = [experiment, *estimators, *_kernels(estimators).values(), *[e.kernel for e in estimators]]
    for obj in objs:
        mod = getattr(obj, "__module__", None) or type(obj).__module__
        if mod == "__main__":
            return f"{obj!r} is defined in __main__ (a notebook or script), which worker processes cannot import"
    try:
        pickle.dumps(objs)
    except Exception as err:  # noqa: BLE001 - any pickling failure means: compute in this process
        return f"it cannot be pickled ({err})"
    return None


def _kernels(estimators: list) -> dict[str, type]:
    """The registered kernel classes the estimators name (a user's kernel must reach the workers too)."""
    from ..kernels import kernel_class

    return {e.kernel: kernel_class(e.kernel) for e in estimators if isinstance(e.kernel, str)}


def _die_with_parent(parent: int) -> None:
    """Ask Linux to end this worker when its parent ends (a killed run leaves no worker computing on)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - not Linux: the pool's own checks remain
        return
    if os.getppid() != parent:  # the parent ended before the request took effect
        os._exit(1)


def _init_worker(threads: int, parent: int) -> None:
    _die_with_parent(parent)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    torch.set_num_threads(threads)


def _compute_one(job: bytes) -> tuple[str, float]:
    """Compute and store one setting (in a worker); returns (label, seconds), or (label, 0) if it was done."""
    from ..estimators import register_estimator
    from .cache import SettingStore, config_key

    from ..kernels import KERNELS, register_kernel

    import torch

    experiment, estimators, kernels, cfg, setting, device, folder, base, label, model_dir, force = pickle.loads(job)
    if torch.get_num_threads() != WORKER_THREADS:  # a Dask worker: one thread, as the cache key says
        torch.set_num_threads(WORKER_THREADS)
    for name, cls in kernels.items():  # the parent's registry entries (a user's, from an importable module)
        if KERNELS.get(name) is not cls:
            register_kernel(name, cls, replace=True)
    for est in estimators:
        register_estimator(est, replace=True)
    store = SettingStore(folder, base)
    with store.lock(label, setting):
        if not force and store.load(label, setting, warn=False, models=model_dir is not None) is not None:
            return label, 0.0  # another run finished it meanwhile
        key = config_key(base)
        if key not in _CONTEXTS:
            _CONTEXTS.clear()
            _CONTEXTS[key] = experiment.prepare(cfg)
        numbers, _ = compute_and_save(experiment, cfg, setting, _CONTEXTS[key], store, label, model_dir, device=device)
        return label, numbers["wall_s"]


def compute_and_save(experiment: "Experiment", cfg: "ExperimentConfig", setting: Any, context: Any, store: Any,
                     label: str, model_dir: Path | None, *, device: str, progress: bool = False,
                     status: Callable[[str], Any] | None = None) -> tuple[dict, dict]:
    """One setting: :meth:`Experiment.compute`, its wall time as ``numbers["wall_s"]``, sealed in ``store``.

    The step the serial runner and every worker share (the caller holds the setting's lock).
    Returns ``(numbers, arrays)``.
    """
    t0 = time.perf_counter()
    numbers, arr = experiment.compute(cfg, setting, context, device=device, progress=progress, status=status,
                                      model_dir=model_dir)
    numbers["wall_s"] = time.perf_counter() - t0
    store.save(label, setting, numbers, arr, model_dir=model_dir)
    return numbers, arr


def compute_in_workers(experiment: "Experiment", cfg: "ExperimentConfig", settings: list, *, workers: int,
                       device: str, folder: Path, base: dict, model_dirs: dict, force: bool = False,
                       on_done: Callable[[str, float], Any] | None = None, scheduler: str | None = None) -> None:
    """Compute ``settings`` in ``workers`` spawned processes (or on a Dask ``scheduler``), the costliest
    first; each is saved in the cache.

    Args:
        force: recompute a setting even if another run has stored it meanwhile.
        on_done: optional callback ``on_done(label, seconds)`` as each setting finishes.
        scheduler: see :func:`parse_scheduler` (None: the process pool).
    Raises:
        whatever a setting's computation raised (the other workers are cancelled).
    """
    compute_jobs_in_workers(experiment, [(cfg, s, folder, base, model_dirs.get(s)) for s in settings], workers=workers,
                            device=device, force=force, on_done=on_done, scheduler=scheduler)


def compute_jobs_in_workers(experiment: "Experiment", jobs: list, *, workers: int, device: str, force: bool = False,
                            on_done: Callable[[str, float], Any] | None = None, scheduler: str | None = None) -> None:
    """Compute ``(cfg, setting, folder, base, model_dir)`` jobs of one experiment, possibly of several
    configurations (the seeds of a study), in one pool of ``workers`` processes, the costliest first,
    or as tasks on a Dask cluster (``scheduler``, :func:`parse_scheduler`)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from ..estimators import get_estimator

    kind, _ = parse_scheduler(scheduler)
    if not jobs:
        return
    names = list(dict.fromkeys(n for job in jobs for n in job[0].estimators))
    estimators = [get_estimator(n) for n in names]
    kernels = _kernels(estimators)
    order = sorted(jobs, key=lambda j: -experiment.cost(j[0], j[1]))
    jobs = [pickle.dumps((experiment, estimators, kernels, cfg, s, device, folder, base, experiment.label(s),
                          model_dir, force)) for cfg, s, folder, base, model_dir in order]
    if kind != "processes":
        _compute_on_dask(scheduler, jobs, [experiment.label(j[1]) for j in order], on_done)
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(order)), mp_context=ctx, initializer=_init_worker,
                             initargs=(WORKER_THREADS, os.getpid())) as pool:
        futures = [pool.submit(_compute_one, job) for job in jobs]
        _collect(futures, as_completed, lambda: [fut.cancel() for fut in futures], on_done)


def _collect(futures: list, completed: Callable, cancel: Callable[[], Any],
             on_done: Callable[[str, float], Any] | None) -> None:
    """Wait for the jobs as they complete (``on_done`` each); on the first error (or an interrupt)
    cancel the rest and raise it."""
    try:
        for fut in completed(futures):
            label, seconds = fut.result()
            if on_done is not None:
                on_done(label, seconds)
    except BaseException:
        cancel()
        raise


def _compute_on_dask(scheduler: str, jobs: list[bytes], labels: list[str],
                     on_done: Callable[[str, float], Any] | None) -> None:
    """One Dask task per job, submitted costliest first (Dask's priorities keep that order)."""
    from distributed import as_completed

    with dask_client(scheduler) as client:
        tag = uuid.uuid4().hex[:8]
        futures = [client.submit(_compute_one, job, key=f"i2f-{label}-{tag}-{i}", pure=False, priority=len(jobs) - i)
                   for i, (job, label) in enumerate(zip(jobs, labels))]
        _collect(futures, as_completed, lambda: client.cancel(futures), on_done)
