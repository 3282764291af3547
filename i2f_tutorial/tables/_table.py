"""The table type and the cell formatter (private; public as ``tables.Table`` and ``tables.fmt``)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence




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
