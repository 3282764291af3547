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

    np.testing.assert_allclose(rollout.as_accel(inv, trust="all")(clean.q[:5], clean.qd[:5], clean.tau[:5]),
                               inverse2forward.forward_dynamics(inv, clean.q[:5], clean.qd[:5], clean.tau[:5]))
    # the default: the forward_model call's (checked, with its fallback)
    np.testing.assert_array_equal(rollout.as_accel(inv)(clean.q[:5], clean.qd[:5], clean.tau[:5]),
                                  inverse2forward.forward_model(inv).predict(clean.q[:5], clean.qd[:5], clean.tau[:5]))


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


# -- the integrator core, the stop rule and the model protocols ------------------------------------
class _ToyPosterior:
    """The exact robot as an inverse model with a small constant posterior; B̂ loses column 1 where lo < q_0 < hi."""

    dynamics = "inverse"

    def __init__(self, robot, lo=np.inf, hi=np.inf):
        self.robot, self.lo, self.hi = robot, lo, hi
        self.noise_std_ = np.full(robot.dof, 0.01)

    def components(self, q, qd):
        B = np.array(self.robot.inertia(q))
        B[(q[:, 0] > self.lo) & (q[:, 0] < self.hi), :, 1] = 0.0
        return self.robot.gravity(q), B, self.robot.nonlinear(q, qd)

    def query_covariance(self, q, qd):
        T, n = q.shape
        return np.broadcast_to(1e-6 * np.eye(n + 2), (T, n, n + 2, n + 2)).copy()


def test_propagate_uncertainty_stops_each_start_on_its_own(panda3, clean):
    # a B̂ exactly singular at start 0's state of step 10: that start stops there, the others go on
    # unchanged (before issue 22 one singular B̂ stopped every start)
    starts, K, k = np.array([0, 30, 60]), 20, 10
    tau = clean.tau[starts[:, None] + np.arange(K)]
    plain = rollout.propagate_uncertainty(_ToyPosterior(panda3), clean.q[starts], clean.qd[starts], tau, clean.rate)
    assert np.all(np.isfinite(plain.q))
    x = plain.q[0, k, 0]
    assert np.all(np.abs(plain.q[1:, :, 0] - x) > 1e-3)  # the others never come near it
    ur = rollout.propagate_uncertainty(_ToyPosterior(panda3, x - 1e-9, x + 1e-9), clean.q[starts], clean.qd[starts], tau,
                                       clean.rate)
    assert np.all(np.isfinite(ur.q[0, : k + 1])) and np.all(np.isnan(ur.q[0, k + 1 :]))
    assert np.all(np.isnan(ur.cov[0, k + 1 :]))
    for f in ("q", "qd", "cov", "cov_model", "cov_noise"):
        np.testing.assert_array_equal(getattr(ur, f)[1:], getattr(plain, f)[1:])
        np.testing.assert_array_equal(getattr(ur, f)[0, : k + 1], getattr(plain, f)[0, : k + 1])


def test_integrate_never_feeds_a_non_finite_stage_to_the_model(panda3, clean):
    # a model that fails at the mid-step stage: integrate stops with a reason and never asks it at NaN states
    seen = []

    def midstep_nan(q, qd, tau):
        seen.append(np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))
        return np.full_like(q, np.nan) if len(seen) == 2 else panda3.forward_dynamics(q, qd, tau)

    ro = rollout.integrate(midstep_nan, clean.q[0], clean.qd[0], clean.tau[:5], clean.rate, method="rk4")
    assert all(seen) and len(seen) == 2
    assert ro.diverged_at == 1 and ro.reason == "t = 0.010 s: non-finite state"
    np.testing.assert_array_equal(ro.qdd[0], panda3.forward_dynamics(clean.q[:1], clean.qd[:1], clean.tau[:1])[0])


