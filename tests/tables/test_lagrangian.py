"""Chapter 9's tables (i2f_tutorial.tables.lagrangian), built from small hand-made results and arrays."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from i2f_tutorial import experiments, tables
from i2f_tutorial.tables import lagrangian


def test_the_chapter_names_are_the_package_names():
    # a name another submodule also exports would shadow this one in the package's star imports
    for name in lagrangian.__all__:
        assert getattr(tables, name) is getattr(lagrangian, name), name


# ---- section 2 ---------------------------------------------------------------------------------------------------


def _energy_inputs():
    N, n = 4, 2
    T_true, V_true = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 1.0, 0.0, 1.0])
    B_true = np.tile(np.eye(n), (N, 1, 1))
    g_true = np.zeros((N, n))
    B = B_true.copy()
    B[:, 0, 1] = 0.25  # asymmetric by 0.25, off by 0.25
    g = g_true + 0.5
    nh = np.zeros((N, n))
    energies = {"lip": (T_true + 0.1, V_true.copy())}
    components = {"lip": (g, B, nh)}
    generic = {"lip": (g, B, nh + 0.002)}
    return energies, components, generic, (T_true, V_true), B_true, g_true


def test_learned_energies_cells():
    energies, components, generic, truth, B_true, g_true = _energy_inputs()
    t = tables.learned_energies(energies, components, generic, truth, B_true, g_true, n_train=300)
    assert t.header[0] == "estimator" and t.header[-1] == "energy vs generic components"
    assert len(t.header) == 8
    std_T = np.std(truth[0])  # 1.118...: 0.1 is 8.9 % of it
    assert f"{0.1 / std_T:.1%}" == "8.9%"
    assert t.rows == [["LIP (I2F)", "300", "0.1 (8.9%)", "0 (0.0%)", "0.25", "0.5", "0.2", "0.002"]]


def test_learned_energies_refuses_mismatched_inputs():
    energies, components, generic, truth, B_true, g_true = _energy_inputs()
    with pytest.raises(ValueError, match="same estimators"):
        tables.learned_energies(energies, {}, generic, truth, B_true, g_true, n_train=3)
    with pytest.raises(ValueError, match="T̂ and V̂ must have shape"):
        tables.learned_energies({"lip": (np.zeros(3), np.zeros(3))}, components, generic, truth, B_true, g_true, 3)
    with pytest.raises(ValueError, match="true_inertia"):
        tables.learned_energies(energies, components, generic, truth, B_true[:, :1], g_true, n_train=3)


# ---- section 3: the DoF sweep ------------------------------------------------------------------------------------


def _sweep():
    acc = lambda m: {"median": m}  # noqa: E731
    return {"experiment": "dof_sweep", "config": {"settings": [2, 3], "estimators": ["se_fd", "gip", "lip"]},
            "rmse": {"gip": {"2": 0.01234, "3": 0.5}, "lip": {"2": 0.001, "3": 0.12346}},
            "acc_error": {"se_fd": {"2": acc(2.3611), "3": acc(3.0)}, "gip": {"2": acc(1.07), "3": acc(16.7)},
                          "lip": {"2": acc(0.01764), "3": acc(0.559)}},
            "acc_error_clean": {"se_fd": {"2": acc(2.36), "3": acc(None)}, "gip": {"2": acc(1.05), "3": acc(16.6)},
                                "lip": {"2": acc(0.0145), "3": acc(0.56)}}}


def test_sweep_torque_rmse_keeps_the_inverse_estimators_and_adds_the_paper_row():
    t = tables.sweep_torque_rmse(_sweep())
    assert t.header == ["estimator", "2 DoF", "3 DoF"]
    assert t.rows == [["GIP (I2F)", "0.0123", "0.5000"], ["LIP (I2F)", "0.0010", "0.1235"]]
    assert t.caption == "**Torque RMSE (N·m) against the noise-free test torques**"
    t = tables.sweep_torque_rmse(_sweep(), paper_gip={2: 0.0016})
    assert t.rows[-1] == ["GIP, the paper's table 1", "0.0016", "nan"]
    assert t.markdown().startswith("**Torque RMSE (N·m)")


def test_sweep_acc_error_cells():
    t = tables.sweep_acc_error(_sweep())
    assert [r[0] for r in t.rows] == ["SE_FD", "GIP (I2F)", "LIP (I2F)"]
    assert t.rows[0] == ["SE_FD", "2.36 / 2.36", "3 / —"]
    assert t.rows[2][1] == "0.0176 / 0.0145"
    assert "measured / noise-free test torques" in t.caption


def test_sweep_tables_refuse_other_results():
    with pytest.raises(TypeError, match="dof_sweep run's results"):
        tables.sweep_torque_rmse([1, 2])
    with pytest.raises(ValueError, match="'rmse'"):
        tables.sweep_torque_rmse({"config": {}})
    bad = _sweep()
    del bad["rmse"]["lip"]["3"]
    with pytest.raises(ValueError, match="estimator 'lip' at setting '3'"):
        tables.sweep_torque_rmse(bad)
    bad = _sweep()
    bad["config"]["estimators"].append("no_such_estimator")
    with pytest.raises(ValueError, match="unknown estimator 'no_such_estimator'"):
        tables.sweep_acc_error(bad)


# ---- section 4: data efficiency -----------------------------------------------------------------------------------


def _efficiency():
    return {"config": {"robot": "ur10", "settings": [2], "estimators": ["se_fd", "lip"]},
            "rmse": {"lip": {"2": [3.0, 4.0]}},
            "median_all": {"se_fd": {"2": 4.2853}, "lip": {"2": 49439234.6}},
            "median_all_clean": {"se_fd": {"2": 4.29}, "lip": {"2": 3.74}}}


def test_efficiency_tables_cells():
    t = tables.efficiency_torque_rmse(_efficiency())
    assert t.header == ["estimator", "2 s"]
    assert t.rows == [["LIP (I2F)", f"{math.sqrt(12.5):.4f}"]] == [["LIP (I2F)", "3.5355"]]
    assert t.caption == "**UR10, torque RMSE over all joints (N·m)**"
    t = tables.efficiency_acc_error(_efficiency())
    assert t.rows == [["SE_FD", "4.29 / 4.29"], ["LIP (I2F)", "4.94e+07 / 3.74"]]
    assert t.caption.startswith("**UR10, q̈ error median over all joints (rad/s²)**")


def test_efficiency_tables_refuse_results_without_their_blocks():
    with pytest.raises(ValueError, match="'median_all'"):
        tables.efficiency_acc_error({"config": {}, "rmse": {}})


# ---- section 6: forward use --------------------------------------------------------------------------------------


def _forward():
    return {"experiment": "forward_use",
            "k_step": {"dof_sweep:3": {"horizons_s": [0.01, 0.2], "starts": 10,
                                       "true": {"median": [8.3e-06, 0.00033]}, "lip": {"median": [5.6e-05, 0.0254]},
                                       "gip": {"median": [0.0012, 5.0]}}},
            "mpc": {"dof_sweep:3": {"horizon": 3, "true": {"rms_tracking": 0.00132, "max_tracking": 0.0044,
                                                           "median_step_s": 0.0003, "stopped_at_s": None},
                                    "se": {"rms_tracking": 1.0},
                                    "lip": {"rms_tracking": 0.00149, "max_tracking": 0.00453,
                                            "median_step_s": 0.014, "stopped_at_s": 1.234}}},
            "closed_loop": {"dof_sweep:3": {"segments": 2, "true": {"rms_tracking": 0.00293, "rms_distance_to_true": 0},
                                            "gip": {"rms_tracking": None, "rms_distance_to_true": None}}}}


def test_forward_kstep_errors_keeps_the_asked_models_in_order():
    fres = experiments.ForwardUseResults(_forward())
    t = tables.forward_kstep_errors(fres, "dof_sweep:3", ("true", "se_fd", "lip", "gip"))
    assert t.header == ["model", "0.01 s", "0.2 s"]
    assert t.rows == [["true robot", "8.3e-06", "0.00033"], ["LIP (I2F)", "5.6e-05", "0.025"],
                      ["GIP (I2F)", "0.0012", "5"]]
    assert t.caption == "**dof_sweep:3: k-step position error, median over 10 starts (rad)**"
    # the raw results work as well
    assert tables.forward_kstep_errors(_forward(), "dof_sweep:3", ["lip"]).rows == [["LIP (I2F)", "5.6e-05", "0.025"]]


def test_forward_mpc_tracking_cells():
    t = tables.forward_mpc_tracking(_forward(), "dof_sweep:3", ("lip", "true", "gip"))
    assert t.rows == [["true robot", "0.00132", "0.0044", "0.3", "—"],
                      ["LIP (I2F)", "0.00149", "0.00453", "14.0", "1.23"]]
    assert t.caption == "**dof_sweep:3: MPC of the true robot, horizon 3 steps**"
    assert t.header[0] == "model in the MPC"


def test_forward_closed_loop_cells():
    t = tables.forward_closed_loop(_forward(), "dof_sweep:3", ("true", "gip", "lip"))
    assert t.rows == [["true robot", "0.00293", "0"], ["GIP (I2F)", "—", "—"]]
    assert t.header == ["simulator", "RMS tracking (rad)", "RMS distance to the true robot's loop (rad)"]


def test_forward_tables_refuse_bad_input():
    with pytest.raises(ValueError, match="no k_step results for setup 'nope'"):
        tables.forward_kstep_errors(_forward(), "nope", ["lip"])
    with pytest.raises(ValueError, match="unknown estimator 'lipp'"):
        tables.forward_closed_loop(_forward(), "dof_sweep:3", ["lipp"])
    with pytest.raises(TypeError, match="sequence of model names"):
        tables.forward_mpc_tracking(_forward(), "dof_sweep:3", "lip")
    with pytest.raises(TypeError, match="ForwardUseResults"):
        tables.forward_mpc_tracking(42, "dof_sweep:3", ["lip"])


# ---- section 7: the real robots ----------------------------------------------------------------------------------


def test_real_logs_nmse_cells():
    ok = lambda t, a: {"status": "ok", "torque": t and {"nmse_per_joint": t}, "acc": {"nmse_per_joint": a}}  # noqa
    results = {"config": {"settings": ["ur10:8", "panda:2"]},
               "settings": {"ur10:8": {"estimators": {"gip": ok([1.0, 3.0, 28.3], [0.5, 0.993, 2.0]),
                                                      "se_fd": ok(None, [0.995])}},
                            "panda:2": {"estimators": {"gip": {"status": "failed"}}}}}
    t = tables.real_logs_nmse(results, ("gip", "se_fd", "lip"))
    assert t.header == ["log:seconds", "GIP (I2F)", "SE_FD", "LIP (I2F)"]
    assert t.rows == [["ur10:8", "3 / 0.993", "— / 0.995", "— / —"],
                      ["panda:2", "failed / failed", "— / —", "— / —"]]
    assert t.caption.startswith("**Real logs: median nMSE over joints, torque / q̈**")
    with pytest.raises(ValueError, match="unknown estimator 'gp'"):
        tables.real_logs_nmse(results, ["gp"])
    with pytest.raises(TypeError, match="sequence of estimator names"):
        tables.real_logs_nmse(results, "gip")


# ---- section 8: what it costs ------------------------------------------------------------------------------------


def test_sweep_fit_seconds_reads_each_estimator_from_its_run():
    base = {"timing": {"2": {"gip": {"fit_s": 0.0612}}, "3": {"gip": {"fit_s": 0.1}}}}
    lag = {"timing": {"2": {"lip": {"fit_s": 0.04}}, "3": {"lip": {}}}}
    t = tables.sweep_fit_seconds({"gip": base, "lip": lag}, ["2", "3"])
    assert t.header == ["setting", "GIP (I2F)", "LIP (I2F)"]
    assert t.rows == [["2 DoF", "0.06", "0.04"], ["3 DoF", "0.10", "—"]]
    assert t.caption.startswith("**Fit time (s), DoF sweep**")
    with pytest.raises(ValueError, match="no timing for setting '4'"):
        tables.sweep_fit_seconds({"gip": base}, ["4"])


def test_lip_posterior_memory_chooses_the_form_by_the_weights():
    # P for two revolute joints: 36 weights (the chapter's panda-2dof); 6 revolute joints: 38,086 > MAX_FEATURES
    two = SimpleNamespace(name="two", dof=2, joint_types=("revolute",) * 2)
    six = SimpleNamespace(name="six", dof=6, joint_types=("revolute",) * 6)
    t = tables.lip_posterior_memory([two, six], n_samples=[10_000, 3_000])
    assert t.header == ["robot", "weights P", "form", "N", "memory of the form", "function space at that N"]
    assert t.rows[0] == ["two", "36", "weight space", "10,000", "0.00 GiB", "3.0 GiB"]
    assert t.rows[1] == ["six", "38,086", "function space", "3,000", "2.41 GiB", "2.4 GiB"]
    with pytest.raises(ValueError, match="one positive count per robot"):
        tables.lip_posterior_memory([two, six], n_samples=[10])
