"""Fixed-step rollouts (i2f_tutorial.rollout) against the data set's trajectory and their own convergence."""
import numpy as np
import pytest

from i2f_tutorial import data, rollout


@pytest.fixture(scope="module")
def clean(panda3):
    return data.simulate(panda3, duration=1.0, noise_std=0.0, seed=3)


def test_true_robot_reproduces_simulated_trajectory(panda3, clean):
    T = 26  # 0.25 s at 100 Hz
    for method, tol in (("rk4", 3e-3), ("euler", 3e-2)):
        ro = rollout.integrate(panda3, clean.q[0], clean.qd[0], clean.tau_true[:T], clean.rate, method=method, hold="linear")
        assert ro.diverged_at is None and len(ro) == T
        np.testing.assert_allclose(ro.t, np.arange(T) / 100.0)
        assert np.max(np.abs(ro.q - clean.q[:T])) < tol, method
        # the first acceleration is the ABA of a consistent sample: the data set's own q̈
        np.testing.assert_allclose(ro.qdd[0], clean.qdd[0], atol=1e-7)
    rk4 = rollout.integrate(panda3, clean.q[0], clean.qd[0], clean.tau_true[:T], clean.rate, method="rk4", hold="linear")
    eul = rollout.integrate(panda3, clean.q[0], clean.qd[0], clean.tau_true[:T], clean.rate, method="euler", hold="linear")
    assert np.max(np.abs(rk4.q - clean.q[:T])) < np.max(np.abs(eul.q - clean.q[:T]))


def _upsampled(tau, k):
    """The linear interpolation of tau on a k times finer grid (what hold='linear' assumes)."""
    T = tau.shape[0]
    t = np.arange((T - 1) * k + 1) / k
    return np.stack([np.interp(t, np.arange(T), tau[:, j]) for j in range(tau.shape[1])], axis=1)


@pytest.mark.parametrize("method, order", [("rk4", 4), ("euler", 1)])
def test_convergence_order(panda3, clean, method, order):
    tau = clean.tau_true[:11]  # 0.1 s
    ends = []
    for k in (1, 2, 8):
        ro = rollout.integrate(panda3, clean.q[0], clean.qd[0], _upsampled(tau, k), clean.rate * k, method=method, hold="linear")
        ends.append(np.concatenate([ro.q[-1], ro.qd[-1]]))
    e1, e2 = np.linalg.norm(ends[0] - ends[2]), np.linalg.norm(ends[1] - ends[2])
    ratio = e1 / e2
    assert ratio > 0.6 * 2**order, (method, ratio)


def test_zoh_holds_the_torque(panda3, clean):
    calls = []

    def accel(q, qd, tau):
        calls.append(tau.copy())
        return panda3.forward_dynamics(q, qd, tau)

    tau = clean.tau_true[:3]
    rollout.integrate(accel, clean.q[0], clean.qd[0], tau, 100.0, method="rk4", hold="zoh")
    assert all(np.array_equal(c[0], tau[0]) for c in calls[:4])
    calls.clear()
    rollout.integrate(accel, clean.q[0], clean.qd[0], tau, 100.0, method="rk4", hold="linear")
    np.testing.assert_allclose(calls[1][0], 0.5 * (tau[0] + tau[1]))
    np.testing.assert_allclose(calls[3][0], tau[1])


def test_inverse_model_goes_through_inverse2forward(panda3, clean):
    # the exact RNEA as an "inverse model": Algorithm 1 must give the ABA's rollout
    f = rollout.as_accel(panda3.inverse_dynamics, kind="inverse")
    a = rollout.integrate(f, clean.q[0], clean.qd[0], clean.tau[:20], clean.rate)
    b = rollout.integrate(panda3, clean.q[0], clean.qd[0], clean.tau[:20], clean.rate)
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)
    out = rollout.simulate_models({"true": panda3, "i2f": f}, clean.q[0], clean.qd[0], clean.tau[:20], clean.rate)
    assert list(out) == ["true", "i2f"]
    np.testing.assert_allclose(rollout.divergence(out["true"].q, out["i2f"].q), 0.0, atol=1e-9)


