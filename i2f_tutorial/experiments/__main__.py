"""Command line of the experiment runner: ``python -m i2f_tutorial.experiments --help``.

One subcommand per registered experiment (:data:`~i2f_tutorial.experiments.EXPERIMENTS`, with
``-`` for ``_``), each with the generic options and its own settings flag (``--dof``,
``--seconds``, an alias of ``--settings``). ``--knob NAME=VALUE`` (repeatable) sets a training
knob of every model the experiment fits (:class:`~i2f_tutorial.models.TrainingConfig` fields; the
value is read as a Python literal, else kept as text); ``--dtype T`` is ``--knob dtype=T``.

``reproduce`` runs every experiment run of the book under a profile (default ``paper``:
:func:`~i2f_tutorial.experiments.plan.reproduce`), resumable, one line per run; ``make reproduce``
calls it.

Exit status 0 on success, 2 on an error, and every error is one line ``error: ...`` on stderr,
never a traceback: a usage error (an unknown flag, a malformed ``--knob`` or ``--workers``; the
line ends with where ``--help`` is), a bad argument, configuration, device or result folder found
by the run (``ValueError``, ``TypeError``, ``OSError``: the message says what was expected), a
scheduler that cannot be reached (named, with how to start one), a computation that needs more
memory than there is (``MemoryError``), and anything else a run raises (its type, then its message;
``I2F_TRACEBACK=1`` re-raises it with the traceback, for a bug report). ``KeyboardInterrupt`` (Ctrl-C)
is left to Python. ``--out`` and ``--device`` are checked before anything is fitted.
"""
from __future__ import annotations

import argparse
import ast
import os
import sys
from typing import Any, Sequence

from ..estimators import estimator_names
from ..models import DTYPES
from . import EXPERIMENTS, get_experiment
from .base import Experiment
from .profiles import DEVICES, profile_names


def _add_common(sp: argparse.ArgumentParser, exp: Experiment) -> None:
    flags = ["--settings"] if exp.setting_flag in ("--settings", "") else [exp.setting_flag, "--settings"]
    sp.add_argument(*flags, dest="settings", type=exp.setting_type, nargs="+", default=None,
                    metavar=exp.setting_name.upper(), help=f"{exp.setting_name} values (default: the profile's)")
    sp.add_argument("--estimators", nargs="+", default=None, metavar="NAME",
                    help=f"registered estimators to compare (default: the profile's); known: {', '.join(estimator_names())}")
    sp.add_argument("--profile", choices=profile_names(), default=None,
                    help="sizes and knobs (default: smoke if I2F_SMOKE=1, else $I2F_PROFILE, else book)")
    sp.add_argument("--out", metavar="DIR", default=None, help="result folder (default: in the cache)")
    sp.add_argument("--device", choices=DEVICES, default="cpu", help="torch device of the GP models")
    sp.add_argument("--dtype", choices=DTYPES, default=None,
                    help="floating-point type of the GP models (default: the profile's, float64); a training knob, "
                         "so it keys the cache (an alias of --knob dtype=T)")
    sp.add_argument("--knob", dest="knobs", action="append", type=_knob, default=None, metavar="NAME=VALUE",
                    help="a training knob of every model fitted (a TrainingConfig field, e.g. iterations=20); it keys "
                         "the cache; repeat for more")
    sp.add_argument("--force", action="store_true", help="recompute even what is cached")
    sp.add_argument("--workers", default=None, type=_workers, metavar="N",
                    help="processes computing settings side by side: a number or 'auto' (default: the profile's)")
    sp.add_argument("--scheduler", default=None, metavar="WHERE",
                    help="where settings are computed: 'processes' (default: this process or --workers processes), "
                         "'local:K' (a Dask LocalCluster of K single-threaded workers) or 'dask://HOST:PORT' (a running "
                         "Dask scheduler whose workers share the cache folder)")
    sp.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    sp.add_argument("--quiet-models", action="store_true", help="only the bar over the settings, no per-joint bars")
    sp.add_argument("--no-figures", action="store_true", help="do not write figures/*.png")
    sp.add_argument("--seeds", type=int, nargs="+", default=None, metavar="SEED",
                    help="repeat the experiment over these seeds (independent trajectories; 0 is the single run) "
                         "and report the mean and 95 %% interval over them")


