"""Identifiability-aware Inverse2Forward: the measure of how well the data determine B̂, and the per-joint fallback."""
import dataclasses
import warnings

import numpy as np
import pytest

import i2f_tutorial.inverse2forward as i2f
from conftest import SMALL

B0 = np.diag([2.0, 1e-3])  # joint 2's inertia is far below the torque noise
SIGMA = 0.1


class Linear:
    """tau = B0 qdd + c: a model whose B̂ is known (no gravity, no velocity terms, c = 0.5 on joint 1)."""

    dof = 2

    def __call__(self, q, qd, qdd):
        return np.asarray(qdd) @ B0.T + np.array([0.5, 0.0])


def _data(T=400, seed=0):
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.standard_normal((3, T, 2))
    tau = Linear()(q, qd, qdd) + SIGMA * rng.standard_normal((T, 2))
    return q, qd, qdd, tau


def test_measure_known_answer():
    q, qd, qdd, tau = _data()
    m = i2f.identifiability(Linear(), (q, qd, qdd, tau))
    # s_j = std(B0 qdd)_j = B0_jj std(qdd_j); sigma_j = residual std = SIGMA (to sampling error)
    np.testing.assert_allclose(m.inertial_std, np.diag(B0) * qdd.std(axis=0), rtol=1e-12)
    np.testing.assert_allclose(m.noise_std, SIGMA, rtol=0.1)
    np.testing.assert_allclose(m.ratio, m.inertial_std / m.noise_std, rtol=1e-12)
    assert m.ratio[0] > 15 and m.ratio[1] < 0.02
    assert m.determined.tolist() == [True, False] and m.undetermined == [1]
    assert m.threshold == i2f.TRUST_THRESHOLD and m.n_rows == 400 and "residual" in m.source
    assert m.with_threshold(1e-3).determined.tolist() == [True, True]


def test_measure_subset_is_bounded_and_deterministic():
    q, qd, qdd, tau = _data(T=3000)
    a = i2f.identifiability(Linear(), (q, qd, qdd, tau), max_rows=500)
    b = i2f.identifiability(Linear(), (q, qd, qdd, tau), max_rows=500)
    assert a.n_rows == 500 and np.array_equal(a.ratio, b.ratio)


def test_fallback_joint_and_solved_joint():
    q, qd, qdd, tau = _data()
    with pytest.warns(RuntimeWarning, match=r"joint\(s\) 2 \(r = 0\.0"):
        fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback=None)
    assert isinstance(fm, i2f.PartialForward) and fm.identifiability.undetermined == [1]
    res = fm.accel(q, qd, tau)
    assert res.fallback.tolist() == [False, True]
    assert np.all(res.qdd[:, 1] == 0.0)  # fallback=None: q̈ = 0
    np.testing.assert_allclose(res.qdd[:, 0], (tau[:, 0] - 0.5) / B0[0, 0], rtol=1e-12)
    nmse = ((res.qdd - qdd) ** 2).mean(axis=0) / qdd.var(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = i2f.forward_model(Linear(), dof=2, trust="all").predict(q, qd, tau)
    raw_nmse = ((raw - qdd) ** 2).mean(axis=0) / qdd.var(axis=0)
    assert nmse[0] < 0.01 and nmse[1] == pytest.approx(1.0, rel=0.2)  # q̈ = 0: the variance itself
    assert raw_nmse[1] > 1e3  # B̂⁻¹ amplifies the noise by 1 / B0_22 = 1000
    assert fm.repair == "bounded"  # the mode's default repair


def test_fallback_to_a_given_forward_model():
    q, qd, qdd, tau = _data()

    class Truth:
        dynamics = "forward"
        dof = 2

        def predict(self, q, qd, tau):
            return np.linalg.solve(B0, (np.asarray(tau) - [0.5, 0.0]).T).T

    with pytest.warns(RuntimeWarning):
        fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback=Truth())
    res = fm.accel(q, qd, tau)
    np.testing.assert_array_equal(res.qdd[:, 1], Truth().predict(q, qd, tau)[:, 1])


