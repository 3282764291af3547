"""GIP's held-out guard on a log (``TrainingConfig.kernel_guard``): a joint whose GIP posterior predicts held-out
time blocks worse than their training mean is fitted with SE, and kept so only where SE predicts them better."""
import warnings

import numpy as np
import pytest
import torch

from i2f_tutorial import data, inverse2forward, models, robots

FAST = dict(n_subset=300, iterations=30, lbfgs_iterations=0, progress=False)


def _growing_log(seed=0, T=800, rate=100.0):
    """A 2-DoF black-box log whose motion grows in time, with friction-like torques that saturate in q̇: each
    time block reaches speeds the others did not, where GIP's quadratic in q̇ continues without bound."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    amp = 0.3 + 1.2 * t / t[-1]
    q = np.stack([amp * np.sin(1.3 * t), 0.5 * amp * np.sin(2.1 * t + 0.3)], 1)
    qd = np.gradient(q, t, axis=0) + 0.005 * rng.standard_normal((T, 2))
    tau = 3.0 * np.tanh(4.0 * qd) + 0.05 * rng.standard_normal((T, 2))
    return data.Dataset.from_arrays(q=q, qd=qd, tau=tau, rate=rate, warn=False)


@pytest.fixture(scope="module")
def guarded():
    torch.set_num_threads(1)
    log, box = _growing_log(), robots.black_box(2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = models.InverseDynamicsGP(box, "gip", **FAST).fit(log)
    return model, log, box, [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]


def test_the_guard_serves_se_on_the_joints_gip_predicts_worse_than_the_mean(guarded):
    model, log, box, messages = guarded
    assert model.joint_kernels_ == ["se", "se"]
    for check in model.kernel_guard_:
        held = check["heldout"]
        assert check["kernel"] == "se" and held["gip"] > held["mean"] and held["se"] < held["gip"]
    assert any("joint(s) 1, 2" in m and "kernel_guard=False" in m for m in messages), messages
    # a served joint is the SE model's own joint: same subset, same knobs, same noise floor
    se = models.InverseDynamicsGP(box, "se", **FAST).fit(log)
    np.testing.assert_allclose(model(log.q, log.qd, log.qdd), se(log.q, log.qd, log.qdd), rtol=1e-9, atol=1e-9)


def test_the_plain_fit_is_one_knob_away(guarded):
    model, log, box, _ = guarded
    plain = models.InverseDynamicsGP(box, "gip", kernel_guard=False, **FAST).fit(log)
    assert plain.joint_kernels_ == ["gip", "gip"] and plain.kernel_guard_ == [None, None]
    assert not np.allclose(plain(log.q, log.qd, log.qdd), model(log.q, log.qd, log.qdd))


def test_simulated_data_are_fitted_as_before(panda3, panda3_sets):
    """A data set with noise-free torques (a simulation) is never held out: the fit is the unguarded one, bit for bit."""
    torch.set_num_threads(1)
    train, test = panda3_sets
    small = dict(n_subset=150, iterations=20, lbfgs_iterations=0, progress=False)
    on = models.InverseDynamicsGP(panda3, "gip", **small).fit(train)
    off = models.InverseDynamicsGP(panda3, "gip", kernel_guard=False, **small).fit(train)
    assert train.tau_true is not None and on.kernel_guard_ == [None] * 3 and on.joint_kernels_ == ["gip"] * 3
    np.testing.assert_array_equal(on(test.q, test.qd, test.qdd), off(test.q, test.qd, test.qdd))


def test_a_guarded_model_saves_loads_and_gives_a_forward_model(guarded, tmp_path):
    model, log, box, _ = guarded
    path = tmp_path / "guarded.pt"
    model.save(path)
    back = models.InverseDynamicsGP.load(path, box)
    assert back.joint_kernels_ == model.joint_kernels_ and back.kernel_guard_ == model.kernel_guard_
    np.testing.assert_array_equal(back(log.q, log.qd, log.qdd), model(log.q, log.qd, log.qdd))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        fm = inverse2forward.forward_model(model, trust="all")
        qdd = fm.accel(log.q[:20], log.qd[:20], log.tau[:20]).qdd
    assert qdd.shape == (20, 2) and np.all(np.isfinite(qdd))


def test_heldout_errors_is_the_blocked_gram_solve(guarded):
    """Against explicit Gram matrices: each of the five blocks predicted by (K + s^2 I)^-1 y on the other blocks."""
    model, log, box, _ = guarded
    gp = model.gps_[0]
    x = torch.as_tensor(np.hstack([log.q, log.qd, log.qdd]))[:200]
    y = (torch.as_tensor(log.tau[:200, 0]) - gp.y_mean) / gp.y_scale
    own, mean = models.heldout_errors(gp, x, y)
    err_gp = err_mean = 0.0
    with torch.no_grad():
        for train, val in data.blocked_folds(200, models.GUARD_FOLDS, 2):
            K = gp.kernel(x[train], x[train]).to_dense() + gp.noise_var * torch.eye(len(train), dtype=x.dtype)
            pred = gp.kernel(x[val], x[train]).to_dense() @ torch.linalg.solve(K, y[train])
            err_gp += float(((pred - y[val]) ** 2).sum())
            err_mean += float(((y[train].mean() - y[val]) ** 2).sum())
    total = float(y.var()) * 200
    assert own == pytest.approx(err_gp / total, rel=1e-6) and mean == pytest.approx(err_mean / total, rel=1e-12)
    nan = models.heldout_errors(gp, x[:10], y[:10])
    assert all(np.isnan(v) for v in nan)


def test_the_knob_is_checked_and_keys_caches_only_when_off():
    assert "kernel_guard" not in models.TrainingConfig().as_dict()
    assert models.TrainingConfig(kernel_guard=False).as_dict()["kernel_guard"] is False
    with pytest.raises(ValueError, match="kernel_guard must be True or False"):
        models.TrainingConfig(kernel_guard="yes")


def test_an_se_fit_on_the_same_rows_loads_the_guards_hyperparameters(guarded):
    """The guard's SE fits are kept (kernel and noise state): an SE model of the same data loads them, and is the
    model a fresh fit gives, bit for bit."""
    from i2f_tutorial.models import _guard

    model, log, box, _ = guarded
    se = models.InverseDynamicsGP(box, "se", **FAST)
    se.fit(log)  # the guard already fitted these joints: loaded
    kept = dict(_guard._HYPERS)
    _guard._HYPERS.clear()
    try:
        fresh = models.InverseDynamicsGP(box, "se", **FAST).fit(log)
    finally:
        _guard._HYPERS.update(kept)
    np.testing.assert_array_equal(se(log.q, log.qd, log.qdd), fresh(log.q, log.qd, log.qdd))
    np.testing.assert_array_equal(se(log.q, log.qd, log.qdd), model(log.q, log.qd, log.qdd))
    assert se.loss_history == fresh.loss_history and se.timings_["hyperparameters"][0] < fresh.timings_["hyperparameters"][0]
