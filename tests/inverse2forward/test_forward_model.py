"""The forward-model object (inverse2forward.forward_model -> ForwardModel): compose once, then call.

Oracles: Pinocchio's ABA and its analytic derivatives (computeABADerivatives), the model's own generic path
(forward_dynamics with compiled=False: the n + 2 query sets or the model's components), central differences,
an exactly singular inverse model, and the forward GP's own predictive variance.
"""
from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from i2f_tutorial import control, inverse2forward as i2f, rollout
from i2f_tutorial.inverse2forward._compiled import solve_rows
from i2f_tutorial.kernels import SEKernel, SEMean
from i2f_tutorial.models import ForwardDynamicsGP, InverseDynamicsGP

from conftest import SMALL as KNOBS


@pytest.fixture(scope="module")
def sp3(panda3, sets):
    return InverseDynamicsGP(panda3, "sp", **KNOBS).fit(sets[0])


@pytest.fixture(scope="module")
def sefd3(panda3, sets):
    return ForwardDynamicsGP(panda3, **KNOBS).fit(sets[0])


class Degenerate:
    """An inverse model whose B̂ loses column 1 exactly (singular) where q[:, 0] > 0, else the true robot's."""

    dynamics = "inverse"

    def __init__(self, robot):
        self.robot, self.dof = robot, robot.dof

    def components(self, q, qd):
        g = self.robot.gravity(q)
        B = self.robot.inertia(q)
        B[q[:, 0] > 0, :, 1] = 0.0
        n = self.robot.inverse_dynamics(q, qd, np.zeros_like(q))
        return g, B, n


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# -- the kinds -------------------------------------------------------------------------------------------------
def test_a_robot_becomes_its_aba_with_pinocchio_derivatives(panda3, sets):
    fm = i2f.forward_model(panda3)
    assert isinstance(fm, i2f.RobotForward) and fm.analytic and fm.path == "robot"
    assert i2f.ExactForward is i2f.RobotForward  # the former name
    ds = sets[1]
    q, qd, tau = ds.q[:20], ds.qd[:20], ds.tau[:20]
    res = fm.accel(q, qd, tau)
    assert isinstance(res, i2f.ForwardResult) and res.report is None and not res.singular.any()
    np.testing.assert_allclose(res.qdd, panda3.forward_dynamics(q, qd, tau), rtol=0, atol=1e-10)
    a, J = fm.jacobian(q, qd, tau)
    m, d = panda3.model, panda3.data
    for t in (0, 7, 19):
        te = tau[t] - panda3.viscous * qd[t] - panda3.coulomb * np.sign(qd[t])
        pin.computeABADerivatives(m, d, q[t], qd[t], te)
        np.testing.assert_allclose(J[t, :, :3], d.ddq_dq, atol=1e-9)
    # the finite-difference wrapper of the base class agrees with the analytic Jacobian
    _, J_fd = i2f.ForwardModel._fd_jacobian(fm, q, qd, tau, 1e-7)
    assert np.max(np.abs(J_fd - J)) <= 1e-4 * max(1.0, np.max(np.abs(J)))


def test_an_exact_compiled_gip_is_the_default_and_matches_the_generic_path(gip3, sets):
    ds = sets[1]
    fm = i2f.forward_model(gip3, trust="all")
    assert isinstance(fm, i2f.CompiledForward) and fm.analytic and fm.path == "compiled"
    generic = i2f.forward_model(gip3, compiled=False, trust="all")
    assert isinstance(generic, i2f.GenericForward) and not generic.analytic and generic.path == "generic"
    fast, slow = fm.accel(ds.q, ds.qd, ds.tau), generic.accel(ds.q, ds.qd, ds.tau)
    assert _rel(fast.qdd, slow.qdd) < 1e-10
    np.testing.assert_array_equal(fast.singular, slow.singular)
    assert fast.report.n_samples == len(ds.q) and fast.report.not_pd == slow.report.not_pd
    # the generic object is the forward_dynamics of the paper, to the bit
    np.testing.assert_array_equal(slow.qdd, i2f.forward_dynamics(gip3, ds.q, ds.qd, ds.tau, compiled=False,
                                                                 warn=False))
    # and the plain call takes the exact fast path by default
    assert _rel(i2f.forward_dynamics(gip3, ds.q, ds.qd, ds.tau, warn=False), slow.qdd) < 1e-10
    # compiled once per fitted model: a second composition reuses it
    assert i2f.forward_model(gip3, trust="all").mean is fm.mean
    # analytic Jacobian against forward differences of the generic object
    q, qd, tau = ds.q[:6], ds.qd[:6], ds.tau[:6]
    _, Ja = fm.jacobian(q, qd, tau)
    _, Jf = generic.jacobian(q, qd, tau)
    assert np.max(np.abs(Ja - Jf)) <= 1e-3 * max(1.0, np.max(np.abs(Ja)))


