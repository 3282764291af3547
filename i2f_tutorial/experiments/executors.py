"""Where the settings are computed: an :class:`Executor` parsed once from ``(workers, scheduler, device)``.

:meth:`Executor.parse` gives a :class:`SerialExecutor` (this process), a :class:`ProcessExecutor`
(spawned worker processes, one BLAS thread each) or a :class:`DaskExecutor` (a Dask cluster); each
answers :attr:`~Executor.threads` (the torch thread count the cache key records) and runs jobs with
:meth:`~Executor.map`. The work of one job is :mod:`~i2f_tutorial.experiments.jobs`'.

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
stale lock is taken over on the same host, see :mod:`~i2f_tutorial.experiments.cache`), so a study
loses nothing but the killed setting's partial work.

Reaching a running Dask scheduler within a bounded time: ``distributed.Client(address, timeout=...)`` bounds the
TCP connect but not the handshake read after it (a silent server keeps it waiting for minutes; another protocol's
bytes read as a frame length of several EiB), so :func:`probe_scheduler` first reads the handshake a Dask server
sends on a plain socket, with one deadline, and :func:`connect_client` then makes the client with the time left
and waits as long for a first worker. Every failure is a ``ValueError`` that names the address and how to start a
scheduler.
"""
from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import re
import socket
import struct
import sys
import threading
import time
import uuid
import warnings
from typing import TYPE_CHECKING, Any, Callable, Iterator

from .jobs import WORKER_THREADS, collect, compute_one, init_worker, job_bytes

if TYPE_CHECKING:
    from .jobs import ExperimentHooks

__all__ = ["WORKER_THREADS", "SCHEDULER_FORMS", "CONNECT_TIMEOUT_S", "HOW_TO_START", "probe_scheduler",
           "connect_client", "parse_scheduler", "dask_client",
           "resolve_workers", "Executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor"]

#: Memory a worker may need at the paper's sizes (one N = 10,000 kernel matrix and its factor).
_WORKER_GIB = 2.5

#: The accepted forms of ``scheduler`` (:func:`parse_scheduler`).
SCHEDULER_FORMS = ("processes", "local:K", "dask://HOST:PORT", "tcp://HOST:PORT")
#: Seconds to wait for a Dask scheduler to accept the connection and send its handshake before the run
#: fails (:func:`probe_scheduler`), and as long again for a first worker.
CONNECT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"^(?:dask|tcp)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")

#: How to start what the runner needs, appended to every connection error.
HOW_TO_START = ("start a scheduler with `dask-scheduler` (it listens on port 8786) and workers with "
                "`dask-worker tcp://HOST:8786`, then pass --scheduler dask://HOST:8786 "
                "(scheduler='dask://HOST:8786'), or use 'local:K' for K workers on this machine")

#: A Dask handshake is a few hundred bytes; a first frame length above this is another protocol.
_MAX_HANDSHAKE = 1 << 20
_Q = struct.Struct("Q")  # distributed.comm.tcp's frame-length format (native byte order)


def _fail(scheduler: str, address: str, what: str) -> ValueError:
    return ValueError(f"cannot reach the Dask scheduler at {scheduler} ({address}): {what}; {HOW_TO_START}")


def _read_exactly(sock: socket.socket, n: int, deadline: float) -> bytes:
    """``n`` bytes from ``sock`` before ``deadline`` (``time.monotonic``); fewer if the peer closes."""
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        chunk = sock.recv(min(n - len(buf), 65536))
        if not chunk:
            break
        buf += chunk
    return bytes(buf)


