"""Benchmark the approximate covariances of q̈ (``cov_method="root"``: a rank-k root of (K + σ²I)⁻¹, LOVE-style;
``cov_method="nystrom"``: a DTC root on m pivoted training rows) against the exact one.

For the GIP and SE inverse-dynamics models of a 5-DoF PANDA on N = 10,000 rows, either fitted here (``--models fit``,
cheap hyperparameter knobs ``n_subset=300, iterations=10, lbfgs_iterations=0``, cached under ``--model-dir``) on
``--states`` test states, or (``--models chapter7``) the paper-profile models of the DoF sweep that chapter 7's
uncertainty experiment scores, read from a cache folder (``--cache-dir``, as ``I2F_CACHE_DIR``:
``dof_sweep/paper-*/models/dof<n>-*/<kernel>.pt``), on its calibration states (``test_points`` = 300 evenly spaced
states of the sweep's test trajectory, :mod:`i2f_tutorial.experiments.uncertainty`):

* the mean-only :func:`~i2f_tutorial.inverse2forward.forward_dynamics` time (after a warm-up call);
* the exact covariance (``return_cov=True``, the default path) with each joint's Cholesky factor kept (its one-time
  cost reported apart), and its ratio to the mean-only time;
* per method and rank / tolerance (``--root-ranks``, ``--tols``, ``--nystrom-tols``, ``--nystrom-ranks``): the root's
  build time (all joints, once per model), the covariance time with the cached root and its ratio to the mean-only
  time, the rank per joint, the root's memory, and the max / median relative error of σ of q̈ against the exact one,
  with the torque noise (``include_noise=True``, the measured-torque calibration) and of the model part alone (the
  noise part ``B̂⁻¹ diag(σ²) B̂⁻ᵀ`` taken off both: the noise-free calibration);
* with ``--calibration``: chapter 7's calibration (:mod:`i2f_tutorial.experiments.uncertainty`, smoke profile,
  caches under ``--cache-dir``) computed twice, exact and with ``cov_method="root"`` injected into its
  ``forward_dynamics`` calls (the experiment itself is not changed), and the coverage / NLPD differences.

Timings are wall-clock on one thread (``torch.set_num_threads(1)``), the best of ``--repeats`` calls, each covariance call
right after a mean-only one (after a warm-up call), whose best time is the row's ``mean s``: the ratio of one row is
taken under one load. The load average is printed beside them because the machine may be shared.

Usage::

    python benchmarks/bench_covariance.py                                   # N = 10,000, 1,000 states (~20 min)
    python benchmarks/bench_covariance.py --models chapter7 --cache-dir ~/.cache/i2f-tutorial \
        --root-ranks 250 500 1000 --tols --nystrom-tols 0.01 0.1 --nystrom-ranks 500 1000   # chapter 7's models
    python benchmarks/bench_covariance.py --n-train 2000 --states 300 --kernels se --tols 0.05
    python benchmarks/bench_covariance.py --calibration                     # also chapter 7's smoke calibration
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np


def _load(kernel: str, n_train: int, dof: int, model_dir: Path):
    from i2f_tutorial import data, robots
    from i2f_tutorial.models import InverseDynamicsGP

    robot = robots.load("panda", dof=dof)
    path = model_dir / f"panda{dof}_{kernel}_{n_train}.pt"
    if path.exists():
        return robot, InverseDynamicsGP.load(path, robot), 0.0
    train = data.simulate(robot, duration=n_train / 100.0, rate=100.0, noise_std=0.01, seed=0)
    t = time.perf_counter()
    model = InverseDynamicsGP(robot, kernel, progress=False, n_subset=300, iterations=10, lbfgs_iterations=0,
                              keep_cholesky=False).fit(train)
    fit_s = time.perf_counter() - t
    model_dir.mkdir(parents=True, exist_ok=True)
    model.save(path)
    return robot, model, fit_s


def _chapter7(kernel: str, dof: int, cache_dir: Path):
    """Chapter 7's model of the paper DoF sweep and its calibration states (what the uncertainty experiment scores)."""
    from i2f_tutorial.experiments.base import get_experiment
    from i2f_tutorial.experiments.profiles import PROFILES
    from i2f_tutorial.experiments.uncertainty import DEFAULT_OPTIONS
    from i2f_tutorial.models import InverseDynamicsGP

    found = sorted(cache_dir.glob(f"dof_sweep/paper-*/models/dof{dof}-*/{kernel}.pt"))
    if len(found) != 1:
        raise SystemExit(f"--models chapter7 needs one paper DoF-sweep model dof_sweep/paper-*/models/dof{dof}-*/"
                         f"{kernel}.pt under --cache-dir {cache_dir}; found {[str(f) for f in found]}")
    sweep = get_experiment("dof_sweep")
    cfg = PROFILES["paper"].experiments["dof_sweep"]
    robot = sweep.robot(cfg, dof)
    _, test = sweep.datasets(cfg, robot, dof, None)
    idx = np.unique(np.linspace(0, len(test) - 1, min(DEFAULT_OPTIONS["test_points"], len(test))).round().astype(int))
    return (robot, InverseDynamicsGP.load(found[0], robot), test.q[idx], test.qd[idx], test.tau[idx], str(found[0]),
            test.qdd[idx], test.tau_true[idx])


