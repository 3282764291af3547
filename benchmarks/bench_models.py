"""Benchmark the GP models: training and posterior time, peak memory, Inverse2Forward throughput.

For the SE and GIP inverse-dynamics models of a 5-DoF PANDA (default training knobs, 0.01 N m
noise, 100 Hz data) and each training size N, one subprocess reports:

* hyperparameter time per joint (exact marginal likelihood on the random ``n_subset`` = 1,000
  subset: independent of N once N >= 1,000) and posterior time per joint (kernel matrix and one
  exact N x N Cholesky), both measured on ``--joints`` joints (default 1, the slowest case being
  the same for all joints);
* peak resident memory of the subprocess (``ru_maxrss``, torch allocations included);
* at the largest N, with the full model (all joints): Inverse2Forward throughput (forward-dynamics
  queries per second through ``i2f_tutorial.inverse2forward.forward_dynamics``, which uses the
  model's ``components`` fast path; for GIP also with the q-factor summed over the N samples instead
  of GIP's weight space, and the generic n + 2 evaluations for comparison) beside Pinocchio's
  ABA (``robot.forward_dynamics``) on the same queries, and the accuracy of both models.

Targets: one joint's posterior at N = 10,000 under 20 s; I2F at N = 10,000, 5 DoF >= 2,000 queries/s.
Timings are wall-clock; the load average is printed because the machine may be shared.

Usage::

    python benchmarks/bench_models.py                      # N = 1000 2000 5000 10000 (many minutes)
    python benchmarks/bench_models.py --sizes 500 1000 --kernels gip --queries 500
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def _one_joint(model, train, joint: int) -> tuple[float, float]:
    """Hyperparameters and posterior of one joint through the public per-joint step of ``model.fit``; (s, s)."""
    from i2f_tutorial.gp import random_subset

    xs, y = model.training_inputs(train)
    subset = random_subset(len(train), model.config.n_subset, model.config.seed)
    _, _, (hyper_s, posterior_s) = model.fit_joint(joint, xs[joint], y[:, joint], subset=subset, keep_cholesky=False)
    return hyper_s, posterior_s


def worker(kernel: str, n_train: int, dof: int, queries: int, joints: int, full: bool) -> dict:
    """Measure one (kernel, N) in this process and return the numbers."""
    import numpy as np
    import torch

    from i2f_tutorial import data, inverse2forward, robots
    from i2f_tutorial.models import InverseDynamicsGP

    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # pay torch.optim's one-time import here
    robot = robots.load("panda", dof=dof)
    train = data.simulate(robot, duration=n_train / 100.0, rate=100.0, noise_std=0.01, seed=0)
    model = InverseDynamicsGP(robot, kernel, progress=False)
    out = {"kernel": kernel, "N": len(train), "dof": dof, "threads": torch.get_num_threads()}
    if full:
        t0 = time.perf_counter()
        model.fit(train)
        out.update(fit_s=time.perf_counter() - t0, hyper_s=model.timings_["hyperparameters"],
                   posterior_s=model.timings_["posterior"], jitter=model.jitter_)
        test = data.simulate(robot, duration=queries / 100.0, rate=100.0, noise_std=0.01, seed=1)
        q, qd, tau = test.q, test.qd, test.tau
        t = time.perf_counter()
        inverse2forward.forward_dynamics(model, q[:10], qd[:10], tau[:10])  # warm-up (GIP: builds its weights)
        out["first_call_s"] = time.perf_counter() - t
        t = time.perf_counter()
        qdd_hat = inverse2forward.forward_dynamics(model, q, qd, tau)
        i2f_s = time.perf_counter() - t
        t = time.perf_counter()
        qdd_aba = robot.forward_dynamics(q, qd, tau)
        aba_s = time.perf_counter() - t
        t = time.perf_counter()
        model.components(q, qd, method="generic")
        generic_s = time.perf_counter() - t
        nsum_qps = None
        if kernel == "gip":  # the same fast path with the q-factor summed over the N samples (no weight space)
            for gp in model.gps_:
                gp.kernel.weight_space = False
            t = time.perf_counter()
            qdd_nsum = inverse2forward.forward_dynamics(model, q, qd, tau)
            nsum_qps = len(q) / (time.perf_counter() - t)
            for gp in model.gps_:
                gp.kernel.weight_space = None
            out["nsum_gap"] = float(np.abs(qdd_nsum - qdd_hat).max())
        err = np.linalg.norm(qdd_hat - qdd_aba, axis=1)
        tau_hat = model(test.q, test.qd, test.qdd)
        out.update(queries=len(q), i2f_qps=len(q) / i2f_s, aba_qps=len(q) / aba_s, generic_qps=len(q) / generic_s,
                   nsum_qps=nsum_qps,
                   median_acc_err=float(np.median(err)),
                   tau_rmse=float(np.sqrt(np.mean((tau_hat - test.tau_true) ** 2))))
    else:
        times = [_one_joint(model, train, j) for j in range(min(joints, dof))]
        out.update(hyper_s=[t[0] for t in times], posterior_s=[t[1] for t in times])
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 2000, 5000, 10000], help="training sizes N")
    p.add_argument("--kernels", nargs="+", default=["se", "gip"], choices=["se", "gip", "sp"])
    p.add_argument("--dof", type=int, default=5)
    p.add_argument("--joints", type=int, default=1, help="joints timed at the sizes below the largest")
    p.add_argument("--queries", type=int, default=2000, help="forward-dynamics queries for the throughput")
    p.add_argument("--worker", nargs=2, metavar=("KERNEL", "N"), help=argparse.SUPPRESS)
    p.add_argument("--full", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], int(args.worker[1]), args.dof, args.queries, args.joints, args.full)))
        return
    largest = max(args.sizes)
    print(f"PANDA {args.dof} DoF, noise 0.01 N m, default InverseDynamicsGP knobs; one subprocess per row; "
          f"load average at start {os.getloadavg()[0]:.1f}")
    print(f"{'kernel':>6} {'N':>6} {'joints':>6} {'hyper/joint s':>13} {'post/joint s':>12} {'max post s':>10} "
          f"{'peak MiB':>9} {'threads':>7}")
    rows = []
    for kernel in args.kernels:
        for n in sorted(args.sizes):
            cmd = [sys.executable, __file__, "--worker", kernel, str(n), "--dof", str(args.dof),
                   "--queries", str(args.queries), "--joints", str(args.joints)] + (["--full"] if n == largest else [])
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                print(f"{kernel:>6} {n:>6} FAILED\n{res.stderr[-2000:]}")
                continue
            r = json.loads(res.stdout.strip().splitlines()[-1])
            rows.append(r)
            h, po = r["hyper_s"], r["posterior_s"]
            print(f"{kernel:>6} {r['N']:>6} {len(h):>6} {sum(h) / len(h):>13.2f} {sum(po) / len(po):>12.2f} "
                  f"{max(po):>10.2f} {r['peak_rss_mib']:>9.0f} {r['threads']:>7}", flush=True)
    full = [r for r in rows if "i2f_qps" in r]
    if full:
        print(f"\nFull {args.dof}-joint models at N = {largest} (fit wall time), Inverse2Forward on {args.queries} "
              "queries (forward_dynamics with the components fast path) vs Pinocchio ABA on the same queries")
        print(f"{'kernel':>6} {'fit s':>7} {'I2F q/s':>9} {'N-sum q/s':>9} {'generic q/s':>11} {'ABA q/s':>9} "
              f"{'median |qdd err|':>17} {'tau RMSE':>9}")
        for r in full:
            nsum = "-" if r.get("nsum_qps") is None else f"{r['nsum_qps']:.0f}"
            print(f"{r['kernel']:>6} {r['fit_s']:>7.1f} {r['i2f_qps']:>9.0f} {nsum:>9} {r['generic_qps']:>11.0f} "
                  f"{r['aba_qps']:>9.0f} {r['median_acc_err']:>17.4f} {r['tau_rmse']:>9.4f}")
        for r in full:
            if r.get("nsum_gap") is not None:
                print(f"{r['kernel']}: first 10-query call {r['first_call_s']:.2f} s (builds the weight space once); "
                      f"max |qdd| difference, weight space vs N-sum: {r['nsum_gap']:.1e} rad/s^2")
    post = [max(r["posterior_s"]) for r in rows if r["N"] == 10000]
    if post:
        print(f"\ntarget: one joint's posterior at N = 10,000 < 20 s: worst {max(post):.1f} s")
    qps = [r["i2f_qps"] for r in full if r["N"] == 10000]
    if qps:
        print(f"target: I2F >= 2,000 queries/s at N = 10,000: worst {min(qps):.0f} q/s")
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
