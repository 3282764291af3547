"""GP models against Pinocchio on a 2-DoF PANDA (fixed seeds, small sizes: well under a minute)."""
from __future__ import annotations

import dataclasses
import types
import warnings

import numpy as np
import pytest
import torch

from conftest import TINY_KNOBS
from i2f_tutorial import data, inverse2forward, models, robots
from i2f_tutorial.gp import cholesky_with_jitter
from i2f_tutorial.kernels import kernel_matmul
from i2f_tutorial.models import ForwardDynamicsGP, InverseDynamicsGP

FAST = dict(progress=False, lbfgs_iterations=0)


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.fixture(scope="module")
def train(robot):
    return data.simulate(robot, duration=5.0, noise_std=0.0, seed=0)


@pytest.fixture(scope="module")
def held_out(robot):
    return data.simulate(robot, duration=4.0, noise_std=0.0, seed=1)


@pytest.fixture(scope="module")
def gip(robot, train):  # the default recipe (Adam, then L-BFGS) on all 500 samples
    return InverseDynamicsGP(robot, "gip", n_subset=500, iterations=100, progress=False).fit(train)


@pytest.fixture(scope="module")
def se(robot, train):
    return InverseDynamicsGP(robot, "se", n_subset=500, iterations=100, progress=False).fit(train)


@pytest.fixture(scope="module")
def small_noisy(robot):
    return data.simulate(robot, duration=1.5, noise_std=0.01, seed=2)


def test_gip_recovers_inverse_dynamics_and_beats_se(gip, se, held_out):
    e_gip = rmse(gip.predict(held_out.q, held_out.qd, held_out.qdd), held_out.tau_true)
    e_se = rmse(se(held_out.q, held_out.qd, held_out.qdd), held_out.tau_true)
    assert e_gip < 1e-3, e_gip
    assert 10 * e_gip < e_se, (e_gip, e_se)
    for model in (gip, se):
        assert len(model.loss_history) == 2 and all(len(h) > 100 for h in model.loss_history)
        assert all(np.isfinite(h).all() and h[-1] < h[0] for h in model.loss_history)
        assert model.jitter_ == [0.0, 0.0]
        assert set(model.timings_) == {"hyperparameters", "posterior"}


def _summand_scale(model, q, qd):
    """max over the n + 2 query sets of sum_m |k(x*, x_m) alpha_m|: the floating-point scale of eq. 4."""
    x = torch.as_tensor(np.concatenate(inverse2forward.query_sets(q, qd), axis=1))
    with torch.no_grad():
        return max(gp.y_scale * float((gp.kernel.forward(x, gp.x_train).abs() @ gp.alpha.abs()).max()) + abs(gp.y_mean)
                   for gp in model.gps_)


@pytest.mark.parametrize("name", ["gip", "se"])
def test_components_structured_equals_generic(name, gip, se, held_out):
    model = {"gip": gip, "se": se}[name]
    q, qd = held_out.q[::7], held_out.qd[::7]
    fast = model.components(q, qd)
    generic = model.components(q, qd, method="generic")
    tol = 1e-10 * _summand_scale(model, q, qd)
    for a, b in zip(fast, generic):
        assert a.shape == b.shape
        assert np.abs(a - b).max() <= tol, (np.abs(a - b).max(), tol)


def _dual_predict(model):
    """The posterior mean as the plain N-sum ``K(x*, X) alpha`` (eq. 4), bypassing every fast path."""
    def f(q, qd, qdd):
        x = torch.as_tensor(np.concatenate([q, qd, qdd], axis=1))
        return np.stack([gp.y_mean + gp.y_scale * kernel_matmul(gp.kernel, x, gp.x_train, gp.alpha)[:, 0].numpy()
                         for gp in model.gps_], axis=1)
    return f