def _best(fn, repeats: int, mean=None):
    """The result of ``fn()`` and its best wall time over ``repeats`` calls; with ``mean`` (the mean-only call), each
    call of ``fn`` follows one of ``mean`` and the best mean-only time comes too (a ratio robust to a changing load)."""
    best, best_mean, out = float("inf"), float("inf"), None
    for _ in range(max(1, repeats)):
        if mean is not None:
            t = time.perf_counter()
            mean()
            best_mean = min(best_mean, time.perf_counter() - t)
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return (out, best) if mean is None else (out, best, best_mean)


def _sd(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(np.einsum("tii->ti", cov), 0.0))


def _errors(c: np.ndarray, c0: np.ndarray) -> tuple[float, float]:
    rel = np.abs(_sd(c) / _sd(c0) - 1.0)
    rel = rel[np.isfinite(rel)]
    return float(rel.max()), float(np.median(rel))


def bench_kernel(kernel: str, args):
    """The rows of one kernel's table, each yielded as soon as it is measured."""
    from i2f_tutorial import data, inverse2forward as i2f

    from i2f_tutorial.uncertainty import calibration

    qdd = tau_true = None
    if args.models == "chapter7":
        robot, model, q, qd, tau, src, qdd, tau_true = _chapter7(kernel, args.dof, Path(args.cache_dir).expanduser())
        fit_s = 0.0
        print(f"  {kernel}: {src}, {len(q)} calibration states", flush=True)
    else:
        robot, model, fit_s = _load(kernel, args.n_train, args.dof, Path(args.model_dir))
        test = data.simulate(robot, duration=args.states / 100.0 + 0.01, rate=100.0, noise_std=0.01, seed=1)
        q, qd, tau = test.q[: args.states], test.qd[: args.states], test.tau[: args.states]
    _, B, _ = i2f.components(model, q, qd)
    Binv = np.linalg.inv(B)
    noise_part = (Binv * (model.noise_std_ ** 2)[None, None, :]) @ np.swapaxes(Binv, 1, 2)
    fd = functools.partial(i2f.forward_dynamics, model, q, qd, tau, warn=False)
    i2f.forward_dynamics(model, q[:2], qd[:2], tau[:2], warn=False)  # warm-up (GIP builds its weight-space weights)
    _, mean_s = _best(fd, args.repeats + 1)
    t = time.perf_counter()
    model.keep_cholesky()
    factor_s = time.perf_counter() - t
    (a0, c0), exact_s, mean_x = _best(lambda: fd(return_cov=True), args.repeats, fd)
    N = model.gps_[0].x_train.shape[0]

    def scores(a, c, **kw) -> tuple:
        """Chapter 7's calibration of these states: (measured, noise-free) :class:`Calibration` (None without truth)."""
        if qdd is None:
            return None, None
        ac, cc = i2f.forward_dynamics(model, q, qd, tau_true, warn=False, return_cov=True, include_noise=False, **kw)
        return calibration(qdd, a, c), calibration(qdd, ac, cc)

    ref = scores(a0, c0)
    if ref[0] is not None:
        for name, cal in zip(("measured", "noise-free"), ref):
            print(f"  {kernel} exact calibration, {name} torques: 95 % coverage {np.round(100 * cal.at(0.95), 1).tolist()} % "
                  f"(Monte Carlo error ±{100 * np.sqrt(0.95 * 0.05 / cal.n_samples):.1f} pp), NLPD {cal.nlpd:.4f}", flush=True)
    base = {"kernel": kernel, "N": N, "mean_s": mean_s, "fit_s": fit_s}
    yield {**base, "mean_s": min(mean_s, mean_x), "method": "exact", "build_s": factor_s, "cov_s": exact_s, "ranks": "-",
           "mem_MB": 8 * N * N * len(model.gps_) / 2**20, "err_max": 0.0, "err_med": 0.0, "err_model_max": 0.0,
           "err_model_med": 0.0, "load": os.getloadavg()[0], "cal": "-"}
    plan = ([("root", "cov_rank", r) for r in args.root_ranks] + [("root", "cov_tol", t) for t in args.tols]
            + [("nystrom", "cov_tol", t) for t in args.nystrom_tols]
            + [("nystrom", "cov_rank", r) for r in args.nystrom_ranks])
    for method, knob, value in plan:
        kw = {knob: value}
        build = "covariance_root" if method == "root" else "nystrom_root"
        t = time.perf_counter()
        roots = [getattr(gp.posterior, build)(**{knob[4:]: value}) for gp in model.gps_]
        build_s = time.perf_counter() - t
        (a, c), cov_s, mean_r = _best(lambda: fd(return_cov=True, cov_method=method, **kw), args.repeats, fd)
        got = scores(a, c, cov_method=method, **kw)
        cal = "-" if got[0] is None else " ".join(
            f"{100 * np.abs(g.at(0.95) - r.at(0.95)).max():.2f}/{g.nlpd - r.nlpd:+.1e}" for g, r in zip(got, ref))
        e_max, e_med = _errors(c, c0)
        m_max, m_med = _errors(c - noise_part, c0 - noise_part)
        ranks = "/".join(str(r.k) if method == "root" else f"{r.k}:{r.columns}" for r in roots)
        yield {**base, "mean_s": mean_r, "method": f"{method} {knob[4:]}={value:g}", "build_s": build_s, "cov_s": cov_s, "ranks": ranks,
               "mem_MB": sum(r.nbytes for r in roots) / 2**20, "err_max": e_max, "err_med": e_med,
               "err_model_max": m_max, "err_model_med": m_med, "load": os.getloadavg()[0], "cal": cal}
        for gp in model.gps_:  # free each root before the next (the N x k roots of a high rank are large)
            gp.posterior.root, gp.posterior.nystrom = None, None
    model.keep_cholesky(False)


