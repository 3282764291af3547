"""The book's tables: each chapter's table built from results (or a chapter's own teaching-size fit) by one call.

A chapter cell asks for a table and gets a :class:`Table`, which renders itself as Markdown (in a notebook and in
the book) and unpacks as ``header, rows`` for :func:`i2f_tutorial.book.show_table`. The numbers are formatted here
(:func:`fmt`), so a cell holds no f-strings and no row loops:

* :mod:`~i2f_tutorial.tables.teaching`: the teaching-size fits of chapters 2, 3 and 10;
* :mod:`~i2f_tutorial.tables.results`: the paper's experiments and forward use (chapters 4-6);
* :mod:`~i2f_tutorial.tables.derived`: the studies beyond the paper (chapter 7);
* :mod:`~i2f_tutorial.tables.real`: the real logs (chapter 8);
* :mod:`~i2f_tutorial.tables.lagrangian`: the Lagrangian kernels and DeLaN (chapter 9).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

__all__ = ["Table", "fmt"]


def fmt(value: Any, spec: str = ".3g", missing: str = "—") -> str:
    """``value`` formatted with ``spec``; ``missing`` for None, NaN or an infinite number.

    Args:
        value: a number (or None). spec: a format spec (``".3g"``, ``".1f"``, ``".0%"``...).
        missing: the cell for a missing or non-finite value.
    Returns:
        The formatted cell. A value that is not a number (a string) is returned as ``str(value)``.
    """
    if value is None:
        return missing
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        return str(value)
    v = float(value)
    if not math.isfinite(v):
        return missing
    return format(v, spec)


@dataclass(frozen=True)
class Table:
    """A table of formatted cells: ``header`` (column titles), ``rows`` (one list of cells each), an optional
    ``caption`` (Markdown, shown above the table).

    It renders as Markdown where it is a cell's last value (``_repr_markdown_``), and unpacks as
    ``header, rows`` (``book.show_table(*table)``, ``book.md_table(*table)``).

    Raises:
        ValueError: an empty header, or a row whose length differs from the header's.
    """

    header: Sequence[str]
    rows: Sequence[Sequence[str]] = field(default_factory=list)
    caption: str | None = None

    def __post_init__(self) -> None:
        from ..book import md_table

        md_table(self.header, self.rows)  # the shape check: fail when built, not when shown

    def __iter__(self) -> Iterator[Any]:
        yield list(self.header)
        yield [list(r) for r in self.rows]

    def __len__(self) -> int:
        return len(self.rows)

    def markdown(self) -> str:
        """The table as a Markdown pipe table, the caption (if any) on a line above it."""
        from ..book import md_table

        body = md_table(self.header, self.rows)
        return f"{self.caption}\n\n{body}" if self.caption else body

    def _repr_markdown_(self) -> str:
        return self.markdown()

    def show(self) -> None:
        """Display the table (caption and all) as rendered Markdown."""
        from IPython.display import Markdown, display

        display(Markdown(self.markdown()))

from . import derived, lagrangian, real, results, teaching  # noqa: E402
from .derived import *  # noqa: E402,F401,F403
from .lagrangian import *  # noqa: E402,F401,F403
from .real import *  # noqa: E402,F401,F403
from .results import *  # noqa: E402,F401,F403
from .teaching import *  # noqa: E402,F401,F403

__all__ += derived.__all__ + lagrangian.__all__ + real.__all__ + results.__all__ + teaching.__all__
