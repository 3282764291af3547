"""The typed views of the experiments' results (experiments.results)."""
from __future__ import annotations

import pytest

from i2f_tutorial import experiments

RESULTS = {
    "experiment": "forward_use",
    "k_step": {"dof_sweep:3": {"horizons_s": [0.01, 0.1], "starts": 4,
                               "true": {"q25": [1, 2], "median": [2, 3], "q75": [3, 4], "stopped": [0, 0]},
                               "gip": {"q25": [1, 2], "median": [4, None], "q75": [5, 6], "stopped": [0, 0.5]}}},
    "closed_loop": {"dof_sweep:3": {"segments": 2, "segment_s": 0.5, "controller": "computed torque",
                                    "true": {"rms_tracking": 0.1, "stopped": 0, "rms_distance_to_true": 0.0},
                                    "gip": {"rms_tracking": None, "stopped": 1, "rms_distance_to_true": None}}},
    "mpc": {"dof_sweep:3": {"seconds": 0.2, "horizon": 3, "preset": "long", "torque_limits": [1, 2],
                            "true": {"rms_tracking": 0.01, "stopped_at_s": None, "fallbacks": 0},
                            "gip": {"rms_tracking": 0.02, "stopped_at_s": None, "fallbacks": 1, "derivatives": "analytic"}}},
    "sources": {"dof_sweep:3": {"experiment": "dof_sweep", "setting": 3, "robot": "panda-3dof", "dof": 3}},
    "timing": {"3": {"gip": {"fit_s": 1.5}, "wall_s": 9.0}},
}


def test_forward_use_views():
    fu = experiments.ForwardUseResults(RESULTS)
    assert fu.setups == fu.closed_loop_setups == fu.mpc_setups == ["dof_sweep:3"]
    ks = fu.k_step("dof_sweep:3")
    assert ks.horizons_s == [0.01, 0.1] and ks.starts == 4 and list(ks.models) == ["true", "gip"]
    assert ks.models["gip"].median == [4, None] and ks.models["gip"].ok
    cl = fu.closed_loop("dof_sweep:3")
    assert cl.segments == 2 and cl.controller == "computed torque" and cl.models["gip"].rms_tracking is None
    assert cl.models["true"].final_distance_median is None  # a field the results lack reads as None
    mpc = fu.mpc("dof_sweep:3")
    assert mpc.horizon == 3 and mpc.controllers == ["gip"] and mpc.models["gip"].derivatives == "analytic"
    src = fu.source("dof_sweep:3")
    assert (src.experiment, src.setting, src.dof) == ("dof_sweep", 3, 3)
    assert experiments.fit_seconds(RESULTS, 3, "gip") == 1.5
    assert experiments.fit_seconds(RESULTS, "3", "se") is None


def test_views_name_what_is_missing():
    fu = experiments.ForwardUseResults(RESULTS)
    with pytest.raises(ValueError, match="no mpc results for setup 'ur10:5'; there are \\['dof_sweep:3'\\]"):
        fu.mpc("ur10:5")
    with pytest.raises(ValueError, match="reads forward_use results; these are 'dof_sweep'"):
        experiments.ForwardUseResults({"experiment": "dof_sweep", "rmse": {}})
    with pytest.raises(ValueError, match="horizons_s"):
        experiments.KStep.of({"gip": {"median": [1]}})
    with pytest.raises(ValueError, match="a mapping"):
        experiments.KStep.of([1, 2])
    with pytest.raises(ValueError, match="no timing for setting 5"):
        experiments.fit_seconds(RESULTS, 5, "gip")
    with pytest.raises(ValueError, match="no 'timing' block"):
        experiments.fit_seconds({}, 5, "gip")


def test_a_real_robot_kstep_block():
    block = {"horizons_s": [0.001, 0.1], "steps": [1, 100], "starts": 4,
             "nominal": {"median": [1, 2], "stopped": [0, 0], "status": "ok"},
             "gip": {"status": "failed: singular"}}
    ks = experiments.KStep.of(block)
    assert ks.steps == [1, 100] and ks.models["nominal"].ok and not ks.models["gip"].ok


def test_plot_closed_loop_and_by_dof():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    errors = {"cl_true_dof_sweep:3": np.array([[1.0, 2.0], [3.0, 4.0]]), "cl_gip_dof_sweep:3": np.array([[1.0, np.nan]] * 2)}
    fig = experiments.plot_closed_loop(errors, ["dof_sweep:3"], ["true", "gip"])
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), [2.0, 3.0])  # the median over segments
    assert np.isinf(fig.axes[0].lines[1].get_ydata()[1])  # a stopped segment counts as an infinite error
    with pytest.raises(ValueError, match="no closed-loop errors of model 'se'"):
        experiments.plot_closed_loop(errors, ["dof_sweep:3"], ["se"])
    res = {"config": {"settings": [2, 3], "estimators": ["se_fd", "gip"]},
           "rmse": {"gip": {"2": 0.1, "3": 0.2}},
           "acc_error_clean": {e: {"2": {"median": 1.0}, "3": {"median": 2.0}} for e in ("se_fd", "gip")}}
    fig = experiments.plot_by_dof(res, highlight=("gip",))
    assert len(fig.axes[0].lines) == 1 and len(fig.axes[1].lines) == 2  # SE_FD has no torque model
    assert fig.axes[1].lines[1].get_linewidth() == 2.0
    with pytest.raises(ValueError, match="dof_sweep"):
        experiments.plot_by_dof({"config": {}})
    plt.close("all")