def probe_scheduler(address: str, timeout: float, scheduler: str | None = None) -> None:
    """Check that a Dask scheduler answers at ``address`` (``"tcp://HOST:PORT"``) within ``timeout`` seconds.

    Connects a plain TCP socket and reads the handshake a Dask server sends on every new connection
    (its 8-byte length, at most 1 MiB, then the packed frames); the connect and the read share one
    deadline, so a server that accepts and stays silent fails after ``timeout`` seconds, and one that
    answers another protocol fails at once. Nothing is sent; the socket is closed afterwards.

    Args:
        address: ``"tcp://HOST:PORT"``. timeout: seconds for the connect and the handshake together.
        scheduler: the address as the user wrote it (for the message; default ``address``).
    Raises:
        ValueError: nothing listens, no answer within ``timeout``, the connection closed, or an answer
            that is not Dask's handshake; the message names the address and how to start a scheduler.
    """
    shown = address if scheduler is None else scheduler
    host, _, port = address.removeprefix("tcp://").rpartition(":")
    host = host.strip("[]")
    if not address.startswith("tcp://") or not host or not port.isdigit():
        raise ValueError(f"a Dask scheduler's address must be 'tcp://HOST:PORT', got {address!r}")
    deadline = time.monotonic() + timeout
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout)
    except TimeoutError:
        raise _fail(shown, address, f"the TCP connection was not accepted within {timeout:g} s") from None
    except OSError as err:
        raise _fail(shown, address, f"cannot connect ({err.strerror or err})") from None
    with sock:
        try:
            head = _read_exactly(sock, _Q.size, deadline)
            if len(head) == _Q.size:
                (size,) = _Q.unpack(head)
                if not _Q.size <= size <= _MAX_HANDSHAKE:
                    raise _fail(shown, address, f"the server there answered {head!r}, which is not Dask's protocol "
                                                "(is it another service, e.g. the Dask dashboard's HTTP port 8787?)")
                body = _read_exactly(sock, size, deadline)
                n_frames = _Q.unpack_from(body)[0] if len(body) >= _Q.size else 0
                if len(body) == size and 1 <= n_frames <= 64 and _Q.size * (1 + n_frames) <= size:
                    return
                if len(body) == size:
                    raise _fail(shown, address, "the server there answered, but not with Dask's handshake "
                                                "(is it another service?)")
        except TimeoutError:
            raise _fail(shown, address, f"the server accepted the TCP connection but sent no Dask handshake within "
                                        f"{timeout:g} s (a firewall, a TLS port or another service?)") from None
        except OSError as err:
            raise _fail(shown, address, f"the connection failed during the handshake ({err.strerror or err})") from None
    raise _fail(shown, address, "the server closed the connection before a complete Dask handshake")