@pytest.fixture(scope="module")
def gip3_long(panda3):
    """GIP with its default knobs on 20 s of the 3-DoF PANDA: enough data that B̂ is determined off the fit's rows."""
    import torch

    from i2f_tutorial import data, models

    torch.set_num_threads(1)
    return models.InverseDynamicsGP(panda3, "gip", progress=False, iterations=30, lbfgs_iterations=10).fit(
        data.simulate(panda3, duration=20.0, noise_std=0.01, seed=0))


def test_well_determined_simulated_model_is_bit_identical(gip3_long, sets):
    _, test = sets
    for model in (gip3_long,):
        fm = i2f.forward_model(model)
        plain = i2f.forward_model(model, trust="all")
        assert type(fm) is type(plain) and fm.identifiability.all_determined
        assert fm.identifiability.source == "fit sample, held out, validated" and plain.identifiability is None
        assert np.all(fm.identifiability.ratio > 2)  # held-out q̈ nMSE below 25 %: above the threshold 1
        # the kNN fallback it was compared with loses on every joint
        assert np.all(fm.identifiability.predicted_nmse < fm.identifiability.fallback_nmse)
        a, b = fm.accel(test.q, test.qd, test.tau), plain.accel(test.q, test.qd, test.tau)
        assert np.array_equal(a.qdd, b.qdd) and a.fallback is None
        assert np.array_equal(a.qdd, i2f.forward_dynamics(model, test.q, test.qd, test.tau, warn=False))


def test_explicit_trust_mask_with_nominal_fallback(gip3, sets, panda3):
    _, test = sets
    fm = i2f.forward_model(gip3, trust=[0, 1], fallback=panda3, repair=False)  # the plain block solve
    assert isinstance(fm, i2f.PartialForward)
    res = fm.accel(test.q, test.qd, test.tau)
    assert res.fallback.tolist() == [False, False, True]
    np.testing.assert_array_equal(res.qdd[:, 2], panda3.forward_dynamics(test.q, test.qd, test.tau)[:, 2])
    g, B, nh = i2f.components(gip3, test.q, test.qd)
    rhs = test.tau[:, :2] - nh[:, :2] - B[:, :2, 2] * res.qdd[:, 2:3]
    np.testing.assert_allclose(res.qdd[:, :2], np.linalg.solve(B[:, :2, :2], rhs[..., None])[..., 0], rtol=1e-8,
                               atol=1e-8)
    with pytest.raises(TypeError, match="no covariance"):
        fm.covariance(test.q, test.qd, test.tau)


def test_bad_inputs():
    q, qd, qdd, tau = _data()
    with pytest.raises(ValueError, match="threshold must be a positive"):
        i2f.identifiability(Linear(), (q, qd, qdd, tau), threshold=0)
    with pytest.raises(ValueError, match="threshold must be a positive"):
        i2f.forward_model(Linear(), dof=2, threshold=float("nan"))
    with pytest.raises(TypeError, match="threshold must be a positive number"):
        i2f.identifiability(Linear(), (q, qd, qdd, tau), threshold="2")
    with pytest.raises(ValueError, match=r"shape \(T, 2\)"):
        i2f.identifiability(Linear(), (q[:, :1], qd, qdd, tau))
    bad = tau.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, bad))
    with pytest.raises(ValueError, match="keeps no training states"):
        i2f.identifiability(Linear())
    with pytest.raises(ValueError, match="tau"):
        i2f.identifiability(Linear(), (q, qd, qdd))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        i2f.forward_model(Linear(), dof=2, trust=np.array([True, False, True]))
    with pytest.raises(ValueError, match="trust must be"):
        i2f.forward_model(Linear(), dof=2, trust="some")
    with pytest.raises(TypeError, match="fallback"):
        i2f.forward_model(Linear(), dof=2, trust=[0], fallback="nominal")


def test_plain_callable_without_data_is_unchanged():
    q, qd, _, tau = _data()
    fm = i2f.forward_model(Linear(), dof=2)
    assert type(fm) is i2f.GenericForward and fm.identifiability is None