def test_single_and_batched_rollouts_share_one_step(panda3, clean):
    # integrate (one-row batches) and batch_step are the same scheme, bit for bit
    x, v, t = clean.q[:3], clean.qd[:3], clean.tau[:3]
    for method in rollout.INTEGRATORS:
        x1, v1 = rollout.batch_step(rollout.batch_accel_fn(panda3), method, x, v, t, t, t, 0.01)
        for s in range(3):
            one = rollout.integrate(panda3, x[s], v[s], np.stack([t[s], t[s]]), 100.0, method=method)
            np.testing.assert_array_equal(one.q[1], x1[s])
            np.testing.assert_array_equal(one.qd[1], v1[s])
    assert rollout.METHODS is rollout.INTEGRATORS


def test_forward_differences_of_a_linear_map_are_exact():
    from i2f_tutorial.rollout._integrator import fd_jacobian, fd_points

    A = np.array([[1.0, -2.0, 0.5], [0.25, 4.0, -1.0]])
    z = np.array([[0.5, -3.0, 2.0], [0.0, 1.0, -8.0]])
    Z, steps = fd_points(z, 2.0 ** -10)
    assert Z.shape == (2, 4, 3) and np.array_equal(Z[:, 0], z)
    Y0, J = fd_jacobian(Z @ A.T, steps)
    np.testing.assert_array_equal(Y0, z @ A.T)
    np.testing.assert_allclose(J, np.broadcast_to(A, (2, 2, 3)), rtol=1e-9)


def test_models_are_told_apart_by_protocol(panda3):
    from i2f_tutorial import protocols as P

    toy = _ToyPosterior(panda3)
    assert isinstance(toy, P.StructuredInverseModel) and isinstance(toy, P.PosteriorModel)
    assert not isinstance(toy, P.FunctionalPosteriorModel) and not isinstance(toy, P.AffinePosteriorModel)
    assert P.model_kind(toy) == "inverse" and P.is_inverse(toy) and P.model_dof(toy) == 3
    assert P.model_kind(panda3) is None and P.model_dof(panda3) == 3
    assert P.model_kind(panda3.inverse_dynamics) is None and P.model_dof(panda3.inverse_dynamics) is None
    assert P.check_posterior(toy) is toy
    with pytest.raises(TypeError, match="posterior"):
        P.check_posterior(panda3)

    class Forward:
        dynamics = "forward"

        def predict(self, q, qd, tau, return_var=False):
            return panda3.forward_dynamics(q, qd, tau)

    assert isinstance(Forward(), P.ForwardDynamicsModel) and isinstance(Forward(), P.ForwardModel) and not isinstance(Forward(), P.ForwardPosteriorModel)
    with pytest.raises(TypeError, match="posterior"):
        rollout.propagate_uncertainty(Forward(), np.zeros(3), np.zeros(3), np.zeros((3, 3)), 100.0)
    np.testing.assert_array_equal(rollout.as_accel(Forward())(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))),
                                  panda3.forward_dynamics(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))))


# -- why a rollout stopped ------------------------------------------------------------------------------
def test_rollout_reports_a_degenerate_model_instead_of_integrating_garbage():
    def f(q, qd, qdd):  # an inverse model whose B is singular: tau depends on qdd_1 only
        return np.stack([qdd[:, 0], np.zeros(len(q))], axis=1)

    ro = rollout.integrate(rollout.as_accel(f, kind="inverse"), [0.0, 0.0], [0.0, 0.0], np.ones((10, 2)), 100.0)
    assert ro.diverged_at == 1 and "singular" in ro.reason and np.isnan(ro.q[1:]).all()


def test_rollout_reports_why_it_stopped(panda2):
    ro = rollout.integrate(lambda q, qd, tau: 1e6 * np.ones_like(q), [0.0, 0.0], [0.0, 0.0], np.zeros((20, 2)), 100.0)
    assert ro.diverged_at is not None and "above max_speed" in ro.reason
    ok = rollout.integrate(panda2, panda2.q_home, [0.0, 0.0], panda2.gravity(np.tile(panda2.q_home, (5, 1))), 100.0)
    assert ok.diverged_at is None and ok.reason is None
