"""Chapter 7's tables (``tables.derived``), each built from a small hand-made results dict."""
import math

import pytest

from i2f_tutorial import experiments, tables

LEVELS = [0.68, 0.95]


def _calib(c68, c95, nlpd_median=1.234, z2=0.987):
    """A ``Calibration.as_dict()`` of 3 joints."""
    return {"levels": LEVELS, "coverage": [c68, c95], "nlpd": 2.0, "nlpd_median": nlpd_median,
            "nlpd_per_joint": [0.5, 0.5, 1.0], "z2_mean": z2, "n_samples": 60, "n_invalid": 0}


def _uncertainty():
    gip = {"measured": _calib([0.5, 0.7, 0.9], [0.9, 0.95, 1.0], 14.0132, 1.8951),
           "clean": _calib([0.6, 0.6, 0.6], [0.96, 0.96, 0.96], 3.0, 1.0),
           "mc": {"points": 5, "samples": 500, "median_rel_sd_diff": 0.96557, "max_rel_sd_diff": 39.1172},
           "speed": {"mean_s": 0.001, "cov_s": 0.011, "factor_s": 0.25, "ratio": 11.13, "mean_states_per_s": 79822.4,
                     "cov_states_per_s": 7169.6, "method": "nystrom (tol 0.01)", "root_s": 0.166},
           "approximation": {"exact_cov_s": 0.016, "joints_with_root": 2, "pivots": [59, None, 58],
                             "max_rel_sd_err": 0.00065845, "median_rel_sd_err": 0.00048333,
                             "measured_exact": _calib([0.5, 0.7, 0.9], [0.9, 0.95, 1.0], 14.0121)},
           "band": {"starts": 4, "seconds": 0.1, "integrated": 2, "coverage_68": [1.0, 0.5, 0.5],
                    "coverage_95": [1.0, 1.0, 1.0], "median_abs_z": 0.19125}}
    se_singular = {"measured": None, "clean": None,
                   "mc": {"points": 5, "samples": 500, "median_rel_sd_diff": None, "max_rel_sd_diff": None},
                   "speed": {"mean_s": 0.003, "cov_s": 0.03, "factor_s": 0.0134, "ratio": 9.79,
                             "mean_states_per_s": 19796.1, "cov_states_per_s": 2021.8, "method": "exact"},
                   "approximation": {"exact_cov_s": 0.028, "joints_with_root": 6, "pivots": [1] * 6,
                                     "max_rel_sd_err": None, "median_rel_sd_err": None, "measured_exact": None}}
    se_fd = {"measured": _calib([0.3, 0.3, 0.6], [0.75, 0.75, 0.75], 9.647, 2.6861),
             "clean": _calib([0.3, 0.3, 0.6], [0.75, 0.75, 0.75], 9.647, 2.6861),
             "band": {"starts": 4, "seconds": 0.1, "integrated": 4, "coverage_68": None,
                      "coverage_95": [0.75, 0.75, 1.0], "median_abs_z": None}}
    return {"calibration": {"dof_sweep:3": {"states": 60, "levels": LEVELS, "se_fd": se_fd, "gip": gip},
                            "data_efficiency:3": {"states": 60, "levels": LEVELS, "se_fd": se_fd, "gip": se_singular}}}


# ----------------------------------------------------------------------------------------------- uncertainty
def test_calibration_coverage_cells_and_caption():
    t = tables.calibration_coverage(_uncertainty(), ["se_fd", "gip"])
    assert list(t.header) == ["setup", "model", "68 % interval covers", "95 % interval covers", "NLPD median (nats)",
                              "mean z²"]
    assert t.caption == tables.CALIBRATION_CAPTIONS["measured"]
    assert t.rows[0] == ["dof_sweep:3", "SE_FD", "40 % [30 %-60 %]", "75 % [75 %-75 %]", "9.65", "2.69"]
    assert t.rows[1] == ["dof_sweep:3", "GIP (I2F)", "70 % [50 %-90 %]", "95 % [90 %-100 %]", "14.01", "1.90"]
    singular = "– (every B̂ singular)"
    assert t.rows[3] == ["data_efficiency:3", "GIP (I2F)", singular, singular, "–", "–"]
    clean = tables.calibration_coverage(_uncertainty(), ["gip"], "clean")
    assert clean.caption.startswith("**With the noise-free torques**")
    assert clean.rows[0][2:] == ["60 % [60 %-60 %]", "96 % [96 %-96 %]", "3.00", "1.00"]
    assert clean.markdown().startswith(clean.caption + "\n\n| setup | model |")