def connect_client(address: str, timeout: float, scheduler: str | None = None) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` with at least one worker, within about ``timeout`` s.

    :func:`probe_scheduler` first; then the client is made with the time left, in a helper thread
    that is abandoned at the deadline (its connection attempt ends with its own timeout), and it
    waits for a first worker as long again.

    Raises:
        ValueError: no scheduler answers (see :func:`probe_scheduler`), the client does not connect in
            time, or the scheduler has no worker within ``timeout`` seconds; each naming the address.
    """
    from distributed import Client

    shown = address if scheduler is None else scheduler
    deadline = time.monotonic() + timeout
    probe_scheduler(address, timeout, shown)
    left = max(deadline - time.monotonic(), 1.0)
    box: dict[str, Any] = {}

    def make() -> None:
        try:
            box["client"] = Client(address, timeout=f"{left}s")
        except BaseException as err:  # noqa: BLE001 - handed to the caller below
            box["error"] = err

    thread = threading.Thread(target=make, name="i2f-dask-connect", daemon=True)
    thread.start()
    thread.join(left + 1.0)
    if thread.is_alive():
        raise _fail(shown, address, f"the scheduler answered but the client did not connect within {timeout:g} s")
    if "error" in box:
        err = box["error"]
        raise _fail(shown, address, f"{type(err).__name__}: {' '.join(str(err).split())}") from None
    client = box["client"]
    try:
        client.wait_for_workers(1, timeout=timeout)
    except BaseException as err:  # TimeoutError (distributed's WorkerStartTimeoutError), or an interrupt
        client.close()
        if not isinstance(err, Exception):
            raise
        raise ValueError(f"the Dask scheduler at {shown} ({address}) has no worker (none joined within {timeout:g} s): "
                         f"start workers with `dask-worker {address}` on machines that share the cache folder") from None
    return client



def parse_scheduler(scheduler: str | None) -> tuple[str, Any]:
    """Where the settings are computed: ``("processes", None)``, ``("local", K)`` or ``("dask", "tcp://HOST:PORT")``.

    Args:
        scheduler: None or ``"processes"`` (this process, or a pool of ``workers`` processes: today's
            default), ``"local:K"`` (a Dask ``LocalCluster`` of K single-threaded workers here),
            ``"dask://HOST:PORT"`` or ``"tcp://HOST:PORT"`` (a running Dask scheduler).
    Raises:
        ValueError: any other value, naming the accepted forms; ``local:K`` with K above
            ``max(64, 4 * os.cpu_count())`` (K processes on this machine).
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
        limit = max(64, 4 * (os.cpu_count() or 1))
        if k > limit:  # each worker is a process importing torch: thousands would exhaust the machine
            raise ValueError(f"scheduler 'local:K' starts K worker processes on this machine; K must be at most "
                             f"{limit} (4 per CPU core, at least 64), got {scheduler!r}")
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
        ValueError: a malformed ``scheduler``, a scheduler that does not accept the connection and send
            Dask's handshake within :data:`CONNECT_TIMEOUT_S` (a silent or non-Dask server included),
            or one without a worker (:func:`connect_client`; the
            message names the address and how to start a scheduler).
    """
    kind, arg = parse_scheduler(scheduler)
    if kind == "processes":
        raise ValueError(f"dask_client needs 'local:K' or a scheduler address, got {scheduler!r}")
    with _client(kind, arg, scheduler) as client:
        yield client


@contextlib.contextmanager
def _client(kind: str, arg: Any, scheduler: str) -> Iterator[Any]:
    """:func:`dask_client` of a parsed scheduler: ``("local", K)`` or ``("dask", address)``."""
    from distributed import Client, LocalCluster

    cluster = None
    if kind == "local":
        env = {var: str(WORKER_THREADS) for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        cluster = LocalCluster(n_workers=arg, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, env=env)
        client = Client(cluster)
    else:
        client = connect_client(arg, CONNECT_TIMEOUT_S, scheduler)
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




class Executor:
    """Where the missing settings of a run are computed, chosen once (:meth:`parse`).

    Attributes:
        device: the torch device of the models.
        parallel: False for this process (:class:`SerialExecutor`), True for workers elsewhere.
    """

    parallel: bool = False

    def __init__(self, device: str = "cpu") -> None:
        self.device = device

    @staticmethod
    def check(workers: int | str | None, scheduler: str | None) -> tuple[str, Any]:
        """Check the forms of ``workers`` (None: the profile's) and ``scheduler`` without choosing;
        returns the parsed scheduler (:func:`parse_scheduler`, for :meth:`parse`).

        Raises:
            ValueError: not a positive integer or ``"auto"``, or not a form of :data:`SCHEDULER_FORMS`.
        """
        if workers is not None:
            resolve_workers(workers, "cpu")
        return parse_scheduler(scheduler)

    @staticmethod
    def parse(workers: int | str, scheduler: str | None, device: str = "cpu", *,
              parsed: tuple[str, Any] | None = None) -> "Executor":
        """The executor of ``scheduler`` (:func:`parse_scheduler`, unless ``parsed`` is its result): a Dask
        one for ``local:K`` or an address; else a pool of ``workers`` processes (:func:`resolve_workers`;
        one on a GPU: this process).

        Raises:
            ValueError: a malformed ``workers`` or ``scheduler``.
        """
        kind, arg = parse_scheduler(scheduler) if parsed is None else parsed
        n = resolve_workers(workers, device)
        if kind != "processes":
            return DaskExecutor(scheduler, device, parsed=(kind, arg))
        return ProcessExecutor(n, device) if n > 1 else SerialExecutor(device)

    @property
    def threads(self) -> int:
        """torch threads each setting is computed with (recorded in the cache key): one off this process."""
        return WORKER_THREADS

    def worth(self, n_jobs: int) -> bool:
        """Whether ``n_jobs`` missing settings are sent to the workers (else they run in this process)."""
        return False

    def where(self, n_jobs: int) -> str:
        """Words for the progress bar: where ``n_jobs`` settings run."""
        return "in this process"

    def map(self, experiment: "ExperimentHooks", jobs: list, *, force: bool = False,
            on_done: Callable[[str, float], Any] | None = None) -> None:
        """Compute ``(cfg, setting, folder, base, model_dir)`` jobs of one experiment (possibly of several
        configurations: the seeds of a study), costliest first; each is sealed in its cache folder.

        Args:
            force: recompute a setting even if another run has stored it meanwhile.
            on_done: optional callback ``on_done(label, seconds)`` as each setting finishes.
        Raises:
            whatever a setting's computation raised (the other jobs are cancelled).
        """
        self.map_many([(experiment, jobs)], force=force, on_done=on_done)

    def map_many(self, groups: list[tuple["ExperimentHooks", list]], *, force: bool = False, interleave: bool = False,
                 on_done: Callable[[str, float], Any] | None = None) -> None:
        """:meth:`map` over the jobs of several experiments in one pool: the groups in order, each one's
        costliest first, so a worker that finishes one run's last setting starts the next run's first;
        ``interleave``: the groups' costliest jobs first, then their second costliest, and so on (for a few
        groups of a few long jobs each, whose costs no common scale compares)."""
        raise NotImplementedError(f"{type(self).__name__} computes in the runner's process")

    def _payloads(self, groups: list, force: bool, interleave: bool = False) -> tuple[list[bytes], list[str]]:
        per = [job_bytes(experiment, jobs, device=self.device, force=force) for experiment, jobs in groups if jobs]
        if interleave:  # round robin over the groups, each in its own costliest-first order
            rounds = max((len(p) for p, _ in per), default=0)
            order = [(p[i], lab[i]) for i in range(rounds) for p, lab in per if i < len(p)]
        else:
            order = [(x, y) for p, lab in per for x, y in zip(p, lab)]
        return [x for x, _ in order], [y for _, y in order]


class SerialExecutor(Executor):
    """This process, one setting after another, with torch's current thread count."""

    @property
    def threads(self) -> int:
        """``torch.get_num_threads()``."""
        import torch

        return torch.get_num_threads()


class ProcessExecutor(Executor):
    """A pool of ``workers`` spawned processes with one BLAS thread each (see the module docstring)."""

    parallel = True

    def __init__(self, workers: int, device: str = "cpu") -> None:
        super().__init__(device)
        self.workers = int(workers)

    def worth(self, n_jobs: int) -> bool:
        """More than one job, and a main module a spawned worker can re-import (else a ``RuntimeWarning``
        says why, and the jobs are computed in this process)."""
        if n_jobs <= 1:
            return False
        main = getattr(sys.modules.get("__main__"), "__file__", None)
        if main is not None and not os.path.isfile(main):
            warnings.warn(f"experiments: computing in this process, not in {self.workers} worker processes: a spawned "
                          f"worker re-imports the main module, and {main!r} is not a file (a script read from standard "
                          "input?); save the script to a file to run it in parallel", RuntimeWarning, stacklevel=3)
            return False
        return True

    def where(self, n_jobs: int) -> str:
        """``"in K processes"``."""
        return f"in {min(self.workers, n_jobs)} processes"

    def map_many(self, groups: list[tuple["ExperimentHooks", list]], *, force: bool = False, interleave: bool = False,
                 on_done: Callable[[str, float], Any] | None = None) -> None:
        """See :meth:`Executor.map_many`."""
        from concurrent.futures import ProcessPoolExecutor, as_completed

        payloads, _ = self._payloads(groups, force, interleave)
        if not payloads:
            return
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(self.workers, len(payloads)), mp_context=ctx, initializer=init_worker,
                                 initargs=(WORKER_THREADS, os.getpid())) as pool:
            futures = [pool.submit(compute_one, job) for job in payloads]
            collect(futures, as_completed, lambda: [fut.cancel() for fut in futures], on_done)


class DaskExecutor(Executor):
    """One Dask task per setting on ``scheduler`` (``"local:K"`` or a scheduler's address), one torch thread each."""

    parallel = True

    def __init__(self, scheduler: str, device: str = "cpu", *, parsed: tuple[str, Any] | None = None) -> None:
        super().__init__(device)
        self.scheduler = scheduler
        self._parsed = parse_scheduler(scheduler) if parsed is None else parsed
        if self._parsed[0] == "processes":
            raise ValueError(f"a DaskExecutor needs 'local:K' or a scheduler address, got {scheduler!r}")

    def worth(self, n_jobs: int) -> bool:
        """Any job."""
        return n_jobs > 0

    def where(self, n_jobs: int) -> str:
        """``"on <scheduler>"``."""
        return f"on {self.scheduler}"

    def map_many(self, groups: list[tuple["ExperimentHooks", list]], *, force: bool = False, interleave: bool = False,
                 on_done: Callable[[str, float], Any] | None = None) -> None:
        """See :meth:`Executor.map_many`; submitted in that order (Dask's priorities keep it)."""
        from distributed import as_completed

        payloads, labels = self._payloads(groups, force, interleave)
        if not payloads:
            return
        with _client(*self._parsed, self.scheduler) as client:
            tag = uuid.uuid4().hex[:8]
            futures = [client.submit(compute_one, job, key=f"i2f-{label}-{tag}-{i}", pure=False,
                                     priority=len(payloads) - i)
                       for i, (job, label) in enumerate(zip(payloads, labels))]
            collect(futures, as_completed, lambda: client.cancel(futures), on_done)
