"""Bad input meets a clear error, and nothing returns a silent result (one test per case)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from i2f_tutorial import data, inverse2forward, robots, rollout
from i2f_tutorial.models import ForwardDynamicsGP, InverseDynamicsGP

FAST = dict(n_subset=40, iterations=3, lbfgs_iterations=0, progress=False)


@pytest.fixture(scope="module")
def ds(panda2):
    return data.simulate(panda2, duration=1.0, seed=0)


# -- robots ---------------------------------------------------------------------------------------
def test_friction_of_the_wrong_length_names_the_argument():
    with pytest.raises(ValueError, match=r"viscous friction coefficients must be a scalar or have shape \(2,\)"):
        robots.load("panda", dof=2, viscous=[0.1, 0.2, 0.3])
    with pytest.raises(TypeError, match="coulomb friction coefficients must be a number"):
        robots.load("panda", dof=2, coulomb="high")


def test_overflowing_dynamics_raise_instead_of_returning_nan(panda2):
    with pytest.raises(ValueError, match="NaN or inf value.*overflow"):
        panda2.inverse_dynamics([0.0, 0.0], [1e200, 0.0], [0.0, 0.0])


def test_complex_inputs_are_refused(panda2):
    with pytest.raises(TypeError, match="q must be real, got complex"):
        panda2.inverse_dynamics(np.array([0.1 + 1e-3j, 0.0]), [0.0, 0.0], [0.0, 0.0])


def test_robot_identity_tells_parameters_apart(panda2):
    assert panda2.fingerprint == robots.load("panda", dof=2).fingerprint
    assert panda2.with_friction(viscous=0.1).fingerprint != panda2.fingerprint
    assert panda2.identity()["joint_names"] == panda2.joint_names


# -- data -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, err, match", [
    (dict(duration="5"), TypeError, "duration must be a real number"),
    (dict(noise_std=None), TypeError, "noise_std must be a real number >= 0"),
    (dict(seed=1.5), TypeError, "seed must be an integer"),
    (dict(seed=-1), ValueError, "seed must be an integer >= 0"),
    (dict(seed=None), TypeError, "seed must be an integer"),
])
def test_simulate_names_bad_arguments(panda2, kw, err, match):
    with pytest.raises(err, match=match):
        data.simulate(panda2, **{"duration": 1.0, **kw})


def test_simulate_without_a_robot():
    with pytest.raises(TypeError, match="robot must be an i2f_tutorial.robots.Robot"):
        data.simulate(None, 1.0)


def test_empty_selections_are_errors(ds):
    with pytest.raises(ValueError, match="selects no sample"):
        ds.first_seconds(0.001)
    with pytest.raises(ValueError, match="selects no sample"):
        ds.subset(np.arange(0))
    with pytest.raises(ValueError, match="selects no sample"):
        ds.subset(ds.q[:, 0] > 1e3)


def test_truncated_or_foreign_dataset_files_name_the_file(ds, tmp_path):
    path = ds.save(tmp_path / "d.npz")
    blob = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    for name in ("cut.npz", "other.npz"):
        with pytest.raises(ValueError, match=rf"{name} is not a valid i2f_tutorial data set"):
            data.Dataset.load(tmp_path / name)
    assert data.Dataset.load(path).robot_id == ds.robot_id != ""


# -- models ---------------------------------------------------------------------------------------
def test_model_refuses_data_from_another_robot_with_the_same_dof(panda2, ds):
    other = panda2.with_friction(viscous=0.2)
    with pytest.raises(ValueError, match="recorded on another robot"):
        InverseDynamicsGP(other, "se", **FAST).fit(ds)
    ur10_2 = _ur10_two_joints()
    with pytest.raises(ValueError, match="recorded on another robot"):
        ForwardDynamicsGP(ur10_2, "se", **FAST).fit(ds)


def test_saved_model_refuses_another_robot_and_bad_files(panda2, ds, tmp_path):
    model = InverseDynamicsGP(panda2, "gip", **FAST).fit(ds)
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


def test_predictions_that_overflow_raise(panda2, ds):
    model = InverseDynamicsGP(panda2, "gip", **FAST).fit(ds)
    with pytest.raises(ValueError, match="predict .joint 1. produced .* NaN or inf"):
        model.predict([0.0, 0.0], [1e200, 0.0], [0.0, 0.0])


# -- Inverse2Forward ------------------------------------------------------------------------------
@pytest.mark.parametrize("B, what", [(np.zeros((3, 2, 2)), "3 have a numerically singular"),
                                     (-np.tile(np.eye(2), (3, 1, 1)), "3 a B̂ that is not positive definite")])
def test_degenerate_inertia_warns_once_per_call(B, what):
    z, tau = np.zeros((3, 2)), np.full((3, 2), 50.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        inverse2forward.forward_dynamics(None, z, z, tau, precomputed=(z, B, z))
    msgs = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(msgs) == 1 and what in msgs[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        inverse2forward.forward_dynamics(None, z, z, tau, precomputed=(z, B, z), warn=False)  # silenced


@pytest.mark.parametrize("rcond", [-1.0, float("nan"), 1.0, "tiny"])
def test_bad_rcond(rcond):
    z = np.zeros((2, 2))
    with pytest.raises((ValueError, TypeError), match="rcond"):
        inverse2forward.forward_dynamics(None, z, z, z, precomputed=(z, np.tile(np.eye(2), (2, 1, 1)), z), rcond=rcond)


# -- rollout --------------------------------------------------------------------------------------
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


def test_near_singular_inertia_is_solved_with_the_same_tolerance():
    """cond(B̂) = 1e13 counts as singular (rcond 1e-12), and the least-squares fallback uses that rcond."""
    B = np.tile(np.diag([1.0, 1e-13]), (4, 1, 1))
    z, tau = np.zeros((4, 2)), np.full((4, 2), 50.0)
    with pytest.warns(RuntimeWarning, match="4 have a numerically singular"):
        qdd, rep = inverse2forward.forward_dynamics(None, z, z, tau, precomputed=(z, B, z), return_report=True)
    assert rep.singular == 4
    np.testing.assert_allclose(qdd, np.tile([50.0, 0.0], (4, 1)))  # not 5e14 along the tiny direction