def test_calibration_coverage_refuses_bad_input():
    with pytest.raises(ValueError, match="torques must be one of"):
        tables.calibration_coverage(_uncertainty(), ["gip"], "noisy")
    with pytest.raises(ValueError, match="unknown estimator 'gpi'"):
        tables.calibration_coverage(_uncertainty(), ["gpi"])
    with pytest.raises(ValueError, match="has no calibration of 'se'"):
        tables.calibration_coverage(_uncertainty(), ["se"])
    with pytest.raises(TypeError, match="sequence of estimator names"):
        tables.calibration_coverage(_uncertainty(), "gip")
    with pytest.raises(ValueError, match="uncertainty experiment"):
        tables.calibration_coverage({"rmse": {}}, ["gip"])


def test_delta_method_check_rows_only_for_models_with_a_monte_carlo_check():
    t = tables.delta_method_check(_uncertainty(), ["se_fd", "gip"])
    assert list(t.header) == ["setup", "model", "states", "draws per state", "median |σ_MC / σ_delta − 1|", "max"]
    assert [list(r) for r in t.rows] == [["dof_sweep:3", "GIP (I2F)", 5, 500, "0.966", "39.1"],
                                         ["data_efficiency:3", "GIP (I2F)", 5, 500, "–", "–"]]
    with pytest.raises(ValueError, match="uncertainty experiment"):
        tables.delta_method_check([], ["gip"])


def test_covariance_cost_cells():
    t = tables.covariance_cost(_uncertainty(), ["se_fd", "gip"])
    assert t.header[4] == "cost ratio" and t.header[-1] == "path"
    # exact cost ratio: exact_cov_s / mean_s = 16
    assert t.rows[0] == ["dof_sweep:3", "GIP (I2F)", "79822", "7170", "11.1×", "0.2 s", "16×", "0.2 s",
                         "nystrom (tol 0.01)"]
    # no root: "–"; the exact cost ratio from the approximation record: 0.028 / 0.003
    assert t.rows[1] == ["data_efficiency:3", "GIP (I2F)", "19796", "2022", "9.8×", "–", "9×", "0.0 s", "exact"]
    with pytest.raises(TypeError):
        tables.covariance_cost(_uncertainty(), "gip")


def test_nystrom_error_cells_and_an_empty_table_without_the_root():
    t = tables.nystrom_error(_uncertainty(), ["se_fd", "gip"])
    assert t.rows[0] == ["dof_sweep:3", "GIP (I2F)", "2 of 3", "0.066 %", "0.0483 %", "95 % [90 %-100 %]",
                         "95 % [90 %-100 %]", "14.013", "14.012"]
    assert t.rows[1] == ["data_efficiency:3", "GIP (I2F)", "6 of 6", "–", "–", "– (every B̂ singular)",
                         "– (every B̂ singular)", "–", "–"]
    res = _uncertainty()
    for per in res["calibration"].values():
        per["gip"] = {k: v for k, v in per["gip"].items() if k != "approximation"}
    assert len(tables.nystrom_error(res, ["gip"])) == 0
    with pytest.raises(ValueError, match="unknown estimator"):
        tables.nystrom_error(res, ["nope"])


def test_rollout_bands_cells_and_caption():
    t = tables.rollout_bands(_uncertainty(), ["se_fd", "gip"])
    assert t.caption.startswith("Open-loop rollouts of 0.1 s from 4 states of each test trajectory")
    assert list(t.header) == ["setup", "model", "rollouts integrated", "within 1σ", "within 2σ", "median |z|"]
    assert t.rows[0] == ["dof_sweep:3", "SE_FD", "4 of 4", "–", "83 %", "–"]
    assert t.rows[1] == ["dof_sweep:3", "GIP (I2F)", "2 of 4", "67 %", "100 %", "0.19"]
    assert len(t) == 3  # the singular model has no band
    assert tables.rollout_bands({"calibration": {}}, ["gip"]).caption is None
    with pytest.raises(ValueError, match="uncertainty experiment"):
        tables.rollout_bands({"calibration": None}, ["gip"])


