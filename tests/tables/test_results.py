"""The tables of chapters 4-6 (i2f_tutorial.tables.results), each built from small hand-made results."""
import copy

import numpy as np
import pytest

from i2f_tutorial import experiments, tables


# -- the DoF sweep ----------------------------------------------------------------------------------------------
def _dof_sweep(profile="smoke"):
    acc = {"se_fd": {"2": {"median": 0.123456, "p90": 1.5, "not_pd": None, "singular": None},
                     "3": {"median": 0.2, "p90": 2.25, "not_pd": None, "singular": None}},
           "gip": {"2": {"median": 0.001234, "p90": 0.0201, "not_pd": 3, "singular": 0},
                   "3": {"median": 0.0042, "p90": 0.05, "not_pd": 0, "singular": 1}}}
    return {"experiment": "dof_sweep", "profile": profile,
            "config": {"settings": [2, 3], "estimators": ["se_fd", "gip"]},
            "acc_error": acc,
            "noise_floor": {"2": {"median": 0.00051}, "3": {"median": 0.00077}},
            "acc_error_clean": {"se_fd": {}, "gip": {"2": {"median": 1e-4}, "3": {"median": 2.5e-4}}},
            "rmse": {"se": {"2": 0.0202, "3": 0.0347}, "gip": {"2": 0.0016, "3": 0.0176}}}


ERRORS = {"se_fd_2": np.zeros((7, 2)), "se_fd_3": np.zeros((7, 3)), "gip_2": np.zeros((7, 2)),
          "gip_3": np.zeros((5, 3))}


def test_acceleration_errors_rows_per_estimator_floor_and_noise_free():
    t = tables.acceleration_errors(_dof_sweep(), ERRORS)
    header, rows = t
    assert header == ["estimator", "", "2 DoF", "3 DoF"]
    assert rows == [
        ["SE$_{FD}$", "median", "0.123", "0.2"],
        ["", "90th percentile", "1.5", "2.25"],
        ["GIP (I2F)", "median", "0.00123", "0.0042"],
        ["", "90th percentile", "0.0201", "0.05"],
        ["", "samples with $\\hat B$ not PD", "3 / 7", "0 / 5"],  # of each DoF's test samples
        ["", "samples with $\\hat B$ singular", "0", "1"],
        ["exact model, measured τ", "median", "0.00051", "0.00077"],
        ["GIP (I2F), noise-free τ", "median", "0.0001", "0.00025"],  # SE_FD's empty block: no row
    ]
    assert t.markdown().startswith("Acceleration error modules (rad/s²), pooled over joints and test samples.")
    # a chosen subset, in the order asked for
    _, rows = tables.acceleration_errors(_dof_sweep(), ERRORS, estimators=["gip"])
    assert [r[0] for r in rows if r[0]] == ["GIP (I2F)", "exact model, measured τ", "GIP (I2F), noise-free τ"]


def test_acceleration_errors_refuses_bad_input():
    with pytest.raises(ValueError, match=r"unknown estimators \['sp'\]"):
        tables.acceleration_errors(_dof_sweep(), ERRORS, estimators=["sp"])
    with pytest.raises(TypeError, match="list of estimator names"):
        tables.acceleration_errors(_dof_sweep(), ERRORS, estimators="gip")
    with pytest.raises(TypeError, match="run.errors"):
        tables.acceleration_errors(_dof_sweep(), [1, 2])
    with pytest.raises(ValueError, match="no errors for 'gip_3'"):
        tables.acceleration_errors(_dof_sweep(), {k: v for k, v in ERRORS.items() if k != "gip_3"})
    with pytest.raises(ValueError, match="lack \\['noise_floor'\\]"):
        tables.acceleration_errors({k: v for k, v in _dof_sweep().items() if k != "noise_floor"}, ERRORS)
    with pytest.raises(ValueError, match="dof_sweep run, got those of 'data_efficiency'"):
        tables.acceleration_errors({**_dof_sweep(), "experiment": "data_efficiency"}, ERRORS)


def test_torque_rmse_beside_the_papers_table_1():
    res = _dof_sweep()
    header, rows = tables.torque_rmse(res)
    assert header == ["estimator", "", "2 DoF", "3 DoF"]
    assert rows[0] == ["SE (I2F)", "ours", "0.0202", "0.0347"]
    # the paper's numbers are experiments.PAPER_TABLE1's: SE 0.0101 at 2 DoF, GIP 0.0088 at 3 DoF
    assert rows[1] == ["SE (I2F)", "paper", "0.0101", "0.0347"]
    assert rows[2] == ["SE (I2F)", "ours / paper", "2.00", "1.00"]
    assert rows[5] == ["GIP (I2F)", "ours / paper", "1.00", "2.00"]
    # the same table the experiments module renders
    assert tables.torque_rmse(res).markdown() == experiments.rmse_table(res)
    # an estimator without a paper row, and a DoF without a number: ours only, "–" where missing
    res["rmse"]["sp"] = {"2": 0.5}
    _, rows = tables.torque_rmse(res)
    assert rows[-1] == ["SP (I2F)", "ours", "0.5000", "–"]
    with pytest.raises(ValueError, match="lack \\['rmse'\\]"):
        tables.torque_rmse({"experiment": "dof_sweep"})
    with pytest.raises(TypeError, match="a mapping"):
        tables.torque_rmse([("se", 1.0)])


