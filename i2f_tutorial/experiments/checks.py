"""Checks of a run's arguments, done before anything is computed or written.

The list arguments (settings, estimators), the device and the result folder: each refused with
a message that names it, so the command line can print it as one line.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = ["DEVICES", "as_list", "check_device", "check_folder"]

#: Devices accepted by the runner.
DEVICES = ("cpu", "cuda")


def as_list(name: str, value: Any, example: str = "[2, 3]") -> list | None:
    """``value`` as a list, for an argument that takes a list (None passes through).

    Raises:
        TypeError: ``value`` is a single value (a number, a string) or a mapping, not a list; the
            message names the argument ``name`` and shows the expected form ``example``.
    """
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise TypeError(f"{name} must be a list, e.g. {name}={example}, got the {type(value).__name__} {value!r}")
    return list(value)


def check_device(device: str) -> None:
    """Refuse a device the runner cannot use, before any work.

    Raises:
        ValueError: not one of :data:`DEVICES`, or ``"cuda"`` with a torch that sees no CUDA GPU
            (a CPU-only build, or no driver).
    """
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"device 'cuda' asked for, but this torch ({torch.__version__}) sees no CUDA GPU; "
                             "use device 'cpu'")


def check_folder(folder: str | Path, *, probe: bool = True) -> Path:
    """Check that results can be written into ``folder`` before any work is done.

    Args:
        folder: the experiment folder. probe: also create it and write and remove a probe file
            (without: only refuse an existing file, which writes nothing).
    Returns:
        The folder.
    Raises:
        NotADirectoryError: ``folder``, or the first of its parents that exists, is a file.
        OSError: it cannot be created or written into (e.g. PermissionError for a read-only folder).
    """
    folder = Path(folder)
    for p in (folder, *folder.parents):  # the folder, or the first of its parents that exists
        if p.exists():
            if not p.is_dir():
                where = "" if p == folder else f" inside {p}, which"
                raise NotADirectoryError(f"the result folder (out) {folder}{where} is an existing file, not a folder")
            break
    if probe:
        tmp = folder / f".write-probe.tmp-{os.getpid()}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o644)
            try:
                os.write(fd, b"probe")
            finally:
                os.close(fd)
            tmp.unlink()
        except OSError as err:
            raise type(err)(f"cannot write into the result folder (out) {folder}: {err.strerror or err}") from err
    return folder
