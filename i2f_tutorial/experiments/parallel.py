"""Settings computed in worker processes or on Dask: the former name of :mod:`~i2f_tutorial.experiments.executors`.

Kept so that ``experiments.parallel.parse_scheduler``, ``resolve_workers``, ``can_send``,
``WORKER_THREADS`` and the rest keep working; new code imports
:mod:`~i2f_tutorial.experiments.executors` (where the settings run, :class:`Executor`) and
:mod:`~i2f_tutorial.experiments.jobs` (the work of one setting).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from .executors import (CONNECT_TIMEOUT_S, SCHEDULER_FORMS, DaskExecutor, Executor, ProcessExecutor, SerialExecutor,
                        dask_client, parse_scheduler, resolve_workers)
from .jobs import WORKER_THREADS, can_send, compute_and_save

__all__ = ["WORKER_THREADS", "SCHEDULER_FORMS", "CONNECT_TIMEOUT_S", "parse_scheduler", "dask_client",
           "resolve_workers", "can_send", "compute_and_save", "compute_in_workers", "compute_jobs_in_workers", "Executor", "SerialExecutor", "ProcessExecutor",
           "DaskExecutor"]


def compute_jobs_in_workers(experiment: Any, jobs: list, *, workers: int, device: str, force: bool = False,
                            on_done: Callable[[str, float], Any] | None = None, scheduler: str | None = None) -> None:
    """``(cfg, setting, folder, base, model_dir)`` jobs in ``workers`` processes, or on a Dask ``scheduler``
    (:meth:`Executor.map <i2f_tutorial.experiments.executors.Executor.map>`)."""
    executor = Executor.parse(workers, scheduler, device)
    if not executor.parallel:
        executor = ProcessExecutor(workers, device)
    executor.map(experiment, jobs, force=force, on_done=on_done)


def compute_in_workers(experiment: Any, cfg: Any, settings: list, *, workers: int, device: str, folder: Path,
                       base: dict, model_dirs: dict, force: bool = False,
                       on_done: Callable[[str, float], Any] | None = None, scheduler: str | None = None) -> None:
    """The ``settings`` of one configuration: :func:`compute_jobs_in_workers`."""
    compute_jobs_in_workers(experiment, [(cfg, s, folder, base, model_dirs.get(s)) for s in settings], workers=workers,
                            device=device, force=force, on_done=on_done, scheduler=scheduler)