@pytest.mark.parametrize("dof, seconds", [(2, 5.0), (3, 1.0)])
def test_gip_weight_space_equals_the_n_sum(dof, seconds, robot, gip, held_out, panda3):
    """GIP's mean is evaluated as a linear model in its D features when D <= N; else as the N-sum."""
    if dof == 2:
        model, sim = gip, held_out
    else:  # D = 125 > N = 100: the N-sum (tiled) path
        bot = panda3
        model = InverseDynamicsGP(bot, "gip", n_subset=100, iterations=10, **FAST).fit(
            data.simulate(bot, duration=seconds, noise_std=0.01, seed=3))
        sim = data.simulate(bot, duration=1.0, noise_std=0.0, seed=4)
    assert all(gp.kernel.uses_weight_space(len(gp.x_train)) == (dof == 2) for gp in model.gps_)
    q, qd = sim.q[::5], sim.qd[::5]
    tol = 1e-10 * max(1.0, _summand_scale(model, q, qd))
    ref = _dual_predict(model)
    assert np.abs(model.predict(sim.q, sim.qd, sim.qdd) - ref(sim.q, sim.qd, sim.qdd)).max() <= tol
    for a, b in zip(model.components(q, qd), inverse2forward.components(ref, q, qd)):
        assert np.abs(a - b).max() <= tol, (np.abs(a - b).max(), tol)
    try:  # the override forces the other path; it must give the same numbers
        for gp in model.gps_:
            gp.kernel.weight_space = dof != 2
        assert all(gp.kernel.uses_weight_space(len(gp.x_train)) == (dof != 2) for gp in model.gps_)
        for a, b in zip(model.components(q, qd), inverse2forward.components(ref, q, qd)):
            assert np.abs(a - b).max() <= tol, (np.abs(a - b).max(), tol)
    finally:
        for gp in model.gps_:
            gp.kernel.weight_space = None


@pytest.mark.parametrize("name", ["gip", "se"])
def test_components_with_rigid_body_prior(name, robot, small_noisy, held_out):
    model = InverseDynamicsGP(robot, name, prior_mean="rigid_body", n_subset=100, iterations=10, **FAST).fit(small_noisy)
    q, qd = held_out.q[::9], held_out.qd[::9]
    fast, generic = model.components(q, qd), model.components(q, qd, method="generic")
    tol = 1e-10 * max(1.0, _summand_scale(model, q, qd))
    for a, b in zip(fast, generic):
        assert np.abs(a - b).max() <= tol
    # the nominal robot is the true one: only a small residual is left on top of Pinocchio's terms
    assert np.abs(fast[1] - robot.inertia(q)).max() < 0.05 * np.abs(robot.inertia(q)).max()


def test_gip_components_match_pinocchio(gip, robot, held_out):
    q, qd = held_out.q[::5], held_out.qd[::5]
    g, B, n_hat = gip.components(q, qd)
    B_true = robot.inertia(q)
    assert np.abs(B - B_true).max() < 1e-2 * np.abs(B_true).max()
    assert np.abs(g - robot.gravity(q)).max() < 1e-2 * np.abs(robot.gravity(q)).max()
    assert np.abs(n_hat - robot.nonlinear(q, qd)).max() < 1e-2 * np.abs(robot.nonlinear(q, qd)).max()
    g1, B1, n1 = gip.components(q[0], qd[0])  # one sample in, one sample out
    assert g1.shape == (2,) and B1.shape == (2, 2) and n1.shape == (2,)
    np.testing.assert_allclose(B1, B[0], rtol=1e-9, atol=1e-12)


def test_same_seed_gives_identical_model(robot, small_noisy, held_out):
    kw = dict(n_subset=60, iterations=15, **FAST)
    a = InverseDynamicsGP(robot, "se", seed=3, **kw).fit(small_noisy)
    b = InverseDynamicsGP(robot, "se", seed=3, **kw).fit(small_noisy)
    c = InverseDynamicsGP(robot, "se", seed=4, **kw).fit(small_noisy)
    args = (held_out.q, held_out.qd, held_out.qdd)
    np.testing.assert_array_equal(a.predict(*args), b.predict(*args))
    assert a.loss_history == b.loss_history
    assert not np.array_equal(a.subset_, c.subset_)
    assert not np.array_equal(a.predict(*args), c.predict(*args))


