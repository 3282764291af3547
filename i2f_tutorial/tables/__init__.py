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

from ._table import Table, fmt

__all__ = ["Table", "fmt"]

from . import derived, lagrangian, real, results, teaching
from .derived import *  # noqa: F401,F403
from .lagrangian import *  # noqa: F401,F403
from .real import *  # noqa: F401,F403
from .results import *  # noqa: F401,F403
from .teaching import *  # noqa: F401,F403

__all__ += derived.__all__ + lagrangian.__all__ + real.__all__ + results.__all__ + teaching.__all__
