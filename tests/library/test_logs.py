"""Logs in, data sets out: Dataset.from_arrays, the q̈ estimate, the public real-robot logs and their bad input."""
from __future__ import annotations

import hashlib
import warnings
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from i2f_tutorial import data, logs, real_logs, robots

ROOT = Path(__file__).resolve().parents[2]


from conftest import MIRROR, needs_mirror  # noqa: E402  (the real logs' local mirror)


@pytest.fixture(autouse=True)
def _never_download(monkeypatch, tmp_path):
    """No test downloads: offline, and a cache of its own."""
    monkeypatch.setenv(real_logs.OFFLINE_VAR, "1")
    monkeypatch.setenv("I2F_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv(real_logs.ENV_VAR, raising=False)


def _sines(T=2000, rate=200.0, freqs=(0.5, 1.0, 2.0)):
    t = np.arange(T) / rate
    w = 2 * np.pi * np.asarray(freqs)
    qd = np.sin(w * t[:, None] + 0.3)
    return t, -np.cos(w * t[:, None] + 0.3) / w, qd, w * np.cos(w * t[:, None] + 0.3)


# ------------------------------------------------------------------ the q̈ estimate
def test_qdd_estimate_of_sines_within_the_documented_bound():
    rate, cutoff, order = 200.0, 10.0, 4
    _, _, qd, qdd = _sines(rate=rate)
    est = logs.estimate_acceleration(qd, rate, cutoff, order)
    f = np.array([0.5, 1.0, 2.0])
    bound = (f / cutoff) ** (2 * order) + (2 * np.pi * f / rate) ** 2 / 6  # the docstring's bound on the gain error
    inner = slice(int(rate), -int(rate))  # one second away from the ends
    rel = np.abs(est[inner] - qdd[inner]).max(axis=0) / np.abs(qdd).max(axis=0)
    assert np.all(rel <= 1.2 * bound + 1e-6), (rel, bound)
    assert np.all(np.abs(est - qdd).max(axis=0) / np.abs(qdd).max(axis=0) < 0.05)  # the ends, padded: a few percent


def test_filter_gain_is_one_half_at_the_cutoff():
    rate, cutoff = 500.0, 10.0
    t = np.arange(5000) / rate
    x = np.sin(2 * np.pi * cutoff * t)[:, None]
    y = logs.lowpass(x, rate, cutoff)
    inner = slice(500, -500)
    assert np.std(y[inner]) / np.std(x[inner]) == pytest.approx(0.5, abs=0.01)  # |H|² = 1/2 (-6 dB) at the cut-off
    chk = logs.filter_check(np.sin(2 * np.pi * 1.0 * t)[:, None], rate, cutoff)
    assert chk.gain[np.argmin(np.abs(chk.freqs - cutoff))] == pytest.approx(0.5, abs=0.05)
    assert chk.gain[1] == pytest.approx(1.0, abs=1e-6) and chk.gain[-1] < 1e-6
    assert chk.psd_raw.shape == chk.psd_estimated.shape == chk.freqs.shape and chk.psd_given is None
    assert np.abs(chk.qdd_estimated - chk.qdd_raw)[500:-500].max() < 1e-3 * np.abs(chk.qdd_raw).max()


def test_default_cutoff_follows_slow_logs():
    assert logs.default_cutoff(1000.0) == logs.DEFAULT_CUTOFF == 10.0
    assert logs.default_cutoff(20.0) == 4.0
    assert logs.min_samples(200.0) == 61  # three periods of the 10 Hz cut-off, plus one
    _, q, qd, qdd = _sines(T=61)
    assert len(data.Dataset.from_arrays(q, qd, qdd, rate=200.0)) == 61


# ------------------------------------------------------------------ Dataset.from_arrays
def test_from_arrays_uniform_log_estimates_qdd_and_has_no_true_torques():
    _, q, qd, qdd = _sines()
    tau = 2.0 * qdd + 0.1 * qd
    bot = robots.black_box(3, name="arm")
    ds = data.Dataset.from_arrays(q, qd, tau, rate=200.0, robot=bot, name="my log")
    assert len(ds) == 2000 and ds.dof == 3 and ds.rate == 200.0
    assert ds.tau_true is None and not ds.has_true_torques and np.isnan(ds.noise_std)
    assert ds.robot_id == bot.fingerprint and ds.robot_name == "arm"
    assert ds.meta["qdd"] == "estimated" and ds.meta["cutoff_hz"] == 10.0 and ds.meta["filter_order"] == 4
    assert ds.meta["cutoff_rule"] == "default" and ds.meta["smooth"] is True  # 10 s: too short for auto_cutoff
    # one band: q, q̇ and τ went through the q̈ estimate's filter; smooth=False keeps the raw signals
    for k, x in (("q", q), ("qd", qd), ("tau", tau)):
        assert np.allclose(getattr(ds, k), logs.lowpass(x, 200.0, 10.0)) and not np.array_equal(getattr(ds, k), x)
    raw = data.Dataset.from_arrays(q, qd, tau, rate=200.0, robot=bot, smooth=False)
    assert np.array_equal(raw.q, q) and np.array_equal(raw.tau, tau) and np.array_equal(raw.qdd, ds.qdd)
    assert np.abs(ds.qdd - qdd)[200:-200].max() < 1e-3 * np.abs(qdd).max()
    with pytest.raises(ValueError, match="not available"):
        ds.true_torques()
    sub = ds.subset(slice(10, 20))
    assert sub.tau_true is None and len(sub) == 10
    train, test = ds.split(0.25)
    assert len(train) + len(test) == len(ds) and test.tau_true is None


def test_from_arrays_keeps_a_given_qdd_and_round_trips(tmp_path):
    _, q, qd, qdd = _sines()
    ds = data.Dataset.from_arrays(q, qd, qdd, rate=200.0, qdd=qdd)
    assert np.array_equal(ds.qdd, qdd) and ds.meta["qdd"] == "given" and "cutoff_hz" not in ds.meta
    back = data.Dataset.load(ds.save(tmp_path / "log.npz"))
    assert back.tau_true is None and np.array_equal(back.qdd, ds.qdd) and np.isnan(back.noise_std)
    sim = data.Dataset(q, qd, qdd, qdd, qdd + 1.0)  # simulated data keep their tau_true
    assert np.array_equal(data.Dataset.load(sim.save(tmp_path / "sim.npz")).true_torques(), qdd + 1.0)


def test_from_arrays_resamples_uneven_time_stamps():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.0007, 0.0088, size=6000))  # the Panda's spread of steps
    w = 2 * np.pi * 0.7
    q = np.sin(w * t)[:, None]
    ds = data.Dataset.from_arrays(q, w * np.cos(w * t)[:, None], q, t=t, rate=100.0, smooth=False)  # q as resampled
    assert ds.meta["cutoff_rule"] == "auto" and 2.0 <= ds.meta["cutoff_hz"] < 10.0  # 28 s of a 0.7 Hz motion
    grid = t[0] + np.arange(len(ds)) / 100.0
    assert grid[-1] <= t[-1] and ds.meta["t0"] == t[0] and ds.meta["resampled_from_hz"] > 100
    assert np.abs(ds.q[:, 0] - np.sin(w * grid)).max() < 1e-3
    inner = slice(100, -100)
    assert np.abs(ds.qdd[inner, 0] + w**2 * np.sin(w * grid[inner])).max() < 0.01 * w**2
    ds_native = data.Dataset.from_arrays(q, q, q, t=t)  # default rate: the median rate
    assert ds_native.rate == float(f"{1 / np.median(np.diff(t)):.4g}")


