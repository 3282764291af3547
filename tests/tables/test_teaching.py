"""The teaching-size tables of chapters 2 and 3, from small hand-made arrays with known errors."""
from types import SimpleNamespace

import numpy as np
import pytest

from i2f_tutorial import tables


# --------------------------------------------------------------------------- chapter 2
TAU = np.array([[1.0, 2.0], [-1.0, -2.0]])
PRED = {"se": TAU + np.array([[0.2, 0.4], [-0.2, 0.4]]), "gip": TAU + 0.1, "sp": TAU - 0.3}


def test_torque_rmse_per_joint_has_the_joints_the_pooled_row_and_the_ratio():
    t = tables.torque_rmse_per_joint(PRED, TAU)
    assert list(t.header) == ["", "std of τ [N·m]", "RMSE SE [N·m]", "RMSE GIP [N·m]", "SE / GIP"]
    assert [list(r) for r in t.rows] == [
        ["joint 1", "1", "0.2000", "0.1000", "2.0"],
        ["joint 2", "2", "0.4000", "0.1000", "4.0"],
        ["all", "1.58", "0.3162", "0.1000", "3.2"],     # sqrt(0.1) / 0.1
    ]
    swapped = tables.torque_rmse_per_joint(PRED, TAU, kernels=("sp", "se"))
    assert swapped.header[-1] == "SP / SE" and swapped.rows[0][2:] == ["0.3000", "0.2000", "1.5"]


def test_torque_rmse_per_joint_refuses_bad_input():
    with pytest.raises(ValueError, match="two estimator names"):
        tables.torque_rmse_per_joint(PRED, TAU, kernels=("se",))
    with pytest.raises(TypeError, match="two estimator names"):
        tables.torque_rmse_per_joint(PRED, TAU, kernels="se")
    with pytest.raises(ValueError, match="no prediction"):
        tables.torque_rmse_per_joint({"se": PRED["se"]}, TAU)
    with pytest.raises(ValueError, match="shape"):
        tables.torque_rmse_per_joint({"se": PRED["se"], "gip": PRED["gip"][:1]}, TAU)
    with pytest.raises(ValueError, match="unknown estimator"):
        tables.torque_rmse_per_joint({"se": TAU, "nope": TAU}, TAU, kernels=("se", "nope"))
    with pytest.raises(TypeError, match="mapping"):
        tables.torque_rmse_per_joint([TAU, TAU], TAU)


def test_torque_rmse_per_kernel_rows_follow_the_training_sets():
    training = {"sp": SimpleNamespace(duration=2.0), "se": SimpleNamespace(duration=3.5)}
    t = tables.torque_rmse_per_kernel(PRED, TAU, training)
    assert list(t.header) == ["kernel", "training data [s]", "RMSE joint 1 [N·m]", "RMSE joint 2 [N·m]"]
    assert [list(r) for r in t.rows] == [["SP", "2", "0.3000", "0.3000"], ["SE", "3.5", "0.2000", "0.4000"]]
    with pytest.raises(ValueError, match="no prediction"):
        tables.torque_rmse_per_kernel({"se": TAU}, TAU, training)


# --------------------------------------------------------------------------- chapter 3
def _truth():
    g = np.array([[0.0, 3.0], [0.0, 3.0]])                   # joint 1 has no gravity torque (vertical axis)
    B = np.tile(np.array([[2.0, 0.5], [0.5, 2.0]]), (2, 1, 1))
    n = np.array([[1.0, -1.0], [1.0, -1.0]])
    return g, B, n