def _knob(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip().isidentifier():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE such as dtype=float32 or iterations=20, got {text!r}")
    try:
        parsed = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        parsed = {"true": True, "false": False, "none": None}.get(value.lower(), value)
    return name.strip(), parsed


def _workers(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}")
    return n


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors as one ``error:`` line (status 2, as argparse's own)."""

    def error(self, message: str) -> Any:  # noqa: D102 - argparse's hook
        self.exit(2, f"error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m i2f_tutorial.experiments",
        description="Run the experiments of Dalla Libera et al. (IFAC 2023) with caching. Results go to "
                    "DIR/results.json (+ errors.npz, figures/, settings/, models/); a second call with the same "
                    "configuration loads them, an interrupted one resumes from the finished settings. Default "
                    "DIR: a folder of $I2F_CACHE_DIR (else ~/.cache/i2f-tutorial) keyed by the configuration.",
    )
    commands = [name.replace("_", "-") for name in EXPERIMENTS]
    sub = p.add_subparsers(dest="experiment", required=True, metavar="{" + ",".join(commands) + "}")
    for command, exp in zip(commands, EXPERIMENTS.values()):
        _add_common(sub.add_parser(command, help=exp.help, description=exp.description or exp.help), exp)
    rp = sub.add_parser("reproduce", help="every experiment run of the book, at a profile's sizes (make reproduce)",
                        description="Compute (or load) every experiment run the chapters make under a profile, into "
                                    "the cache the book reads: then `I2F_PROFILE=PROFILE make book` renders the book "
                                    "from it. Resumable: a second call computes only what is missing.")
    rp.add_argument("--profile", choices=profile_names(), default="paper", help="sizes and statistics (default: paper)")
    rp.add_argument("--scheduler", default=None, metavar="WHERE",
                    help="'processes' (default), 'local:K' or 'dask://HOST:PORT' (checked before anything runs)")
    rp.add_argument("--device", choices=DEVICES, default="cpu", help="torch device of the GP models")
    rp.add_argument("--workers", default=None, type=_workers, metavar="N",
                    help="worker processes (default: the profile's)")
    rp.add_argument("--only", nargs="+", default=None, metavar="EXPERIMENT", help="just these experiments' runs")
    rp.add_argument("--force", action="store_true", help="recompute even what is cached")
    rp.add_argument("--no-progress", action="store_true", help="only the lines per run, no progress bars")
    rp.add_argument("--no-pack", action="store_true",
                    help="each run with its own pool, one after another (default: every missing setting of every "
                         "run in one pool first, so no core waits for a run's last setting)")
    rp.add_argument("--list", action="store_true", help="print the runs and exit")
    return p


def _reproduce(args: argparse.Namespace) -> int:
    from .plan import book_runs, reproduce

    if args.list:
        for r in book_runs(args.profile):
            print(f"{r.title:32s} chapter {r.chapter}: {r.experiment}, settings {list(r.config.settings)}"
                  + (f", seeds {list(r.config.seeds)}" if r.config.seeds else ""))
        return 0
    reproduce(args.profile, scheduler=args.scheduler, device=args.device, workers=args.workers,
              only=tuple(args.only) if args.only else None, force=args.force, progress=not args.no_progress,
              pack=not args.no_pack)
    return 0


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    if isinstance(err, OSError) and err.strerror is not None and err.filename is not None:
        return f"{err.filename}: {err.strerror}"
    if isinstance(err, MemoryError):
        return f"out of memory: {text or 'an allocation failed'} (smaller sizes, fewer --workers, or another profile)"
    if isinstance(err, (ValueError, TypeError, OSError)) and text:
        return text
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 on success, 2 on an error, reported as one ``error:`` line).

    Raises:
        SystemExit: ``--help`` (status 0) and argparse's usage errors (status 2, one ``error:`` line).
    """
    args = _parser().parse_args(argv)
    try:
        if args.experiment == "reproduce":
            return _reproduce(args)
        exp = get_experiment(args.experiment)
        knobs = dict(args.knobs or [])
        if args.dtype is not None:  # the alias of --knob dtype=T
            knobs["dtype"] = args.dtype
        run = exp.run(args.profile, settings=args.settings, estimators=args.estimators, out=args.out,
                      device=args.device, force=args.force,
                      progress=False if args.no_progress else (True if args.quiet_models else "all"),
                      figures=not args.no_figures, workers=args.workers, seeds=args.seeds,
                      scheduler=args.scheduler, knobs=knobs or None)
        summary = exp.summary(run)
    except Exception as err:  # noqa: BLE001 - every error is one line; KeyboardInterrupt and SystemExit pass
        if os.environ.get("I2F_TRACEBACK") == "1":
            raise
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 2
    print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