def test_the_default_check_hands_over_the_joints_eq3_cannot_predict(panda3, sets):
    """The validated measure (the default of forward_model): the true rigid-body model on data whose joint-3 torque
    carries noise far above its inertial torque: eq. 3's in-sample q̈ is worse than q̈ = 0 on joint 3, which falls
    back, while the joints it does predict are still solved; the fit sample travels with a saved model."""
    import io

    from i2f_tutorial import models

    train, test = sets
    rng = np.random.default_rng(0)
    tau = train.tau.copy()
    tau[:, 2] += rng.normal(0.0, 20.0 * np.std(train.tau[:, 2]), len(train))
    m = models.RigidBodyPrior(panda3).fit(dataclasses.replace(train, tau=tau))
    assert m.fit_sample_["tau"].shape == (min(len(train), 2000), 3)
    with pytest.warns(RuntimeWarning, match="joint"):
        fm = i2f.forward_model(m, fallback=None)
    idn = fm.identifiability
    assert idn.source.startswith("fit sample") and not idn.determined[2] and idn.determined.any()
    assert idn.ratio[2] < i2f.VALIDATED_THRESHOLD <= idn.ratio[idn.determined].min()
    res = fm.accel(test.q, test.qd, test.tau)
    assert res.fallback.tolist() == (~idn.determined).tolist() and np.all(res.qdd[:, 2] == 0.0)
    j = int(np.flatnonzero(idn.determined)[0])
    assert np.mean((res.qdd[:, j] - test.qdd[:, j]) ** 2) < np.var(test.qdd[:, j])  # beats q̈ = 0 where trusted
    # a GP keeps its fit sample through save and load, and the check gives the same verdict
    gp = models.InverseDynamicsGP(panda3, "gip", **SMALL).fit(train)
    buf = io.BytesIO()
    gp.save(buf)
    buf.seek(0)
    back = models.InverseDynamicsGP.load(buf, panda3)
    np.testing.assert_array_equal(back.fit_sample_["qdd"], gp.fit_sample_["qdd"])
    assert (i2f.forward_model(back).identifiability.determined.tolist()
            == i2f.forward_model(gp).identifiability.determined.tolist())


def test_the_validated_measure_refuses_a_sample_without_torques(gip3, sets):
    with pytest.raises(ValueError, match="tau"):
        i2f.validated_identifiability(gip3, (sets[1].q, sets[1].qd, sets[1].qdd))
    with pytest.raises(ValueError, match="shape"):
        i2f.validated_identifiability(gip3, (sets[1].q[:, :2], sets[1].qd, sets[1].qdd, sets[1].tau))


