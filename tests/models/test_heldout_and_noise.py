"""Two pieces the defaults on real logs rest on: a GP conditioned on other rows with its own hyperparameters
(``PerJointGP.conditioned_on``, the held-out check of Inverse2Forward) and the noise floor a forward GP takes from
an estimated q̈ (``TrainingConfig.qdd_noise_floor``)."""
import dataclasses

import numpy as np
import pytest
import torch

from i2f_tutorial import data, models, robots

FAST = dict(n_subset=150, iterations=20, lbfgs_iterations=0, progress=False)


@pytest.fixture(scope="module")
def fit3(panda3, panda3_sets):
    torch.set_num_threads(1)
    train, _ = panda3_sets
    return models.InverseDynamicsGP(panda3, "gip", **FAST).fit(train), train


def test_conditioned_on_every_training_row_is_the_model(fit3, panda3_sets):
    m, train = fit3
    test = panda3_sets[1]
    same = m.conditioned_on(train.q, train.qd, train.qdd, train.tau)
    assert same is not m and same.gps_[0] is not m.gps_[0] and same.fit_sample_ is None
    np.testing.assert_allclose(same(test.q, test.qd, test.qdd), m(test.q, test.qd, test.qdd), rtol=0, atol=1e-9)
    # the original keeps its posterior (the copy did not take it)
    assert m.gps_[0].posterior is not None and m.gps_[0].posterior.x_train.shape[0] == len(train)


def test_conditioned_on_fewer_rows_is_the_gp_of_those_rows(fit3, panda3_sets):
    """Against an explicit Gram solve: alpha = (K + s^2 I)^-1 y on the rows given, the same hyperparameters."""
    m, train = fit3
    test = panda3_sets[1]
    rows = slice(0, 120)
    sub = m.conditioned_on(train.q[rows], train.qd[rows], train.qdd[rows], train.tau[rows])
    gp = m.gps_[0]
    x = torch.as_tensor(np.hstack([train.q[rows], train.qd[rows], train.qdd[rows]]))
    xt = torch.as_tensor(np.hstack([test.q, test.qd, test.qdd]))
    with torch.no_grad():
        K = gp.kernel(x, x).to_dense() + gp.noise_var * torch.eye(len(x), dtype=x.dtype)
        y = (torch.as_tensor(train.tau[rows, 0]) - gp.y_mean) / gp.y_scale
        mean = gp.kernel(xt, x).to_dense() @ torch.linalg.solve(K, y)
    np.testing.assert_allclose(sub(test.q, test.qd, test.qdd)[:, 0], gp.y_mean + gp.y_scale * mean.numpy(),
                               rtol=1e-6, atol=1e-6 * np.abs(test.tau[:, 0]).max())


def test_conditioned_on_refuses_bad_input(fit3, panda3):
    m, train = fit3
    with pytest.raises(TypeError, match="4 arrays"):
        m.conditioned_on(train.q, train.qd, train.qdd)
    with pytest.raises(ValueError):
        m.conditioned_on(train.q[:, :2], train.qd, train.qdd, train.tau)
    bad = train.tau.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError):
        m.conditioned_on(train.q, train.qd, train.qdd, bad)
    with pytest.raises(RuntimeError, match="not fitted"):
        models.InverseDynamicsGP(panda3, "gip").conditioned_on(train.q, train.qd, train.qdd, train.tau)


