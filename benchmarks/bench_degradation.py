"""Graceful degradation of Inverse2Forward on the real logs (issue 23, section 2): q̈ nMSE per joint and B̂ counts.

GIP with default knobs except the sizes (``--n-subset`` hyperparameter samples, every ``--stride``-th
training sample for the posterior), and GIP with the nominal model as prior mean, each solved with
``repair=False``, ``"reflect"``, ``"clip"``, ``"bounded"`` and ``"nominal"`` (``nominal=`` the
example-robot-data robot), against the measured (UR10) or estimated (Panda) q̈ of the fixed test split.
Baselines: q̈ = 0 and the nominal robot's ABA. nMSE per joint = mean((q̈̂ − q̈)²) / var(q̈).

    I2F_DATA_DIR=../shared/data I2F_OFFLINE=1 python benchmarks/bench_degradation.py

Measured with the defaults (2 shared CPU cores, about 15 min; median q̈ nMSE over joints; q̈ = 0: 1.0):

=============  ========  ========  =======  =======  =========  =======
UR10 / Panda   False     reflect   clip     bounded  bounded+N  nominal
=============  ========  ========  =======  =======  =========  =======
GIP            5.9e9     2.3e6     1.8e12   2.3e6    9.0e3      6.5e4
GIP + RB mean  5.5e6     1.6e5     1.7e12   3.1e3    1.0e3      4.4e4
GIP            2.2e4     778       5.2e9    161      307        319
GIP + RB mean  161       7.2e3     9.2e8    9.5      9.1        41
=============  ========  ========  =======  =======  =========  =======

B̂ was not PD on 2474/2474 UR10 and 1200/1200 (GIP) and 1164/1200 (GIP + RB mean) Panda test states;
``bounded`` gave no sample a larger ‖q̈‖ than ``False``, reflect/clip/nominal did on many. Nothing
beat q̈ = 0 on these logs.
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time

import numpy as np
import torch

from i2f_tutorial import inverse2forward, real_logs
from i2f_tutorial.models import InverseDynamicsGP

REPAIRS = (False, "reflect", "clip", "bounded", "nominal")


def nmse(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    return np.mean((pred - true) ** 2, axis=0) / np.var(true, axis=0)


def fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:9.3g}" for x in v)


def run(name: str, n_subset: int, stride: int, seed: int) -> list[str]:
    train, test = real_logs.load_split(name)
    robot = real_logs.nominal_robot(name)
    sub = train.subset(slice(0, None, stride))
    rows = [f"\n## {name}: train {len(sub)} of {len(train)} samples (stride {stride}), test {len(test)}, "
            f"n_subset {n_subset}"]
    rows.append(f"{'model':14s} {'repair':9s} {'median':>9s} | nMSE per joint{'':40s}| not_pd singular capped nominal")
    rows.append(f"{'zero q̈':14s} {'':9s} {np.median(nmse(np.zeros_like(test.qdd), test.qdd)):9.3g} | "
                f"{fmt(nmse(np.zeros_like(test.qdd), test.qdd))}")
    aba = robot.forward_dynamics(test.q, test.qd, test.tau)
    rows.append(f"{'nominal ABA':14s} {'':9s} {np.median(nmse(aba, test.qdd)):9.3g} | {fmt(nmse(aba, test.qdd))}")
    for label, kw in (("GIP", {}), ("GIP+RB mean", {"prior_mean": "rigid_body", "nominal_robot": robot})):
        t0 = time.perf_counter()
        model = InverseDynamicsGP(robot, "gip", n_subset=n_subset, seed=seed, progress=False, **kw).fit(sub)
        comps = inverse2forward.components(model, test.q, test.qd)
        fit_s = time.perf_counter() - t0
        qdd0 = None
        for rep in REPAIRS:
            extra = {"nominal": robot} if rep == "nominal" else {}
            qdd, r = inverse2forward.forward_dynamics(None, test.q, test.qd, test.tau, repair=rep, precomputed=comps,
                                                      return_report=True, warn=False, **extra)
            if rep is False:
                qdd0 = qdd
            worse = int(np.sum(np.linalg.norm(qdd, axis=1) > np.linalg.norm(qdd0, axis=1)))
            e = nmse(qdd, test.qdd)
            rows.append(f"{label:14s} {str(rep):9s} {np.median(e):9.3g} | {fmt(e)} | {r.not_pd:6d} {r.raw_singular:8d} "
                        f"{r.capped:6d} {r.nominal:7d}   (||q̈|| above unrepaired: {worse})")
        rows.append(f"{'':14s} (fit + components {fit_s:.0f} s; max ||B̂ - B_nominal||_F / ||B_nominal||_F median "
                    f"{np.median(np.linalg.norm(comps[1] - robot.inertia(test.q), axis=(1, 2)) / np.linalg.norm(robot.inertia(test.q), axis=(1, 2))):.3g})")
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--logs", nargs="+", default=["ur10_picknplace", "panda_exciting"])
    p.add_argument("--n-subset", type=int, default=500)
    p.add_argument("--stride", type=int, default=3, help="posterior on every stride-th training sample")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(2)
    print("command: python " + " ".join(shlex.quote(a) for a in sys.argv))
    for name in args.logs:
        print("\n".join(run(name, args.n_subset, args.stride, args.seed)), flush=True)


if __name__ == "__main__":
    main()
