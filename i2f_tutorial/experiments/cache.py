"""A result cache keyed by the full configuration and the library version, that heals itself.

Layout of one experiment's folder (default ``<root>/<experiment>/<profile>-<key>``, where
``<root>`` is ``$I2F_CACHE_DIR`` or ``~/.cache/i2f-tutorial``; or the folder given by ``out``)::

    results.json            the assembled numbers (written last; "key" says for which config;
                            "integrity" holds its own checksum and that of errors.npz)
    errors.npz              per-sample acceleration-error modules of every setting (the box plots)
    figures/*.png           the figures drawn from results.json / errors.npz
    settings/<label>-<key>.json   one finished setting (one DoF, one seconds value): its numbers and,
                                  in "integrity", its own checksum and those of its .npz and models
    settings/<label>-<key>.npz    its error modules
    settings/<label>-<key>.lock   while a run computes that setting (see **Locks**)
    models/<label>-<key>/<estimator>.pt  the fitted models of the settings that keep them

**Keys.** A setting's key hashes (:func:`config_key`) everything its numbers depend on: the
configuration without the list of settings, the setting, the estimators' definitions and every
training knob of their models, the device, the library version, the cache format
(:data:`FORMAT`) and torch's intra-op thread count (``torch.get_num_threads()``: it changes the
order of floating-point reductions, hence a few figures at the 1e-9 level). A run with another
thread count is a cache miss and recomputes.

**Writes.** Every file is written to a temporary file ``.<name>.tmp-<pid>`` in the same folder
and moved into place with :func:`os.replace`, so an interrupted run never leaves a half-written
result; a setting counts as finished once its ``.json`` exists (written after its ``.npz`` and
models). A rerun with the same configuration loads finished settings and computes only the
missing ones; the temporaries of a killed run are removed at the start of the next
(:func:`clean_stale`). Two runs into one folder share the work:
a setting is computed under its lock file, and a second run waits for it and loads it.

**Integrity.** Each JSON record carries a SHA-256 checksum of its own content and of the files
it vouches for (:func:`seal`, :func:`read_verified`). On load, a truncated, corrupt, missing or
hand-edited file is reported with one ``RuntimeWarning`` naming it and what is wrong, and is
not used: its setting is recomputed, or ``results.json`` and ``errors.npz`` are re-assembled from
the settings.

**Locks.** Two runs into the same folder must not both fit the same setting: the runner holds a
:class:`FileLock` (``settings/<label>-<key>.lock``) while it computes a setting. The lock is created
with ``os.open(..., O_CREAT | O_EXCL)`` and holds ``<pid>``, the host name and the time; a second
run waits until it is gone and then reuses the finished setting. A lock whose process is dead (same
host) is *stale*: it is taken over, under a short-lived guard file (``<lock>.break``) so that two
waiters never remove each other's fresh lock. A lock written by another host (a Dask worker
elsewhere, sharing the cache folder) cannot have its pid checked: its holder refreshes the file's
modification time every :data:`HEARTBEAT_S` seconds while it computes, and a lock from another host
that has not been refreshed for :data:`REMOTE_STALE_S` seconds is stale (its worker died or lost the
shared folder), so Dask's retry of the task on another worker takes it over. :func:`clean_stale`
removes at the start of a run what a killed one left: temporaries of the atomic writes
(``.<name>.tmp-<pid>``, see :func:`atomic_write_bytes`) whose process is dead or which are older
than :data:`STALE_TMP_S`, stale locks and orphan guards.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
import socket
import threading
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["ENV_VAR", "FORMAT", "cache_root", "config_key", "atomic_write_bytes", "write_json", "read_json",
           "write_npz", "read_npz", "save_model", "file_sha256", "seal", "read_verified", "SettingStore", "STALE_TMP_S",
           "HEARTBEAT_S", "REMOTE_STALE_S", "pid_alive", "lock_owner", "FileLock", "clean_stale"]

#: Environment variable naming the cache root.
ENV_VAR = "I2F_CACHE_DIR"
#: Version of the layout and records; part of every key (2: checksums, locks, thread count in the key).
FORMAT = 2
_INTEGRITY = "integrity"


def cache_root() -> Path:
    """``$I2F_CACHE_DIR`` if set, else ``~/.cache/i2f-tutorial``."""
    env = os.environ.get(ENV_VAR, "").strip()
    return Path(env).expanduser() if env else Path.home() / ".cache" / "i2f-tutorial"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        obj = float(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _canonical(obj: Any) -> bytes:
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":")).encode()


def config_key(config: dict, length: int = 12) -> str:
    """Short SHA-256 of the canonical JSON of ``config`` (sorted keys); equal configs, equal keys."""
    return hashlib.sha256(_canonical(config)).hexdigest()[:length]


def atomic_write_bytes(path: str | Path, payload: bytes) -> Path:
    """Write ``payload`` to ``path`` through a temporary file and :func:`os.replace`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON (NaN/inf become null, numpy types plain)."""
    return atomic_write_bytes(path, (json.dumps(_jsonable(obj), indent=1, sort_keys=False) + "\n").encode())


def read_json(path: str | Path) -> dict | None:
    """The JSON object at ``path``, or None if it is missing or unreadable (no integrity check)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """Atomically write a dict of arrays as a compressed ``.npz``."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return atomic_write_bytes(path, buf.getvalue())


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` as a dict (empty if the file is missing)."""
    path = Path(path)
    if not path.is_file():
        return {}
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def save_model(model: Any, path: str | Path) -> Path:
    """Save a fitted model atomically: its ``save`` into memory, then :func:`atomic_write_bytes`."""
    buf = io.BytesIO()
    model.save(buf)
    return atomic_write_bytes(path, buf.getvalue())


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def seal(obj: dict, files: dict[str, str] | None = None) -> dict:
    """``obj`` (JSON-friendly) with an ``"integrity"`` block: the checksums of ``files`` and its own.

    Args:
        obj: the record (a dict; an ``"integrity"`` key is replaced).
        files: path relative to the experiment folder (POSIX) -> :func:`file_sha256` of the files
            the record vouches for.
    Returns:
        The sealed record: ``integrity = {"files": files, "sha256": <SHA-256 of the canonical JSON
        of the record with integrity = {"files": files}>}``. Write it with :func:`write_json`.
    """
    body = _jsonable({k: v for k, v in obj.items() if k != _INTEGRITY})
    body[_INTEGRITY] = {"files": dict(files or {})}
    body[_INTEGRITY]["sha256"] = hashlib.sha256(_canonical(body)).hexdigest()
    return body


