"""The compiled Inverse2Forward path (inverse2forward.compile_forward) and MPC with analytic derivatives.

Oracles: the models' own components and forward_dynamics (the batched path), central finite
differences of the compiled accelerations, MPCTracker's forward-difference linearization, and
Pinocchio's ABA (values) for the exact model's derivatives.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from i2f_tutorial import control, inverse2forward, rollout
from i2f_tutorial.inverse2forward._compiled import ExactForward, solve_rows
from i2f_tutorial.models import InverseDynamicsGP

from conftest import SMALL as KNOBS


def _central_jacobian(f, q, qd, tau, h=1e-6):
    n = q.shape[1]
    z = np.concatenate([q, qd, tau], axis=1)
    J = np.empty((len(q), n, 3 * n))
    for k in range(3 * n):
        step = h * np.maximum(1.0, np.abs(z[:, k]))[:, None]
        zp, zm = z.copy(), z.copy()
        zp[:, k:k + 1] += step
        zm[:, k:k + 1] -= step
        J[:, :, k] = (f(zp[:, :n], zp[:, n:2 * n], zp[:, 2 * n:]) - f(zm[:, :n], zm[:, n:2 * n], zm[:, 2 * n:])) / (2 * step)
    return J


@pytest.mark.parametrize("name", ["gip3", "se3"])
def test_compiled_components_match_the_model(name, request, sets):
    model = request.getfixturevalue(name)
    fast = inverse2forward.compile_forward(model)
    test = sets[1]
    for mine, ref in zip(fast.components(test.q, test.qd), model.components(test.q, test.qd)):
        assert np.max(np.abs(mine - ref)) <= 1e-11 * max(1.0, np.max(np.abs(ref)))


@pytest.mark.parametrize("name", ["gip3", "se3"])
def test_small_batches_agree_with_the_batched_path(name, request, sets):
    fast = inverse2forward.compile_forward(request.getfixturevalue(name))
    t = sets[1]
    comps = fast.components(t.q, t.qd)
    qdd = fast.predict(t.q, t.qd, t.tau)
    for i in (0, 7, len(t.q) - 1):
        one = fast.components(t.q[i], t.qd[i])
        for a, b in zip(one, comps):
            assert np.max(np.abs(a - b[i])) <= 1e-12 * max(1.0, np.max(np.abs(b[i])))
        cond = np.linalg.cond(comps[1][i])
        a1 = fast.predict(t.q[i], t.qd[i], t.tau[i])
        assert a1.shape == (3,)
        assert np.max(np.abs(a1 - qdd[i])) <= 1e-12 * cond * max(1.0, np.max(np.abs(qdd[i])))
    pair = fast.predict(t.q[3:5], t.qd[3:5], t.tau[3:5])
    assert np.max(np.abs(pair - qdd[3:5])) <= 1e-12 * np.max(np.linalg.cond(comps[1][3:5])) * np.max(np.abs(qdd))


@pytest.mark.parametrize("kernel", ["gip", "se"])
def test_small_batch_jacobians_agree_with_the_batched_path(kernel, request, sets):
    fast = inverse2forward.compile_forward(request.getfixturevalue(f"{kernel}3"))
    t = sets[1]
    q, qd, tau = t.q[:40], t.qd[:40], t.tau[:40]
    a, J = fast.jacobian(q, qd, tau)
    cond = np.linalg.cond(fast.components(q, qd)[1])
    for rows in ([0], [17], [3, 4, 5], list(range(30, 40))):
        a1, J1 = fast.jacobian(q[rows], qd[rows], tau[rows])
        tol = 1e-12 * np.max(cond[rows])
        assert np.max(np.abs(a1 - a[rows])) <= tol * max(1.0, np.max(np.abs(a[rows])))
        assert np.max(np.abs(J1 - J[rows])) <= tol * max(1.0, np.max(np.abs(J[rows])))
    comps = fast._mean.derivatives(q, qd)
    one = fast._mean.derivatives(q[5:6], qd[5:6])
    for x, y in zip(one, comps):
        assert np.max(np.abs(x[0] - y[5])) <= 1e-12 * max(1.0, np.max(np.abs(y[5])))


def test_compiled_accelerations_match_forward_dynamics(gip3, sets):
    t = sets[1]
    fast = inverse2forward.compile_forward(gip3)
    ref = inverse2forward.forward_dynamics(gip3, t.q, t.qd, t.tau, warn=False)
    assert np.max(np.abs(fast.predict(t.q, t.qd, t.tau) - ref)) <= 1e-9 * np.max(np.abs(ref))
    assert np.array_equal(fast(t.q, t.qd, t.tau), fast.predict(t.q, t.qd, t.tau))


@pytest.mark.parametrize("name", ["gip3", "se3"])
def test_jacobian_matches_central_differences(name, request, sets):
    fast = inverse2forward.compile_forward(request.getfixturevalue(name))
    t = sets[1]
    q, qd, tau = t.q[::20], t.qd[::20], t.tau[::20]
    a, J = fast.jacobian(q, qd, tau)
    assert np.array_equal(a, fast.predict(q, qd, tau)) or np.allclose(a, fast.predict(q, qd, tau), rtol=1e-9, atol=0)
    Jfd = _central_jacobian(fast.predict, q, qd, tau)
    assert np.max(np.abs(J - Jfd)) <= 1e-5 * np.max(np.abs(J))
    assert np.allclose(J[:, :, 6:], np.linalg.inv(fast.components(q, qd)[1]), rtol=1e-10, atol=1e-12)


def test_compiled_model_rolls_out_like_the_model(gip3, sets):
    t = sets[1]
    fast = inverse2forward.compile_forward(gip3)
    mine = rollout.integrate(fast, t.q[0], t.qd[0], t.tau[:8], t.rate)  # open loop: a short horizon
    ref = rollout.integrate(inverse2forward.forward_model(gip3, trust="all"), t.q[0], t.qd[0], t.tau[:8], t.rate)
    assert np.isfinite(ref.q).all() and np.max(np.abs(mine.q - ref.q)) <= 1e-9 * max(1.0, np.max(np.abs(ref.q)))


def test_weight_space_posterior_compiles(panda3, sets):
    model = InverseDynamicsGP(panda3, "gip", method="weight_space", **KNOBS).fit(sets[0])
    fast = inverse2forward.compile_forward(model)
    t = sets[1]
    ref = inverse2forward.forward_dynamics(model, t.q, t.qd, t.tau, warn=False)
    assert np.max(np.abs(fast.predict(t.q, t.qd, t.tau) - ref)) <= 1e-8 * np.max(np.abs(ref))


def test_exact_forward_derivatives_match_aba(panda3, sets):
    robot = panda3.with_friction(viscous=0.3, coulomb=0.0)
    exact = ExactForward(robot)
    t = sets[1]
    q, qd, tau = t.q[::25], t.qd[::25], t.tau[::25]
    a, J = exact.jacobian(q, qd, tau)
    assert np.allclose(a, robot.forward_dynamics(q, qd, tau), rtol=1e-12, atol=1e-12)
    Jfd = _central_jacobian(robot.forward_dynamics, q, qd, tau)
    assert np.max(np.abs(J - Jfd)) <= 1e-5 * np.max(np.abs(J))


def test_singular_rows_are_nan():
    B = np.stack([np.eye(2), np.array([[1.0, 2.0], [2.0, 4.0]]), np.diag([1.0, 1e-14])])
    x, Binv = solve_rows(B, np.ones((3, 2)), 1e-12)
    assert np.allclose(x[0], 1.0) and np.isnan(x[1:]).all() and np.isnan(Binv[1:]).all()
    x0, _ = solve_rows(B[[0, 2]], np.ones((2, 2)), 0.0)  # rcond=0: only exact singularity
    assert np.allclose(x0[1], [1.0, 1e14])


def test_mpc_analytic_linearization_matches_forward_differences(gip3, panda3, sets):
    ref = control.Reference.from_dataset(sets[1], 0.1, start=0.2)
    plain = inverse2forward.forward_model(gip3, trust="all")  # the plain solve (this small fit fails the check)
    fd = control.MPCTracker(plain, ref.rate, horizon=3, derivatives="fd")
    an = control.MPCTracker(plain, ref.rate, horizon=3, derivatives="auto")
    assert (fd.derivatives_used, an.derivatives_used) == ("fd", "analytic")
    x = np.r_[sets[1].q[30], sets[1].qd[30]]
    u = sets[1].tau[30]
    y_fd, Fx_fd, Fu_fd = fd._linearize(x, u)
    y_an, Fx_an, Fu_an = an._linearize(x, u)
    assert np.allclose(y_an, y_fd, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(Fx_an - Fx_fd)) <= 1e-4 * np.max(np.abs(Fx_an))
    assert np.max(np.abs(Fu_an - Fu_fd)) <= 1e-4 * np.max(np.abs(Fu_an))


def test_mpc_tracks_alike_with_either_derivatives(panda3, sets):
    ref = control.Reference.from_dataset(sets[1], 0.2, start=0.3)
    rms = {}
    for d in ("fd", "auto"):
        mpc = control.MPCTracker(panda3, ref.rate, horizon=5, warmup=5, u_max=panda3.model.effortLimit, derivatives=d)
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            rms[d] = control.closed_loop(panda3, mpc, ref).rms_tracking_error()
        assert not mpc.stats.fallbacks
    assert np.isfinite(rms["fd"]) and abs(rms["auto"] - rms["fd"]) <= 0.05 * rms["fd"]


def test_bad_input(gip3, panda3, sets):
    with pytest.raises(ValueError, match="horizon"):
        control.MPCTracker(panda3, 100.0, horizon=0)
    with pytest.raises(ValueError, match="horizon"):
        control.MPCTracker(panda3, 100.0, horizon=control.MAX_HORIZON + 1)
    with pytest.raises(ValueError, match="derivatives"):
        control.MPCTracker(panda3, 100.0, derivatives="exact")
    plain = lambda q, qd, tau: np.zeros_like(q)  # noqa: E731
    plain.dof = 3
    with pytest.raises(ValueError, match="analytic"):
        control.MPCTracker(plain, 100.0, derivatives="analytic")
    assert control.MPCTracker(plain, 100.0, derivatives="auto").derivatives_used == "fd"
    for bad in (0.0, 1.0, -1e-9, float("nan")):
        with pytest.raises(ValueError, match="tolerance"):
            inverse2forward.compile_forward(gip3, tolerance=bad)
    with pytest.raises(ValueError, match="rcond"):
        inverse2forward.compile_forward(gip3, rcond=1.0)
    with pytest.raises(ValueError, match="probes"):
        inverse2forward.compile_forward(gip3, probes=0)
    with pytest.raises(ValueError, match="prior mean"):
        inverse2forward.compile_forward(InverseDynamicsGP(panda3, "gip", prior_mean="rigid_body", **KNOBS).fit(sets[0]))
    with pytest.raises(ValueError, match="not a fitted"):
        inverse2forward.compile_forward(panda3)
    fast = inverse2forward.compile_forward(gip3)
    with pytest.raises(ValueError, match="shape"):
        fast.predict(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="return_var"):
        fast.predict(np.zeros(3), np.zeros(3), np.zeros(3), return_var=True)