def _curve(T=1500, seed=0):
    """A time series through Linear's inputs: q̈_2 is -q_2 (predictable from the state), its torque is noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 100.0
    q = np.stack([np.sin(0.7 * t) + 0.3 * np.sin(2.3 * t), np.sin(1.1 * t + 0.5)], 1)
    qd = np.stack([0.7 * np.cos(0.7 * t) + 0.69 * np.cos(2.3 * t), 1.1 * np.cos(1.1 * t + 0.5)], 1)
    qdd = np.stack([-0.49 * np.sin(0.7 * t) - 1.587 * np.sin(2.3 * t), -1.21 * np.sin(1.1 * t + 0.5)], 1)
    tau = Linear()(q, qd, qdd) + SIGMA * rng.standard_normal((T, 2))
    return q, qd, qdd, tau


def test_the_default_fallback_is_learned_on_the_checked_rows():
    """fallback="auto" (the default): joint 2, whose torque cannot give q̈ (B = 1e-3 under noise 0.1), is checked
    against a kNN forward model fitted on the same rows, which beats q̈ = 0 there, and served by whichever of that
    kNN and SE_FD (fitted on the same rows) predicts its held-out q̈ best; joint 1 is still solved by eq. 3."""
    from i2f_tutorial import models

    q, qd, qdd, tau = _curve()
    with pytest.warns(RuntimeWarning, match=r"joint\(s\) 2"):
        fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau))
    idn = fm.identifiability
    assert idn.undetermined == [1] and idn.fallback_learned.tolist() == [True, True]
    assert idn.fallback_nmse[1] < 0.4 and idn.predicted_nmse[0] < idn.fallback_nmse[0]
    served = fm.fallback.served
    assert served[0] is None and served[1] in ("se_fd", "knn")
    q2, qd2, qdd2, tau2 = _curve(seed=1)
    res = fm.accel(q2, qd2, tau2)
    assert res.fallback.tolist() == [False, True]
    if served[1] == "se_fd":
        expected = models.se_fd_fallback(q, qd, qdd, tau).predict(q2, qd2, tau2)
    else:
        expected = models.knn_fallback(q, qd, qdd, tau).predict(q2, qd2, tau2)
    np.testing.assert_allclose(res.qdd[:, 1], expected[:, 1], rtol=0, atol=1e-9)
    assert np.mean((res.qdd[:, 1] - qdd2[:, 1]) ** 2) < 0.2 * np.var(qdd2[:, 1])  # far better than q̈ = 0
    zero = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback="zero")
    assert np.all(zero.accel(q2, qd2, tau2).qdd[:, 1] == 0.0)
    knn = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback="knn")  # a named one serves alone
    np.testing.assert_allclose(knn.accel(q2, qd2, tau2).qdd[:, 1],
                               models.knn_fallback(q, qd, qdd, tau).predict(q2, qd2, tau2)[:, 1], rtol=0, atol=1e-12)
    assert isinstance(i2f.FALLBACKS["knn"], i2f.FallbackFactory) and i2f.DEFAULT_FALLBACK == "knn"
    assert i2f.SERVING_FALLBACKS == ("se_fd",) and isinstance(i2f.FALLBACKS["se_fd"], i2f.FallbackFactory)
    with pytest.raises(TypeError, match="fallback"):
        i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback="nearest")
    with pytest.raises(TypeError, match="callable"):
        i2f.register_fallback("bad", 3)


class _Oracle:
    """A forward 'model' that knows q̈ on the rows it was fitted on (and predicts ``scale`` times it)."""

    def __init__(self, q, qdd, scale):
        self.rows = {q[i].tobytes(): qdd[i] for i in range(len(q))}
        self.scale, self.dof = scale, q.shape[1]

    def predict(self, q, qd, tau):
        return self.scale * np.stack([self.rows.get(np.asarray(r).tobytes(), np.zeros(self.dof)) for r in q])


def test_a_serving_fallback_serves_the_joints_handed_over_where_it_predicts_them_best(monkeypatch):
    """SERVING_FALLBACKS are tried on the joints handed over only: one that predicts them better held out (here an
    oracle of every row's q̈) serves them and is fitted once; one worse than the yardstick (the oracle's q̈ times
    -3) does not; a trusted joint is never served."""
    q, qd, qdd, tau = _curve()
    fits = []

    def oracle(scale):
        def fit(q_, qd_, qdd_, tau_):
            fits.append(len(q_))
            whole = (q, qdd)  # knows every row of the curve, held out or not
            return _Oracle(*whole, scale)
        return fit

    i2f.register_fallback("oracle_good", oracle(1.0))
    i2f.register_fallback("oracle_bad", oracle(-3.0))
    try:
        monkeypatch.setattr(i2f, "SERVING_FALLBACKS", ("oracle_bad", "oracle_good"))
        with pytest.warns(RuntimeWarning):
            fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau))
        assert fm.fallback.served == [None, "oracle_good"]
        res = fm.accel(q, qd, tau)
        np.testing.assert_array_equal(res.qdd[:, 1], qdd[:, 1])  # the oracle's q̈ on joint 2
        assert not np.array_equal(res.qdd[:, 0], qdd[:, 0])  # joint 1: eq. 3's solve, not the oracle
        monkeypatch.setattr(i2f, "SERVING_FALLBACKS", ("oracle_bad",))
        with pytest.warns(RuntimeWarning):
            fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau))
        assert fm.fallback.served == [None, "knn"]
    finally:
        del i2f.FALLBACKS["oracle_good"], i2f.FALLBACKS["oracle_bad"]


def test_a_fallback_factory_keeps_its_fit_per_rows_and_conditions_a_gp_instead_of_refitting():
    from i2f_tutorial import data, models

    q, qd, qdd, tau = _curve(T=300)
    calls = []

    def fit(q_, qd_, qdd_, tau_, *, qdd_noise_std=None):
        calls.append(qdd_noise_std)
        return models.se_fd_fallback(q_, qd_, qdd_, tau_, qdd_noise_std=qdd_noise_std)

    fac = i2f.FallbackFactory("se_fd_test", fit)
    noise = np.array([0.05, 0.01])
    a = fac.fit(q, qd, qdd, tau, qdd_noise_std=noise)
    assert fac.fit(q, qd, qdd, tau, qdd_noise_std=noise) is a and len(calls) == 1
    np.testing.assert_array_equal(calls[0], noise)
    gp = a.model.gps_[0]
    assert gp.noise_floor * gp.y_scale == pytest.approx(0.05)  # the estimate's noise is the floor
    split = data.blocked_folds(len(q), 5, 3)
    held = fac.heldout(q, qd, qdd, tau, split, qdd_noise_std=noise)
    assert len(calls) == 1  # conditioned, not refitted
    for tr, va in split:
        np.testing.assert_allclose(held[va], a.conditioned_on(q[tr], qd[tr], tau[tr], qdd[tr]).predict(q[va], qd[va], tau[va]),
                                   rtol=0, atol=1e-10)
    assert fac.fit(q[:-1], qd[:-1], qdd[:-1], tau[:-1]) is not a and len(calls) == 2  # other rows: a new fit
    plain = i2f.FallbackFactory("plain", lambda *rows: models.knn_fallback(*rows))
    plain.fit(q, qd, qdd, tau, qdd_noise_std=noise)  # a builder without the keyword does not get it


def test_a_learned_fallback_is_fitted_with_the_served_models_knobs():
    """A builder that takes ``config`` gets the served model's TrainingConfig (a GP's; None for a model without
    one), and its fits are kept per rows and knobs; SE_FD's fallback fits with those knobs (its hyperparameter
    subset and steps), never keeping its factor."""
    from i2f_tutorial import models

    q, qd, qdd, tau = _curve(T=300)
    seen = []

    def fit(q_, qd_, qdd_, tau_, *, config=None):
        seen.append(config)
        return models.knn_fallback(q_, qd_, qdd_, tau_)

    fac = i2f.FallbackFactory("knobs_test", fit)
    small = models.TrainingConfig(n_subset=50, iterations=3, lbfgs_iterations=0)
    a = fac.fit(q, qd, qdd, tau, config=small)
    assert fac.fit(q, qd, qdd, tau, config=small) is a and seen == [small]
    assert fac.fit(q, qd, qdd, tau, config=small.replace(n_subset=60)) is not a and len(seen) == 2
    assert fac.fit(q, qd, qdd, tau) is not a and seen[-1] is None  # no knobs: the builder's defaults
    typed = i2f.FallbackFactory("typed_test", fit, config_type=models.TrainingConfig)
    typed.fit(q, qd, qdd, tau, config={"n_subset": 50})  # knobs of another type: the builder's defaults
    assert seen[-1] is None and i2f.FALLBACKS["se_fd"].config_type is models.TrainingConfig
    fb = models.se_fd_fallback(q, qd, qdd, tau, config=small)
    assert fb.model.config == small.replace(keep_cholesky=False)
    with pytest.raises(TypeError, match="TrainingConfig"):
        models.se_fd_fallback(q, qd, qdd, tau, config={"n_subset": 50})


def test_forward_models_fallback_config_reaches_the_serving_fallback(monkeypatch):
    """``forward_model(fallback_config=...)`` fits a learned fallback with those knobs (a model without its own:
    the builder's defaults otherwise); anything but a TrainingConfig is a TypeError."""
    from i2f_tutorial import models

    q, qd, qdd, tau = _curve()
    seen = []

    def fit(q_, qd_, qdd_, tau_, *, config=None):
        seen.append(config)
        return _Oracle(q, qdd, 1.0)

    i2f.register_fallback("oracle_knobs", fit)
    try:
        monkeypatch.setattr(i2f, "SERVING_FALLBACKS", ("oracle_knobs",))
        small = models.TrainingConfig(n_subset=50)
        with pytest.warns(RuntimeWarning):
            fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback_config=small)
        assert fm.fallback.served == [None, "oracle_knobs"] and seen and all(c is small for c in seen)
        seen.clear()
        with pytest.warns(RuntimeWarning):
            i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau))
        assert seen and all(c is None for c in seen)  # Linear has no config: the builder's defaults
    finally:
        del i2f.FALLBACKS["oracle_knobs"]
    with pytest.raises(TypeError, match="fallback_config must be None or the knobs a registered fallback takes "
                                        r"\(TrainingConfig\)"):
        i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau), fallback_config={"n_subset": 50})


