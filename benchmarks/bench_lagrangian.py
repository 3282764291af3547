"""LIP (i2f_tutorial.lagrangian) against GIP (InverseDynamicsGP, kernel "gip"): torque RMSE and fit time.

For each PANDA DoF: N training samples (100 Hz, 0.01 N m torque noise, seed 0) and a test trajectory
(seed 1, 10 s); both models with their default training knobs, one torch thread. Printed per DoF:
LIP's feature count P, the fit times (s), the torque RMSE against the noise-free torques (N m), and the
median |q̈ error| of Inverse2Forward against ABA on the noise-free test torques (rad/s²). Timings are
wall-clock on a possibly shared machine (the load average is printed).

Usage::

    python benchmarks/bench_lagrangian.py                  # 2, 3, 4 DoF, N = 1000
    python benchmarks/bench_lagrangian.py --dofs 2 3 --n-train 2000
"""
from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    """Run the comparison and print one row per (DoF, model)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dofs", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--n-train", type=int, default=1000)
    args = parser.parse_args()

    import numpy as np
    import torch

    from i2f_tutorial import data, inverse2forward, robots
    from i2f_tutorial.lagrangian import LIPModel
    from i2f_tutorial.models import InverseDynamicsGP

    torch.set_num_threads(1)
    print(f"N = {args.n_train}, noise 0.01 N m, one thread, load average {os.getloadavg()[0]:.2f}")
    print(f"{'DoF':>3} {'model':>5} {'P':>6} {'fit s':>7} {'tau RMSE':>10} {'qdd med':>9}")
    for dof in args.dofs:
        robot = robots.load("panda", dof=dof)
        train = data.simulate(robot, duration=args.n_train / 100.0, noise_std=0.01, seed=0)
        test = data.simulate(robot, duration=10.0, noise_std=0.01, seed=1)
        aba = robot.forward_dynamics(test.q, test.qd, test.tau_true)
        for name in ("gip", "lip"):
            model = LIPModel(robot) if name == "lip" else InverseDynamicsGP(robot, "gip", progress=False)
            t0 = time.perf_counter()
            model.fit(train)
            fit_s = time.perf_counter() - t0
            tau = model(test.q, test.qd, test.qdd)
            rmse = float(np.sqrt(np.mean((tau - test.tau_true) ** 2)))
            qdd = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau_true, warn=False)
            med = float(np.median(np.abs(qdd - aba)))
            P = model.features.n_features if name == "lip" else "-"
            print(f"{dof:>3} {name:>5} {P:>6} {fit_s:>7.1f} {rmse:>10.4g} {med:>9.3g}", flush=True)


if __name__ == "__main__":
    main()