def test_a_kernel_without_a_compiled_mean_keeps_the_generic_path(sp3, sets):
    fm = i2f.forward_model(sp3, trust="all")  # the plain solve: this small fit's joint 1 fails the data check
    assert isinstance(fm, i2f.GenericForward) and fm.path == "generic"
    ds = sets[1]
    np.testing.assert_array_equal(fm.accel(ds.q, ds.qd, ds.tau).qdd,
                                  i2f.forward_dynamics(sp3, ds.q, ds.qd, ds.tau, warn=False))
    assert i2f.compile_reason(sp3) and "compiled mean" in i2f.compile_reason(sp3)


def test_the_kernel_decides_its_compiled_mean(gip3, panda3, sets):
    class MySE(SEKernel):  # a subclass: SE's compiled mean declines it (its math may differ)
        pass

    assert MySE.compiled_mean([], ("revolute",) * 3) is None

    class Offers(SEKernel):  # a user's kernel that offers one
        @classmethod
        def compiled_mean(cls, gps, joint_types):
            return SEMean(gps, len(joint_types))

    se = InverseDynamicsGP(panda3, "se", **KNOBS).fit(sets[0])
    for gp in se.gps_:
        gp.kernel.__class__ = Offers
    assert i2f.compile_reason(se) is None
    assert isinstance(i2f.forward_model(se, compiled=True, trust="all"), i2f.CompiledForward)
    for gp in se.gps_:
        gp.kernel.__class__ = MySE
    i2f.forward_model(se)  # not cached across the class change: the posteriors are the same objects, so clear
    assert isinstance(i2f.forward_model(se, compiled=False), i2f.GenericForward)
    with pytest.raises(ValueError, match="compiled_mean declined"):
        i2f.compile_forward(se)


def test_a_forward_gp_is_a_learned_forward_model_with_its_variance(sefd3, sets):
    ds = sets[1]
    fm = i2f.forward_model(sefd3)
    assert isinstance(fm, i2f.LearnedForward) and fm.path == "learned" and not fm.analytic
    np.testing.assert_array_equal(fm.accel(ds.q, ds.qd, ds.tau).qdd, sefd3.predict(ds.q, ds.qd, ds.tau))
    mean, cov = fm.covariance(ds.q[:5], ds.qd[:5], ds.tau[:5])
    _, var = sefd3.predict(ds.q[:5], ds.qd[:5], ds.tau[:5], return_var=True)
    np.testing.assert_allclose(np.diagonal(cov, axis1=1, axis2=2), var + sefd3.noise_std_ ** 2)


def test_the_covariance_of_an_inverse_model_is_forward_dynamics_return_cov(gip3, sets):
    ds = sets[1]
    fm = i2f.forward_model(gip3, compiled=False, trust="all")
    qdd, cov = fm.covariance(ds.q[:8], ds.qd[:8], ds.tau[:8])
    qdd2, cov2 = i2f.forward_dynamics(gip3, ds.q[:8], ds.qd[:8], ds.tau[:8], return_cov=True, warn=False)
    np.testing.assert_array_equal(qdd, qdd2)
    np.testing.assert_array_equal(cov, cov2)
    with pytest.raises(TypeError, match="no posterior"):
        i2f.forward_model(gip3, trust="all").covariance(ds.q[:2], ds.qd[:2], ds.tau[:2])  # the compiled mean has none


# -- one singular rule -----------------------------------------------------------------------------------------
def test_one_rule_decides_which_states_are_singular(panda3, sets):
    ds = sets[1]
    model = Degenerate(panda3)
    fm = i2f.forward_model(model)
    q, qd, tau = ds.q, ds.qd, ds.tau
    res = fm.accel(q, qd, tau)
    B = model.components(q, qd)[1]
    rule, _ = i2f.singular_rows(B)
    assert rule.any() and not rule.all()
    np.testing.assert_array_equal(res.singular, rule)
    assert np.all(np.isinf(res.condition[rule])) and np.all(np.isfinite(res.condition[~rule]))
    # predict (what the rollouts and the MPC integrate) is NaN exactly there
    pred = fm.predict(q, qd, tau)
    np.testing.assert_array_equal(~np.isfinite(pred).all(axis=1), rule)
    np.testing.assert_array_equal(rollout.batch_accel_fn(model)(q, qd, tau), pred)
    # forward_dynamics counts the same states, and the compiled solve refuses the same
    with pytest.warns(RuntimeWarning, match="singular"):
        _, report = i2f.forward_dynamics(model, q, qd, tau, return_report=True)
    assert report.singular == int(rule.sum())
    x, _ = solve_rows(B, tau - model.components(q, qd)[2], i2f.DEFAULT_RCOND)
    np.testing.assert_array_equal(~np.isfinite(x).all(axis=1), rule)