def test_reference_comparison_puts_the_earlier_figures_beside_todays():
    ref = experiments.reference_results("dof_sweep")
    res = {"experiment": "dof_sweep", "profile": "paper",
           "rmse": {"gip": {d: 2 * v for d, v in ref["rmse"]["gip"].items()}},
           "acc_error": {"gip": {d: {"median": 0.5 * v["median"]} for d, v in ref["acc_error"]["gip"].items()}}}
    table, worst = tables.reference_comparison(res)
    header, rows = table
    dofs = sorted(int(d) for d in ref["acc_error"]["gip"])
    assert header == ["estimator", ""] + [f"{d} DoF" for d in dofs]
    assert rows[0][:2] == ["GIP (I2F)", "torque RMSE, now"]
    assert rows[1] == ["", "before"] + [format(ref["rmse"]["gip"][str(d)], ".4g") for d in dofs]
    assert rows[2] == ["", "now / before"] + ["2.00"] * len(dofs)
    assert rows[3][1] == "median |q̈ error|, now" and rows[5][2:] == ["0.50"] * len(dofs)
    assert worst == {"rmse": 2.0, "acc_median": 0.5}
    assert (table.markdown(), worst) == experiments.compare_with_reference(res)

    eff_ref = experiments.reference_results("data_efficiency")
    eff = {"experiment": "data_efficiency", "profile": "paper",
           "median_all": {"se_fd": {s: 3 * v for s, v in eff_ref["median_all"]["se_fd"].items()}}}
    table, worst = tables.reference_comparison(eff)
    assert table.header[2] == f"{sorted(eff_ref['median_all']['se_fd'], key=float)[0]} s"
    assert table.rows[0][:2] == ["SE_FD", "median |q̈ error|, now"] and set(table.rows[2][2:]) == {"3.00"}
    assert worst == {"acc_median": 3.0}

    with pytest.raises(ValueError, match="paper profile's; these results are 'smoke'"):
        tables.reference_comparison({**res, "profile": "smoke"})
    with pytest.raises(ValueError, match="'dof_sweep' or 'data_efficiency', got those of 'forward_use'"):
        tables.reference_comparison({**res, "experiment": "forward_use"})


# -- the data efficiency ----------------------------------------------------------------------------------------
def _efficiency():
    return {"experiment": "data_efficiency", "profile": "smoke",
            "config": {"settings": [10, 20], "estimators": ["se_fd", "se", "gip"]},
            "median_all": {"gip": {"10": 0.04567, "20": 0.012}, "se_fd": {"10": 351.619, "20": 3.4998},
                           "se": {"10": 1.0, "20": 2e-5}},
            "singular": {"se": {"10": 0, "20": 10000}, "gip": {"10": 0, "20": 3}},
            "not_pd": {"se": {"10": 3292, "20": 10000}, "gip": {"10": 458, "20": 0}}}


def test_pooled_medians_in_the_configurations_order():
    t = tables.pooled_medians(_efficiency())
    assert t.header == ["estimator", "10 s", "20 s"]
    assert t.rows == [["SE_FD", "352", "3.5"], ["SE (I2F)", "1", "2e-05"], ["GIP (I2F)", "0.0457", "0.012"]]
    assert t.caption == "Median error pooled over joints (rad/s²):"
    assert [r[0] for r in tables.pooled_medians(_efficiency(), estimators=["gip", "se"]).rows] == ["GIP (I2F)",
                                                                                                  "SE (I2F)"]
    with pytest.raises(ValueError, match="data_efficiency run, got those of 'dof_sweep'"):
        tables.pooled_medians(_dof_sweep())


def test_singular_counts_per_inverse_estimator():
    t = tables.singular_counts(_efficiency(), n_test=10000)
    assert t.header == ["estimator", "", "10 s", "20 s"]
    assert t.rows == [["SE (I2F)", "$\\hat B$ singular", "0", "10000"], ["", "$\\hat B$ not PD", "3292", "10000"],
                      ["GIP (I2F)", "$\\hat B$ singular", "0", "3"], ["", "$\\hat B$ not PD", "458", "0"]]
    assert t.caption.startswith("Test samples (of 10000) where Inverse2Forward met a singular")
    assert tables.singular_counts(_efficiency(), np.int64(5)).caption.startswith("Test samples (of 5)")
    with pytest.raises(ValueError, match="at least 1"):
        tables.singular_counts(_efficiency(), n_test=0)
    with pytest.raises(TypeError, match="an int"):
        tables.singular_counts(_efficiency(), n_test="10000")
    no_config = {k: v for k, v in _efficiency().items() if k != "config"}
    with pytest.raises(ValueError, match="lack \\['config'\\]"):
        tables.singular_counts(no_config, n_test=10)