def calibration_diff(tol: float, cache_dir: str, method: str = "root") -> list[str]:
    """Chapter 7's smoke calibration, exact and with the root injected; the coverage / NLPD differences."""
    os.environ.setdefault("I2F_CACHE_DIR", cache_dir)
    from i2f_tutorial import inverse2forward as i2f
    from i2f_tutorial.experiments.profiles import PROFILES
    from i2f_tutorial.experiments.uncertainty import UNCERTAINTY

    cfg = PROFILES["smoke"].experiments["uncertainty"]
    context = UNCERTAINTY.prepare(cfg)
    plain = i2f.forward_dynamics

    def rooted(*a, **kw):
        if kw.get("return_cov"):
            kw.setdefault("cov_method", method)
            kw.setdefault("cov_tol", tol)
        return plain(*a, **kw)

    out = [f"chapter-7 calibration, smoke profile, cov_method={method!r} cov_tol={tol:g} minus exact "
           "(95 % coverage per joint, mean NLPD; measured torques | noise-free torques):"]
    for setting in cfg.settings:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exact, _ = UNCERTAINTY.compute(cfg, setting, context)
            i2f.forward_dynamics = rooted
            try:
                approx, _ = UNCERTAINTY.compute(cfg, setting, context)
            finally:
                i2f.forward_dynamics = plain
        for name, e in exact["calibration"].items():
            if not isinstance(e, dict) or "measured" not in e or "speed" not in e:
                continue  # SE_FD: its own variance, not Inverse2Forward's
            a = approx["calibration"][name]
            lv = list(np.isclose(exact["calibration"]["levels"], 0.95)).index(True)
            parts = []
            for kind in ("measured", "clean"):
                if e[kind] is None or a[kind] is None:
                    parts.append(f"{kind}: none (no valid covariance)")
                    continue
                dc = np.asarray(a[kind]["coverage"][lv]) - np.asarray(e[kind]["coverage"][lv])
                parts.append(f"{kind}: cov95 {np.round(100 * np.asarray(e[kind]['coverage'][lv]), 1).tolist()} % "
                             f"diff {np.round(100 * dc, 2).tolist()} pp, NLPD {e[kind]['nlpd']:.4f} diff "
                             f"{a[kind]['nlpd'] - e[kind]['nlpd']:+.2e}")
            out.append(f"  {setting:>20s} {name:>4s}  " + " | ".join(parts))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-train", type=int, default=10_000)
    ap.add_argument("--dof", type=int, default=5)
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--kernels", nargs="+", default=["gip", "se"])
    ap.add_argument("--models", choices=("fit", "chapter7"), default="fit",
                    help="fit cheap models here, or read chapter 7's paper DoF-sweep models from --cache-dir")
    ap.add_argument("--tols", nargs="*", type=float, default=[0.01, 0.1], help="cov_method='root' with cov_tol")
    ap.add_argument("--root-ranks", nargs="*", type=int, default=[], help="cov_method='root' with cov_rank")
    ap.add_argument("--nystrom-tols", nargs="*", type=float, default=[0.01], help="cov_method='nystrom' with cov_tol")
    ap.add_argument("--nystrom-ranks", nargs="*", type=int, default=[], help="cov_method='nystrom' with cov_rank")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per figure (the best is printed)")
    ap.add_argument("--model-dir", default="/tmp/i2f_bench_covariance")
    ap.add_argument("--calibration", action="store_true", help="also chapter 7's smoke calibration, exact vs root")
    ap.add_argument("--calibration-method", choices=("root", "nystrom"), default="root",
                    help="--calibration's method (its cov_tol: the smallest of --tols, or of --nystrom-tols)")
    ap.add_argument("--cache-dir", default="/tmp/i2f_bench_covariance/cache",
                    help="chapter 7's caches (--models chapter7, as I2F_CACHE_DIR) or the smoke calibration's")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    print("command: python " + " ".join([sys.argv[0], *(argv if argv is not None else sys.argv[1:])]))
    print(f"torch threads 1, load average at start {os.getloadavg()}")
    head = (f"{'kernel':>6s} {'N':>6s} {'method':>20s} {'build s':>8s} {'cov s':>7s} {'mean s':>7s} {'cov/mean':>8s} "
            f"{'(b+c)/mean':>10s} {'ranks':>19s} {'mem MB':>7s} {'σ err max':>9s} {'med':>8s} {'model max':>9s} "
            f"{'med':>8s} {'load':>5s}  Δcal meas | clean")
    states = "chapter 7's calibration states" if args.models == "chapter7" else f"{args.states} test states"
    print(f"\n{args.dof}-DoF PANDA, {states} (build: the factors for exact, the roots for root / nystrom)")
    print(head, flush=True)
    for r in (r for k in args.kernels for r in bench_kernel(k, args)):  # each row as soon as it is measured
        print(f"{r['kernel']:>6s} {r['N']:>6d} {r['method']:>20s} {r['build_s']:8.1f} {r['cov_s']:7.3f} "
              f"{r['mean_s']:7.4f} {r['cov_s'] / r['mean_s']:8.1f} {(r['build_s'] + r['cov_s']) / r['mean_s']:10.1f} "
              f"{r['ranks']:>19s} {r['mem_MB']:7.0f} {r['err_max']:9.2e} {r['err_med']:8.1e} "
              f"{r['err_model_max']:9.2e} {r['err_model_med']:8.1e} {r['load']:5.2f}  {r['cal']}", flush=True)
    print("σ err: relative error of σ of q̈ against the exact covariance (measured torques, noise included); model: the "
          "model part alone. Δcal (chapter7): largest change of a joint's 95 % coverage (pp) / of the NLPD, measured and "
          "noise-free torques. ranks: per joint, k (root) or m:r (nystrom: pivots:columns). The root's error is one-sided (never narrower), the Nystrom root's two-sided.")
    if args.calibration:
        print()
        tols = args.tols if args.calibration_method == "root" else args.nystrom_tols
        for line in calibration_diff(min(tols or [0.01]), args.cache_dir, args.calibration_method):
            print(line)
    print(f"load average at end {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