def test_save_load_roundtrip_is_exact(gip, robot, small_noisy, held_out, tmp_path, panda3):
    args = (held_out.q, held_out.qd, held_out.qdd)
    gip.save(tmp_path / "gip.pt")
    loaded = InverseDynamicsGP.load(tmp_path / "gip.pt", robot)
    np.testing.assert_array_equal(loaded.predict(*args), gip.predict(*args))
    for a, b in zip(loaded.components(held_out.q, held_out.qd), gip.components(held_out.q, held_out.qd)):
        np.testing.assert_array_equal(a, b)
    assert loaded.loss_history == gip.loss_history and loaded.config == gip.config
    sp = InverseDynamicsGP(robot, "sp", prior_mean="rigid_body", n_subset=60, iterations=5, **FAST).fit(small_noisy)
    sp.save(tmp_path / "sp.pt")
    np.testing.assert_array_equal(InverseDynamicsGP.load(tmp_path / "sp.pt", robot).predict(*args), sp.predict(*args))
    with pytest.raises(ValueError, match="DoF"):
        InverseDynamicsGP.load(tmp_path / "gip.pt", panda3)
    with pytest.raises(ValueError, match="nominal"):
        InverseDynamicsGP.load(tmp_path / "sp.pt", robot, nominal_robot=robot.with_friction(0.1))
    heavier = robots.load("panda", dof=2)
    heavier.model.inertias[1].mass *= 1.1
    with pytest.raises(ValueError, match="nominal"):
        InverseDynamicsGP.load(tmp_path / "sp.pt", robot, nominal_robot=heavier)
    with pytest.raises(ValueError, match="not a ForwardDynamicsGP"):
        ForwardDynamicsGP.load(tmp_path / "gip.pt", robot)


def test_posterior_variance(se, gip, held_out, train):
    mean, var = se.predict(held_out.q, held_out.qd, held_out.qdd, return_var=True)
    assert var.shape == mean.shape and np.all(var >= 0)
    _, var_noisy = se.predict(held_out.q, held_out.qd, held_out.qdd, return_var=True, include_noise=True)
    assert np.all(var_noisy > 0)
    np.testing.assert_allclose(var_noisy - var, np.tile(se.noise_std_**2, (len(var), 1)), rtol=1e-6, atol=1e-15)
    _, var_train = se.predict(train.q[:50], train.qd[:50], train.qdd[:50], return_var=True)
    _, var_far = se.predict(train.q[:50] + 2.0, train.qd[:50], train.qdd[:50], return_var=True)
    assert np.all(var_far > 100 * var_train.max())
    _, var_gip = gip.predict(held_out.q, held_out.qd, held_out.qdd, return_var=True, include_noise=True)
    assert np.all(var_gip > 0) and np.all(np.isfinite(var_gip))


def test_variance_without_kept_cholesky_matches(robot, small_noisy, held_out):
    kw = dict(n_subset=60, iterations=10, **FAST)
    a = InverseDynamicsGP(robot, "se", keep_cholesky=True, **kw).fit(small_noisy)
    b = InverseDynamicsGP(robot, "se", keep_cholesky=False, **kw).fit(small_noisy)
    assert a.gps_[0].chol is not None and b.gps_[0].chol is None
    args = (held_out.q[:40], held_out.qd[:40], held_out.qdd[:40])
    np.testing.assert_allclose(a.predict(*args, return_var=True)[1], b.predict(*args, return_var=True)[1], rtol=1e-8, atol=1e-14)


def test_semiparametric_kernel_model(robot, train, held_out):
    sp = InverseDynamicsGP(robot, "sp", n_subset=300, iterations=100, **FAST).fit(train.first_seconds(3.0))
    e = rmse(sp(held_out.q, held_out.qd, held_out.qdd), held_out.tau_true)
    assert e < 1e-3, e


def test_rigid_body_prior_learns_friction_residual(robot, held_out):
    true = robot.with_friction(viscous=0.3)
    ds = data.simulate(true, duration=3.0, noise_std=0.0, seed=5)
    model = InverseDynamicsGP(true, "se", prior_mean="rigid_body", nominal_robot=robot, n_subset=300,
                              iterations=100, **FAST).fit(ds)
    target = true.inverse_dynamics(held_out.q, held_out.qd, held_out.qdd)
    e_prior = rmse(robot.inverse_dynamics(held_out.q, held_out.qd, held_out.qdd), target)
    e_model = rmse(model(held_out.q, held_out.qd, held_out.qdd), target)
    assert e_model < 0.1 * e_prior, (e_model, e_prior)


