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
    settings/<label>-<key>.lock   while a run computes that setting (:mod:`~i2f_tutorial.experiments.locks`)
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
(:func:`~i2f_tutorial.experiments.locks.clean_stale`). Two runs into one folder share the work:
a setting is computed under its lock file, and a second run waits for it and loads it.

**Integrity.** Each JSON record carries a SHA-256 checksum of its own content and of the files
it vouches for (:func:`seal`, :func:`read_verified`). On load, a truncated, corrupt, missing or
hand-edited file is reported with one ``RuntimeWarning`` naming it and what is wrong, and is
not used: its setting is recomputed, or ``results.json`` and ``errors.npz`` are re-assembled from
the settings.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .locks import FileLock

__all__ = ["ENV_VAR", "FORMAT", "cache_root", "config_key", "atomic_write_bytes", "write_json", "read_json", "write_npz",
           "read_npz", "save_model", "file_sha256", "seal", "read_verified", "SettingStore"]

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
        """A :class:`~i2f_tutorial.experiments.locks.FileLock` on the setting (``kwargs`` go to it)."""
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
