"""MPC with the learned GIP model: median step time and tracking, forward differences vs analytic derivatives (issue 26).

Chapter 6's MPC setup (:mod:`i2f_tutorial.experiments.forward_use`): track 1 s of the test trajectory
from t = 1 s at 100 Hz with :class:`~i2f_tutorial.control.MPCTracker` (Crocoddyl's box-constrained
FDDP, the robot's effort limits, one DDP iteration per step, 10 at the first), the true robot
simulated by RK4. For the 5-DoF PANDA (``dof_sweep:5``) and the UR10 (``data_efficiency:100``), GIP
on N = 10,000 (the paper profile's data; small hyperparameter knobs, cached, see
``bench_throughput.KNOBS``) and the exact model (Pinocchio's ABA), at each horizon, with
``derivatives="fd"`` (today's forward differences) and ``"auto"`` (GIP compiled by
:func:`~i2f_tutorial.inverse2forward.compile_forward`; the exact model with Pinocchio's ABA
derivatives), all in one run: median wall time of one control step (ms), model queries per step,
RMS tracking error of the true robot (rad) and the steps that fell back on the previous plan.
Extra rows (``--w-qd``, default 0) repeat the analytic runs without the velocity-tracking cost: with
the default ``w_qd = 10`` a longer horizon tracks the positions worse, with the exact model as well
(the cost trades position against velocity error over more steps), and without it better.

One thread (torch and BLAS) unless ``--threads``; the load average is printed because the machine may
be shared (the step times are medians over the 100 steps; the first step's warm-up is excluded by
the median).

Usage::

    python benchmarks/bench_mpc.py                          # both robots, horizons 5 and 20
    python benchmarks/bench_mpc.py --robots panda5 --horizons 5 20 40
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


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", nargs="+", default=["panda5", "ur10"])
    p.add_argument("--horizons", type=int, nargs="+", default=[5, 20])
    p.add_argument("--derivatives", nargs="+", default=["fd", "auto"], choices=["fd", "auto"])
    p.add_argument("--seconds", type=float, default=1.0, help="length of the tracked segment, s")
    p.add_argument("--iterations", type=int, default=1, help="DDP iterations per control step")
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
            ref = control.Reference.from_dataset(test, args.seconds, start=1.0)
            for label, model in (("exact", robot), ("GIP", gip)):
                runs = [(H, d, 10.0) for H in args.horizons for d in args.derivatives]
                runs += [(H, "auto", w) for H in args.horizons for w in args.w_qd]
                for H, d, w_qd in runs:
                    mpc = control.MPCTracker(model, ref.rate, horizon=H, warmup=10, iterations=args.iterations,
                                             w_qd=w_qd, u_max=robot.model.effortLimit, derivatives=d)
                    t0 = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)  # the fallbacks are counted
                        cl = control.closed_loop(robot, mpc, ref, method="rk4")
                    st = mpc.stats
                    rows.append((name, len(train), label, H, mpc.derivatives_used, w_qd, 1e3 * st.median_step_s,
                                 st.queries / max(st.steps, 1), cl.rms_tracking_error(), len(st.fallbacks),
                                 time.perf_counter() - t0))
                    r = rows[-1]
                    print(f"# {r[0]} {r[2]} H={r[3]} {r[4]} w_qd={r[5]:g}: {r[6]:.2f} ms/step, RMS {r[8]:.3g} rad "
                          f"({r[10]:.0f} s)", flush=True)
    print(f"$ {cmd}")
    print(f"{args.seconds:g} s of chapter 6's test trajectory at 100 Hz, FDDP with torque limits, {args.iterations} "
          f"iteration(s) per step; float64, {args.threads} thread(s); load average at start {load0}, at end "
          f"{os.getloadavg()} (a shared 2-core machine)")
    print(f"{'robot':>6} {'N':>6} {'model':>5} {'H':>3} {'derivatives':>11} {'w_qd':>5} {'median ms/step':>14} "
          f"{'queries/step':>12} {'RMS tracking rad':>16} {'fallbacks':>9}")
    for name, N, label, H, d, w_qd, ms, qps, rms, fb, _ in rows:
        print(f"{name:>6} {N:>6} {label:>5} {H:>3} {d:>11} {w_qd:>5g} {ms:>14.2f} {qps:>12.0f} {rms:>16.4g} {fb:>9}")


if __name__ == "__main__":
    main()