def read_verified(path: str | Path, folder: str | Path) -> tuple[dict | None, str | None]:
    """A sealed JSON record (:func:`seal`), checked with every file it vouches for.

    Args:
        path: the record. folder: the experiment folder its ``files`` are relative to.
    Returns:
        ``(record, None)`` (the record still holds its ``"integrity"`` block) when the record and its
        files are intact; ``(None, None)`` when ``path`` does not exist; ``(None, problem)``
        otherwise, ``problem`` naming the bad file and what is wrong with it.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (FileNotFoundError, NotADirectoryError):
        return None, None
    except OSError as err:
        return None, f"{path}: unreadable ({err.strerror or err})"
    try:
        rec = json.loads(text)
    except ValueError as err:
        return None, f"{path}: not valid JSON, truncated or corrupt ({err})"
    if not isinstance(rec, dict):
        return None, f"{path}: not a JSON object"
    block = rec.get(_INTEGRITY)
    if not (isinstance(block, dict) and isinstance(block.get("sha256"), str) and isinstance(block.get("files"), dict)):
        return None, f"{path}: no checksum (written by an older version, or edited by hand)"
    if seal(rec, block["files"])[_INTEGRITY]["sha256"] != block["sha256"]:
        return None, f"{path}: checksum mismatch (edited by hand, or corrupt)"
    for rel, digest in block["files"].items():
        f = Path(folder) / rel
        try:
            ok = file_sha256(f) == digest
        except FileNotFoundError:
            return None, f"{f}: missing (the record {path.name} vouches for it)"
        except OSError as err:
            return None, f"{f}: unreadable ({err.strerror or err})"
        if not ok:
            return None, f"{f}: checksum mismatch (truncated, corrupt or replaced)"
    return rec, None


class SettingStore:
    """The finished settings of one experiment folder, one sealed JSON (+ NPZ, + models) per setting.

    Args:
        folder: the experiment folder.
        base: the configuration every setting shares (without the list of settings).
    """

    def __init__(self, folder: str | Path, base: dict):
        self.folder = Path(folder)
        self.base = dict(base)

    def key(self, setting: Any) -> str:
        """Key of one setting: the shared configuration plus the setting's value."""
        return config_key({**self.base, "setting": setting})

    def paths(self, label: str, setting: Any) -> tuple[Path, Path]:
        """(json, npz) paths of a setting."""
        stem = f"{label}-{self.key(setting)}"  # not Path.with_suffix: a label such as "s2.5" has a dot
        return self.folder / "settings" / f"{stem}.json", self.folder / "settings" / f"{stem}.npz"

    def lock_path(self, label: str, setting: Any) -> Path:
        """The lock file held while a run computes the setting."""
        return self.folder / "settings" / f"{label}-{self.key(setting)}.lock"

    def lock(self, label: str, setting: Any, **kwargs: Any) -> FileLock:
        """A :class:`FileLock` on the setting (``kwargs`` go to it)."""
        return FileLock(self.lock_path(label, setting), **kwargs)

    def model_dir(self, label: str, setting: Any) -> Path:
        """Folder of a setting's fitted models (``<estimator>.pt`` files)."""
        return self.folder / "models" / f"{label}-{self.key(setting)}"

    def _rel(self, path: Path) -> str:
        return path.relative_to(self.folder).as_posix()

    def load(self, label: str, setting: Any, *, warn: bool = True,
             models: bool = False) -> tuple[dict, dict[str, np.ndarray]] | None:
        """``(numbers, arrays)`` of a finished, intact setting, or None (not finished, or damaged).

        A damaged setting (its JSON, NPZ or a model file truncated, corrupt, missing or edited) is
        reported by one ``RuntimeWarning`` naming the file (if ``warn``) and counts as not finished.
        With ``models``, a setting finished without saving fitted models (by a version that kept
        the models of fewer settings) counts as not finished too, silently.
        """
        js, nz = self.paths(label, setting)
        rec, problem = read_verified(js, self.folder)
        if rec is not None and self._rel(nz) not in rec[_INTEGRITY]["files"]:
            rec, problem = None, f"{js}: does not vouch for its arrays {nz.name}"
        if rec is not None and models and not any(f.startswith("models/") for f in rec[_INTEGRITY]["files"]):
            return None
        if problem is not None and warn:
            warnings.warn(f"experiment cache: {problem}; recomputing the setting {label}", RuntimeWarning, stacklevel=2)
        if rec is None:
            return None
        rec.pop(_INTEGRITY)
        return rec, read_npz(nz)

    def save(self, label: str, setting: Any, numbers: dict, arrays: dict[str, np.ndarray],
             model_dir: str | Path | None = None) -> None:
        """Store a finished setting: arrays (and models, already saved in ``model_dir``) first, the
        sealed JSON (the completion marker, with the checksums of the others) last."""
        js, nz = self.paths(label, setting)
        write_npz(nz, arrays)
        files = {self._rel(nz): file_sha256(nz)}
        if model_dir is not None:
            for pt in sorted(Path(model_dir).glob("*.pt")):
                files[self._rel(pt)] = file_sha256(pt)
        write_json(js, seal(numbers, files))


# -- locks and stale files --------------------------------------------------------------------------------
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
