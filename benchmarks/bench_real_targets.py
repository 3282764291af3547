"""The real-robot targets, printed beside the 10-NN and q̈ = 0: the experiment's numbers and a never-seen log.

Two parts (both by default):

``--profile P`` (default ``paper``): the ``real_robots`` experiment's results (computed, or read from the cache),
per log and setting, per joint:

* every GP inverse model's torque nMSE against the 10-NN (``knn``), least squares and, on the Panda, the
  identified model (targets: UR10 every GP < 1; Panda every GP within 2x of the better of LS and the identified
  model);
* SE_FD's q̈ nMSE against kNN_FD (target: at most kNN_FD's);
* every inverse model's q̈ nMSE by the default ``forward_model`` call (which joints it trusts, ``✓``) against
  q̈ = 0 (targets: UR10 <= 1 on every joint; Panda <= 0.2 on joint 2, <= 0.6 on joint 4, <= 1.5 on joints 1 and
  3, <= 1 on the others).

``--unseen``: each log as a user would bring it, raw arrays through ``Dataset.from_arrays`` with every default
(filter, cut-off) and ``robots.black_box`` (no URDF), split in time (the first 75 % for training, the last 25 %
for testing, 1 s apart) and, with ``--novel``, by ``data.novel_split``; every default model: SE, GIP, DeLaN and
LIP (``lagrangian.lip_model``: function space for 6 and 7 joints; inverse), kNN of both maps, SE_FD; scored on torques and on the one-step velocity change
``Δq̇ = q̇(t + dt) − q̇(t)`` (a forward model predicts ``q̈ dt``; zero predicts no change). Targets: no inverse
model worse than the training mean on torques, the best within 0.8x of the 10-NN; SE_FD at most kNN_FD's Δq̇
nMSE; the best default Inverse2Forward <= 1 and <= 1.1x SE_FD.

    PYTHONPATH=$PWD python benchmarks/bench_real_targets.py --profile paper      # the experiment (cached after once)
    PYTHONPATH=$PWD python benchmarks/bench_real_targets.py --unseen --stride 5  # a user's log, library defaults
"""
from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

GP_INVERSE = ("se", "gip", "gip_friction", "sp", "sp_prior", "delan")
PANDA_ACC = {1: 0.2, 3: 0.6, 0: 1.5, 2: 1.5}  # 0-based joint -> the default Inverse2Forward's target (else 1)


def _fmt(v: float | None) -> str:
    return "    n/a" if v is None or not np.isfinite(v) else f"{v:7.3g}"


def _row(name: str, values, marks=None, note: str = "") -> None:
    marks = marks or [""] * len(values)
    print(f"  {name:32s}" + " ".join(f"{_fmt(v)}{m:1s}" for v, m in zip(values, marks)) + (f"   {note}" if note else ""))


def _ok(flag: bool) -> str:
    return "met" if flag else "NOT met"


