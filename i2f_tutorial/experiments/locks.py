"""Per-setting lock files and the clean-up of what a killed run leaves behind.

Two runs into the same folder must not both fit the same setting: the runner holds a
:class:`FileLock` (``settings/<label>-<key>.lock``) while it computes a setting. The lock is
created with ``os.open(..., O_CREAT | O_EXCL)`` and holds ``<pid>``, the host name and the time;
a second run waits until it is gone and then reuses the finished setting. A lock whose process
is dead (same host) is *stale*: it is taken over, under a short-lived guard file
(``<lock>.break``) so that two waiters never remove each other's fresh lock. A lock written by
another host (a Dask worker elsewhere, sharing the cache folder) cannot have its pid checked: its
holder refreshes the file's modification time every :data:`HEARTBEAT_S` seconds while it computes,
and a lock from another host that has not been refreshed for :data:`REMOTE_STALE_S` seconds is
stale (its worker died or lost the shared folder), so Dask's retry of the task on another worker
takes it over.

:func:`clean_stale` removes at the start of a run what a killed one left: temporaries of the
atomic writes (``.<name>.tmp-<pid>``, see :func:`~i2f_tutorial.experiments.cache.atomic_write_bytes`)
whose process is dead or which are older than :data:`STALE_TMP_S`, stale locks and orphan guards.
"""
from __future__ import annotations

import os
import re
import socket
import threading
import time
from pathlib import Path
from typing import Any, Callable

__all__ = ["STALE_TMP_S", "HEARTBEAT_S", "REMOTE_STALE_S", "pid_alive", "lock_owner", "FileLock", "clean_stale"]

#: A temporary older than this (seconds) is stale even if a process with its pid is alive (pid reuse).
STALE_TMP_S = 600.0
#: A lock or guard file without a readable owner is stale once older than this (its writer died
#: between creating and filling it).
_UNREADABLE_GRACE_S = 30.0
#: Seconds between two refreshes of a held lock's modification time (its heartbeat).
HEARTBEAT_S = 20.0

#: A lock of another host is stale once its heartbeat has stopped for this many seconds (15 missed beats:
#: generous, since the hosts' clocks and a shared file system's times may differ by a few seconds).
REMOTE_STALE_S = 300.0

_TMP = re.compile(r"^\..+\.tmp-(\d+)$")