# ------------------------------------------------------------------------------------------------------ seeds
def _seeds():
    per = {"rmse": {"se": {"3": 1.0}, "gip": {"3": 2.0}}, "acc_error": {"se": {"3": {"median": 1.5, "p90": 3.0}}}}
    over = {"mean": {"rmse": {"se": {"3": 18.17184}, "gip": {"3": 11.18423}},
                     "acc_error": {"se": {"3": {"median": 12.1834}}}},
            "ci95_low": {"rmse": {"se": {"3": 0.20271}, "gip": {"3": -10.27891}},
                         "acc_error": {"se": {"3": {"median": 1.96512}}}},
            "ci95_high": {"rmse": {"se": {"3": 36.14081}, "gip": {"3": 32.64732}},
                          "acc_error": {"se": {"3": {"median": 22.4012}}}}}
    return {"seeds": [0, 1, 2], "per_seed": {"0": per, "1": per, "2": per}, "over_seeds": over}


def test_seed_statistics_matches_the_experiments_seed_table():
    t = tables.seed_statistics(_seeds(), "rmse", caption="**torque RMSE**")
    assert list(t.header) == ["rmse (3 seeds)", "3"]
    assert t.rows == [["SE (I2F)", "18.1718 [0.2027, 36.1408]"], ["GIP (I2F)", "11.1842 [-10.2789, 32.6473]"]]
    assert t.markdown() == "**torque RMSE**\n\n" + experiments.seed_table(_seeds(), "rmse")
    g = tables.seed_statistics(_seeds(), ("acc_error", "median"), spec=".4g")
    assert list(g.header) == ["acc_error/median (3 seeds)", "3"]
    assert g.rows == [["SE (I2F)", "12.18 [1.965, 22.4]"]]
    assert g.markdown() == experiments.seed_table(_seeds(), ("acc_error", "median"), fmt="{:.4g}")


def test_seed_statistics_marks_a_missing_mean_and_refuses_bad_input():
    res = _seeds()
    del res["over_seeds"]["mean"]["rmse"]["gip"]
    assert tables.seed_statistics(res, "rmse").rows[1] == ["GIP (I2F)", "–"]
    with pytest.raises(ValueError, match="run over seeds"):
        tables.seed_statistics({"rmse": {}}, "rmse")
    with pytest.raises(ValueError, match="no block 'fit_s'"):
        tables.seed_statistics(_seeds(), "fit_s")
    with pytest.raises(ValueError, match="not a number"):
        tables.seed_statistics(_seeds(), "acc_error")
    with pytest.raises(TypeError, match=r"\(name, key\) pair"):
        tables.seed_statistics(_seeds(), ["acc_error", "median"])


def test_paired_claims_cells():
    pc = experiments.paired_comparison([1.0, 2.0, 3.0], [2.0, 3.0, 7.0])
    t = tables.paired_claims([("3 DoF, torque RMSE: GIP < SE", pc, pc.a_below_b), ("B", pc, False)])
    assert list(t.header) == ["claim (A vs B)", "ratio A / B [95 %]", "seeds with A < B", "p (paired t)", "verdict"]
    row = t.rows[0]
    assert row[0] == "3 DoF, torque RMSE: GIP < SE"
    assert row[1] == f"{pc.ratio:.3g} [{pc.ratio_ci95[0]:.3g}, {pc.ratio_ci95[1]:.3g}]"
    assert math.isclose(float(row[1].split()[0]), math.exp((math.log(0.5) + math.log(2 / 3) + math.log(3 / 7)) / 3),
                        rel_tol=1e-2)
    assert row[2] == "3 of 3" and row[3] == f"{pc.p_value:.2g}"
    assert row[4] == ("supported" if pc.a_below_b else "not supported")
    assert t.rows[1][4] == "not supported"
    with pytest.raises(TypeError, match="claim 0 must be"):
        tables.paired_claims([("A", (0.5, 0.2, 1.3), True)])
    with pytest.raises(TypeError, match="claim 0 must be"):
        tables.paired_claims([("A", pc)])


# --------------------------------------------------------------------------------------------- model mismatch
def _mismatch():
    acc = {"ls": {"3": {"median": 0.0048, "not_pd": 0}, "2": {"median": 0.0135, "not_pd": 0}},
           "gip": {"3": {"median": 6.742, "not_pd": 0}, "2": {"median": 57.32, "not_pd": 152}}}
    return {"rmse": {"panda3": {"ls": {"2": 0.0175312, "3": 0.00530612}, "gip": {"2": 28.9912, "3": 26.4812}}},
            "acc_error": {"panda3": acc},
            "acc_error_clean": {"panda3": {"ls": {"2": {"median": 0.0134712}, "3": {"median": 0.00484931}},
                                           "gip": {"2": {"median": 57.3212}, "3": {"median": 6.74231}}}},
            "friction": {"panda3": {"true": {"viscous": 0.5, "coulomb": 0.8},
                                    "ls": {"2": {"viscous": [0.5, 0.505, 0.5003], "coulomb": [0.8, 0.798, 0.801]}}}}}


