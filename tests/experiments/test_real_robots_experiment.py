"""The real_robots experiment (chapter 8) at smoke size, and its scoring on measured torques only."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from i2f_tutorial import data, estimators, experiments, real_logs
from i2f_tutorial.experiments import real_robots as rr
from i2f_tutorial.experiments import real_scoring as rs
from i2f_tutorial.experiments import scoring

ROOT = Path(__file__).resolve().parents[2]


from conftest import MIRROR, needs_mirror  # noqa: E402  (the real logs' local mirror)


@pytest.fixture(autouse=True)
def _offline(monkeypatch, tmp_path):
    """No test downloads; the logs come from the mirror."""
    monkeypatch.setenv(real_logs.OFFLINE_VAR, "1")
    monkeypatch.setenv("I2F_CACHE_DIR", str(tmp_path / "cache"))
    if MIRROR is not None:
        monkeypatch.setenv(real_logs.ENV_VAR, str(MIRROR))


def _log(robot, seconds=2.0, seed=0):
    """A simulated data set passed through from_arrays: a log with measured torques only."""
    sim = data.simulate(robot, seconds, seed=seed, rate=100.0, cutoff=1.0, noise_std=0.01)
    return data.Dataset.from_arrays(sim.q, sim.qd, sim.tau, rate=sim.rate, qdd=sim.qdd), sim


# -- scoring pieces ---------------------------------------------------------------------------------
def test_nmse_and_torque_errors():
    y = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]])
    p = y + np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    assert rs.nmse_per_joint(p, y) == [pytest.approx(1.0 / np.var([0, 2, 4])), None]  # a constant joint: None
    e = rs.torque_errors(p, y)
    assert e["rmse_per_joint"] == [1.0, 0.0] and e["rmse"] == pytest.approx(np.sqrt(0.5))
    assert rs.nmse_per_joint(np.tile(y.mean(0), (3, 1)), y)[0] == pytest.approx(1.0)  # the mean predictor scores 1
    with pytest.raises(ValueError, match="same shape"):
        rs.nmse_per_joint(p[:2], y)


def test_finite_or_none():
    assert rs.finite_or_none({"a": [1.0, np.inf, np.float64("nan")], "b": (2, "x")}) == {"a": [1.0, None, None],
                                                                                        "b": [2, "x"]}


def test_state_distance_and_bins(panda2):
    ds, _ = _log(panda2, 2.0)
    train, test = ds.subset(slice(0, 100)), ds.subset(slice(50, 200))
    d = rs.state_distance(train, test)
    assert d.shape == (150,) and np.all(d[:50] == 0.0) and np.all(d[50:] > 0)  # samples 50-99 are training states
    edges = np.array([0.0, 1e-9, d.max()])
    curve = rs.error_by_distance(test.tau + 1.0, test.tau, d, edges)
    var = np.var(test.tau, axis=0)
    assert curve == [pytest.approx(np.mean(1.0 / var))] * 2
    assert rs.error_by_distance(test.tau, test.tau, d, np.array([0.0, 1e-9, 1e-8, d.max()]))[1] is None  # empty bin


def test_nearest_training_sample(panda2):
    ds, _ = _log(panda2, 2.0)
    train = ds.subset(slice(0, 100))
    assert np.array_equal(rs.nearest_training_sample(train, ds.subset(slice(20, 60))), np.arange(20, 60))


def test_baselines_and_score_model(panda2):
    ds, sim = _log(panda2, 3.0)
    train, test = ds.subset(slice(0, 200)), ds.subset(slice(200, 300))
    base = rs.baselines(panda2, train, test, {"acc": test.qdd})
    assert set(base["nearest"]) == {"torque"}
    assert base["nominal"]["torque"]["rmse"] < 0.05  # the true model, measured torques with 0.01 N·m noise
    assert base["zero_acc"]["acc"]["median"] == pytest.approx(np.median(np.abs(test.qdd)))
    model, entry = rs.fit_safely("prior", panda2, train, experiments.get_profile("smoke").experiment("model_mismatch"),
                                 nominal_robot=panda2)
    assert entry["status"] == "ok"
    s = rs.score_model("prior", model, test, {"acc": test.qdd}, distance=np.zeros(len(test)), edges=[0.0, 1.0])
    assert s["status"] == "ok" and s["not_pd"] == 0 and s["singular"] == 0
    assert s["torque"]["rmse"] == pytest.approx(base["nominal"]["torque"]["rmse"])
    assert s["acc"]["median"] == pytest.approx(base["nominal"]["acc"]["median"], rel=1e-6)


class _Broken:
    dynamics = "forward"

    def fit(self, dataset):
        return self

    def predict(self, q, qd, tau):
        raise RuntimeError("broken on purpose")


def test_failures_are_recorded_not_raised(panda2):
    ds, _ = _log(panda2, 2.0)
    cfg = experiments.get_profile("smoke").experiment("model_mismatch")

    def _raise(robot, nominal_robot=None):
        raise RuntimeError("cannot build")

    estimators.register_estimator(estimators.Estimator("_t_fails", label="fails", color="k", dynamics="inverse",
                                                       factory=_raise))
    try:
        model, entry = rs.fit_safely("_t_fails", panda2, ds, cfg)
    finally:
        del estimators.ESTIMATORS["_t_fails"]
    assert model is None and entry["status"] == "failed" and "RuntimeError: cannot build" in entry["error"]
    estimators.register_estimator(estimators.Estimator("_t_broken", label="broken", color="k", dynamics="forward",
                                                       factory=lambda robot, nominal_robot=None: _Broken()))
    try:
        s = rs.score_model("_t_broken", _Broken(), ds, {"acc": ds.qdd})
    finally:
        del estimators.ESTIMATORS["_t_broken"]
    assert s["status"] == "failed" and "broken on purpose" in s["error"]
    ks = rs.k_step_block({"true": panda2, "broken": _Broken().predict}, ds, (0.01, 0.05), 3)
    assert ks["broken"]["status"] == "failed" and ks["true"]["status"] == "ok"
    assert ks["steps"] == [1, 5] and ks["true"]["median"][0] < 1e-3 and ks["true"]["stopped"] == [0.0, 0.0]


def test_score_estimators_on_a_real_log_never_substitutes(panda2):
    """scoring.score_estimators on a log without tau_true: RMSE against measured only, no clean scores."""
    ds, sim = _log(panda2, 2.0)
    fitted = {"prior": estimators.get_estimator("prior").make(panda2).fit(ds)}
    real, _ = scoring.score_estimators(fitted, ds, clean_torques=True)
    simulated, _ = scoring.score_estimators(fitted, sim, clean_torques=True)
    assert real["prior"]["rmse"] is None and real["prior"]["rmse_per_joint"] is None and real["prior"]["clean"] is None
    assert "measured" in real["prior"]["rmse_against"]
    assert real["prior"]["rmse_measured"] == pytest.approx(simulated["prior"]["rmse_measured"])
    assert simulated["prior"]["rmse"] == 0.0 and "rmse_against" not in simulated["prior"]


def test_friction_prior():
    panda = real_logs.nominal_robot("panda_exciting")
    qd = np.array([[0.3, -0.2, 0.1, 0.0, 0.5, -0.5, 1.0]])
    q, qdd = np.zeros((1, 7)), np.zeros((1, 7))
    m = estimators.get_estimator("prior_friction").make(panda)
    np.testing.assert_allclose(m.predict(q, qd, qdd), panda.inverse_dynamics(q, qd, qdd) + real_logs.panda_friction(qd))
    with pytest.raises(ValueError, match="7 joints"):
        estimators.get_estimator("prior_friction").make(real_logs.nominal_robot("ur10_picknplace"))


# -- settings and options ----------------------------------------------------------------------------
@pytest.mark.parametrize("setting, match", [("kuka:2", "setting is"), ("ur10:0", "positive"), ("ur10", "setting is")])
def test_bad_settings(setting, match):
    with pytest.raises(ValueError, match=match):
        experiments.run("real_robots", "smoke", settings=[setting], progress=False)


def test_bad_options():
    cfg = experiments.get_profile("smoke").experiment("real_robots")
    for opts, match in (({"repiar": True}, "unknown"), ({"repair": "magic"}, "repair"),
                        ({"horizons": (0.1, -1.0)}, "positive seconds"), ({"train_stride": 0}, "positive integer"),
                        ({"kstep_starts": -1}, "non-negative")):
        with pytest.raises(ValueError, match=match):
            experiments.run("real_robots", "smoke", config=cfg.replace(options=opts), progress=False)


def test_normalize_and_model_settings():
    exp = experiments.get_experiment("real_robots")
    assert exp.normalize("UR10:20.0") == "ur10:20" and exp.label("panda:3.5") == "panda-3.5"
    cfg = experiments.get_profile("paper").experiment("real_robots")
    assert set(exp.model_settings(cfg)) == {"ur10:78", "panda:14", "ur10:novel", "panda:novel"}
    assert "prior_friction" not in exp.estimators_for(cfg, "ur10:10") and "prior_friction" in exp.estimators_for(cfg, "panda:7")


# -- the experiment at smoke size --------------------------------------------------------------------
@needs_mirror
def test_real_robots_smoke(tmp_path):
    run = experiments.run("real_robots", "smoke", out=tmp_path, progress=False)
    res = run.results
    assert set(res["settings"]) == {"ur10:8", "panda:2", "panda:novel"}
    ur, pa, nv = res["settings"]["ur10:8"], res["settings"]["panda:2"], res["settings"]["panda:novel"]
    assert ur["split"] == pa["split"] == "replay" and nv["split"] == "novel"
    assert nv["novel_split"]["median_distance"] >= 0.5 and nv["distance"]["quantiles"]["0.5"] >= 0.5  # no replay
    assert pa["signals"]["cutoff_hz"] == 5.0 and ur["signals"]["cutoff_hz"] == 10.0 and pa["signals"]["smooth"]
    for name in ("knn", "knn_fd", "pc_ls", "panda_identified", "delan"):
        assert name in pa["estimators"] and pa["estimators"][name]["status"] == "ok", name
    gip = pa["estimators"]["gip"]
    assert gip["identifiability"]["source"].startswith("fit sample") and len(gip["identifiability"]["ratio"]) == 7
    assert "acc_all" in gip and len(gip["inertia_floor"]) == 7
    assert res["identifiability"]["panda"]["gip"]["2"] == gip["identifiability"]
    assert "prior_friction" in pa["estimators"] and "prior_friction" not in ur["estimators"]
    assert ur["references"] == ["acc", "acc_logged"] and pa["references"] == ["acc"]
    assert ur["n_train"] == 200 and pa["n_train"] == 80  # 8 s at 125 Hz, 2 s at 200 Hz, every 5th sample
    for p in (ur, pa):
        for name, e in p["estimators"].items():
            assert e["status"] == "ok", (name, e.get("error"))
            assert "torque" in e or name in ("se_fd", "knn_fd")
            assert (e["not_pd"] is None) == (name in ("se_fd", "knn_fd")) or "acc_all_error" in e
        assert set(p["baselines"]) == {"mean", "zero_acc", "nominal", "nearest"}
        assert p["baselines"]["mean"]["torque"]["against"] == "measured torques"
        assert {"nominal", "zero_acc", "gip", "se_fd"} <= set(p["kstep"]) and len(p["kstep"]["horizons_s"]) == 2
        assert p["kstep"]["steps"][0] == 1
        assert sum(p["distance"]["counts"]) == p["n_test"]
    # the prior estimator is the nominal baseline (RNEA), computed apart
    assert ur["estimators"]["prior"]["torque"]["nmse_per_joint"] == pytest.approx(
        ur["baselines"]["nominal"]["torque"]["nmse_per_joint"])
    # the training-mean baseline, recomputed from the log
    train, test, _ = rr.real_datasets("ur10:8", train_stride=5)
    test = test.subset(slice(None, None, 10))
    expect = rs.nmse_per_joint(np.tile(train.tau.mean(0), (len(test), 1)), test.tau)
    assert ur["baselines"]["mean"]["torque"]["nmse_per_joint"] == pytest.approx(expect)
    assert (tmp_path / "figures" / "real_robots.png").is_file()
    header, rows = experiments.real_table(res, "panda:2", "acc")
    assert header[-2:] == ["not PD", "singular"] and len(rows) == 3 + len(pa["estimators"])  # no "nearest" for q̈
    again = experiments.run("real_robots", "smoke", out=tmp_path, progress=False)
    assert again.from_cache and again.results["torque_nmse"] == res["torque_nmse"]
    gip = run.load_model("gip", "panda:2")
    assert gip.dynamics == "inverse"


def test_data_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(real_logs.ENV_VAR, str(tmp_path))
    assert rr.data_dir() == tmp_path
