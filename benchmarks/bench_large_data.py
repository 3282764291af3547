"""Benchmark learning from large data sets: fit time, peak memory and accuracy against N.

A 3-DoF PANDA (the library's simulator, 100 Hz, 0.01 N m torque noise) is trained on N samples,
N = 10^3 ... 10^6 (10 s ... 10,000 s of data), with

* GIP, ``method="weight_space"``: the exact posterior as Bayesian linear regression on GIP's
  1,250 explicit features, sufficient statistics summed over row chunks (memory independent of N);
* GIP and SE, ``method="exact"``: one N x N Cholesky per joint, up to N = 10^4 (the paper's size;
  10^5 would need 80 GB per joint);
* GIP and SE, ``method="inducing"``: SGPR's sparse posterior on 1,000 inducing inputs (the
  hyperparameter subset), O(N M^2) time and O(M^2) memory, from N = 10^4 on;
* with ``--cases se:svgp``: GPyTorch's SVGP (``method="svgp"``), inducing inputs learned on mini-batches.

Hyperparameters are fitted on the same 1,000-sample subset size in every case (the library's
defaults), so the posterior on N rows is what grows. Each case runs in a fresh process, so its
peak resident memory (``ru_maxrss``) is its own. Printed per case: seconds to simulate the data,
to fit the hyperparameters and the posterior, peak memory, torque RMSE against the noise-free
torques and the median and 90th percentile of the Inverse2Forward acceleration error
``|q̈_true - q̈_hat|`` on a fixed 30 s test trajectory.

Usage::

    python benchmarks/bench_large_data.py                                 # the full grid (about 15 min on 2 cores)
    python benchmarks/bench_large_data.py --sizes 1000 10000 --json /tmp/large.json --plot /tmp/large.png
    python benchmarks/bench_large_data.py --dof 2 --sizes 1000 3000       # a quick look
    python benchmarks/bench_large_data.py --dof 5 --sizes 100000 --cases gip:inducing se:inducing
    python benchmarks/bench_large_data.py --sizes 1000000 --cases gip:weight_space --n-subset 3000
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

CASES = (("gip", "weight_space"), ("gip", "exact"), ("gip", "inducing"), ("se", "exact"), ("se", "inducing"))
EXACT_MAX = 10_000
INDUCING_MIN = 10_000  # below, the exact posterior is cheap: the default grid fits no sparse one


def run_case(dof: int, kernel: str, method: str, n: int, seed: int, n_subset: int = 1000) -> dict:
    """One fit in this process: times, peak memory and test errors."""
    import numpy as np

    from i2f_tutorial import data, inverse2forward as i2f, robots
    from i2f_tutorial.models import InverseDynamicsGP

    robot = robots.load("panda", dof=dof)
    t0 = time.perf_counter()
    train = data.simulate(robot, duration=n / 100.0, noise_std=0.01, seed=seed)
    test = data.simulate(robot, duration=30.0, noise_std=0.01, seed=seed + 1)
    t_sim = time.perf_counter() - t0
    model = InverseDynamicsGP(robot, kernel, method=method, n_subset=n_subset, progress=False).fit(train)
    t0 = time.perf_counter()
    tau = model.predict(test.q, test.qd, test.qdd)
    qdd = i2f.forward_dynamics(model, test.q, test.qd, test.tau, warn=False)
    t_pred = time.perf_counter() - t0
    err = np.linalg.norm(qdd - test.qdd, axis=1)
    return {"dof": dof, "kernel": kernel, "method": method, "n": len(train), "n_subset": n_subset, "simulate_s": t_sim,
            "hyperparameters_s": float(sum(model.timings_["hyperparameters"])),
            "posterior_s": float(sum(model.timings_["posterior"])), "predict_s": t_pred,
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
            "tau_rmse": float(np.sqrt(np.mean((tau - test.tau_true) ** 2))),
            "qdd_median": float(np.median(err)), "qdd_p90": float(np.quantile(err, 0.9))}


def _table(rows: list[dict]) -> str:
    head = f"{'kernel':<6} {'method':<13} {'N':>9} {'subset':>6} {'sim s':>7} {'hyper s':>8} {'post s':>8} {'total s':>8} " \
           f"{'peak GiB':>9} {'tau RMSE':>9} {'qdd med':>8} {'qdd p90':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        total = r["simulate_s"] + r["hyperparameters_s"] + r["posterior_s"]
        lines.append(f"{r['kernel']:<6} {r['method']:<13} {r['n']:>9,} {r.get('n_subset', 1000):>6,} {r['simulate_s']:>7.1f} "
                     f"{r['hyperparameters_s']:>8.1f} {r['posterior_s']:>8.1f} {total:>8.1f} {r['peak_rss_gib']:>9.2f} "
                     f"{r['tau_rmse']:>9.2e} {r['qdd_median']:>8.4f} {r['qdd_p90']:>8.4f}")
    return "\n".join(lines)


def _plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    for kernel, method, sub in dict.fromkeys((r["kernel"], r["method"], r.get("n_subset", 1000)) for r in rows):
        rs = sorted((r for r in rows if (r["kernel"], r["method"], r.get("n_subset", 1000)) == (kernel, method, sub)),
                    key=lambda r: r["n"])
        n = [r["n"] for r in rs]
        label = f"{kernel.upper()} {method.replace('_', ' ')}" + ("" if sub == 1000 else f", hyperparameters on {sub:,} rows")
        axes[0].loglog(n, [r["tau_rmse"] for r in rs], "o-", label=label)
        axes[1].loglog(n, [r["qdd_median"] for r in rs], "o-", label=label)
        axes[2].loglog(n, [r["hyperparameters_s"] + r["posterior_s"] for r in rs], "o-", label=label)
    for ax, title in zip(axes, ("torque RMSE (N m)", "median q̈ error (rad/s²)", "fit time (s): hyperparameters + posterior")):
        ax.axvline(10_000, color="0.6", ls=":", lw=1)
        ax.set_xlabel("training samples N")
        ax.set_title(title)
    axes[0].legend(fontsize=7)
    axes[0].text(10_000, 1.02, " paper's N", transform=axes[0].get_xaxis_transform(), fontsize=8, color="0.4")
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dof", type=int, default=3)
    p.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000, 1_000_000])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-subset", type=int, default=1000,
                   help="rows the hyperparameters are fitted on (default 1000, the models' default)")
    p.add_argument("--cases", nargs="+", metavar="KERNEL:METHOD", default=None,
                   help="cases to run (default: " + " ".join(f"{k}:{m}" for k, m in CASES) + ")")
    p.add_argument("--json", help="write the rows to this file")
    p.add_argument("--from-json", nargs="+", metavar="FILE",
                   help="run nothing: print the table (and --plot) of rows written by earlier --json runs")
    p.add_argument("--plot", help="write the figure (PNG) to this file")
    p.add_argument("--case", nargs=3, metavar=("KERNEL", "METHOD", "N"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.case:
        kernel, method, n = args.case
        print(json.dumps(run_case(args.dof, kernel, method, int(n), args.seed, args.n_subset)))
        return 0
    if args.from_json:
        rows = [r for f in args.from_json for r in json.load(open(f))]
        print(_table(sorted(rows, key=lambda r: (r["n"], r["kernel"], r["method"], r.get("n_subset", 1000)))))
        if args.plot:
            _plot(rows, args.plot)
        return 0
    cases = CASES if args.cases is None else [tuple(c.split(":", 1)) for c in args.cases]
    rows = []
    print(f"== large-data benchmark: PANDA {args.dof} DoF, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}",
          flush=True)
    for n in args.sizes:
        for kernel, method in cases:
            if args.cases is None and ((method == "exact" and n > EXACT_MAX) or (method in ("inducing", "svgp") and n < INDUCING_MIN)):
                continue
            out = subprocess.run([sys.executable, __file__, "--dof", str(args.dof), "--seed", str(args.seed),
                                  "--n-subset", str(args.n_subset),
                                  "--case", kernel, method, str(n)], capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{kernel} {method} N={n}: failed\n{out.stderr[-2000:]}", file=sys.stderr)
                continue
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(_table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(_table(rows))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    if args.plot:
        _plot(rows, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