def test_the_rollout_and_the_mpc_take_a_composed_model(gip3, panda3, sets):
    ds = sets[1]
    a = rollout.integrate(i2f.forward_model(gip3), ds.q[0], ds.qd[0], ds.tau[:30], ds.rate)
    b = rollout.integrate(gip3, ds.q[0], ds.qd[0], ds.tau[:30], ds.rate)
    np.testing.assert_array_equal(a.q, b.q)  # the model is composed the same way (the default call) at the entry
    fm = i2f.forward_model(gip3, trust="all")  # the plain solve, compiled: analytic derivatives for the MPC
    ref = control.Reference.from_dataset(ds, 0.2, start=0.2)
    mpc = control.MPCTracker(fm, ref.rate, warmup=5, u_max=panda3.model.effortLimit)
    assert mpc.derivatives_used == "analytic" and mpc.horizon == 20
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        loop = control.closed_loop(panda3, mpc, ref)
    assert np.isfinite(loop.rms_tracking_error())


# -- bad input ------------------------------------------------------------------------------------------------
def test_bad_input_is_refused_with_what_was_expected(gip3, panda3, sets):
    ds = sets[1]
    fm = i2f.forward_model(gip3, trust="all")
    with pytest.raises(ValueError, match=r"\(T, 3\)"):
        fm.accel(ds.q[:, :2], ds.qd[:, :2], ds.tau[:, :2])
    generic = i2f.forward_model(gip3, compiled=False, trust="all")
    with pytest.raises(ValueError, match="3 columns"):
        generic.accel(ds.q[:, :2], ds.qd[:, :2], ds.tau[:, :2])
    bad = ds.q[:4].copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN|finite"):
        generic.accel(bad, ds.qd[:4], ds.tau[:4])
    with pytest.raises(ValueError, match="inverse-dynamics models"):
        i2f.forward_model(panda3, repair="bounded")
    with pytest.raises(ValueError, match="composed ForwardModel already"):
        i2f.forward_model(fm, rcond=1e-9)
    assert i2f.forward_model(fm) is fm
    with pytest.raises(TypeError, match="compiled must be"):
        i2f.forward_model(gip3, compiled="yes")
    with pytest.raises(ValueError, match="dof=n"):
        i2f.forward_model(lambda q, qd, qdd: qdd)
    with pytest.raises(ValueError, match="disagrees"):
        i2f.forward_model(gip3, dof=2)
    with pytest.raises(ValueError, match="rcond"):
        i2f.forward_model(gip3, rcond=2.0)
    with pytest.raises(ValueError, match="repair"):
        i2f.forward_model(gip3, repair="magic")
    with pytest.raises(TypeError, match="forward_model needs"):
        i2f.forward_model(42)
    with pytest.raises(ValueError, match="covariance"):
        fm.predict(ds.q[:2], ds.qd[:2], ds.tau[:2], return_var=True)
    plain = i2f.forward_model(panda3.inverse_dynamics, dof=3)  # a plain callable is an inverse model
    np.testing.assert_allclose(plain.predict(ds.q[:5], ds.qd[:5], ds.tau[:5]),
                               panda3.forward_dynamics(ds.q[:5], ds.qd[:5], ds.tau[:5]), atol=1e-9)


def test_the_auto_compile_keeps_to_its_budget(panda3, sets, monkeypatch):
    """``compiled="auto"`` asks the kernel what compiling costs (``compiled_mean_cost``) and does not try past
    ``COMPILE_BUDGET``; ``compiled=True`` compiles regardless."""
    model = InverseDynamicsGP(panda3, "gip", **KNOBS).fit(sets[0])
    gps = model.gps_
    cost = type(gps[0].kernel).compiled_mean_cost(gps, tuple(panda3.joint_types))
    n, D = 3, 5 ** 3
    assert cost == 3 * len(gps[0].posterior.x_train) * D * n * (n + 1 + n * (n + 1) // 2)
    monkeypatch.setattr(i2f, "COMPILE_BUDGET", cost / 2)
    assert isinstance(i2f.forward_model(model, trust="all"), i2f.GenericForward)
    assert isinstance(i2f.forward_model(model, compiled=True, trust="all"), i2f.CompiledForward)
    monkeypatch.setattr(i2f, "COMPILE_BUDGET", cost * 2)
    other = InverseDynamicsGP(panda3, "gip", **KNOBS).fit(sets[0])  # a fresh model: nothing cached
    assert isinstance(i2f.forward_model(other, trust="all"), i2f.CompiledForward)


def test_the_mpc_finds_the_derivatives_behind_a_generic_composition(gip3, panda3, sets, monkeypatch):
    """A model composed without its compiled mean (over budget, or compiled=False) still gives the MPC the
    model's analytic derivatives; a repaired composition keeps forward differences (its solve is not the compiled one)."""
    fm = i2f.forward_model(gip3, compiled=False, trust="all")
    assert isinstance(fm, i2f.GenericForward)
    assert control.MPCTracker(fm, 100.0).derivatives_used == "analytic"
    repaired = i2f.forward_model(gip3, repair="bounded", trust="all")
    assert control.MPCTracker(repaired, 100.0).derivatives_used == "fd"
