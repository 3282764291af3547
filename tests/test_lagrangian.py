"""LIP (i2f_tutorial.lagrangian) against independent oracles: finite differences of the Euler-Lagrange
operator, Pinocchio's RNEA, CRBA, ABA and energies, and the generic Inverse2Forward path."""
from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
import torch

from i2f_tutorial import data, inverse2forward, robots
from i2f_tutorial.lagrangian import LagrangianFeatures, LIPModel


def _rand(shape, seed):
    return torch.as_tensor(np.random.default_rng(seed).standard_normal(shape))


@pytest.mark.parametrize("types", [("revolute", "revolute"), ("revolute", "prismatic", "revolute")])
def test_regressor_is_the_euler_lagrange_operator_by_finite_differences(types):
    f = LagrangianFeatures(types)
    n = len(types)
    q, qd, qdd = (_rand((6, n), s) for s in (1, 2, 3))
    w = _rand((f.n_features,), 4)

    def lagrangian(q_, qd_):
        return f.kinetic_energy(w, q_, qd_) - f.potential_energy(w, q_)

    def partial(q_, qd_, wrt):  # autograd of the scalar energies (torch.autograd, not torch.func)
        q_, qd_ = q_.clone().requires_grad_(True), qd_.clone().requires_grad_(True)
        return torch.autograd.grad(lagrangian(q_, qd_).sum(), [q_, qd_][wrt])[0]

    h = 1e-5  # d/dt of the momentum along (qd, qdd) by central differences
    ddt = (partial(q + h * qd, qd + h * qdd, 1) - partial(q - h * qd, qd - h * qdd, 1)) / (2 * h)
    tau_fd = ddt - partial(q, qd, 0)
    Phi = f.regressor(q, qd, qdd)
    assert Phi.shape == (6, n, f.n_features)
    np.testing.assert_allclose((Phi @ w).numpy(), tau_fd.numpy(), rtol=1e-6, atol=1e-6 * float(tau_fd.abs().max()))
    np.testing.assert_allclose(f.torques(w, q, qd, qdd).numpy(), (Phi @ w).numpy(), rtol=1e-12, atol=1e-10)
    # B = the Hessian of T in qd (autograd), g = the gradient of V (finite differences)
    H = torch.func.vmap(torch.func.hessian(lambda a, b: f.kinetic_energy(w, a[None], b[None])[0], argnums=1))(q, qd)
    B = f.inertia(w, q)
    np.testing.assert_allclose(B.numpy(), H.numpy(), atol=1e-10)
    assert torch.equal(B, B.transpose(1, 2))
    eye = torch.eye(n, dtype=torch.float64)
    g_fd = torch.stack([(f.potential_energy(w, q + h * e) - f.potential_energy(w, q - h * e)) / (2 * h) for e in eye], 1)
    np.testing.assert_allclose(f.gravity(w, q).numpy(), g_fd.numpy(), rtol=1e-6, atol=1e-7)


@pytest.fixture(scope="module", params=[2, 3])
def fitted(request):
    torch.set_num_threads(1)
    robot = robots.load("panda", dof=request.param)
    train = data.simulate(robot, duration=5.0 * request.param, noise_std=0.0, seed=0)
    test = data.simulate(robot, duration=2.0, noise_std=0.0, seed=1)
    return robot, LIPModel(robot, noise_floor=1e-5).fit(train), test


def test_noise_free_fit_recovers_the_rigid_body_model(fitted):
    robot, model, test = fitted
    scale = float(np.abs(test.tau_true).max())
    tau = model(test.q, test.qd, test.qdd)
    assert np.sqrt(np.mean((tau - test.tau_true) ** 2)) < 1e-5 * scale  # measured: 1e-11 (2 DoF), 3e-7 (3 DoF)
    g, B, nh = model.components(test.q, test.qd)
    np.testing.assert_array_equal(B, np.swapaxes(B, 1, 2))  # symmetric by construction
    B_true = robot.inertia(test.q)
    assert np.max(np.abs(B - B_true)) < 5e-5 * np.max(np.abs(B_true))  # measured: 1e-10, 2e-6
    assert np.max(np.abs(g - robot.gravity(test.q))) < 2e-5 * scale
    assert np.max(np.abs(nh - robot.nonlinear(test.q, test.qd))) < 2e-5 * scale
    # the energies, with no energy labels: T against Pinocchio's, V up to a constant
    T_pin = np.array([pin.computeKineticEnergy(robot.model, robot.data, a, b) for a, b in zip(test.q, test.qd)])
    V_pin = np.array([pin.computePotentialEnergy(robot.model, robot.data, a) for a in test.q])
    T, V = model.kinetic_energy(test.q, test.qd), model.potential_energy(test.q)
    assert np.max(np.abs(T - T_pin)) < 2e-5 * np.max(T_pin)  # measured: 5e-11, 5e-7
    assert np.max(np.abs((V - V.mean()) - (V_pin - V_pin.mean()))) < 2e-5 * np.ptp(V_pin)
    # the model's own regressor gives the same torques
    np.testing.assert_allclose(model.regressor(test.q[:5], test.qd[:5], test.qdd[:5]) @ model.w_, tau[:5], atol=1e-9)


