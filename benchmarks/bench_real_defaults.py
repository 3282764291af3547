"""The library's default GP models on the real logs, black-box, against a 10-NN and the training mean.

For each real log (UR10 78 s at train stride 5, Panda 14 s at stride 1): per-joint torque nMSE of the
inverse models (``--kernels``, default ``se gip``; add ``lip`` where affordable), of ``KNNInverseModel``
and of the training mean; per-joint q̈ nMSE of SE_FD and of ``KNNForwardModel``. nMSE = MSE / variance of
the test reference, per joint. Every model is built with its defaults on ``robots.black_box(dof)`` (a
user's log without a URDF). One torch thread; ``--min-lengthscale 0`` shows the fits without the guard.

    PYTHONPATH=$PWD python benchmarks/bench_real_defaults.py [--logs ur10:78:5 panda:14:1] [--kernels se gip]
"""
from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import torch


def nmse(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.mean((pred - ref) ** 2, 0) / ref.var(0)


def row(name: str, e: np.ndarray, extra: str = "") -> None:
    print(f"  {name:10s} " + " ".join(f"{v:8.3g}" for v in e) + f"   median {np.median(e):.3g}{extra}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", nargs="+", default=["ur10:78:5", "panda:14:1"], help="KEY:SECONDS:STRIDE")
    ap.add_argument("--kernels", nargs="*", default=["se", "gip"], help="inverse models: se, gip, lip, ...")
    ap.add_argument("--no-fd", action="store_true", help="skip SE_FD")
    ap.add_argument("--min-lengthscale", type=float, default=None, help="override the guard's knob (0: off)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    from i2f_tutorial import models, robots
    from i2f_tutorial.experiments.real_robots import real_datasets

    knobs = {} if args.min_lengthscale is None else {"min_lengthscale": args.min_lengthscale}
    for spec in args.logs:
        key, sec, stride = spec.split(":")
        train, test, _ = real_datasets(f"{key}:{sec}", train_stride=int(stride))
        bb = robots.black_box(train.q.shape[1])
        print(f"{key} {sec} s, stride {stride}: {len(train)} training, {len(test)} test samples")
        print("  torque nMSE per joint")
        row("mean", nmse(np.broadcast_to(train.tau.mean(0), test.tau.shape), test.tau))
        row("10-NN", nmse(models.KNNInverseModel(bb).fit(train)(test.q, test.qd, test.qdd), test.tau))
        for kern in args.kernels:
            t = time.perf_counter()
            if kern == "lip":
                from i2f_tutorial import lagrangian
                m = lagrangian.LIPModel(bb).fit(train)
            else:
                m = models.InverseDynamicsGP(bb, kern, progress=False, **knobs).fit(train)
            guard = sum(getattr(gp, "lengthscale_guard", False) for gp in getattr(m, "gps_", []) or [])
            row(kern, nmse(m(test.q, test.qd, test.qdd), test.tau), f"  ({time.perf_counter() - t:.0f} s, guard on {guard} joints)")
        if not args.no_fd:
            print("  q̈ nMSE per joint")
            row("10-NN fd", nmse(models.KNNForwardModel(bb).fit(train)(test.q, test.qd, test.tau), test.qdd))
            t = time.perf_counter()
            f = models.ForwardDynamicsGP(bb, "se", progress=False, **knobs).fit(train)
            guard = sum(gp.lengthscale_guard for gp in f.gps_)
            row("SE_FD", nmse(f(test.q, test.qd, test.tau), test.qdd), f"  ({time.perf_counter() - t:.0f} s, guard on {guard} joints)")


if __name__ == "__main__":
    main()
