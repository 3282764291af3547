"""MPC with the learned GIP model: median step time and tracking, forward differences vs analytic derivatives (issue 26).

Chapter 6's MPC setup (:mod:`i2f_tutorial.experiments.forward_use`): track 1 s of the test trajectory
from t = 1 s at 100 Hz with :class:`~i2f_tutorial.control.MPCTracker` (Crocoddyl's box-constrained
FDDP, the robot's effort limits, one DDP iteration per step, 10 at the first), the true robot
simulated by RK4. For the 5-DoF PANDA (``dof_sweep:5``) and the UR10 (``data_efficiency:100``), GIP
on N = 10,000 (the paper profile's data; small hyperparameter knobs, cached, see
``bench_throughput.KNOBS``) and the exact model (Pinocchio's ABA), at each horizon, all in one run:

* ``derivatives="fd"`` (today's forward differences, chapter 6's default) and ``"auto"`` (GIP compiled
  by :func:`~i2f_tutorial.inverse2forward.compile_forward`; the exact model with Pinocchio's ABA
  derivatives);
* ``forward_pass="model"`` (the solver's line search queries the model point by point) and ``"linear"``
  (the real-time iteration: one batched model call with derivatives per step), analytic derivatives;
* the velocity weight ``w_qd`` = 10 (the default) and the values of ``--w-qd`` (default 0): with
  ``w_qd = 10`` a longer horizon tracks the positions worse, with the exact model as well (the cost
  trades position against velocity error over more steps), without it better.

The table gives the median wall time of one control step (ms), model queries per step, RMS tracking
error of the true robot (rad) and the steps that fell back on the previous plan; the rows marked
``preset=long`` are :meth:`MPCTracker.from_preset("long") <i2f_tutorial.control.MPCTracker.from_preset>`
at that horizon. The last lines check issue 26's target: GIP's step at a horizon >= 20 with the
``long`` settings <= 10 ms, tracking no worse than chapter 6's settings at horizon 5.

One thread (torch and BLAS) unless ``--threads``; the load average is printed because the machine may
be shared (the step times are medians over the 100 steps; the first step's warm-up is excluded by
the median).

Usage::

    python benchmarks/bench_mpc.py                          # both robots, horizons 5 and 20
    python benchmarks/bench_mpc.py --robots panda5 --horizons 5 20 40
    python benchmarks/bench_mpc.py --robots ur10 --horizons 20 --derivatives auto --forward-passes linear
    python benchmarks/bench_mpc.py --models exact --starts 1 3 6 --horizons 20 40 --derivatives auto  # other segments
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_throughput import fitted  # noqa: E402


def _runs(args) -> list:
    """``(H, derivatives, forward_pass, w_qd, preset)`` of each run: chapter 6's settings at horizon 5 first."""
    runs = [(5, "fd", "model", 10.0, "short")]
    for H in args.horizons:
        for d in args.derivatives:
            for fp in args.forward_passes:
                for w in [10.0] + [w for w in args.w_qd if w != 10.0]:
                    if d == "fd" and (fp != "model" or w != 10.0):
                        continue  # forward differences: today's controller only
                    preset = "long" if (d, fp, w) == ("auto", "linear", 0.0) else ""
                    if (H, d, fp, w) != (5, "fd", "model", 10.0):
                        runs.append((H, d, fp, w, preset))
    return runs


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", nargs="+", default=["panda5", "ur10"])
    p.add_argument("--horizons", type=int, nargs="+", default=[5, 20])
    p.add_argument("--derivatives", nargs="+", default=["fd", "auto"], choices=["fd", "auto"])
    p.add_argument("--forward-passes", nargs="+", default=["model", "linear"], choices=["model", "linear"])
    p.add_argument("--seconds", type=float, default=1.0, help="length of the tracked segment, s")
    p.add_argument("--starts", type=float, nargs="+", default=[1.0], help="where the segments start, s")
    p.add_argument("--models", nargs="+", default=["exact", "GIP"], choices=["exact", "GIP"])
    p.add_argument("--w-qd", type=float, nargs="*", default=[0.0],
                   help="extra runs (analytic derivatives only) with this velocity weight instead of the default 10")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--cache", default="/tmp/i2f-bench-models")
    args = p.parse_args(argv)
    import numpy as np
    import torch
    from threadpoolctl import threadpool_limits

    from i2f_tutorial import control

    torch.set_num_threads(args.threads)
    cmd = " ".join(["python", f"benchmarks/{Path(__file__).name}"] + (sys.argv[1:] if argv is None else list(argv)))
    rows = []
    load0 = os.getloadavg()
    with threadpool_limits(args.threads):
        for name in args.robots:
            robot, gip, train, test = fitted(name, "gip", 100.0, Path(args.cache))
            todo = [(label, model, start) for label, model in (("exact", robot), ("GIP", gip)) if label in args.models
                    for start in args.starts]
            for label, model, start in todo:
                ref = control.Reference.from_dataset(test, args.seconds, start=start)
                for H, d, fp, w_qd, preset in _runs(args):
                    kw = dict(horizon=H, w_qd=w_qd, derivatives=d, forward_pass=fp)
                    common = dict(warmup=10, u_max=robot.model.effortLimit)
                    if preset:
                        mpc = control.MPCTracker.from_preset(preset, model, ref.rate, horizon=H, **common)
                        assert all(getattr(mpc, k) == v for k, v in kw.items() if k != "derivatives")
                    else:
                        mpc = control.MPCTracker(model, ref.rate, **kw, **common)
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)  # the fallbacks are counted
                        cl = control.closed_loop(robot, mpc, ref, method="rk4")
                    st = mpc.stats
                    rows.append((name, len(train), label, H, mpc.derivatives_used, fp, w_qd, preset, 1e3 * st.median_step_s,
                                 st.queries / max(st.steps, 1), cl.rms_tracking_error(), len(st.fallbacks),
                                 time.perf_counter() - t0, start))
                    r = rows[-1]
                    print(f"# {r[0]} {r[2]} t0={start:g} H={r[3]} {r[4]} {r[5]} w_qd={r[6]:g} {r[7]}: {r[8]:.2f} ms/step, "
                          f"RMS {r[10]:.3g} rad ({r[12]:.0f} s; load {os.getloadavg()[0]:.2f})", flush=True)
    print(f"$ {cmd}")
    print(f"{args.seconds:g} s of chapter 6's test trajectory at 100 Hz from t0, FDDP with torque limits, 1 iteration per "
          f"step; float64, {args.threads} thread(s); load average at start {load0}, at end {os.getloadavg()} "
          "(a shared 2-core machine)")
    print(f"{'robot':>6} {'N':>6} {'model':>5} {'t0 s':>4} {'H':>3} {'derivatives':>11} {'fwd pass':>8} {'w_qd':>5} {'preset':>8} "
          f"{'median ms/step':>14} {'queries/step':>12} {'RMS tracking rad':>16} {'fallbacks':>9}")
    for name, N, label, H, d, fp, w_qd, preset, ms, qps, rms, fb, _, start in rows:
        print(f"{name:>6} {N:>6} {label:>5} {start:>4g} {H:>3} {d:>11} {fp:>8} {w_qd:>5g} {preset:>8} {ms:>14.2f} {qps:>12.0f} "
              f"{rms:>16.4g} {fb:>9}")
    for name, label, start in sorted({(r[0], r[2], r[13]) for r in rows}):
        base = [r for r in rows if (r[0], r[2], r[13], r[7]) == (name, label, start, "short")]
        for r in (r for r in rows if (r[0], r[2], r[13], r[7]) == (name, label, start, "long") and r[3] >= 20):
            ok = r[8] <= 10.0 and r[10] <= base[0][10]
            print(f"target {name} {label} t0={start:g}: preset long H={r[3]} {r[8]:.2f} ms/step (<= 10), RMS {r[10]:.4g} "
                  f"rad vs {base[0][10]:.4g} at chapter 6's H=5: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