def test_downsampling_does_not_alias():
    rate_in, rate_out = 1000.0, 200.0
    t = np.arange(10000) / rate_in
    slow = np.sin(2 * np.pi * 1.0 * t)
    x = (slow + 0.5 * np.sin(2 * np.pi * 230.0 * t))[:, None]  # 230 Hz would fold to 30 Hz at 200 Hz
    _, out, rate = logs.resample(t, {"x": x}, rate_out)
    grid = np.arange(len(out["x"])) / rate
    err = out["x"][200:-200, 0] - np.sin(2 * np.pi * grid[200:-200])
    assert rate == rate_out and np.abs(err).max() < 0.01


@pytest.mark.parametrize("case, match", [
    ("nan", "NaN or inf"),
    ("inf", "NaN or inf"),
    ("lengths", "same number of samples"),
    ("backwards", "goes backwards"),
    ("repeat", "repeats"),
    ("short", "too short for the filter"),
    ("dof", "robot has 4 DoF"),
    ("columns", "3 columns"),
    ("no rate", "rate="),
    ("cutoff", "Nyquist"),
    ("t length", "one time stamp"),
    ("t in ms", "must be in seconds"),
])
def test_bad_logs_are_clear_value_errors(case, match):
    t, q, qd, qdd = _sines(T=300)
    kw: dict = {"rate": 200.0}
    if case == "nan":
        qd = qd.copy(); qd[5, 1] = np.nan
    elif case == "inf":
        q = q.copy(); q[7, 0] = np.inf
    elif case == "lengths":
        qd = qd[:-1]
    elif case == "backwards":
        t = t.copy(); t[10] = t[8]; kw = {"t": t}
    elif case == "repeat":
        t = t.copy(); t[10] = t[9]; kw = {"t": t}
    elif case == "short":
        q, qd, qdd = q[:20], qd[:20], qdd[:20]
    elif case == "dof":
        kw["robot"] = robots.black_box(4)
    elif case == "columns":
        qd = qd[:, :2]
    elif case == "no rate":
        kw = {}
    elif case == "cutoff":
        kw["cutoff"] = 150.0
    elif case == "t length":
        kw = {"t": t[:-3]}
    elif case == "t in ms":
        kw = {"t": 1000.0 * t, "rate": 200.0}
    with pytest.raises(ValueError, match=match):
        data.Dataset.from_arrays(q, qd, qdd, **kw)


