"""Scoring the real logs consistently: the floor raw τ puts under a forward model, the splits, the q̈ SNR.

On both logs the project holds (:mod:`i2f_tutorial.real_logs`, the local mirror ``../shared/data`` or
``$I2F_DATA_DIR``), prints

1. the *floor* per joint on the replay test segment: the nMSE (over the reference q̈'s variance) of
   ``B(q)⁻¹ (τ_in − H τ_raw)``, the part of a forward model's input torque that its q̈ reference, having
   passed through the filter ``H``, cannot contain, mapped through the nominal inertia (any model's q̈
   error has it on top of its own). *Before*: raw τ against the 10 Hz estimate (``smooth=False,
   cutoff=10``, the old default). *After*: the library's default (q, q̇, τ through the q̈ filter; Panda
   5 Hz, UR10 10 Hz); for the UR10's logged q̈ before: raw τ and raw logged q̈ (H = identity), after:
   both through the 10 Hz filter. Beside it the nominal model's ABA q̈ nMSE (model error included);
2. the replay and novel splits (:func:`i2f_tutorial.real_logs.load_split`): train / test sizes, the
   training share and the median nearest-training distance of the test states
   (:func:`i2f_tutorial.experiments.real_scoring.state_distance`);
3. the in-band SNR per joint of the estimated q̈ (``meta["qdd_snr"]``, :func:`i2f_tutorial.logs.acceleration_snr`).

Usage::

    python benchmarks/bench_real_scoring.py        # both logs, about 10 s on 2 cores
"""
from __future__ import annotations

import warnings

import numpy as np


def _fmt(v) -> str:
    return " ".join(f"{x:9.3g}" for x in v)


def floor(nominal, test, tau_in, tau_ref_band, qdd_ref) -> np.ndarray:
    """nMSE per joint of ``B(q)⁻¹ (tau_in − tau_ref_band)`` over ``var(qdd_ref)`` on ``test``."""
    B = nominal.inertia(test.q)
    a = np.linalg.solve(B, (tau_in - tau_ref_band)[..., None])[..., 0]
    return (a ** 2).mean(0) / qdd_ref.var(0)


def main() -> None:
    from i2f_tutorial import logs, real_logs
    from i2f_tutorial.experiments.real_robots import data_dir
    from i2f_tutorial.experiments.real_scoring import nmse_per_joint, state_distance

    where = data_dir()
    for name in real_logs.LOGS:
        meta = real_logs.info(name)
        nominal = real_logs.nominal_robot(name)
        print(f"== {name} ({meta.rate:g} Hz)")
        variants = [("estimated", "estimated")] + ([("logged", "logged")] if name == "ur10_picknplace" else [])
        for label, qdd in variants:
            old_tr, old_te = real_logs.load_split(name, data_dir=where, qdd=qdd, smooth=False, cutoff=10.0)
            new_tr, new_te = real_logs.load_split(name, data_dir=where, qdd=qdd)
            raw_te = old_te  # raw q, q̇, τ (and logged q̈) on the same samples
            fc = new_te.meta["cutoff_hz"]
            full_raw = real_logs.load(name, data_dir=where, smooth=False, cutoff=10.0, qdd=qdd)
            sl = slice(len(full_raw) - len(raw_te), None)
            if qdd == "estimated":
                ref_band_old = logs.lowpass(full_raw.tau, full_raw.rate, 10.0)[sl]
            else:
                ref_band_old = raw_te.tau  # the logged q̈ is unfiltered: H = identity
            ref_band_new = logs.lowpass(full_raw.tau, full_raw.rate, fc)[sl]
            before = floor(nominal, raw_te, raw_te.tau, ref_band_old, old_te.qdd)
            after = floor(nominal, new_te, new_te.tau, ref_band_new, new_te.qdd)
            aba_old = nmse_per_joint(nominal.forward_dynamics(old_te.q, old_te.qd, old_te.tau), old_te.qdd)
            aba_new = nmse_per_joint(nominal.forward_dynamics(new_te.q, new_te.qd, new_te.tau), new_te.qdd)
            print(f"  q̈ {label}: cut-off before 10 Hz{' (q̈ unfiltered)' if qdd == 'logged' else ''}, after {fc:g} Hz")
            print(f"    floor before  {_fmt(before)}")
            print(f"    floor after   {_fmt(after)}")
            print(f"    nominal ABA nMSE before {_fmt(aba_old)}")
            print(f"    nominal ABA nMSE after  {_fmt(aba_new)}")
        for split in real_logs.SPLITS:
            tr, te = real_logs.load_split(name, split=split, data_dir=where)
            d = state_distance(tr, te)
            extra = ""
            if split == "novel":
                ns = tr.meta["novel_split"]
                extra = (f"  test [{ns['test_start'] / tr.rate:.1f}, {ns['test_stop'] / tr.rate:.1f}) s, "
                         f"radius {ns['radius']:.3g}")
            print(f"  split {split:<6s}: train {len(tr):5d} ({len(tr) / (len(tr) + len(te)) * 100:.0f} % of train+test,"
                  f" {tr.meta.get('novel_split', {}).get('train_fraction', len(tr) / len(full_raw)) * 100:.0f} % of the log),"
                  f" test {len(te):5d}; median nearest-training distance {np.median(d):.4g}{extra}")
        ds = real_logs.load(name, data_dir=where)
        print(f"  q̈ in-band SNR per joint (cut-off {ds.meta['cutoff_hz']:g} Hz): {_fmt(ds.meta['qdd_snr'])}")


if __name__ == "__main__":
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        main()