def profile_targets(profile: str) -> None:
    """Print the experiment's targets (see the module)."""
    from i2f_tutorial import experiments

    run = experiments.run("real_robots", profile, progress=True)
    res = run.results
    print(f"real_robots, profile {profile} ({'cached' if run.from_cache else 'computed now'})")
    for s, p in res["settings"].items():
        log, est, base = s.split(":")[0], p["estimators"], p["baselines"]
        n = p["dof"]
        ok = {e: v for e, v in est.items() if v.get("status") == "ok"}
        print(f"\n{s} ({p['split']} split; {p['n_train']} training, {p['n_test']} test samples)"
              + "".join(f"{'joint ' + str(j + 1):>9s}" for j in range(n)))
        print(" torque nMSE")
        _row("training mean", base["mean"]["torque"]["nmse_per_joint"])
        for e in ("knn", "ls", "pc_ls", "panda_identified"):
            if e in ok:
                _row(e, ok[e]["torque"]["nmse_per_joint"])
        ref = None
        if log == "panda":
            refs = [np.array(ok[e]["torque"]["nmse_per_joint"], float) for e in ("ls", "panda_identified") if e in ok]
            ref = np.min(refs, axis=0) if refs else None
        for e in GP_INVERSE:
            if e not in ok:
                continue
            v = np.array(ok[e]["torque"]["nmse_per_joint"], float)
            met = v < 1 if log == "ur10" else (v <= 2 * ref if ref is not None else np.zeros(n, bool))
            _row(e, v, ["" if m else "!" for m in met], f"target {_ok(bool(met.all()))}")
        print(" q̈ nMSE (inverse models: the default call; ✓ trusted joint, ! target missed)")
        _row("q̈ = 0", base["zero_acc"]["acc"]["nmse_per_joint"])
        if "knn_fd" in ok:
            _row("knn_fd", ok["knn_fd"]["acc"]["nmse_per_joint"])
        if "se_fd" in ok and "knn_fd" in ok:
            a, b = np.array(ok["se_fd"]["acc"]["nmse_per_joint"], float), np.array(ok["knn_fd"]["acc"]["nmse_per_joint"], float)
            _row("se_fd", a, ["" if x <= y else "!" for x, y in zip(a, b)], f"at most kNN_FD's: {_ok(bool(np.all(a <= b)))}")
        for e, v in ok.items():
            if "identifiability" not in v or "acc" not in v:
                continue
            a = np.array(v["acc"]["nmse_per_joint"], float)
            goal = np.array([PANDA_ACC.get(j, 1.0) if log == "panda" else 1.0 for j in range(n)])
            trusted = v["identifiability"]["determined"]
            marks = ["!" if not x <= g else ("✓" if t else "") for x, g, t in zip(a, goal, trusted)]
            _row(f"{e} (default I2F)", a, marks,
                 f"target {_ok(bool(np.all(a <= goal)))}; trusted joints "
                 f"{[j + 1 for j, t in enumerate(trusted) if t]}")


def _raw_logs(data: Path) -> dict:
    """The two logs as a user holds them: arrays straight from the files (no library reader)."""
    from scipy.io import loadmat

    x = np.asarray(loadmat(str(data / "ur10-picknplace" / "URpickNplace.mat"))["urPicknPlace"], dtype=float)
    out = {"ur10": dict(q=x[:, :6], qd=x[:, 6:12], tau=x[:, 18:24], rate=125.0)}
    folder = data / "panda-exciting"
    cols = {k: np.loadtxt(folder / f"exciting_traj_{k}.txt").reshape(-1) for k in ("positions", "velocity", "torques", "time")}
    out["panda"] = dict(q=cols["positions"].reshape(-1, 7), qd=cols["velocity"].reshape(-1, 7),
                        tau=cols["torques"].reshape(-1, 7), t=cols["time"], rate=200.0)
    return out


def _time_split(ds, share: float = 0.75, gap_s: float = 1.0):
    cut, gap = int(share * len(ds)), int(gap_s * ds.rate)
    return ds.subset(slice(0, cut - gap)), ds.subset(slice(cut, None))