def test_mismatch_errors_cells_header_and_caption():
    t = tables.mismatch_errors(_mismatch(), "panda3", ["ls", "gip"], test_samples=200.0)
    assert t.caption == "**panda3** (test samples: 200)"
    assert list(t.header) == ["estimator", "τ RMSE, 2 s", "τ RMSE, 3 s", "q̈ median (clean τ), 2 s",
                              "q̈ median (clean τ), 3 s", "non-PD B̂, 2 s", "non-PD B̂, 3 s"]
    assert t.rows[0] == ["LS (rigid body + friction)", "0.01753", "0.005306", "0.01347", "0.004849", "0", "0"]
    assert t.rows[1] == ["GIP (I2F)", "28.99", "26.48", "57.32", "6.742", "152", "0"]
    assert tables.mismatch_errors(_mismatch(), "panda3", ["gip"]).caption == "**panda3**"
    with pytest.raises(ValueError, match="unknown robot 'ur10'"):
        tables.mismatch_errors(_mismatch(), "ur10", ["gip"])
    with pytest.raises(ValueError, match="no score of 'se'"):
        tables.mismatch_errors(_mismatch(), "panda3", ["se"])
    with pytest.raises(ValueError, match="model_mismatch experiment"):
        tables.mismatch_errors({"rmse": {}}, "panda3", ["gip"])


def test_friction_identified_cells():
    t = tables.friction_identified(_mismatch())
    assert t.caption == "Friction identified by least squares (mean over joints [range]):"
    assert t.rows == [["panda3", "2", "0.5", "0.5018 [0.5, 0.505]", "0.8", "0.7997 [0.798, 0.801]"]]
    with pytest.raises(ValueError, match="model_mismatch experiment"):
        tables.friction_identified({"rmse": {}})


# ------------------------------------------------------------------------------------------------- large data
def _large(paper_n=1000):
    return {"rmse": {"gip": {"300": 10.85986, "1000": 1.320606}, "se_sgpr": {"1000": 13.03512, "3000": 11.32017}},
            "fit_s": {"gip": {"300": 0.14, "1000": 0.6}, "se_sgpr": {"1000": 0.11, "3000": 12.51}},
            "methods": {"gip": "exact", "se_sgpr": "inducing", "gip_ws": "weight_space"}, "paper_n": paper_n, "dof": 3}


def test_large_data_rmse_cells_and_the_paper_row():
    t = tables.large_data_rmse(_large(), ["gip", "se_sgpr"], paper={"gip": 0.51234})
    assert t.caption == "**Torque RMSE (N·m), 3-DoF PANDA, against the training samples N**"
    assert list(t.header) == ["estimator", "posterior", "N = 300", "N = 1,000", "N = 3,000"]
    assert t.rows == [["GIP (I2F)", "exact", "10.8599", "1.3206", "–"],
                      ["SE, inducing points (I2F)", "inducing", "–", "13.0351", "11.3202"],
                      ["GIP (I2F)", "paper, table 1", "", "0.5123", ""]]
    # the paper's N not among the settings: no paper rows
    assert len(tables.large_data_rmse(_large(paper_n=10_000), ["gip"], paper={"gip": 0.5})) == 1
    ws = tables.large_data_rmse(_large(), ["gip_ws"])
    assert ws.rows == [["GIP, weight space (I2F)", "weight space", "–", "–", "–"]]
    with pytest.raises(ValueError, match="'se' was not fitted"):
        tables.large_data_rmse(_large(), ["se"])
    with pytest.raises(ValueError, match="large_data experiment"):
        tables.large_data_rmse({"rmse": {}}, ["gip"])


def test_large_data_fit_time_cells():
    t = tables.large_data_fit_time(_large(), ["gip", "se_sgpr"])
    assert t.caption == "**Fit time (s)**, hyperparameters and posterior, all joints"
    assert list(t.header) == ["estimator", "N = 300", "N = 1,000", "N = 3,000"]
    assert t.rows == [["GIP (I2F)", "0", "1", "–"], ["SE, inducing points (I2F)", "–", "0", "13"]]
    with pytest.raises(TypeError):
        tables.large_data_fit_time(_large(), "gip")