def test_forward_dynamics_gp(robot, train, held_out):
    fd = ForwardDynamicsGP(robot, n_subset=300, iterations=60, **FAST).fit(train)
    pred = fd.predict(held_out.q, held_out.qd, held_out.tau)
    assert pred.shape == held_out.qdd.shape
    assert rmse(pred, held_out.qdd) < 0.3 * float(np.std(held_out.qdd)), rmse(pred, held_out.qdd)
    resid = ForwardDynamicsGP(robot, prior_mean="aba", n_subset=50, iterations=5, **FAST).fit(train.first_seconds(1.0))
    np.testing.assert_allclose(resid(held_out.q, held_out.qd, held_out.tau), held_out.qdd, atol=1e-6)
    _, var = fd.predict(held_out.q[:10], held_out.qd[:10], held_out.tau[:10], return_var=True)
    assert np.all(var >= 0)


def test_bad_input_raises_value_errors(robot, gip, train, held_out):
    with pytest.raises(ValueError, match="unknown kernel .matern.; known kernels"):
        InverseDynamicsGP(robot, "matern")
    with pytest.raises(ValueError, match="prior_mean"):
        InverseDynamicsGP(robot, "se", prior_mean="aba")
    with pytest.raises(ValueError, match="cannot model forward dynamics"):
        ForwardDynamicsGP(robot, "gip")
    with pytest.raises(ValueError, match="n_subset"):
        InverseDynamicsGP(robot, "se", n_subset=0)
    with pytest.raises(ValueError, match="lr"):
        InverseDynamicsGP(robot, "se", lr=-1.0)
    with pytest.raises(ValueError, match="min_samples"):
        InverseDynamicsGP(robot, "se", **FAST).fit(train.subset(np.arange(5)))
    fields = {k: getattr(train, k).copy() for k in ("q", "qd", "qdd", "tau")}
    fields["tau"][3, 1] = np.nan
    with pytest.raises(ValueError, match="dataset.tau"):
        InverseDynamicsGP(robot, "se", **FAST).fit(types.SimpleNamespace(**fields))
    fields["tau"] = train.tau[:-1]
    with pytest.raises(ValueError, match="same number of samples"):
        InverseDynamicsGP(robot, "se", **FAST).fit(types.SimpleNamespace(**fields))
    with pytest.raises(TypeError, match="dataset must have"):
        InverseDynamicsGP(robot, "se", **FAST).fit(np.zeros((20, 6)))
    q3 = np.zeros((4, 3))
    with pytest.raises(ValueError, match="2 DoF"):
        gip.predict(q3, q3, q3)
    with pytest.raises(ValueError, match="2 DoF"):
        gip.components(q3, q3)
    with pytest.raises(ValueError, match="same number of samples"):
        gip.predict(held_out.q, held_out.qd[:-1], held_out.qdd)
    with pytest.raises(ValueError, match="method"):
        gip.components(held_out.q, held_out.qd, method="fast")
    with pytest.raises(RuntimeError, match="not fitted"):
        InverseDynamicsGP(robot, "gip").predict(held_out.q, held_out.qd, held_out.qdd)


