"""Execute the book's chapters in parallel into Jupyter Book's execution cache, before ``jupyter-book build``.

Jupyter Book 1.x (``execute_notebooks: cache``, MyST-NB over jupyter-cache) executes the chapters one after another
while Sphinx reads them. A chapter alternates between single-threaded Python (Pinocchio loops, figures, meshcat
animations) and short multi-threaded fits, so one at a time leaves a core idle much of the time. This script runs
the chapters not yet in the cache in ``--jobs`` kernels at once, each as MyST-NB would run it (its folder as the
working directory, the ``execute`` timeout and ``allow_errors`` of ``book/_config.yml``, the same environment), and
files each executed notebook in the cache ``jupyter-book build --path-output OUT`` reads
(``OUT/_build/.jupyter_cache``). The build then finds every chapter cached and only renders; a chapter's numbers
are the same as from a serial build (the same kernel, thread count and inputs).

A chapter that fails here is reported in one line and left out of the cache: ``jupyter-book build`` executes it
again and fails the build with its usual traceback (``-W``), so a failure is never hidden.

Usage (``make book`` and ``make check-book`` call it)::

    python scripts/execute_chapters.py [--jobs 2] [--path-output .] [--source .] [--toc book/_toc.yml]
                                       [--config book/_config.yml]
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def chapters(toc: Path, root: Path) -> list[Path]:
    """The notebooks of the table of contents ``toc`` (its documents whose ``.ipynb`` exists under ``root``), in its
    order, as Jupyter Book reads it (``sphinx_external_toc``, its own parser)."""
    from sphinx_external_toc.parsing import parse_toc_yaml

    paths = (root / f"{docname}.ipynb" for docname in parse_toc_yaml(str(toc)))
    return [p.resolve() for p in paths if p.is_file()]


def execute_settings(config: Path) -> tuple[float | None, bool, bool]:
    """``(timeout s, allow_errors, run_in_temp)`` of the ``execute`` section of the book's ``_config.yml``."""
    import yaml

    ex = (yaml.safe_load(config.read_text()) or {}).get("execute") or {}
    timeout = ex.get("timeout", 30)
    return (None if timeout in (None, -1) else float(timeout)), bool(ex.get("allow_errors", False)), bool(
        ex.get("run_in_temp", False))


def _execute(path: str, timeout: float | None, allow_errors: bool) -> tuple[str, object, float, str | None]:
    """Worker: execute the notebook at ``path`` in its folder, as MyST-NB's cache mode does."""
    import nbformat
    from jupyter_cache.executors.utils import single_nb_execution

    nb = nbformat.read(path, as_version=4)
    res = single_nb_execution(nb, cwd=str(Path(path).parent), timeout=timeout, allow_errors=allow_errors,
                              meta_override=True)
    err = res.err
    if err is not None:  # the cell's own exception (CellExecutionError carries its name and value)
        ename, evalue = getattr(err, "ename", None), getattr(err, "evalue", None)
        err = f"{ename}: {evalue}" if ename else f"{type(err).__name__}: {str(err).strip().splitlines()[-1][:300]}"
    return path, res.nb, res.time, err


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="kernels at once (default 2)")
    ap.add_argument("--path-output", default=str(ROOT), help="jupyter-book's --path-output (default: the repository)")
    ap.add_argument("--source", default=str(ROOT), help="the book's source folder, where the toc's files are "
                                                        "(jupyter-book build's argument; default: the repository)")
    ap.add_argument("--toc", default=str(ROOT / "book/_toc.yml"))
    ap.add_argument("--config", default=str(ROOT / "book/_config.yml"))
    args = ap.parse_args(argv)
    if args.jobs < 1:
        print(f"error: --jobs must be at least 1, got {args.jobs}", file=sys.stderr)
        return 2
    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    timeout, allow_errors, in_temp = execute_settings(Path(args.config))
    if in_temp:  # MyST-NB would run them in a temporary folder: leave it to jupyter-book
        print("execute_chapters: run_in_temp is set in the book's config; jupyter-book executes the chapters")
        return 0
    cache = get_cache(str(Path(args.path_output).resolve() / "_build" / ".jupyter_cache"))
    todo = []
    for path in chapters(Path(args.toc), Path(args.source)):
        try:
            cache.match_cache_notebook(nbformat.read(str(path), as_version=4))
        except KeyError:
            todo.append(path)
    if not todo:
        print("execute_chapters: every chapter is cached")
        return 0
    # the last chapters first: they build on more of the library and tend to take longest (in the book's cold build
    # chapter 10 about a minute, chapters 1, 4 and 6 10-20 s), so short ones fill in at the end, not long ones
    todo.reverse()
    print(f"execute_chapters: {len(todo)} chapter(s) in {args.jobs} kernels", flush=True)
    t0, failed = time.perf_counter(), 0
    with cf.ProcessPoolExecutor(max_workers=min(args.jobs, len(todo))) as pool:
        futures = {pool.submit(_execute, str(p), timeout, allow_errors): p for p in todo}
        for fut in cf.as_completed(futures):
            name = futures[fut].stem
            try:
                path, nb, seconds, err = fut.result()
            except Exception as exc:  # a kernel that died, a notebook that cannot be read: the build reports it
                path, nb, seconds, err = str(futures[fut]), None, float("nan"), f"{type(exc).__name__}: {exc}"
            if err is not None:
                failed += 1
                print(f"  {name}: FAILED after {seconds:.0f} s ({err.splitlines()[0]}); "
                      "jupyter-book executes it again and reports it", flush=True)
                continue
            record = cache.add_nb_to_project(path)
            cache.cache_notebook_bundle(CacheBundleIn(nb, record.uri, data={"execution_seconds": seconds}),
                                        check_validity=False, overwrite=True)
            print(f"  {name}: {seconds:.0f} s", flush=True)
    print(f"execute_chapters: {len(todo) - failed} of {len(todo)} cached in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