# -- the forward model in use -----------------------------------------------------------------------------------
def _forward_use():
    return {
        "experiment": "forward_use",
        "k_step": {
            "dof_sweep:2": {"horizons_s": [0.01, 0.1, 1.0], "starts": 4,
                            "true": {"median": [1e-5, 2e-4, 0.01], "stopped": [0.0, 0.0, 0.0]},
                            "gip": {"median": [2e-5, 4e-4, None], "stopped": [0.0, 0.0, 0.75]}},
            "data_efficiency:10": {"horizons_s": [0.01, 0.1, 1.0], "starts": 4,
                                   "true": {"median": [1e-5, 1e-3, 0.1], "stopped": [0.0, 0.0, 0.0]},
                                   "gip": {"median": [1e-5, 1.5e-3, 0.25], "stopped": [0.0, 0.0, 0.0]}}},
        "closed_loop": {
            "dof_sweep:2": {"segments": 2, "segment_s": 0.5, "controller": "computed torque",
                            "true": {"rms_tracking": 0.002929, "stopped": 0, "rms_distance_to_true": 0.0},
                            "gip": {"rms_tracking": None, "stopped": 1, "rms_distance_to_true": None}}},
        "mpc": {
            "dof_sweep:2": {"seconds": 0.2, "horizon": 3, "preset": "long", "torque_limits": [87.0, 87.0],
                            "true": {"rms_tracking": 0.01, "stopped_at_s": None, "median_step_s": 0.00049,
                                     "queries_per_s": 21558.79, "queries_per_step": 3.47, "fallbacks": 0,
                                     "derivatives": "analytic"},
                            "gip": {"rms_tracking": 0.0123, "stopped_at_s": None, "median_step_s": 0.0007,
                                    "queries_per_s": 7933.4, "queries_per_step": 3.79, "fallbacks": 0,
                                    "derivatives": "analytic"},
                            "se_fd": {"rms_tracking": None, "stopped_at_s": 0.15, "median_step_s": 0.0019,
                                      "queries_per_s": 12489.5, "queries_per_step": 83.7, "fallbacks": 2,
                                      "derivatives": None}}},
    }


def test_k_step_prediction_at_a_horizon_and_the_longest():
    t = tables.k_step_prediction(_forward_use())
    assert t.header == ["setup", "model", "0.1 s", "1 s", "stopped"]
    assert t.rows == [["dof_sweep:2", "true robot", "0.0002", "0.01", "0 %"],
                      ["", "GIP (I2F)", "0.0004 (2.0×)", "stopped", "75 %"],
                      ["data_efficiency:10", "true robot", "0.001", "0.1", "0 %"],
                      ["", "GIP (I2F)", "0.0015 (1.5×)", "0.25 (2.5×)", "0 %"]]
    assert t.caption.startswith("Median position error (rad) after the horizon")
    # the typed view reads the same; other horizons, and one the run lacks (the longest alone)
    fu = experiments.ForwardUseResults(_forward_use())
    assert tables.k_step_prediction(fu, at_s=[0.01]).header[2:4] == ["0.01 s", "1 s"]
    assert tables.k_step_prediction(fu, at_s=[0.5]).header == ["setup", "model", "1 s", "stopped"]


def test_k_step_prediction_refuses_bad_input():
    with pytest.raises(ValueError, match="without a 'k_step' block"):
        tables.k_step_prediction({"experiment": "forward_use"})
    with pytest.raises(TypeError, match="forward_use run"):
        tables.k_step_prediction(["k_step"])
    with pytest.raises(TypeError, match="list of horizons"):
        tables.k_step_prediction(_forward_use(), at_s=0.1)


def test_closed_loop_simulation_per_simulator():
    t = tables.closed_loop_simulation(_forward_use())
    assert t.header == ["setup", "simulator", "RMS tracking", "RMS distance to true", "segments stopped"]
    assert t.rows == [["dof_sweep:2", "true robot", "0.00293", "0", "0 / 2"], ["", "GIP (I2F)", "–", "–", "1 / 2"]]
    assert t.caption.startswith("computed torque; 2 segments of 0.5 s. RMS tracking error")
    res = _forward_use()
    del res["closed_loop"]
    with pytest.raises(ValueError, match="no closed-loop setups"):
        tables.closed_loop_simulation(res)


def test_mpc_tracking_against_the_exact_model():
    t = tables.mpc_tracking(_forward_use())
    assert t.header == ["setup", "MPC model", "RMS tracking", "derivatives", "ms / step", "queries / step",
                        "queries / s", "fallbacks"]
    assert t.rows == [["dof_sweep:2", "exact", "0.01", "analytic", "0.5", "3", "21,559", "0"],
                      ["", "GIP (I2F)", "0.0123 (1.23×)", "analytic", "0.7", "4", "7,933", "0"],
                      ["", "SE_FD", "stopped at 0.15 s", "fd", "1.9", "84", "12,490", "2"]]
    assert t.caption.startswith("Tracking 0.2 s of the test trajectory, horizon 3 steps:")
    res = copy.deepcopy(_forward_use())
    res["mpc"] = {}
    with pytest.raises(ValueError, match="no MPC setups"):
        tables.mpc_tracking(res)
