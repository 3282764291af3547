"""Tests for scripts/execute_chapters.py: the chapters it finds, and one run on a tiny book whose cache MyST-NB reads."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "execute_chapters.py"


def _load():
    spec = importlib.util.spec_from_file_location("execute_chapters", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("execute_chapters", mod)
    spec.loader.exec_module(mod)
    return mod


ec = _load()


def test_it_finds_the_books_chapters_in_the_tocs_order_and_reads_the_execute_settings():
    found = ec.chapters(ROOT / "book" / "_toc.yml", ROOT)
    assert [p.name for p in found] == sorted(p.name for p in (ROOT / "notebooks").glob("*.ipynb"))
    timeout, allow_errors, in_temp = ec.execute_settings(ROOT / "book" / "_config.yml")
    assert timeout == 7200 and allow_errors is False and in_temp is False


def _notebook(path: Path, code: str) -> None:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_markdown_cell("# A page"), nbformat.v4.new_code_cell(code)]
    nbformat.write(nb, str(path))


def test_a_run_caches_what_myst_nb_reads_and_leaves_a_failing_chapter_to_the_build(tmp_path, capsys):
    from jupyter_cache import get_cache

    (tmp_path / "nb").mkdir()
    _notebook(tmp_path / "nb" / "a.ipynb", "import os\nprint('cwd', os.path.basename(os.getcwd()))")
    _notebook(tmp_path / "nb" / "b.ipynb", "print(6 * 7)")
    _notebook(tmp_path / "nb" / "bad.ipynb", "raise ValueError('a chapter that fails')")
    toc = tmp_path / "_toc.yml"
    toc.write_text("format: jb-book\nroot: intro\nchapters:\n  - file: nb/a\n  - file: nb/b\n  - file: nb/bad\n"
                   "  - file: nb/missing\n")
    config = tmp_path / "_config.yml"
    config.write_text("execute:\n  execute_notebooks: cache\n  timeout: 120\n")
    out = tmp_path / "out"
    args = ["--jobs", "2", "--source", str(tmp_path), "--toc", str(toc), "--config", str(config), "--path-output", str(out)]
    assert ec.main(args) == 0
    printed = capsys.readouterr().out
    assert "3 chapter(s) in 2 kernels" in printed and "bad: FAILED" in printed and "ValueError" in printed
    assert "2 of 3 cached" in printed
    cache = get_cache(str(out / "_build" / ".jupyter_cache"))
    for name, text in (("a", "cwd nb"), ("b", "42")):  # run in the notebook's folder, as MyST-NB runs it
        nb = nbformat.read(str(tmp_path / "nb" / f"{name}.ipynb"), as_version=4)
        cache.match_cache_notebook(nb)  # MyST-NB's lookup: raises KeyError where it would execute
        _, merged = cache.merge_match_into_notebook(nb)
        assert text in merged.cells[1].outputs[0]["text"]
    with pytest.raises(KeyError):
        cache.match_cache_notebook(nbformat.read(str(tmp_path / "nb" / "bad.ipynb"), as_version=4))
    assert ec.main(args[:-2] + ["--path-output", str(out)]) == 0  # a second run executes only the failing one
    assert "1 chapter(s)" in capsys.readouterr().out
    assert ec.main(["--jobs", "0"]) == 2
