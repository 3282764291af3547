"""results tables (see :mod:`i2f_tutorial.tables`)."""
from __future__ import annotations

__all__: list[str] = []
