"""LIP (i2f_tutorial.lagrangian) against GIP (InverseDynamicsGP, kernel "gip"): size, fit time, memory, accuracy.

For each PANDA DoF: N training samples (100 Hz, 0.01 N m torque noise, seed 0) and a test trajectory
(seed 1, 10 s); LIP with its defaults (chain structure, a 200-row evidence subset, 50 L-BFGS iterations), GIP
with the paper profile's knobs (``PAPER_DOF_KNOBS``: a 1,000-sample subset, 30 Adam steps, 50 L-BFGS
iterations), one torch thread. Each (DoF, model) runs in its own process, so that its peak resident memory
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``) is its own. Printed per row: LIP's feature count P and the exact
posterior's memory (weight space: the P x P factor, ``8 P²`` bytes, and the precision while fitting, the same
again, whatever N; GIP: the N x N Cholesky per joint, ``8 N²``), the fit time split into hyperparameters and
posterior (s), peak RSS (GiB), the torque RMSE against the noise-free torques (N m) and the median |q̈ error| of
Inverse2Forward against ABA on the noise-free test torques (rad/s²). Timings are wall-clock on a possibly shared
machine (the load average is printed).

Usage::

    python benchmarks/bench_lagrangian.py                              # 2, 3, 4 DoF, N = 1000
    python benchmarks/bench_lagrangian.py --dofs 2 3 4 5 --n-train 2000
    python benchmarks/bench_lagrangian.py --dofs 5 --n-train 10000 --gip-n-train 2000
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys


def _row(dof: int, name: str, n_train: int) -> dict:
    """Fit one model on one data set in this process and measure it."""
    import resource
    import time

    import numpy as np
    import torch

    from i2f_tutorial import data, inverse2forward, robots
    from i2f_tutorial.experiments.profiles import PAPER_DOF_KNOBS
    from i2f_tutorial.lagrangian import LIPModel
    from i2f_tutorial.models import InverseDynamicsGP

    torch.set_num_threads(1)
    robot = robots.load("panda", dof=dof)
    train = data.simulate(robot, duration=n_train / 100.0, noise_std=0.01, seed=0)
    test = data.simulate(robot, duration=10.0, noise_std=0.01, seed=1)
    aba = robot.forward_dynamics(test.q, test.qd, test.tau_true)
    if name == "lip":
        model = LIPModel(robot)
        P = model.features.n_features
        memory = f"{2 * 8 * P * P / 2 ** 30:.2f}"  # factor + precision while fitting
    else:
        model = InverseDynamicsGP(robot, "gip", progress=False, **PAPER_DOF_KNOBS)
        P = "-"
        memory = f"{8 * n_train ** 2 / 2 ** 30:.2f}"  # one joint's N x N Cholesky at a time
    t0 = time.perf_counter()
    model.fit(train)
    fit_s = time.perf_counter() - t0
    tim = {k: float(sum(v)) for k, v in model.timings_.items()}
    tau = model(test.q, test.qd, test.qdd)
    qdd = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau_true, warn=False)
    return dict(dof=dof, model=name, N=train.q.shape[0], P=P, memory=memory, fit=fit_s, hyper=tim["hyperparameters"],
                post=tim["posterior"], rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20,
                rmse=float(np.sqrt(np.mean((tau - test.tau_true) ** 2))), qdd=float(np.median(np.abs(qdd - aba))))


def main() -> None:
    """Run the comparison and print one row per (DoF, model)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dofs", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--n-train", type=int, default=1000)
    parser.add_argument("--gip-n-train", type=int, default=None, help="GIP's N if not --n-train (GIP is the slower)")
    parser.add_argument("--models", nargs="+", default=["gip", "lip"], choices=["gip", "lip"])
    parser.add_argument("--one", nargs=3, metavar=("DOF", "MODEL", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(_row(int(args.one[0]), args.one[1], int(args.one[2]))))
        return
    print(" ".join(sys.argv))
    print(f"noise 0.01 N m, one thread, load average at start {os.getloadavg()[0]:.2f}")
    head = f"{'DoF':>3} {'model':>5} {'N':>6} {'P':>6} {'post GiB':>8} {'fit s':>7} {'hyper s':>7} {'post s':>7} " \
           f"{'peak GiB':>8} {'tau RMSE':>10} {'qdd med':>9} {'load':>5}"
    print(head, flush=True)
    for dof in args.dofs:
        for name in args.models:
            n = args.gip_n_train if (name == "gip" and args.gip_n_train) else args.n_train
            out = subprocess.run([sys.executable, __file__, "--one", str(dof), name, str(n)], capture_output=True,
                                 text=True, check=True).stdout.strip().splitlines()[-1]
            r = json.loads(out)
            print(f"{r['dof']:>3} {r['model']:>5} {r['N']:>6} {r['P']:>6} {r['memory']:>8} {r['fit']:>7.1f} "
                  f"{r['hyper']:>7.1f} {r['post']:>7.1f} {r['rss']:>8.2f} {r['rmse']:>10.4g} {r['qdd']:>9.3g} "
                  f"{os.getloadavg()[0]:>5.2f}", flush=True)


if __name__ == "__main__":
    main()