def test_cholesky_jitter_is_reported_and_failure_raises():
    ones = torch.ones(5, 5, dtype=torch.float64)  # rank one: the plain factorization fails
    ones[4, 4] -= 1e-3
    with pytest.warns(RuntimeWarning, match="jitter"):
        L, jitter = cholesky_with_jitter(ones.clone(), desc="test")
    assert jitter > 0 and torch.isfinite(L).all()
    with pytest.raises(RuntimeError, match="not positive definite"):
        cholesky_with_jitter(-torch.eye(3, dtype=torch.float64), desc="test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        L, jitter = cholesky_with_jitter(torch.eye(3, dtype=torch.float64) * 2.0, desc="test")
    assert jitter == 0.0


def test_models_work_on_a_robot_from_urdf():
    """Any robot object works, including one built by robots.from_urdf (here the UR10's URDF, 2 joints)."""
    from pathlib import Path

    import example_robot_data as erd

    w = erd.load("ur10")
    bot = robots.from_urdf(w.urdf, package_dirs=[str(Path(w.urdf).resolve().parents[4])],
                           active_joints=["shoulder_pan_joint", "shoulder_lift_joint"])
    assert bot.dof == 2
    sim = data.simulate(bot, duration=2.0, noise_std=0.0, seed=5)
    check = data.simulate(bot, duration=1.0, noise_std=0.0, seed=6)
    inv = InverseDynamicsGP(bot, "gip", n_subset=200, iterations=30, **FAST).fit(sim)
    tau_hat = inv(check.q, check.qd, check.qdd)
    assert rmse(tau_hat, check.tau_true) < 0.05 * float(np.std(check.tau_true))
    qdd_hat = inverse2forward.forward_dynamics(inv, check.q, check.qd, check.tau_true)
    assert qdd_hat.shape == check.qdd.shape and np.all(np.isfinite(qdd_hat))
    fwd = ForwardDynamicsGP(bot, "se", n_subset=200, iterations=30, **FAST).fit(sim)
    assert fwd.predict(check.q, check.qd, check.tau).shape == check.qdd.shape


def test_any_gpytorch_kernel_fits_predicts_saves_loads_and_goes_through_i2f(robot, train, held_out, tmp_path):
    """A GPyTorch kernel instance needs no library edit: generic paths end to end."""
    import gpytorch

    matern = gpytorch.kernels.ScaleKernel(gpytorch.kernels.MaternKernel(nu=2.5, ard_num_dims=3 * robot.dof))
    model = InverseDynamicsGP(robot, matern, n_subset=200, iterations=60, lbfgs_iterations=20, progress=False).fit(train)
    assert model.kernel_name == "ScaleKernel" and all(gp.kernel is not matern for gp in model.gps_)
    tau = model.predict(held_out.q, held_out.qd, held_out.qdd)
    assert rmse(tau, held_out.tau_true) < 0.1 * float(np.std(held_out.tau_true))
    with pytest.raises(ValueError, match="structured"):
        model.components(held_out.q[:5], held_out.qd[:5], method="structured")
    qdd = inverse2forward.forward_dynamics(model, held_out.q, held_out.qd, held_out.tau)
    assert np.median(np.abs(qdd - held_out.qdd)) < 0.15 * float(np.median(np.abs(held_out.qdd)))
    model.save(tmp_path / "matern.pt")
    loaded = InverseDynamicsGP.load(tmp_path / "matern.pt", robot)
    np.testing.assert_array_equal(loaded.predict(held_out.q, held_out.qd, held_out.qdd), tau)
    fd = ForwardDynamicsGP(robot, matern, n_subset=100, iterations=5, **FAST).fit(train)
    assert fd.predict(held_out.q, held_out.qd, held_out.tau).shape == held_out.q.shape


def test_kernel_instance_of_the_wrong_size_is_a_clear_error(robot):
    import gpytorch

    with pytest.raises(ValueError, match="cannot take inputs of 6 columns"):
        InverseDynamicsGP(robot, gpytorch.kernels.RBFKernel(ard_num_dims=9))
    with pytest.raises(TypeError, match="registered name"):
        InverseDynamicsGP(robot, 3.0)
    with pytest.raises(ValueError, match=r"unknown training knob\(s\) \['iters'\]"):
        InverseDynamicsGP(robot, "se", iters=5)


def test_training_config_is_typed_validated_and_shared(robot):
    from i2f_tutorial.models import TrainingConfig

    cfg = TrainingConfig(n_subset=200, lr=0.05)
    model = InverseDynamicsGP(robot, "gip", config=cfg, seed=3, progress=False)
    assert model.config == cfg.replace(seed=3) and model.config.seed == 3 and cfg.seed == 0
    assert InverseDynamicsGP.default_config() == TrainingConfig() == ForwardDynamicsGP.default_config()
    # the posterior method's knobs enter the dict (and so the cache keys) only away from their defaults
    assert set(cfg.as_dict()) == set(TrainingConfig.knob_names()) - {"method", "n_inducing", "svgp_batch_size", "svgp_epochs",
                                                                      "svgp_lr", "learn_inducing", "svgp_optimal_q", "dtype", "min_lengthscale",
                                                                      "qdd_noise_floor", "kernel_guard"}
    sparse = cfg.replace(method="inducing", n_inducing=300).as_dict()
    assert sparse["method"] == "inducing" and sparse["n_inducing"] == 300 and TrainingConfig(**sparse) == cfg.replace(
        method="inducing", n_inducing=300)
    for bad in (dict(n_subset=0), dict(lr=float("nan")), dict(noise_floor=-1.0), dict(keep_cholesky="yes"),
                dict(iterations=True), dict(method="sparse"), dict(n_inducing=0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TrainingConfig(**bad)


def test_fit_joint_reproduces_fit(robot, small_noisy, held_out):
    """The public per-joint step (used by the benchmark) gives the same GP as fit()."""
    model = InverseDynamicsGP(robot, "se", n_subset=60, iterations=5, **FAST).fit(small_noisy)
    xs, y = model.training_inputs(small_noisy)
    gp, hist, (t_hyp, t_post) = model.fit_joint(1, xs[1], y[:, 1], subset=model.subset_)
    assert hist == model.loss_history[1] and t_hyp >= 0 and t_post >= 0
    x = torch.as_tensor(np.concatenate([held_out.q, held_out.qd, held_out.qdd], axis=1))
    torch.testing.assert_close(gp.mean(x), model.gps_[1].mean(x), rtol=0, atol=0)


def test_torques_from_components_equal_predict_for_gip_only(robot, gip, se, small_noisy, held_out):
    """GIP's posterior mean is B(q) qdd + n(q, qd) exactly (motion features [qdd, 1, qd (x) qd]), with
    and without the rigid-body prior mean; SE's is not affine in qdd, and says so."""
    q, qd, qdd = held_out.q[:200], held_out.qd[:200], held_out.qdd[:200]
    with_prior = InverseDynamicsGP(robot, "gip", prior_mean="rigid_body", nominal_robot=robot.with_friction(viscous=0.1),
                                   n_subset=100, iterations=5, **FAST).fit(small_noisy)
    for model in (gip, with_prior):
        assert model.affine_in_acceleration
        tau = model.torques_from_components(model.components(q, qd), qdd)
        ref = model.predict(q, qd, qdd)
        np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    assert not se.affine_in_acceleration
    with pytest.raises(ValueError, match="affine in qdd"):
        se.torques_from_components(se.components(q, qd), qdd)
    with pytest.raises(ValueError, match="expected components"):
        gip.torques_from_components(gip.components(q, qd), qdd[:10])


# -- the parametric baseline (eq. 2 by least squares) ------------------------------------------------
def test_rigid_body_ls_recovers_torques_and_friction_exactly(panda3):
    nominal = panda3
    true = nominal.with_friction(viscous=[0.5, 0.2, 0.1], coulomb=[0.3, 0.2, 0.1]).with_payload(1.5, (0.0, 0.0, 0.05))
    train = data.simulate(true, 4.0, seed=1, noise_std=0.0)
    test = data.simulate(true, 2.0, seed=2, noise_std=0.0)
    with pytest.raises(ValueError, match="recorded on another robot"):  # as the GP models, since issue 24
        models.RigidBodyLS(nominal).fit(train)
    train.robot_id = test.robot_id = ""  # the data's origin vouched for: only the nominal robot's kinematics are used
    ls = models.RigidBodyLS(nominal).fit(train)
    np.testing.assert_allclose(ls.viscous_, true.viscous, atol=1e-8)
    np.testing.assert_allclose(ls.coulomb_, true.coulomb, atol=1e-8)
    np.testing.assert_allclose(ls.predict(test.q, test.qd, test.qdd), test.tau_true, atol=1e-8)
    assert ls.rank_ < 10 * 3 + 6  # only the base parameters are identifiable
    qdd = inverse2forward.forward_dynamics(ls, test.q, test.qd, test.tau_true)  # Algorithm 1 on it
    np.testing.assert_allclose(qdd, test.qdd, atol=1e-7)
    # without friction columns the same data leave a residual of the friction's size
    rigid = models.RigidBodyLS(nominal, friction=False).fit(train)
    assert np.sqrt(np.mean((rigid.predict(test.q, test.qd, test.qdd) - test.tau_true) ** 2)) > 0.05


def test_rigid_body_ls_bad_input(robot, panda3):
    r = robot
    ls = models.RigidBodyLS(r)
    with pytest.raises(RuntimeError, match="not fitted"):
        ls.predict(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError):
        ls.fit(data.simulate(panda3, 0.5, seed=0))
    with pytest.raises(TypeError, match="Robot"):
        models.RigidBodyLS("panda")


TINY_FIT = dict(n_subset=40, iterations=3, lbfgs_iterations=0, progress=False)  # the bad-input cases' fits


# -- bad input: another robot's data, foreign files, overflow ---------------------------------------
def test_model_refuses_data_from_another_robot_with_the_same_dof(panda2, panda2_data):
    other = panda2.with_friction(viscous=0.2)
    with pytest.raises(ValueError, match="recorded on another robot"):
        InverseDynamicsGP(other, "se", **TINY_FIT).fit(panda2_data)
    ur10_2 = _ur10_two_joints()
    with pytest.raises(ValueError, match="recorded on another robot"):
        ForwardDynamicsGP(ur10_2, "se", **TINY_FIT).fit(panda2_data)


def test_saved_model_refuses_another_robot_and_bad_files(panda2, panda2_data, tmp_path):
    model = InverseDynamicsGP(panda2, "gip", **TINY_FIT).fit(panda2_data)
    model.save(tmp_path / "m.pt")
    with pytest.raises(ValueError, match="holds a model of robot 'panda-2dof'"):
        InverseDynamicsGP.load(tmp_path / "m.pt", panda2.with_friction(coulomb=0.1))
    blob = (tmp_path / "m.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(blob[: len(blob) // 3])
    (tmp_path / "text.pt").write_text("not a model")
    for name in ("cut.pt", "text.pt"):
        with pytest.raises(ValueError, match=rf"{name} is not a valid i2f_tutorial model file"):
            InverseDynamicsGP.load(tmp_path / name, panda2)
    torch.save({"class": "Something"}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a InverseDynamicsGP"):
        InverseDynamicsGP.load(tmp_path / "foreign.pt", panda2)


def test_predictions_that_overflow_raise(panda2, panda2_data):
    model = InverseDynamicsGP(panda2, "gip", **TINY_FIT).fit(panda2_data)
    with pytest.raises(ValueError, match="predict .joint 1. produced .* NaN or inf"):
        model.predict([0.0, 0.0], [1e200, 0.0], [0.0, 0.0])


def _ur10_two_joints():
    from pathlib import Path

    import example_robot_data as erd

    w = erd.load("ur10")
    return robots.from_urdf(w.urdf, package_dirs=[str(Path(w.urdf).resolve().parents[4])],
                            active_joints=["shoulder_pan_joint", "shoulder_lift_joint"])


# -- standardized targets -------------------------------------------------------------------------
@pytest.mark.parametrize("kernel", ["gip", "se"])
def test_an_offset_or_a_unit_change_of_the_torques_leaves_the_error_unchanged(panda2, kernel):
    """Each joint's GP sees (tau - mean) / std: shifting by 1e6 N m or scaling by 1e3 changes nothing."""
    train = data.simulate(panda2, duration=2.0, seed=3)
    test = data.simulate(panda2, duration=1.0, noise_std=0.0, seed=4)
    kw = dict(n_subset=150, iterations=20, lbfgs_iterations=5, progress=False)

    def error(offset=0.0, scale=1.0, **extra):
        shifted = data.Dataset(train.q, train.qd, train.qdd, scale * train.tau + offset, scale * train.tau_true + offset,
                               robot_name=train.robot_name, rate=train.rate, robot_id=train.robot_id)
        model = InverseDynamicsGP(panda2, kernel, noise_floor=2e-4 * scale, **kw, **extra).fit(shifted)
        return (model.predict(test.q, test.qd, test.qdd) - offset) / scale - test.tau_true

    base = error()
    rms = float(np.sqrt(np.mean(base**2)))
    for offset, scale in ((1e6, 1.0), (0.0, 1e3), (-3e4, 1e-2)):
        err = error(offset, scale)
        assert abs(float(np.sqrt(np.mean(err**2))) - rms) <= 1e-3 * rms, (offset, scale)
    raw = error(1e6, 1.0, standardize=False)  # what a zero-mean GP on raw targets does
    assert float(np.sqrt(np.mean(raw**2))) > 100 * rms


# -- the robot identity in every fit --------------------------------------------------------------------
def _fitters(robot):
    cfg = models.TrainingConfig(**TINY_KNOBS)
    return {
        "InverseDynamicsGP": lambda: models.InverseDynamicsGP(robot, "se", config=cfg, progress=False),
        "ForwardDynamicsGP": lambda: models.ForwardDynamicsGP(robot, "se", config=cfg, progress=False),
        "RigidBodyLS": lambda: models.RigidBodyLS(robot),
        "RigidBodyPrior": lambda: models.RigidBodyPrior(robot, robot=robot),
    }


FITTERS = ["InverseDynamicsGP", "ForwardDynamicsGP", "RigidBodyLS", "RigidBodyPrior"]


@pytest.mark.parametrize("name", FITTERS)
def test_data_of_another_dof_is_refused_as_such(panda2, panda3, name):
    other = data.simulate(panda3, 0.5, seed=0)
    with pytest.raises(ValueError, match="3 DoF.*2 DoF") as err:
        _fitters(panda2)[name]().fit(other)
    assert "same DoF" not in str(err.value)


@pytest.mark.parametrize("name", FITTERS)
def test_data_of_another_robot_of_the_same_dof_is_refused(panda2, name):
    other = data.simulate(panda2.with_payload(1.0), 0.5, seed=0)
    with pytest.raises(ValueError, match="recorded on another robot"):
        _fitters(panda2)[name]().fit(other)
    vouched = dataclasses.replace(other, robot_id="")
    _fitters(panda2)[name]().fit(vouched)  # the origin vouched for: accepted


def test_rigid_body_prior_without_robot_checks_the_dof_only(panda2, panda3):
    nominal = panda2.with_parameters(panda2.perturbed_parameters(3))
    models.RigidBodyPrior(nominal).fit(data.simulate(panda2, 0.5))  # the nominal model differs by design
    with pytest.raises(ValueError, match="3 DoF"):
        models.RigidBodyPrior(nominal).fit(data.simulate(panda3, 0.5))


@pytest.mark.parametrize("name", FITTERS)
@pytest.mark.parametrize("bad", [{"q": np.zeros((3, 2))}, "data", None, np.zeros((3, 2))])
def test_a_fit_given_no_dataset_is_a_type_error(panda2, name, bad):
    with pytest.raises(TypeError, match="[Dd]ataset"):
        _fitters(panda2)[name]().fit(bad)


# -- the least-squares baseline's checks and warnings -------------------------------------------------
@pytest.mark.parametrize("friction", ["no", "yes", 0, 1, None, np.array([1])])
def test_rigid_body_ls_friction_must_be_a_bool(panda2, friction):
    with pytest.raises(TypeError, match="friction"):
        models.RigidBodyLS(panda2, friction=friction)


@pytest.mark.parametrize("n_samples", [1, 3, 5])
def test_a_rank_deficient_least_squares_stack_warns_with_its_rank(panda2, n_samples):
    ds = data.simulate(panda2, 1.0, seed=1).subset(slice(0, n_samples))
    with pytest.warns(RuntimeWarning, match=r"rank \d+ of the robot's \d+ identifiable"):
        ls = models.RigidBodyLS(panda2).fit(ds)
    assert ls.rank_ < ls.base_rank_


@pytest.mark.parametrize("robot_name", ["panda2", "panda3"])
def test_an_exciting_least_squares_stack_does_not_warn(request, robot_name):
    robot = request.getfixturevalue(robot_name)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        ls = models.RigidBodyLS(robot).fit(data.simulate(robot, 4.0, seed=1))
    assert ls.rank_ == ls.base_rank_ and ls.condition_ <= models.LS_CONDITION_WARN


def test_an_ill_conditioned_least_squares_stack_warns_with_its_condition(panda2):
    ds = data.simulate(panda2, 4.0, seed=1)
    qd, qdd = ds.qd * 1e-7, ds.qdd * 1e-7  # a barely moving robot: gravity swamps the inertia's columns
    ill = dataclasses.replace(ds, qd=qd, qdd=qdd, tau=panda2.inverse_dynamics(ds.q, qd, qdd))
    with pytest.warns(RuntimeWarning, match="condition number"):
        models.RigidBodyLS(panda2).fit(ill)


# -- a noise floor that swamps the targets ----------------------------------------------------------------
@pytest.mark.parametrize("cls", ["InverseDynamicsGP", "ForwardDynamicsGP"])
def test_a_noise_floor_swamping_tiny_targets_warns(panda2, cls):
    ds = data.simulate(panda2, 1.0, seed=1, noise_std=0.0)
    tiny = dataclasses.replace(ds, tau=ds.tau * 1e-6, tau_true=ds.tau_true * 1e-6,
                               qdd=ds.qdd * (1e-6 if cls == "ForwardDynamicsGP" else 1.0))
    model = _fitters(panda2)[cls]()
    with pytest.warns(RuntimeWarning, match="noise_floor"):
        model.fit(tiny)
    with warnings.catch_warnings():  # the same data in N·m: no warning
        warnings.simplefilter("error", RuntimeWarning)
        _fitters(panda2)[cls]().fit(ds)