def test_component_errors_relative_to_the_truth_and_the_asymmetry():
    g, B, n = _truth()
    B_se = B.copy()
    B_se[:, 0, 1] += 0.1
    se = (g + np.array([0.5, 0.3]), B_se, n.copy())
    t = tables.component_errors({"se": se, "gip": (g, B, n)}, truth=(g, B, n))
    assert list(t.header) == ["component", "RMS of the truth", "SE (I2F): RMSE (relative)",
                              "GIP (I2F): RMSE (relative)"]
    rows = {r[0]: list(r[1:]) for r in t.rows}
    assert list(rows) == ["ĝ joint 1 [N·m]", "ĝ joint 2 [N·m]", "B̂ diagonal [kg·m²]", "B̂ off-diagonal [kg·m²]",
                          "n̂ joint 1 [N·m]", "n̂ joint 2 [N·m]", "asymmetry B̂ᵢⱼ - B̂ⱼᵢ [kg·m²]"]
    assert rows["ĝ joint 1 [N·m]"] == ["0", "5.00e-01 (g ≡ 0: vertical axis)", "0.00e+00 (g ≡ 0: vertical axis)"]
    assert rows["ĝ joint 2 [N·m]"] == ["3", "3.00e-01 (10.0%)", "0.00e+00 (0.0%)"]
    assert rows["B̂ diagonal [kg·m²]"][:2] == ["2", "0.00e+00 (0.0%)"]
    assert rows["B̂ off-diagonal [kg·m²]"][:2] == ["0.5", "7.07e-02 (14.1%)"]   # sqrt(0.01 / 2), of 0.5
    assert rows["asymmetry B̂ᵢⱼ - B̂ⱼᵢ [kg·m²]"] == ["0 (B = Bᵀ)", "1.00e-01", "0.00e+00"]


def test_component_errors_refuses_bad_input():
    g, B, n = _truth()
    with pytest.raises(ValueError, match="shape"):
        tables.component_errors({"se": (g, B[:, :1], n)}, truth=(g, B, n))
    with pytest.raises(ValueError, match="unknown estimator"):
        tables.component_errors({"nope": (g, B, n)}, truth=(g, B, n))
    with pytest.raises(TypeError, match=r"\(g, B, n\)"):
        tables.component_errors({"se": (g, B)}, truth=(g, B, n))


def test_acceleration_error_modules_medians_and_percentile():
    qdd = np.zeros((3, 2))
    t = tables.acceleration_error_modules({"se_fd": [[1.0, 0.0], [-2.0, 0.0], [3.0, 4.0]], "floor": qdd + 1e-3},
                                          qdd)
    assert list(t.header) == ["estimator", "median joint 1", "median joint 2", "median, all", "90th percentile, all"]
    assert [list(r) for r in t.rows] == [["SE_FD", "2.0000", "0.0000", "1.5000", "3.5000"],
                                         ["noise floor", "0.0010", "0.0010", "0.0010", "0.0010"]]
    with pytest.raises(ValueError, match="unknown estimator"):
        tables.acceleration_error_modules({"nope": qdd}, qdd)
    with pytest.raises(ValueError, match="shape"):
        tables.acceleration_error_modules({"se": qdd[:2]}, qdd)


def test_repair_effects_medians_over_pd_and_non_pd_samples():
    not_pd = np.array([False, False, True, True])
    e0 = np.array([[1.0], [3.0], [5.0], [7.0]])
    repaired = {"reflect": np.array([[1.0], [1.0], [2.0], [2.0]]), "clip": np.array([[0.0], [0.0], [10.0], [30.0]])}
    all_pd = (np.zeros(4, bool), e0, repaired, 0.0)
    t = tables.repair_effects([("gip", 1.0, (not_pd, e0, repaired, 12.5)), ("se", None, all_pd)])
    assert t.header[:3] == ["model", "B̂ not PD", "max change of q̈ by reflect [rad/s²]"]
    assert [list(r) for r in t.rows] == [
        ["GIP (I2F), 1 s of data", "2 / 4", "1.25e+01", "2", "1", "6", "2", "20"],
        ["SE (I2F)", "0 / 4", "0.00e+00", "4", "1.5", "–", "–", "–"],
    ]
    with pytest.raises(ValueError, match="'reflect' and 'clip'"):
        tables.repair_effects([("gip", None, (not_pd, e0, {"reflect": e0}, 1.0))])
    with pytest.raises(TypeError, match="estimator, seconds"):
        tables.repair_effects([("gip", (not_pd, e0, repaired, 1.0))])
    with pytest.raises(ValueError, match="one entry per sample"):
        tables.repair_effects([("gip", None, (not_pd[:2], e0, repaired, 1.0))])


