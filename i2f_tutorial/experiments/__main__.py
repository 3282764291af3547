"""Command line of the experiment runner: ``python -m i2f_tutorial.experiments --help``."""
from __future__ import annotations

import argparse
import json
import sys

from .profiles import profile_names
from .runner import DEVICES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m i2f_tutorial.experiments",
        description="Run the experiments of Dalla Libera et al. (IFAC 2023) with caching. Results go to "
                    "DIR/results.json (+ errors.npz, figures/, settings/, models/); a second call with the same "
                    "configuration loads them, an interrupted one resumes from the finished settings. Default "
                    "DIR: a folder of $I2F_CACHE_DIR (else ~/.cache/i2f-tutorial) keyed by the configuration.",
    )
    sub = p.add_subparsers(dest="experiment", required=True, metavar="{dof-sweep,data-efficiency}")

    def common(sp):
        sp.add_argument("--profile", choices=profile_names(), default=None,
                        help="sizes and knobs (default: smoke if I2F_SMOKE=1, else paper)")
        sp.add_argument("--out", metavar="DIR", default=None, help="result folder (default: in the cache)")
        sp.add_argument("--device", choices=DEVICES, default="cpu", help="torch device of the GP models")
        sp.add_argument("--force", action="store_true", help="recompute even what is cached")
        sp.add_argument("--no-progress", action="store_true", help="hide the progress bars")
        sp.add_argument("--quiet-models", action="store_true", help="only the bar over the settings, no per-joint bars")
        sp.add_argument("--no-figures", action="store_true", help="do not write figures/*.png")

    d = sub.add_parser("dof-sweep", help="PANDA, accuracy vs DoF (paper figure 2, table 1)",
                       description="PANDA with 2..5 active joints: acceleration errors of SE_FD, SE and GIP, and "
                                   "the inverse-dynamics torque RMSEs.")
    d.add_argument("--dof", type=int, nargs="+", default=None, metavar="K", help="DoFs (default: the profile's)")
    common(d)
    e = sub.add_parser("data-efficiency", help="UR10, accuracy vs seconds of training data (paper figure 1)",
                       description="UR10 trained on the first S seconds of one trajectory, tested on another.")
    e.add_argument("--seconds", type=float, nargs="+", default=None, metavar="S",
                   help="seconds of training data (default: the profile's)")
    common(e)
    return p


def _summary(run) -> str:
    r = run.results
    lines = [f"{run.experiment} [{run.profile}] -> {run.folder / 'results.json'}",
             f"  {'loaded from cache' if run.from_cache else f'computed {run.computed}, loaded {run.loaded}'}; "
             f"wall time of all settings {r.get('wall_s_total', float('nan')):.1f} s"]
    if run.experiment == "dof_sweep":
        from .dof_sweep import rmse_table

        lines.append(rmse_table(r))
        for est, per in r["acc_error"].items():
            lines.append(f"  {est:6s} " + "  ".join(f"{k} DoF: median {v['median']:.3g}, p90 {v['p90']:.3g}, "
                                                   f"not PD {v['not_pd']}" for k, v in per.items()))
    else:
        for est, per in r["median"].items():
            lines.append(f"  {est:6s} median per joint: " + "; ".join(
                f"{k} s: " + ", ".join(f"{x:.3g}" for x in v) for k, v in per.items()))
        lines.append(f"  singular B̂: {json.dumps(r['singular'])}")
        if "match" in r:
            lines.append(f"  GIP matches SE_FD@{r['match']['reference_seconds']} s with: {r['match']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Entry point; returns the exit status (0 on success, 2 on a bad argument)."""
    args = _parser().parse_args(argv)
    from . import run_data_efficiency, run_dof_sweep

    kw = dict(profile=args.profile, out=args.out, device=args.device, force=args.force,
              progress=False if args.no_progress else (True if args.quiet_models else "all"),
              figures=not args.no_figures)
    try:
        if args.experiment == "dof-sweep":
            run = run_dof_sweep(dofs=args.dof, **kw)
        else:
            run = run_data_efficiency(seconds=args.seconds, **kw)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(_summary(run))
    return 0


if __name__ == "__main__":
    sys.exit(main())
