"""What the golden captures share: the CPU's name (bits depend on it) and loading a capture script as a module."""
from __future__ import annotations

import importlib.util
import platform
from pathlib import Path
from types import ModuleType

HERE = Path(__file__).resolve().parent


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (``platform.processor()`` where that is unreadable)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def load_capture(name: str) -> ModuleType:
    """The capture script ``tests/golden/<name>.py`` as a module (the golden tests recompute with it)."""
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
