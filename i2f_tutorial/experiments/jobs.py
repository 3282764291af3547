"""The work of one setting, wherever it runs (in this process, a worker process or a Dask task), and
:class:`ExperimentHooks`, what the runner and the executors call on an experiment.

:func:`compute_and_save` is the step the serial runner and every worker share; :func:`compute_one` is
what a worker runs for one pickled job (:func:`job_bytes`): it re-registers the parent's kernels and
estimators, takes the setting's lock, computes and seals the setting in the cache. :func:`can_send`
says whether an experiment can be sent to workers at all. The executors
(:mod:`~i2f_tutorial.experiments.executors`) decide where the jobs run.
"""
from __future__ import annotations

import os
import pickle
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol

if TYPE_CHECKING:
    import numpy as np

    from ..data import Dataset
    from ..robots import Robot
    from .profiles import ExperimentConfig

__all__ = ["ExperimentHooks", "WORKER_THREADS", "can_send", "kernel_classes", "init_worker", "compute_one",
           "compute_and_save", "job_bytes", "collect"]

#: torch threads of each worker process (part of the cache key of a parallel run).
WORKER_THREADS = 1

_CONTEXTS: dict[str, Any] = {}  # per worker: the experiments' prepared contexts, by cache key (the last few)
_MAX_CONTEXTS = 3


class ExperimentHooks(Protocol):
    """What the runner and the executors call on an experiment (:class:`~i2f_tutorial.experiments.Experiment`).

    A protocol, so that the runner and the executors name what they call without importing the
    experiments' base class (which imports the runner)."""

    name: str
    setting_type: Callable[[str], Any]
    fits_models: bool
    results_version: int

    def normalize(self, setting: Any) -> Any:
        """The canonical value of a setting."""

    def label(self, setting: Any) -> str:
        """File label of a setting."""

    def validate(self, cfg: ExperimentConfig) -> None:
        """Check a configuration."""

    def before_run(self, cfg: ExperimentConfig, request: Any) -> None:
        """Work before the run (a derived experiment runs its sources)."""

    def cache_config(self, cfg: ExperimentConfig, device: str, *, threads: int | None = None) -> dict:
        """The cache key's content."""

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """Relative cost of a setting."""

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """The settings whose models are saved."""

    def robot(self, cfg: ExperimentConfig, setting: Any = None) -> "Robot":
        """The robot of a setting."""

    def datasets(self, cfg: ExperimentConfig, robot: "Robot", setting: Any = None,
                 context: Any = None) -> tuple["Dataset", "Dataset"]:
        """The data of a setting."""

    def prepare(self, cfg: ExperimentConfig) -> Any:
        """Context shared by the settings."""

    def compute(self, cfg: ExperimentConfig, setting: Any, context: Any, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Numbers and arrays of one setting."""

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` from the per-setting numbers."""

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict:
        """Figures of a run."""

    def plot_seeds(self, results: dict) -> dict:
        """Figures of a run over seeds."""



def can_send(experiment: "ExperimentHooks", estimators: list) -> str | None:
    """Why the experiment cannot be sent to worker processes (None: it can).

    A spawned worker imports the library afresh: an experiment or estimator defined in a
    notebook or a script's ``__main__`` does not exist there, and a lambda kernel cannot be pickled.
    """
    objs = [experiment, *estimators, *kernel_classes(estimators).values(), *[e.kernel for e in estimators]]
    for obj in objs:
        mod = getattr(obj, "__module__", None) or type(obj).__module__
        if mod == "__main__":
            return f"{obj!r} is defined in __main__ (a notebook or script), which worker processes cannot import"
    try:
        pickle.dumps(objs)
    except Exception as err:  # noqa: BLE001 - any pickling failure means: compute in this process
        return f"it cannot be pickled ({err})"
    return None


def kernel_classes(estimators: list) -> dict[str, type]:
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


def init_worker(threads: int, parent: int) -> None:
    """Start of a worker process: end with the parent, use ``threads`` BLAS and torch threads."""
    _die_with_parent(parent)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    torch.set_num_threads(threads)


def compute_one(job: bytes) -> tuple[str, float]:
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
            while len(_CONTEXTS) >= _MAX_CONTEXTS:  # the oldest goes (a pool interleaves a few runs' settings)
                _CONTEXTS.pop(next(iter(_CONTEXTS)))
            _CONTEXTS[key] = experiment.prepare(cfg)
        numbers, _ = compute_and_save(experiment, cfg, setting, _CONTEXTS[key], store, label, model_dir, device=device)
        return label, numbers["wall_s"]


def compute_and_save(experiment: "ExperimentHooks", cfg: "ExperimentConfig", setting: Any, context: Any, store: Any,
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


def job_bytes(experiment: "ExperimentHooks", jobs: list, *, device: str, force: bool) -> tuple[list[bytes], list[str]]:
    """``(cfg, setting, folder, base, model_dir)`` jobs of one experiment, costliest first, pickled for
    :func:`compute_one` with the estimators and kernel classes they name; returns ``(payloads, labels)``."""
    from ..estimators import get_estimator

    names = list(dict.fromkeys(n for job in jobs for n in job[0].estimators))
    estimators = [get_estimator(n) for n in names]
    kernels = kernel_classes(estimators)
    order = sorted(jobs, key=lambda j: -experiment.cost(j[0], j[1]))
    payloads = [pickle.dumps((experiment, estimators, kernels, cfg, s, device, folder, base, experiment.label(s),
                              model_dir, force)) for cfg, s, folder, base, model_dir in order]
    return payloads, [experiment.label(j[1]) for j in order]


def collect(futures: list, completed: Callable, cancel: Callable[[], Any],
             on_done: Callable[[str, float], Any] | None) -> None:
    """Wait for the jobs (futures of :func:`compute_one`) as they complete (``on_done`` each); on the first error (or an interrupt)
    cancel the rest and raise it."""
    try:
        for fut in completed(futures):
            label, seconds = fut.result()
            if on_done is not None:
                on_done(label, seconds)
    except BaseException:
        cancel()
        raise