def unseen(stride: int, novel: bool) -> None:
    """Every default model on each log as a user would bring it (see the module)."""
    import torch

    from i2f_tutorial import data, inverse2forward, lagrangian, models, robots
    from i2f_tutorial.experiments.real_robots import data_dir

    torch.set_num_threads(max(1, torch.get_num_threads()))
    folder = data_dir()
    if folder is None:
        raise SystemExit("the logs are not found: set I2F_DATA_DIR to a folder holding them")
    for key, arrays in _raw_logs(Path(folder)).items():
        ds = data.Dataset.from_arrays(**arrays, name=key)
        splits = {"time": _time_split(ds)}
        if novel:
            splits["novel"] = data.novel_split(ds)
        for split, (train, test) in splits.items():
            train = train.subset(slice(None, None, stride))
            bb = robots.black_box(ds.dof)
            dt = 1.0 / ds.rate
            nxt = np.r_[np.arange(1, len(test)), len(test) - 1]  # the one-step velocity change on the test block
            dqd = test.qd[nxt] - test.qd

            def nmse(pred, ref):
                return np.mean((np.asarray(pred) - ref) ** 2, 0) / ref.var(0)

            print(f"\n{key}, {split} split, every default: {len(train)} training, {len(test)} test samples "
                  f"(cut-off {ds.meta['cutoff_hz']:g} Hz, {ds.meta['cutoff_rule']})" + "".join(
                      f"{'joint ' + str(j + 1):>9s}" for j in range(ds.dof)))
            inverse, fits = {}, {}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for name, build in (("knn", lambda: models.KNNInverseModel(bb)),
                                    ("se", lambda: models.InverseDynamicsGP(bb, "se", progress=False)),
                                    ("gip", lambda: models.InverseDynamicsGP(bb, "gip", progress=False)),
                                    ("delan", lambda: lagrangian.DeLaNModel(bb, progress=False)),
                                    ("lip", lambda: lagrangian.lip_model(bb))):
                    t0 = time.perf_counter()
                    inverse[name] = build().fit(train)
                    fits[name] = time.perf_counter() - t0
                fwd = {"knn_fd": models.KNNForwardModel(bb).fit(train),
                       "se_fd": models.ForwardDynamicsGP(bb, "se", progress=False).fit(train)}
            print(" torque nMSE")
            mean_t = nmse(np.broadcast_to(train.tau.mean(0), test.tau.shape), test.tau)
            _row("training mean", mean_t)
            tq = {n: nmse(m(test.q, test.qd, test.qdd), test.tau) for n, m in inverse.items()}
            for n, v in tq.items():
                _row(n, v, note=f"median {np.median(v):.3g} ({fits[n]:.0f} s)")
            learned = [n for n in tq if n != "knn"]
            worse = [n for n in learned if np.median(tq[n]) > np.median(mean_t)]
            best = min(learned, key=lambda n: np.median(tq[n]))
            print(f"  -> no default inverse model worse than the mean: {_ok(not worse)} {worse or ''}; best {best} "
                  f"within 0.8x of the 10-NN: {_ok(bool(np.median(tq[best]) <= 0.8 * np.median(tq['knn'])))}")
            print(" one-step velocity change nMSE (forward models: q̈ dt; inverse: the default forward_model call)")
            _row("zero", nmse(np.zeros_like(dqd), dqd))
            dv = {n: nmse(m.predict(test.q, test.qd, test.tau) * dt, dqd) for n, m in fwd.items()}
            for n, v in dv.items():
                _row(n, v, note=f"median {np.median(v):.3g}")
            i2f = {}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for n in learned:
                    t0 = time.perf_counter()
                    fm = inverse2forward.forward_model(inverse[n])
                    took = time.perf_counter() - t0  # the default call's check (a held-out fallback fit included)
                    i2f[n] = nmse(fm.accel(test.q, test.qd, test.tau).qdd * dt, dqd)
                    idn = fm.identifiability
                    trusted = [] if idn is None else [j + 1 for j, d in enumerate(idn.determined) if d]
                    _row(f"{n} (default I2F)", i2f[n], note=f"median {np.median(i2f[n]):.3g}; trusted joints {trusted} ({took:.0f} s)")
            bi = min(i2f, key=lambda n: np.median(i2f[n]))
            print(f"  -> SE_FD at most kNN_FD's: {_ok(bool(np.median(dv['se_fd']) <= np.median(dv['knn_fd'])))}; best "
                  f"default I2F ({bi}) <= 1: {_ok(bool(np.median(i2f[bi]) <= 1))}, <= 1.1x SE_FD: "
                  f"{_ok(bool(np.median(i2f[bi]) <= 1.1 * np.median(dv['se_fd'])))} (medians over joints)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default=None, help="the real_robots profile to check (paper, smoke)")
    ap.add_argument("--unseen", action="store_true", help="the never-seen-log protocol on both logs")
    ap.add_argument("--novel", action="store_true", help="with --unseen: also the novel split")
    ap.add_argument("--stride", type=int, default=5, help="with --unseen: keep every stride-th training sample")
    args = ap.parse_args()
    if args.profile is None and not args.unseen:
        args.profile, args.unseen = "paper", True
    if args.profile:
        profile_targets(args.profile)
    if args.unseen:
        unseen(args.stride, args.novel)


if __name__ == "__main__":
    main()