def test_the_se_fd_fallback_answers_within_its_reach_and_the_training_range():
    from i2f_tutorial import models

    q, qd, qdd, tau = _curve(T=300)
    fb = models.se_fd_fallback(q, qd, qdd, tau)
    assert isinstance(fb, models.ReachForward) and fb.reach > 0
    inside = fb.predict(q[:20], qd[:20], tau[:20])
    np.testing.assert_array_equal(inside, np.clip(fb.model.predict(q[:20], qd[:20], tau[:20]), *fb.bounds))
    far = fb.predict(q[:5] + 50.0, qd[:5], tau[:5])  # far from every row: q̈ = 0
    assert np.all(far == 0.0) and np.all(fb.distance(q[:5] + 50.0, qd[:5], tau[:5]) > fb.reach)
    lo, hi = fb.bounds
    np.testing.assert_array_equal(lo, qdd.min(axis=0))
    wild = fb.predict(q[:5], qd[:5], 1e3 * tau[:5])
    assert np.all((wild >= lo) & (wild <= hi))
    with pytest.raises(TypeError, match="cannot be conditioned"):
        models.knn_fallback(q, qd, qdd, tau).conditioned_on(q, qd, tau, qdd)


def test_the_fit_sample_keeps_the_qdd_estimate_noise(panda3):
    from i2f_tutorial import data, protocols

    ds = data.simulate(panda3, duration=0.5, seed=0)
    ds.meta["qdd_noise_std"] = [0.1, 0.2, 0.3]

    class M:
        pass

    m = M()
    protocols.keep_fit_sample(m, ds)
    np.testing.assert_array_equal(m.fit_sample_["qdd_noise_std"], [0.1, 0.2, 0.3])
    del ds.meta["qdd_noise_std"]
    protocols.keep_fit_sample(m, ds)
    assert set(m.fit_sample_) == {"q", "qd", "qdd", "tau"}


