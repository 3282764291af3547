"""The Table type and the cell formatter every chapter's table goes through."""
import math

import numpy as np
import pytest

from i2f_tutorial import book, tables


def test_fmt_formats_numbers_and_marks_missing_values():
    assert tables.fmt(0.123456) == "0.123"
    assert tables.fmt(np.float64(2.5), ".1f") == "2.5"
    assert tables.fmt(3, ".0f") == "3"
    for missing in (None, math.nan, math.inf, -np.inf):
        assert tables.fmt(missing) == "—"
    assert tables.fmt(None, missing="n/a") == "n/a"
    assert tables.fmt("failed") == "failed"
    assert tables.fmt(True) == "True"


def test_table_renders_as_markdown_and_unpacks_for_show_table():
    t = tables.Table(["model", "nMSE"], [["GIP", tables.fmt(0.01234)], ["a|b", "1"]], caption="**caption**")
    md = t._repr_markdown_()
    assert md.startswith("**caption**\n\n| model | nMSE |")
    assert "| a\\|b | 1 |" in md
    header, rows = t
    assert book.md_table(header, rows) == md.split("\n\n", 1)[1]
    assert len(t) == 2
    assert tables.Table(["x"], [["1"]]).markdown() == "| x |\n|---|\n| 1 |"


def test_table_refuses_ragged_rows_when_built():
    with pytest.raises(ValueError, match="row 0 has 1 cells, the header 2"):
        tables.Table(["a", "b"], [["1"]])
    with pytest.raises(ValueError, match="at least one column"):
        tables.Table([], [])