def pid_alive(pid: int) -> bool:
    """Whether a process with id ``pid`` exists on this machine (``os.kill(pid, 0)``; a zombie counts as dead).

    Where that cannot be checked (Windows, where signal 0 is not a probe) every pid counts as alive.
    """
    if pid <= 0:
        return False
    if os.name == "nt":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):  # exists, owned by another user (or not checkable: assume alive)
        return True
    try:  # Linux: a zombie (killed, not yet reaped) is dead
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _age(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return 0.0


def lock_owner(path: str | Path) -> dict[str, Any] | None:
    """``{"pid", "host", "time"}`` written in a lock file, or None if it is missing or unreadable."""
    try:
        fields = Path(path).read_text().split()
        return {"pid": int(fields[0]), "host": fields[1], "time": float(fields[2])}
    except (OSError, ValueError, IndexError):
        return None


def _is_stale(path: Path, owner: dict[str, Any] | None) -> bool:
    if owner is None:
        return path.exists() and _age(path) > _UNREADABLE_GRACE_S
    if owner["host"] != socket.gethostname():  # no pid to check: the heartbeat
        return _age(path) > REMOTE_STALE_S
    return not pid_alive(owner["pid"])


def _break(path: Path, seen: str | None) -> bool:
    """Remove the stale lock ``path`` if it still has the content ``seen``; True if removed."""
    guard = path.with_name(path.name + ".break")
    try:
        fd = os.open(guard, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        if _age(guard) > _UNREADABLE_GRACE_S:  # its breaker died: drop the guard, retry later
            guard.unlink(missing_ok=True)
        return False
    try:
        try:
            now = path.read_text()
        except OSError:
            return False
        if now == (seen or "") or (seen is None and not now.strip()):
            path.unlink(missing_ok=True)
            return True
        return False
    finally:
        os.close(fd)
        guard.unlink(missing_ok=True)


class FileLock:
    """An inter-process lock held by the existence of a file (``O_CREAT | O_EXCL``).

    Use as a context manager (``with FileLock(path, on_wait=...) as lock:``): entering waits until
    the lock is free (or stale, then taken over); :attr:`waited` says whether another process held
    it. While held, a daemon thread refreshes the file's modification time every ``heartbeat_s``
    seconds (how other hosts tell a live holder from a dead one). Leaving removes the file if it is
    still this process's.

    Args:
        path: the lock file.
        poll_s: seconds between two tries while another process holds the lock.
        timeout_s: give up after this many seconds (None: wait as long as it takes).
        on_wait: called once with the owner (``{"pid", "host", "time"}`` or None) when waiting starts.
        heartbeat_s: seconds between two refreshes of the held lock's modification time.
    """

    def __init__(self, path: str | Path, *, poll_s: float = 0.5, timeout_s: float | None = None,
                 on_wait: Callable[[dict | None], Any] | None = None, heartbeat_s: float = HEARTBEAT_S):
        self.path = Path(path)
        self.heartbeat_s = float(heartbeat_s)
        self._beat: threading.Event | None = None
        self.poll_s = poll_s
        self.timeout_s = timeout_s
        self.on_wait = on_wait
        self.waited = False
        self.took_over = False
        self._content: str | None = None

    def acquire(self) -> "FileLock":
        """Wait for the lock, then hold it.

        Raises:
            TimeoutError: not acquired within ``timeout_s``.
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        content = f"{os.getpid()} {socket.gethostname()} {time.time():.3f}\n"
        t0 = time.monotonic()
        while True:
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pass
            else:
                with os.fdopen(fd, "w") as fh:
                    fh.write(content)
                self._content = content
                self._start_heartbeat()
                return self
            try:
                seen: str | None = self.path.read_text()
            except FileNotFoundError:
                continue  # released meanwhile: try again at once
            except OSError:
                seen = None
            owner = lock_owner(self.path) if seen else None
            if _is_stale(self.path, owner) and _break(self.path, seen):
                self.took_over = True
                continue
            if not self.waited:
                self.waited = True
                if self.on_wait is not None:
                    self.on_wait(owner)
            if self.timeout_s is not None and time.monotonic() - t0 > self.timeout_s:
                raise TimeoutError(f"lock {self.path} is still held by {owner} after {self.timeout_s:g} s")
            time.sleep(self.poll_s)

    def _start_heartbeat(self) -> None:
        stop = self._beat = threading.Event()

        def beat() -> None:
            while not stop.wait(self.heartbeat_s):
                try:
                    os.utime(self.path)
                except OSError:  # removed (taken over as stale) or the folder is gone: nothing to refresh
                    return

        threading.Thread(target=beat, name=f"heartbeat {self.path.name}", daemon=True).start()

    def release(self) -> None:
        """Remove the lock file if it is still this process's (a no-op otherwise)."""
        if self._beat is not None:
            self._beat.set()
            self._beat = None
        if self._content is None:
            return
        try:
            if self.path.read_text() == self._content:
                self.path.unlink()
        except OSError:
            pass
        self._content = None

    def __enter__(self) -> "FileLock":
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


def clean_stale(folder: str | Path, max_age_s: float = STALE_TMP_S) -> list[Path]:
    """Remove what killed runs left in an experiment folder; returns the removed paths.

    Looks only in the folders the cache writes (``folder``, ``settings/``, ``figures/``,
    ``models/*/``): temporaries ``.<name>.tmp-<pid>`` whose pid is dead or that are older than
    ``max_age_s``, locks whose process is dead (same host) or whose heartbeat stopped
    :data:`REMOTE_STALE_S` ago (another host), and guard files older than 30 s.
    Files that cannot be removed (a read-only folder) are left alone.
    """
    folder = Path(folder)
    dirs = [folder, folder / "settings", folder / "figures"]
    try:
        dirs += [d for d in (folder / "models").iterdir() if d.is_dir()]
    except OSError:
        pass
    removed = []
    for d in dirs:
        try:
            entries = list(d.iterdir())
        except OSError:
            continue
        for p in entries:
            m = _TMP.match(p.name)
            if m:
                stale = not pid_alive(int(m.group(1))) or _age(p) > max_age_s
            elif p.name.endswith(".lock.break"):
                stale = _age(p) > _UNREADABLE_GRACE_S
            elif p.name.endswith(".lock"):
                try:
                    seen: str | None = p.read_text()
                except OSError:
                    seen = None
                stale = _is_stale(p, lock_owner(p)) and _break(p, seen)
                if stale:
                    removed.append(p)
                continue
            else:
                continue
            if stale:
                try:
                    p.unlink()
                    removed.append(p)
                except OSError:
                    pass
    return removed
