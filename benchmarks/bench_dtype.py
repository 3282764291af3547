"""Benchmark the models' ``dtype``: float64 (the default) against float32, speed and accuracy.

For the SE and GIP inverse-dynamics models of a PANDA (3 DoF by default, default training knobs,
0.01 N m noise, 100 Hz data) at each training size N and each dtype, one subprocess reports:

* fit time (hyperparameters on the ``n_subset`` = 1,000 subset, then the exact posterior on all N);
* predict time of ``--queries`` torque predictions (posterior mean);
* Inverse2Forward time of ``--queries`` forward-dynamics queries (``inverse2forward.forward_dynamics``,
  the components fast path);
* torque RMSE against the noise-free torques, q̈ RMSE of Inverse2Forward against the true accelerations,
  the largest jitter the posterior Cholesky needed and the number of RuntimeWarnings (jitter, early stops);
* for float32, the RMS gap of its torque predictions to the float64 model's (same data and seed).

Timings are wall-clock on the CPU (``torch.get_num_threads()`` threads; the load average is printed,
as the machine may be shared). A GPU is where float32 pays most; this measures the CPU.

Usage::

    python benchmarks/bench_dtype.py                              # 3 DoF, N = 2000 5000 (many minutes)
    python benchmarks/bench_dtype.py --n-subset 300 --iterations 60 --lbfgs-iterations 20   # lighter knobs
    python benchmarks/bench_dtype.py --sizes 1000 --kernels gip --dtypes float64 float32 --queries 500
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def worker(kernel: str, n_train: int, dof: int, queries: int, dtype: str, out_path: str | None, knobs: dict,
           threads: int | None) -> dict:
    """Fit and time one (kernel, N, dtype) in this process; save its test predictions to ``out_path``."""
    import warnings

    import numpy as np
    import torch

    if threads:
        torch.set_num_threads(threads)

    from i2f_tutorial import data, inverse2forward, robots
    from i2f_tutorial.models import InverseDynamicsGP

    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # pay torch.optim's one-time import here
    robot = robots.load("panda", dof=dof)
    train = data.simulate(robot, duration=n_train / 100.0, rate=100.0, noise_std=0.01, seed=0)
    test = data.simulate(robot, duration=queries / 100.0, rate=100.0, noise_std=0.01, seed=1)
    model = InverseDynamicsGP(robot, kernel, dtype=dtype, progress=False, **knobs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        t = time.perf_counter()
        model.fit(train)
        fit_s = time.perf_counter() - t
        model.predict(test.q[:10], test.qd[:10], test.qdd[:10])  # warm-up (caches built once per model)
        t = time.perf_counter()
        tau_hat = model.predict(test.q, test.qd, test.qdd)
        predict_s = time.perf_counter() - t
        inverse2forward.forward_dynamics(model, test.q[:10], test.qd[:10], test.tau[:10], warn=False)  # warm-up
        t = time.perf_counter()
        qdd_hat = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau, warn=False)
        i2f_s = time.perf_counter() - t
    if out_path:
        np.save(out_path, tau_hat)
    return {"kernel": kernel, "N": len(train), "dof": dof, "dtype": dtype, "threads": torch.get_num_threads(),
            "queries": len(test), "fit_s": fit_s, "predict_s": predict_s, "i2f_s": i2f_s,
            "tau_rmse": float(np.sqrt(np.mean((tau_hat - test.tau_true) ** 2))),
            "qdd_rmse": float(np.sqrt(np.mean((qdd_hat - test.qdd) ** 2))),
            "jitter": float(max(model.jitter_)), "warnings": sum(issubclass(w.category, RuntimeWarning) for w in caught)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[2000, 5000], help="training sizes N")
    p.add_argument("--kernels", nargs="+", default=["gip", "se"], choices=["se", "gip", "sp"])
    p.add_argument("--dtypes", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    p.add_argument("--dof", type=int, default=3)
    p.add_argument("--queries", type=int, default=1000, help="test queries for predict and Inverse2Forward")
    p.add_argument("--n-subset", type=int, help="hyperparameter subset (default: the models' 1000)")
    p.add_argument("--iterations", type=int, help="Adam steps (default: the models' 100)")
    p.add_argument("--lbfgs-iterations", type=int, help="L-BFGS iterations (default: the models' 50)")
    p.add_argument("--threads", type=int, help="torch threads per subprocess (default: torch's)")
    p.add_argument("--knobs", help=argparse.SUPPRESS)
    p.add_argument("--worker", nargs=3, metavar=("KERNEL", "N", "DTYPE"), help=argparse.SUPPRESS)
    p.add_argument("--save", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], int(args.worker[1]), args.dof, args.queries, args.worker[2], args.save,
                                json.loads(args.knobs or "{}"), args.threads)))
        return
    knobs = {k: v for k, v in (("n_subset", args.n_subset), ("iterations", args.iterations),
                               ("lbfgs_iterations", args.lbfgs_iterations)) if v is not None}
    import tempfile

    import numpy as np

    print(f"PANDA {args.dof} DoF, noise 0.01 N m, InverseDynamicsGP knobs {knobs or 'default'}, {args.queries} test "
          f"queries; one subprocess per row; load average at start {os.getloadavg()[0]:.1f}")
    print(f"{'kernel':>6} {'N':>5} {'dtype':>7} {'fit s':>7} {'predict s':>9} {'I2F s':>7} {'tau RMSE':>9} "
          f"{'qdd RMSE':>9} {'gap to f64':>10} {'max jitter':>10} {'warns':>5} {'threads':>7}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for kernel in args.kernels:
            for n in args.sizes:
                preds = {}
                for dtype in args.dtypes:
                    path = os.path.join(tmp, f"{kernel}_{n}_{dtype}.npy")
                    cmd = [sys.executable, __file__, "--worker", kernel, str(n), dtype, "--dof", str(args.dof),
                           "--queries", str(args.queries), "--save", path, "--knobs", json.dumps(knobs)]
                    cmd += ["--threads", str(args.threads)] if args.threads else []
                    res = subprocess.run(cmd, capture_output=True, text=True)
                    if res.returncode != 0:
                        print(f"{kernel:>6} {n:>5} {dtype:>7} FAILED\n{res.stderr[-2000:]}", flush=True)
                        continue
                    r = json.loads(res.stdout.strip().splitlines()[-1])
                    preds[dtype] = np.load(path)
                    gap = "-" if dtype == "float64" or "float64" not in preds else \
                        f"{np.sqrt(np.mean((preds[dtype] - preds['float64']) ** 2)):.4f}"
                    print(f"{kernel:>6} {r['N']:>5} {dtype:>7} {r['fit_s']:>7.1f} {r['predict_s']:>9.3f} {r['i2f_s']:>7.3f} "
                          f"{r['tau_rmse']:>9.4f} {r['qdd_rmse']:>9.4f} {gap:>10} {r['jitter']:>10.1e} {r['warnings']:>5} "
                          f"{r['threads']:>7}", flush=True)


if __name__ == "__main__":
    main()