def _friction_case():
    robot = SimpleNamespace(nonlinear=lambda q, qd: np.zeros_like(q),
                            inertia=lambda q: np.tile(np.eye(q.shape[1]), (len(q), 1, 1)))
    ds = SimpleNamespace(q=np.zeros((2, 1)), qd=np.zeros((2, 1)), qdd=np.zeros((2, 1)), tau_true=np.zeros((2, 1)))
    model = SimpleNamespace(noise_std_=np.array([0.01234]))
    comp = (np.zeros((2, 1)), np.full((2, 1, 1), 1.2), np.ones((2, 1)))
    return robot, ds, model, comp


def test_friction_models_errors_against_each_robots_terms():
    robot, ds, model, comp = _friction_case()
    entry = ("gip", "friction", model, robot, ds, np.array([[0.3], [0.4]]), comp, np.array([[1.0], [3.0]]),
             SimpleNamespace(not_pd=7))
    t = tables.friction_models([entry])
    assert list(t.header) == ["model", "data", "torque RMSE [N·m]", "learned noise std [N·m]", "RMSE of n̂ [N·m]",
                              "RMSE of B̂ [kg·m²]", "B̂ not PD", "median q̈ error [rad/s²]"]
    assert list(t.rows[0]) == ["GIP (I2F)", "friction", "0.3536", np.array2string(np.array([0.01234]), precision=3),
                               "1.0000", "0.2000", "7", "2.0000"]
    with pytest.raises(TypeError, match="entry 0"):
        tables.friction_models([entry[:8]])
    with pytest.raises(ValueError, match="tau_hat"):
        tables.friction_models([entry[:5] + (np.zeros((3, 1)),) + entry[6:]])


def test_learned_friction_coefficients_per_joint():
    coef = np.array([[0.5, 0.3, 0.0], [0.1234, -0.05, 1.0]])
    t = tables.learned_friction({"gip": (coef, np.array([0.999, -3.14159]))}, viscous=0.5, coulomb=0.3)
    assert list(t.header) == ["model", "joint", "viscous in n̂ (true 0.5)", "Coulomb in n̂ (true 0.3)",
                              "R² of n̂ - n_rigid against F"]
    assert [list(r) for r in t.rows] == [["GIP (I2F)", "joint 1", "0.500", "0.300", "1.00"],
                                         ["GIP (I2F)", "joint 2", "0.123", "-0.050", "-3.14"]]
    with pytest.raises(ValueError, match="r2"):
        tables.learned_friction({"gip": (coef, np.zeros(3))}, viscous=0.5, coulomb=0.3)
    with pytest.raises(TypeError, match=r"\(coef, r2\)"):
        tables.learned_friction({"gip": coef}, viscous=0.5, coulomb=0.3)


def test_coupling_errors_per_kappa():
    qdd = np.array([[1.0], [3.0]])                           # median |q̈| = 2
    B = np.ones((2, 1, 1))
    case = (0.00511, 0.03, B + 1e-14, qdd + np.array([[0.1], [0.3]]), qdd + 0.25, 0)
    t = tables.coupling_errors([case], B=B, qdd=qdd)
    assert t.header[3] == "I2F median error [rad/s²] (of median |q̈|)" and len(t.header) == 7
    assert list(t.rows[0]) == ["0.00511", "3%", "1.0e-14", "0.2000 (10.0%)", "0.300", "2.5e-01", "0"]
    with pytest.raises(ValueError, match="B must"):
        tables.coupling_errors([case], B=np.ones((2, 2, 2)), qdd=qdd)
    with pytest.raises(TypeError, match="entry 0"):
        tables.coupling_errors([case[:5]], B=B, qdd=qdd)