def test_components_from_the_energy_equal_the_generic_path(fitted):
    _, model, test = fitted
    mine = model.components(test.q[:50], test.qd[:50])
    generic = inverse2forward.components(lambda q, qd, qdd: model(q, qd, qdd), test.q[:50], test.qd[:50])
    for a, b in zip(mine, generic):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(b))))
    assert all(np.array_equal(a, b) for a, b in zip(inverse2forward.components(model, test.q[:50], test.qd[:50]), mine))


def test_forward_dynamics_with_the_model_is_close_to_aba(fitted):
    robot, model, test = fitted
    qdd = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau, warn=False)
    aba = robot.forward_dynamics(test.q, test.qd, test.tau)
    assert np.median(np.abs(qdd - aba)) < 1e-4 * np.max(np.abs(aba))


def test_black_box_robot_and_prismatic_joints_fit():
    robot = robots.load("panda", dof=2)
    ds = replace(data.simulate(robot, duration=4.0, noise_std=0.01, seed=0), robot_id="")
    model = LIPModel(robots.black_box(2), lbfgs_iterations=20).fit(ds)
    tau = model(ds.q, ds.qd, ds.qdd)
    assert np.sqrt(np.mean((tau - ds.tau_true) ** 2)) < 0.05
    assert 1e-5 <= model.noise_std_.min() and model.noise_std_.max() < 0.1
    assert LagrangianFeatures(("prismatic", "revolute")).n_features == 15 * 4
    # the three solves of the posterior mean give the same torques: normal equations, dual form, streaming QR
    args = [torch.as_tensor(a) for a in (ds.q, ds.qd, ds.qdd, ds.tau)]
    s, noise = torch.as_tensor(model.prior_variance_), torch.as_tensor(model.noise_std_)

    def torques(w, rows=args):
        return model.features.torques(w, *rows[:3]).numpy()

    tol = 2e-3 * ds.noise_std  # measured: 3e-11 (normal equations), 4e-6 (dual, 40 samples); far below the noise
    np.testing.assert_allclose(torques(model._posterior_qr(*args, s.sqrt(), noise)), tau, atol=tol)
    short = [a[:40] for a in args]  # N n = 80 < P = 100: the dual form
    np.testing.assert_allclose(torques(model._posterior(*short, s, noise), short),
                               torques(model._posterior_qr(*short, s.sqrt(), noise), short), atol=tol)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="spherical"):
        LIPModel(SimpleNamespace(dof=2, joint_types=("revolute", "spherical")))
    with pytest.raises(ValueError, match="free-flyer"):
        LagrangianFeatures(("revolute", "freeflyer"))
    with pytest.raises(TypeError, match="joint_types"):
        LIPModel(object())
    with pytest.raises(ValueError, match=r"P = 2265625 .*max_features = 10000.*Way out"):
        LIPModel(robots.black_box(7))
    assert LIPModel(robots.black_box(7), max_features=3_000_000).features.n_features == 5 ** 7 * 29
    robot = robots.load("panda", dof=2)
    model = LIPModel(robot)
    with pytest.raises(ValueError, match="not fitted"):
        model(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="3 DoF"):
        model.fit(data.simulate(robots.load("panda", dof=3), duration=1.0, seed=0))
    model.fit(data.simulate(robot, duration=2.0, seed=0))
    with pytest.raises(ValueError, match=r"shape \(T, 2\)"):
        model(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"shape \(T, 2\)"):
        model.components(np.zeros((4, 3)), np.zeros((4, 3)))


def test_lip_is_a_registered_estimator_the_experiments_run(tmp_path):
    """``"lip"`` in the estimator registry: the DoF sweep fits and scores it like any inverse model (smoke size)."""
    from i2f_tutorial import estimators, experiments

    est = estimators.get_estimator("lip")
    assert est.is_inverse and not est.is_gp
    run = experiments.run_dof_sweep("smoke", dofs=[2], estimators=("lip",), out=tmp_path / "lip", progress=False,
                                    figures=False)
    rmse = run.results["rmse"]["lip"]
    values = np.asarray(list(rmse.values()), dtype=float).ravel()
    assert values.size and np.all(np.isfinite(values)) and np.all(values > 0)
    acc = run.results["acc_error"]["lip"]["2"]
    assert np.isfinite(acc["median"]) and acc["not_pd"] is not None and acc["not_pd"] >= 0