def test_a_nan_names_the_sample_and_joint():
    _, q, qd, qdd = _sines(T=300)
    qd[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"qd holds 1 NaN or inf value\(s\) \(the first at sample 5, joint 2\)"):
        data.Dataset.from_arrays(q, qd, qdd, rate=200.0)


# ------------------------------------------------------------------ files in the logs' formats
def _write_ur10(path: Path, T=400, rate=125.0) -> np.ndarray:
    t = np.arange(T) / rate
    w = 2 * np.pi * np.linspace(0.3, 0.8, 6)
    q = np.sin(w * t[:, None]); qd = w * np.cos(w * t[:, None]); qdd = -w**2 * q
    x = np.hstack([q, qd, qdd + 0.01, 3.0 * qdd + np.sin(q)])
    path.parent.mkdir(parents=True, exist_ok=True)
    savemat(path, {"urPicknPlace": x, "urPicknPlaceHyper": x[:50]})
    return x


def _write_panda(folder: Path, T=3000, seed=0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.round(np.cumsum(rng.uniform(0.0007, 0.003, size=T)) - 0.0007, 5)
    w = 2 * np.pi * np.linspace(0.2, 0.6, 7)
    q = np.sin(w * t[:, None]); qd = w * np.cos(w * t[:, None])
    folder.mkdir(parents=True, exist_ok=True)
    for key, arr in (("positions", q), ("velocity", qd), ("torques", 2 * q), ("time", t)):
        np.savetxt(folder / f"exciting_traj_{key}.txt", arr.reshape(-1), fmt="%.9g")
    return t, q


def test_read_ur10_file_written_here(tmp_path):
    x = _write_ur10(tmp_path / "u.mat")
    ds = real_logs.read_ur10(tmp_path / "u.mat", smooth=False)
    assert len(ds) == 400 and ds.dof == 6 and ds.rate == 125.0 and ds.tau_true is None
    assert np.array_equal(ds.q, x[:, :6]) and np.array_equal(ds.qd, x[:, 6:12]) and np.array_equal(ds.tau, x[:, 18:])
    assert np.abs(ds.qdd - x[:, 12:18] + 0.01)[60:-60].max() < 0.01  # estimated, not the logged column
    logged = real_logs.read_ur10(tmp_path / "u.mat", qdd="logged", smooth=False)
    assert np.array_equal(logged.qdd, x[:, 12:18])
    # the default: every signal through the q̈ filter, a logged q̈ too (both variants see one band)
    fc = real_logs.read_ur10(tmp_path / "u.mat").meta["cutoff_hz"]
    for variant in (real_logs.read_ur10(tmp_path / "u.mat"), real_logs.read_ur10(tmp_path / "u.mat", qdd="logged")):
        assert variant.meta["smooth"] is True and variant.meta["cutoff_hz"] == fc
        assert np.allclose(variant.tau, logs.lowpass(x[:, 18:], 125.0, fc))
    assert np.allclose(real_logs.read_ur10(tmp_path / "u.mat", qdd="logged").qdd, logs.lowpass(x[:, 12:18], 125.0, fc))
    savemat(tmp_path / "bad.mat", {"urPicknPlace": x[:, :20]})
    with pytest.raises(ValueError, match="24 columns"):
        real_logs.read_ur10(tmp_path / "bad.mat")
    savemat(tmp_path / "other.mat", {"something": x})
    with pytest.raises(ValueError, match="urPicknPlace"):
        real_logs.read_ur10(tmp_path / "other.mat")


def test_read_panda_files_written_here(tmp_path):
    t, q = _write_panda(tmp_path / "p")
    ds = real_logs.read_panda(tmp_path / "p")
    assert ds.rate == 200.0 and ds.dof == 7 and ds.meta["qdd"] == "estimated"
    assert len(ds) == int(np.floor((t[-1] - t[0]) * 200 + 1e-9)) + 1
    grid = t[0] + np.arange(len(ds)) / 200.0
    w = 2 * np.pi * np.linspace(0.2, 0.6, 7)
    assert np.abs(ds.q - np.sin(w * grid[:, None])).max() < 1e-3
    (tmp_path / "p" / "exciting_traj_velocity.txt").write_text("1\n2\n3\n")
    with pytest.raises(ValueError, match="7 per sample"):
        real_logs.read_panda(tmp_path / "p")
    (tmp_path / "p" / "exciting_traj_velocity.txt").unlink()
    with pytest.raises(ValueError, match="velocity.txt is missing"):
        real_logs.read_panda(tmp_path / "p")


def test_panda_time_going_backwards_is_refused(tmp_path):
    t, _ = _write_panda(tmp_path / "p", T=500)
    t[100] = t[98]
    np.savetxt(tmp_path / "p" / "exciting_traj_time.txt", t, fmt="%.9g")
    with pytest.raises(ValueError, match="goes backwards at sample 100"):
        real_logs.read_panda(tmp_path / "p")


# ------------------------------------------------------------------ names, hashes, missing files
def test_unknown_log_lists_the_known_ones():
    with pytest.raises(ValueError, match="ur10_picknplace.*panda_exciting"):
        real_logs.load("kuka_wiggle")
    assert real_logs.LOGS == ("ur10_picknplace", "panda_exciting")
    for name in real_logs.LOGS:
        meta = real_logs.info(name)
        assert len(meta.commit) == 40 and meta.commit in meta.base_url and meta.licence and meta.citation
        assert all(len(h) == 64 for h in meta.files.values())
        assert meta.train[1] < meta.test[0]  # non-overlapping, test later


def test_a_file_with_another_hash_names_the_file_and_both_hashes(tmp_path):
    path = tmp_path / "ur10-picknplace" / "URpickNplace.mat"
    _write_ur10(path)
    got = hashlib.sha256(path.read_bytes()).hexdigest()
    want = real_logs.info("ur10_picknplace").files["URpickNplace.mat"]
    with pytest.raises(ValueError) as err:
        real_logs.load("ur10_picknplace", data_dir=tmp_path)
    assert str(path) in str(err.value) and got in str(err.value) and want in str(err.value)


def test_a_missing_file_offline_says_where_to_put_it(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"put it at .*panda-exciting.exciting_traj_positions\.txt"):
        real_logs.load("panda_exciting", data_dir=tmp_path)
    with pytest.raises(ValueError, match=f"set {real_logs.ENV_VAR}"):
        real_logs.fetch("panda_exciting")


def test_a_missing_file_without_network_says_where_to_put_it(tmp_path, monkeypatch):
    pooch = pytest.importorskip("pooch")

    def no_network(*args, **kwargs):
        raise ConnectionError("no route to host")

    monkeypatch.delenv(real_logs.OFFLINE_VAR)
    monkeypatch.setattr(pooch, "retrieve", no_network)
    with pytest.raises(ValueError, match=r"could not be downloaded from https://raw\.githubusercontent\.com/.*"
                                         r"ConnectionError.*put it at"):
        real_logs.fetch("ur10_picknplace")


def test_a_cached_download_is_hash_checked(tmp_path, monkeypatch):
    monkeypatch.setenv("I2F_CACHE_DIR", str(tmp_path / "c"))
    cached = real_logs.cache_dir() / "ur10-picknplace" / "URpickNplace.mat"
    assert cached.parent.parent == tmp_path / "c" / "real-logs"
    _write_ur10(cached)
    with pytest.raises(ValueError, match="SHA-256"):
        real_logs.fetch("ur10_picknplace")


def test_panda_friction_model():
    f = real_logs.panda_friction(np.zeros((3, 7)))
    assert np.allclose(f, 0.0)  # tau_f(0) = 0 by construction
    fast = real_logs.panda_friction(np.full(7, 10.0))
    A = np.array(real_logs.PANDA_FRICTION["A"]); s = np.array(real_logs.PANDA_FRICTION["s"])
    a = np.array(real_logs.PANDA_FRICTION["alpha"])
    assert np.allclose(fast, A - A / (1 + np.exp(-a * s)), atol=1e-6)
    with pytest.raises(ValueError, match="7 joints"):
        real_logs.panda_friction(np.zeros((3, 6)))


# ------------------------------------------------------------------ the real logs (local mirror)
@needs_mirror
def test_real_ur10_log():
    tr, te = real_logs.load_split("ur10_picknplace", data_dir=MIRROR)
    ds = real_logs.load("ur10_picknplace", data_dir=MIRROR)
    assert len(ds) == 12349 and ds.rate == 125.0 and ds.dof == 6 and ds.tau_true is None and ds.robot_id == ""
    assert (len(tr), len(te)) == (9750, 2474)
    assert np.array_equal(tr.q, ds.q[:9750]) and np.array_equal(te.q, ds.q[-2474:])
    moving = np.abs(ds.qd).sum(axis=1) > 0.05
    assert 0.35 < moving.mean() < 0.45  # the README's 41 %


@needs_mirror
def test_real_panda_log():
    tr, te = real_logs.load_split("panda_exciting", data_dir=MIRROR)
    assert (len(tr), len(te), tr.rate) == (2800, 1200, 200.0)
    assert tr.meta["resampled_from_hz"] == 1000.0 and tr.meta["qdd"] == "estimated"
    nominal = real_logs.nominal_robot("panda_exciting")
    pred = nominal.inverse_dynamics(te.q, te.qd, te.qdd)
    nmse = ((pred - te.tau) ** 2).mean(axis=0) / te.tau.var(axis=0)
    assert np.all(nmse[:3] < 0.15)  # the README's 0.09, 0.04, 0.05
    with_friction = pred + real_logs.panda_friction(te.qd)
    nmse_f = ((with_friction - te.tau) ** 2).mean(axis=0) / te.tau.var(axis=0)
    assert nmse_f[6] < 0.1 < nmse[6]  # the identified friction explains the wrist


def test_simulated_data_sets_are_unchanged_by_optional_true_torques(tmp_path):
    """Golden: a simulated data set keeps tau_true through subset, split, first_seconds and save/load, exactly."""
    sim = data.simulate(robots.load("panda", dof=2), duration=3.0, rate=100.0, seed=1)
    assert sim.has_true_torques and sim.noise_std == 0.01
    again = data.simulate(robots.load("panda", dof=2), duration=3.0, rate=100.0, seed=1)
    assert all(np.array_equal(getattr(sim, k), getattr(again, k)) for k in ("q", "qd", "qdd", "tau", "tau_true"))
    path = sim.save(tmp_path / "sim.npz")
    with np.load(path) as z:
        assert set(z.files) == {"q", "qd", "qdd", "tau", "tau_true", "robot_name", "dof", "seed", "rate", "noise_std",
                                "robot_id"}
    back = data.Dataset.load(path)
    tr, te = sim.split(0.3, seed=2)
    for d, ref in ((back, sim), (sim.first_seconds(1.0), sim.subset(slice(0, 100))), (tr, sim.subset(np.sort(
            np.random.default_rng(2).permutation(300)[90:])))):
        assert all(np.array_equal(getattr(d, k), getattr(ref, k)) for k in ("q", "qd", "qdd", "tau", "tau_true"))
    assert back.robot_id == sim.robot_id and len(te) == 90


def test_plots_of_a_log_use_the_measured_torques():
    import matplotlib

    matplotlib.use("Agg")
    from i2f_tutorial import plots

    _, q, qd, qdd = _sines(T=400)
    ds = data.Dataset.from_arrays(q, qd, 2.0 * qdd, rate=200.0)
    fig = plots.plot_trajectory(ds)
    torque_lines = fig.axes[3].lines
    assert any(np.array_equal(np.asarray(line.get_ydata()), ds.tau[:, 0]) for line in torque_lines)
    assert "measured" in [h.get_text() for h in fig.legends[0].get_texts()]
    with pytest.raises(ValueError, match="tau_true is not available"):
        plots.plot_spectrum(ds, signal="tau_true")


# ------------------------------------------------------------------ round 2: one band, the cut-off, noisy q̈, splits
def _motion_log(T=6000, rate=200.0, noise=1e-4, seed=0, freqs=(0.3, 0.4, 0.5)):
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    w = 2 * np.pi * np.asarray(freqs)
    q = np.sin(w * t[:, None]) / w
    qd = np.cos(w * t[:, None]) + noise * rng.standard_normal((T, len(freqs)))
    return q, qd, 3.0 * q + 0.5 * qd


def test_a_joint_whose_qdd_is_noise_is_warned_about_by_name():
    assert issubclass(logs.NoisyAccelerationWarning, UserWarning) and "NoisyAccelerationWarning" in logs.__all__
    q, qd, tau = _motion_log()
    qd[:, 1] = 1e-3 * np.random.default_rng(1).standard_normal(len(qd))  # joint 2: no motion, only sensor noise
    with pytest.warns(logs.NoisyAccelerationWarning, match=r"joint 2 \(SNR") as rec:
        ds = data.Dataset.from_arrays(q, qd, tau, rate=200.0)
    assert len(rec) == 1 and "joint 1" not in str(rec[0].message) and "joint 3" not in str(rec[0].message)
    snr = ds.meta["qdd_snr"]
    assert len(snr) == 3 and snr[1] < 1.0 and snr[0] > 100 and snr[2] > 100
    with warnings.catch_warnings():
        warnings.simplefilter("error", logs.NoisyAccelerationWarning)
        quiet = data.Dataset.from_arrays(q, qd, tau, rate=200.0, warn=False)  # recorded, not warned
    assert quiet.meta["qdd_snr"] == snr


def test_a_clean_log_is_not_warned_about_and_its_snr_is_high():
    q, qd, tau = _motion_log(noise=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", logs.NoisyAccelerationWarning)
        ds = data.Dataset.from_arrays(q, qd, tau, rate=200.0)
    assert min(ds.meta["qdd_snr"]) > 10
    # the estimate's noise power is what the SNR says: white q̇ noise alone gives an SNR near 0
    noise = 1e-2 * np.random.default_rng(2).standard_normal((6000, 2))
    assert np.all(logs.acceleration_snr(noise, 200.0, 5.0) < 0.3)


def test_auto_cutoff_follows_the_motion_band_and_ignores_one_joints_tone():
    q, qd, tau = _motion_log()  # motion up to 0.5 Hz, 30 s
    fc, rule = logs.auto_cutoff(qd, 200.0)
    assert rule == "auto" and 3.0 <= fc <= 7.0  # ten times the band edge (Welch bins of 0.125 Hz)
    t = np.arange(len(qd)) / 200.0
    toned = qd.copy()
    toned[:, 2] += 0.05 * np.sin(2 * np.pi * 52.0 * t)  # one joint's resonance (the UR10's wrist)
    assert logs.auto_cutoff(toned, 200.0) == (fc, "auto")
    fast = np.cos(2 * np.pi * 3.0 * t)[:, None] * np.ones((1, 3))
    assert logs.auto_cutoff(fast, 200.0) == (10.0, "auto")  # clipped at default_cutoff
    assert logs.auto_cutoff(qd[:2000], 200.0) == (10.0, "default")  # 10 s: too short a spectrum
    ds = data.Dataset.from_arrays(q, qd, tau, rate=200.0)
    assert ds.meta["cutoff_hz"] == fc and ds.meta["cutoff_rule"] == "auto"
    assert data.Dataset.from_arrays(q, qd, tau, rate=200.0, cutoff=4.0).meta["cutoff_rule"] == "given"


def test_a_given_qdd_is_filtered_only_when_asked():
    q, qd, tau = _motion_log()
    qdd = np.gradient(qd, 1 / 200.0, axis=0)
    given = data.Dataset.from_arrays(q, qd, tau, rate=200.0, qdd=qdd)
    assert given.meta["smooth"] is False and np.array_equal(given.tau, tau) and "qdd_snr" not in given.meta
    both = data.Dataset.from_arrays(q, qd, tau, rate=200.0, qdd=qdd, smooth=True, cutoff=5.0)
    assert np.allclose(both.qdd, logs.lowpass(qdd, 200.0, 5.0)) and np.allclose(both.tau, logs.lowpass(tau, 200.0, 5.0))
    with pytest.raises(ValueError, match="smooth must be"):
        data.Dataset.from_arrays(q, qd, tau, rate=200.0, smooth="yes")


def _periodic(T=2700, rate=100.0, period=13.0):
    t = np.arange(T) / rate
    w = 2 * np.pi / period * np.array([1.0, 2.0, 3.0])
    q = np.sin(w * t[:, None]); qd = w * np.cos(w * t[:, None]); qdd = -w ** 2 * q
    return data.Dataset(q, qd, qdd, np.tile(np.arange(T, dtype=float)[:, None], (1, 3)), rate=rate)  # τ: sample index


def test_novel_split_does_not_replay_a_periodic_log():
    from i2f_tutorial.experiments.real_scoring import state_distance

    ds = _periodic()  # 27 s: two periods of 13 s (the Panda's log: 21 s, 13.33 s)
    replay_train, replay_test = ds.subset(slice(0, 2000)), ds.subset(slice(2100, None))
    assert np.median(state_distance(replay_train, replay_test)) < 0.01  # a later period retraces an earlier one
    train, test = data.novel_split(ds)
    ns = train.meta["novel_split"]
    assert train.meta["split"] == test.meta["split"] == "novel" and test.meta["novel_split"] == ns
    assert len(test) == 540 and ns["test_stop"] - ns["test_start"] == 540 and ns["radius"] == 0.5
    assert np.array_equal(test.q, ds.q[ns["test_start"]:ns["test_stop"]])  # contiguous
    assert len(train) >= 0.4 * len(ds) and ns["train_fraction"] == len(train) / len(ds)
    d = state_distance(train, test)
    assert np.median(d) > 0.3 and ns["median_distance"] >= ns["radius"]
    # no training sample within the guard (1 s) of the block
    idx = train.tau[:, 0].astype(int)
    assert not np.any((idx > ns["test_start"] - 100) & (idx < ns["test_stop"] + 100))
    # "farthest" trades training data for distance; the default keeps the most training data at the full radius
    far_train, far_test = data.novel_split(ds, choose="farthest")
    assert np.median(state_distance(far_train, far_test)) >= np.median(d) - 1e-12
    assert ns["choose"] == "most_training" and len(train) >= len(far_train)
    with pytest.raises(ValueError, match="choose"):
        data.novel_split(ds, choose="nearest")
    with pytest.raises(ValueError, match="leaves"):
        data.novel_split(ds, test_fraction=0.5, guard=15.0)


@needs_mirror
def test_real_logs_score_consistently_and_split_without_replay():
    from i2f_tutorial.experiments.real_scoring import state_distance

    with pytest.raises(ValueError, match="split must be one of"):
        real_logs.load_split("panda_exciting", split="random", data_dir=MIRROR)
    for name, fc in (("panda_exciting", 5.0), ("ur10_picknplace", 10.0)):
        assert real_logs.info(name).cutoff == fc
        raw = real_logs.load(name, data_dir=MIRROR, smooth=False)
        ds = real_logs.load(name, data_dir=MIRROR)
        assert ds.meta["cutoff_hz"] == raw.meta["cutoff_hz"] == fc and ds.meta["smooth"] is True
        assert np.allclose(ds.tau, logs.lowpass(raw.tau, ds.rate, fc)) and np.array_equal(ds.qdd, raw.qdd)
        assert min(ds.meta["qdd_snr"]) > 5  # no joint of either log is noise-dominated (UR10 wrist 3: 7.4)
        rtr, rte = real_logs.load_split(name, data_dir=MIRROR)
        ntr, nte = real_logs.load_split(name, split="novel", data_dir=MIRROR)
        assert rtr.meta["split"] == "replay" and ntr.meta["split"] == "novel"
        assert np.median(state_distance(rtr, rte)) < 0.05 < 0.5 < np.median(state_distance(ntr, nte))
        assert len(ntr) >= 0.4 * len(ds) and len(nte) == round(0.2 * len(ds))
    logged = real_logs.load("ur10_picknplace", data_dir=MIRROR, qdd="logged")
    assert logged.meta["smooth"] is True and logged.meta["cutoff_hz"] == 10.0
