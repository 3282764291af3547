"""A result cache keyed by the full configuration and the library version.

Layout of one experiment's folder (default ``<root>/<experiment>/<profile>-<key>``, where
``<root>`` is ``$I2F_CACHE_DIR`` or ``~/.cache/i2f-tutorial``; or the folder given by ``out``)::

    results.json            the assembled numbers (written last; "key" says for which config)
    errors.npz              per-sample acceleration-error modules of every setting (the box plots)
    figures/*.png           the figures drawn from results.json / errors.npz
    settings/<label>-<key>.json + .npz   one finished setting (one DoF, one seconds value)
    models/<label>-<key>/<estimator>.pt  the fitted models of the settings that keep them

Every file is written to a temporary file in the same folder and moved into place with
:func:`os.replace`, so an interrupted run never leaves a half-written result; a setting
counts as finished once its ``.json`` exists (written after its ``.npz``). A rerun with
the same configuration loads finished settings and computes only the missing ones.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ENV_VAR", "cache_root", "config_key", "atomic_write_bytes", "write_json", "read_json", "write_npz",
           "read_npz", "save_model", "SettingStore"]

#: Environment variable naming the cache root.
ENV_VAR = "I2F_CACHE_DIR"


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


def config_key(config: dict, length: int = 12) -> str:
    """Short SHA-256 of the canonical JSON of ``config`` (sorted keys); equal configs, equal keys."""
    blob = json.dumps(_jsonable(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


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
    """The JSON object at ``path``, or None if it is missing or unreadable."""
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


class SettingStore:
    """The finished settings of one experiment folder, one JSON (+ NPZ) per setting.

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

    def model_dir(self, label: str, setting: Any) -> Path:
        """Folder of a setting's fitted models (``<estimator>.pt`` files)."""
        return self.folder / "models" / f"{label}-{self.key(setting)}"

    def load(self, label: str, setting: Any) -> tuple[dict, dict[str, np.ndarray]] | None:
        """``(numbers, arrays)`` of a finished setting, or None if it is not finished."""
        js, nz = self.paths(label, setting)
        numbers = read_json(js)
        if numbers is None:
            return None
        return numbers, read_npz(nz)

    def save(self, label: str, setting: Any, numbers: dict, arrays: dict[str, np.ndarray]) -> None:
        """Store a finished setting: arrays first, the JSON (the completion marker) last."""
        js, nz = self.paths(label, setting)
        write_npz(nz, arrays)
        write_json(js, numbers)
