"""The Lagrangian GP in function space (i2f_tutorial.lse): LSE and LIP-function-space against GIP.

For each robot (PANDA 2-5 DoF, UR10) and training size N (100 Hz, 0.01 N m torque noise, seed 0) and a test
trajectory (seed 1, 10 s): LSE (``LagrangianGP(robot, "se")``), LIP in function space
(``LagrangianGP(robot, "gip")``, chain structure) and, for reference, GIP (``InverseDynamicsGP(robot, "gip")``)
with their default knobs, one torch thread, each in a fresh process. Printed per row: the fit time split
(hyperparameters / posterior, s), the process's peak resident memory (GiB; ``base``: the same
process before the fit, with the imports and the data), the torque RMSE against the noise-free torques (N m), and the median |q̈ error|
of Inverse2Forward (``inverse2forward.forward_dynamics(model, q, qd, tau_true)`` against
``robot.forward_dynamics``, rad/s²). Wall-clock on a possibly shared machine (the load average is printed).

Usage::

    python benchmarks/bench_lse.py                                   # the default table (PANDA 2-5, UR10 1000, 3000)
    python benchmarks/bench_lse.py --rows panda2:1000 ur10:1000 --models lse lip_fs
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import os
import resource
import time

DEFAULT_ROWS = ["panda2:1000", "panda3:1000", "panda4:1000", "panda5:1000", "ur10:1000", "ur10:3000"]
MODELS = ("lse", "lip_fs", "gip")


def _rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def run_one(robot_spec: str, n_train: int, model_name: str) -> dict:
    """Fit one model in this (fresh) process and score it; returns the row's numbers."""
    import numpy as np
    import torch

    from i2f_tutorial import data, inverse2forward, robots
    from i2f_tutorial.lse import LagrangianGP
    from i2f_tutorial.models import InverseDynamicsGP

    torch.set_num_threads(1)
    name, dof = ("ur10", None) if robot_spec == "ur10" else ("panda", int(robot_spec.removeprefix("panda")))
    robot = robots.load(name, dof=dof)
    train = data.simulate(robot, duration=n_train / 100.0, noise_std=0.01, seed=0)
    test = data.simulate(robot, duration=10.0, noise_std=0.01, seed=1)
    aba = robot.forward_dynamics(test.q, test.qd, test.tau_true)
    base = _rss_gib()
    if model_name == "gip":
        model = InverseDynamicsGP(robot, "gip", progress=False)
    else:
        model = LagrangianGP(robot, "se" if model_name == "lse" else "gip")
    t0 = time.perf_counter()
    model.fit(train)
    fit_s = time.perf_counter() - t0
    tm = getattr(model, "timings_", {})
    hyp = float(np.sum(tm.get("hyperparameters", [np.nan])))
    post = float(np.sum(tm.get("posterior", [np.nan])))
    t1 = time.perf_counter()
    tau = model(test.q, test.qd, test.qdd)
    pred_s = time.perf_counter() - t1
    rmse = float(np.sqrt(np.mean((tau - test.tau_true) ** 2)))
    qdd = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau_true, warn=False)
    med = float(np.median(np.abs(qdd - aba)))
    return {"fit": fit_s, "hyp": hyp, "post": post, "pred": pred_s, "rss": _rss_gib(), "base": base, "rmse": rmse,
            "med": med}


def main() -> None:
    """Run every (robot, N, model) in a fresh process and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", nargs="+", default=DEFAULT_ROWS, help="robot:N, robot in panda2..panda7, ur10")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--gip-max-n", type=int, default=1000, help="GIP (reference) only up to this N")
    args = parser.parse_args()
    print(f"noise 0.01 N m, test 10 s (seed 1), one torch thread per fresh process, load average "
          f"{os.getloadavg()[0]:.2f} at start")
    print(f"{'robot':>6} {'N':>5} {'model':>7} {'hyp s':>7} {'post s':>7} {'fit s':>7} {'pred s':>7} {'peak GiB':>8} {'base':>5} "
          f"{'tau RMSE':>9} {'qdd med':>9} {'load':>5}")
    ctx = mp.get_context("spawn")
    for row in args.rows:
        spec, n = row.split(":")
        for m in args.models:
            if m == "gip" and int(n) > args.gip_max_n:
                continue
            with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
                r = pool.submit(run_one, spec, int(n), m).result()
            print(f"{spec:>6} {n:>5} {m:>7} {r['hyp']:>7.1f} {r['post']:>7.1f} {r['fit']:>7.1f} {r['pred']:>7.2f} "
                  f"{r['rss']:>8.2f} {r['base']:>5.2f} {r['rmse']:>9.4g} {r['med']:>9.3g} {os.getloadavg()[0]:>5.2f}", flush=True)


if __name__ == "__main__":
    main()