def test_learned_models_dispatch(panda3, clean):
    from i2f_tutorial import models

    fd = models.ForwardDynamicsGP(panda3, n_subset=40, iterations=1, lbfgs_iterations=0, progress=False).fit(clean.subset(slice(0, 60)))
    acc = rollout.as_accel(fd)
    np.testing.assert_allclose(acc(clean.q[:5], clean.qd[:5], clean.tau[:5]), fd.predict(clean.q[:5], clean.qd[:5], clean.tau[:5]))
    inv = models.InverseDynamicsGP(panda3, "gip", n_subset=40, iterations=1, lbfgs_iterations=0, progress=False).fit(clean.subset(slice(0, 60)))
    from i2f_tutorial import inverse2forward

    np.testing.assert_allclose(rollout.as_accel(inv)(clean.q[:5], clean.qd[:5], clean.tau[:5]),
                               inverse2forward.forward_dynamics(inv, clean.q[:5], clean.qd[:5], clean.tau[:5]))


def test_divergence_stops_and_is_marked(panda3, clean):
    def exploding(q, qd, tau):
        return np.full_like(q, 1e6)

    ro = rollout.integrate(exploding, clean.q[0], clean.qd[0], clean.tau[:10], 100.0, method="euler", max_speed=100.0)
    assert ro.diverged_at == 1
    assert np.all(np.isnan(ro.q[1:])) and np.all(np.isfinite(ro.q[0]))
    held = rollout.hold_last_finite(ro.q)
    assert np.all(np.isfinite(held)) and np.array_equal(held[5], ro.q[0])

    def nan_after(q, qd, tau):
        return np.full_like(q, np.nan) if q[0, 0] != clean.q[0, 0] else np.zeros_like(q)

    ro = rollout.integrate(nan_after, clean.q[0], clean.qd[0] + 1.0, clean.tau[:10], 100.0, method="euler")
    assert ro.diverged_at == 2 and np.all(np.isfinite(ro.q[1]))


def test_bad_inputs(panda3, clean):
    q0, qd0, tau = clean.q[0], clean.qd[0], clean.tau[:5]
    with pytest.raises(ValueError, match="method"):
        rollout.integrate(panda3, q0, qd0, tau, 100.0, method="leapfrog")
    with pytest.raises(ValueError, match="hold"):
        rollout.integrate(panda3, q0, qd0, tau, 100.0, hold="cubic")
    for rate in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="rate"):
            rollout.integrate(panda3, q0, qd0, tau, rate)
    with pytest.raises(ValueError, match="q0"):
        rollout.integrate(panda3, clean.q[:2], qd0, tau, 100.0)
    with pytest.raises(ValueError, match="qd0"):
        rollout.integrate(panda3, q0, qd0[:2], tau, 100.0)
    with pytest.raises(ValueError, match="tau"):
        rollout.integrate(panda3, q0, qd0, tau[:, :2], 100.0)
    bad = tau.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="tau"):
        rollout.integrate(panda3, q0, qd0, bad, 100.0)
    with pytest.raises(ValueError, match="shape"):
        rollout.integrate(lambda q, qd, t: np.zeros((1, 7)), q0, qd0, tau, 100.0)
    with pytest.raises(TypeError):
        rollout.as_accel(42)
    with pytest.raises(ValueError, match="kind"):
        rollout.as_accel(panda3.inverse_dynamics, kind="sideways")
    with pytest.raises(ValueError, match="inverse"):
        rollout.as_accel(panda3, repair=True)
    with pytest.raises(ValueError, match="shape"):
        rollout.divergence(clean.q[:4], clean.q[:5])
    with pytest.raises(ValueError, match="non-empty"):
        rollout.simulate_models({}, q0, qd0, tau, 100.0)