def _log(seed=0, T=600, rate=100.0):
    """A 2-DoF black-box log through Dataset.from_arrays: q̈ estimated by the library (meta["qdd_noise_std"])."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    q = np.stack([np.sin(0.9 * t), 0.6 * np.sin(1.7 * t + 0.3)], 1)
    qd = np.gradient(q, t, axis=0) + 0.01 * rng.standard_normal((T, 2))
    tau = np.stack([2.0 * np.sin(q[:, 0]), np.cos(q[:, 1])], 1) + 0.02 * rng.standard_normal((T, 2))
    return data.Dataset.from_arrays(q=q, qd=qd, tau=tau, rate=rate)


def test_the_forward_noise_floor_is_the_estimates_own_noise():
    torch.set_num_threads(1)
    log = _log()
    floor = np.asarray(log.meta["qdd_noise_std"])
    assert floor.shape == (2,) and np.all(floor > 0)
    np.testing.assert_allclose(floor, log.qdd.std(0) / np.sqrt(1 + np.asarray(log.meta["qdd_snr"])), rtol=1e-12)
    bb = robots.black_box(2)
    on = models.ForwardDynamicsGP(bb, "se", **FAST).fit(log)
    np.testing.assert_array_equal(on.target_noise_floors(log), floor)
    assert np.all(on.noise_std_ >= floor * (1 - 1e-9))  # noise_std_ in target units
    off = models.ForwardDynamicsGP(bb, "se", qdd_noise_floor=False, **FAST).fit(log)
    assert off.target_noise_floors(log) is None
    assert "qdd_noise_floor" not in models.TrainingConfig().as_dict()  # cache keys of the default stay
    assert models.TrainingConfig(qdd_noise_floor=False).as_dict()["qdd_noise_floor"] is False
    with pytest.raises(ValueError, match="qdd_noise_floor"):
        models.TrainingConfig(qdd_noise_floor="yes")


def test_data_without_an_estimated_qdd_fit_as_before():
    """A simulated data set (no meta) and an inverse model: the knob changes nothing, bit for bit."""
    torch.set_num_threads(1)
    bb = robots.black_box(2)
    log = _log(seed=1)
    plain = dataclasses.replace(log, meta={})
    a = models.ForwardDynamicsGP(bb, "se", **FAST).fit(plain)
    b = models.ForwardDynamicsGP(bb, "se", qdd_noise_floor=False, **FAST).fit(plain)
    np.testing.assert_array_equal(a.predict(log.q, log.qd, log.tau), b.predict(log.q, log.qd, log.tau))
    c = models.InverseDynamicsGP(bb, "se", **FAST).fit(log)
    d = models.InverseDynamicsGP(bb, "se", qdd_noise_floor=False, **FAST).fit(log)
    assert c.target_noise_floors(log) is None
    np.testing.assert_array_equal(c(log.q, log.qd, log.qdd), d(log.q, log.qd, log.qdd))


def test_the_knn_fallback_answers_within_its_reach():
    """models.knn_fallback: the kNN's q̈ near the rows it was fitted on, q̈ = 0 beyond the distance its own blocked
    cross-validation tested it at (the REACH_QUANTILE quantile of the validation rows' nearest-row distances)."""
    from sklearn.neighbors import NearestNeighbors

    rng = np.random.default_rng(0)
    t = np.arange(1200) / 100.0
    q = np.stack([np.sin(0.7 * t), np.sin(1.1 * t + 0.3)], 1)
    qd = np.gradient(q, t, axis=0)
    qdd = np.gradient(qd, t, axis=0)
    tau = qdd + 0.05 * rng.standard_normal(q.shape)
    fb = models.knn_fallback(q, qd, qdd, tau)
    assert isinstance(fb, models.ReachForward) and fb.dof == 2 and fb.reach > 0
    near = fb.predict(q[::7], qd[::7], tau[::7])
    np.testing.assert_array_equal(near, fb.model.predict(q[::7], qd[::7], tau[::7]))  # training rows: distance 0
    far = fb.predict(q[:5] + 10.0, qd[:5], tau[:5])
    assert np.all(far == 0.0) and np.all(fb.distance(q[:5] + 10.0, qd[:5], tau[:5]) > fb.reach)
    # the reach is the quantile of the held-out rows' distances, in the model's standardized inputs
    m = fb.model
    x = (np.hstack([q, qd, tau]) - m.x_mean_) / m.x_scale_
    d = np.concatenate([NearestNeighbors(n_neighbors=1).fit(x[tr]).kneighbors(x[va])[0][:, 0]
                        for tr, va in data.blocked_folds(len(x), m.n_folds, m.folds_gap_)])
    assert fb.reach == pytest.approx(np.quantile(d, models.REACH_QUANTILE), rel=1e-12)


def test_a_saved_forward_gp_keeps_its_noise_floors(tmp_path):
    torch.set_num_threads(1)
    log = _log(seed=2)
    bb = robots.black_box(2)
    m = models.ForwardDynamicsGP(bb, "se", **FAST).fit(log)
    m.save(tmp_path / "fd.pt")
    back = models.ForwardDynamicsGP.load(tmp_path / "fd.pt", bb)
    np.testing.assert_array_equal(back.noise_std_, m.noise_std_)
    a, va = m.predict(log.q[:20], log.qd[:20], log.tau[:20], return_var=True)
    b, vb = back.predict(log.q[:20], log.qd[:20], log.tau[:20], return_var=True)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(vb, va, rtol=1e-10)