def test_a_fallback_that_loses_to_zero_is_not_used():
    """Where the fitted fallback is worse than q̈ = 0 held out (i.i.d. rows: nothing to learn), q̈ = 0 serves."""
    q, qd, qdd, tau = _data(T=600)
    with pytest.warns(RuntimeWarning):
        fm = i2f.forward_model(Linear(), dof=2, data=(q, qd, qdd, tau))
    assert fm.identifiability.fallback_learned[1] == False  # noqa: E712
    assert np.all(fm.accel(q, qd, tau).qdd[:, 1] == 0.0)


def test_the_heldout_check_catches_a_gp_that_only_interpolates(gip3, sets):
    """The small GIP fit (3 s, 15 Adam steps) checked on its own rows looks determined on every joint; held out (each
    block of time from the model conditioned on the others) joint 1 is not, and on a new trajectory the plain solve
    is indeed far worse than q̈ = 0 there."""
    inside = i2f.validated_identifiability(gip3, heldout=False)
    held = i2f.validated_identifiability(gip3)
    assert inside.all_determined and "held out" not in inside.source
    assert not held.all_determined and held.source == "fit sample, held out, validated"
    _, test = sets
    plain = i2f.forward_model(gip3, trust="all").accel(test.q, test.qd, test.tau).qdd
    for j in held.undetermined:
        assert np.mean((plain[:, j] - test.qdd[:, j]) ** 2) > np.var(test.qdd[:, j])
    with pytest.raises(ValueError, match="folds"):
        i2f.validated_identifiability(gip3, folds=1)
