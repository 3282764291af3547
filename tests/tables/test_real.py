"""The tables of chapter 8 (the real logs), built from hand-made ``real_robots`` results."""
import numpy as np
import pytest

from i2f_tutorial import tables


def _acc(v):
    return {"nmse_per_joint": v}


def _setting(split="replay", refs=("acc",)):
    return {
        "split": split, "n_train": 200, "n_test": 48, "dof": 2, "references": list(refs),
        "baselines": {"mean": {"torque": _acc([1.04, 1.7]), "acc": _acc([1.0, 1.0])},
                      "zero_acc": {"acc": _acc([1.0, 1.0])},
                      "nominal": {"torque": _acc([1.57, 46.21]), "acc": _acc([267.0, 1760.4])}},
        "estimators": {
            "gip": {"status": "ok", "torque": _acc([21.93, 34.7]), "acc": _acc([0.977, 1.013]),
                    "acc_all": _acc([4734.0, None]), "acc_logged": _acc([0.979, 1.01]), "not_pd": 48, "singular": 0,
                    "identifiability": {"ratio": [0.0431, 1.26], "determined": [False, True],
                                        "fallback_learned": [True, False]},
                    "by_distance": {"torque": [0.11, None, 27.74]}},
            "delan": {"status": "ok", "torque": _acc([1.59, 1.9]), "acc": _acc([0.5, 2.0]), "not_pd": 0,
                      "singular": 0, "identifiability": {"ratio": [0.52, 0.69], "determined": [False, False],
                                                         "fallback_learned": None}},
            "se": {"status": "failed", "error": "Cholesky failed"},
            "se_fd": {"status": "ok", "acc": _acc([0.95, 0.996]), "not_pd": None, "singular": None,
                      "by_distance": {"torque": None, "acc": [0.5, 0.6, 0.7]}},
        },
        "excitation": {"inertial_std": [1.2234, 0.000201], "torque_std": [9.37, 4.111]},
        "kstep": {"horizons_s": [0.008, 0.096], "starts": 4, "steps": [1, 12],
                  "nominal": {"median": [0.076, 14.51], "stopped": [0.0, 0.0], "status": "ok"},
                  "zero_acc": {"median": [2.11e-05, 0.000253], "stopped": [0.0, 0.0], "status": "ok"},
                  "gip": {"median": [0.0123, None], "stopped": [0.0, 0.25], "status": "ok"},
                  "se": {"status": "failed"}},
    }


@pytest.fixture
def results():
    novel = _setting("novel")
    del novel["kstep"]
    panda = _setting(refs=("acc",))
    panda["estimators"]["gip"]["by_distance"] = {"torque": [0.167, 0.907, 1.95]}
    ur20 = _setting(refs=("acc", "acc_logged"))
    ur20["estimators"]["gip"]["by_distance"] = {"torque": [1.0, 2.0, 3.0]}
    return {"settings": {"panda:2": panda, "ur10:20": ur20, "ur10:8": _setting(refs=("acc", "acc_logged")),
                         "ur10:novel": novel},
            "torque_nmse": {}, "acc_nmse": {}}


def test_real_nmse_torque_and_acc_tables(results):
    t = tables.real_nmse(results, "ur10:8", "torque")
    assert t.header == ["estimator", "joint 1", "joint 2", "median"]
    assert t.caption == ("**ur10:8** (replay split; 200 training samples, 48 test samples): torque nMSE per joint")
    rows = {r[0]: r for r in t.rows}
    assert rows["training-target mean"] == ["training-target mean", "1.04", "1.7", "1.37"]
    assert rows["nominal model (RNEA / ABA)"][1:] == ["1.57", "46.2", "23.9"]
    assert rows["GIP (I2F)"] == ["GIP (I2F)", "21.9", "34.7", "28.3"]
    assert rows["SE (I2F)"] == ["SE (I2F)", "failed", "failed", "Cholesky failed"]
    assert "zero acceleration" not in rows  # no torque
    acc = tables.real_nmse(results, "ur10:novel", "acc")
    assert acc.header[-2:] == ["not PD", "singular"]
    assert acc.caption.startswith("**ur10:novel** (novel split: no test state replays a training state; ")
    assert acc.caption.endswith("q̈ nMSE per joint, the default call")
    rows = {r[0]: r for r in acc.rows}
    assert rows["GIP (I2F)"] == ["GIP (I2F)", "0.977", "1.01", "0.995", "48", "0"]
    assert rows["SE_FD"][-2:] == ["", ""]
    allj = {r[0]: r for r in tables.real_nmse(results, "ur10:8", "acc_all").rows}
    assert allj["GIP (I2F)"][1:4] == ["4.73e+03", "n/a", "4.73e+03"]
    with pytest.raises(ValueError, match="what must be one of"):
        tables.real_nmse(results, "ur10:8", "velocity")
    with pytest.raises(ValueError, match="unknown setting 'ur10:9'"):
        tables.real_nmse(results, "ur10:9")
    with pytest.raises(ValueError, match="real_robots"):
        tables.real_nmse({"k_step": {}}, "ur10:8")


def test_real_nmse_tables_follow_the_references(results):
    ur = tables.real_nmse_tables(results, "ur10:8")
    assert [t.caption.rsplit(": ", 1)[1] for t in ur] == [
        "torque nMSE per joint", "q̈ nMSE per joint, the default call",
        "q̈ nMSE per joint, the solve on every joint (bounded repair)",
        "q̈ nMSE per joint (logged q̈), the default call"]
    assert len(tables.real_nmse_tables(results, "panda:2")) == 3  # no logged q̈
    with pytest.raises(ValueError, match="unknown setting"):
        tables.real_nmse_tables(results, "kuka:3")


def test_real_identifiability_cells(results):
    t = tables.real_identifiability(results, "ur10:8", ["gip", "delan", "pc_ls"], floor=[267.4, 1.08e9])
    assert t.header == ["joint", "std of B(q) q̈ (N·m)", "std of τ (N·m)", "inertia floor", "GIP (I2F)",
                        "DeLaN (I2F)", "PC-LS (rigid body + friction, LMI)"]
    assert t.rows[0] == ["1", "1.22", "9.37", "267", "0.043 → kNN; 0.977", "0.52 → 0; 0.5", "—"]
    assert t.rows[1] == ["2", "0.000201", "4.11", "1.08e+09", "1.3 ✓; 1.01", "0.69 → 0; 2", "—"]
    assert t.caption.startswith("**ur10:8**: per joint, the nominal inertial torque's spread")
    assert tables.real_identifiability(results, "ur10:8", ["gip"]).rows[0][3] == "—"  # no floor
    with pytest.raises(ValueError, match="unknown estimator 'gp'"):
        tables.real_identifiability(results, "ur10:8", ["gp"])
    with pytest.raises(ValueError, match="one value per joint"):
        tables.real_identifiability(results, "ur10:8", ["gip"], floor=[1.0])
    with pytest.raises(TypeError, match="sequence of estimator names"):
        tables.real_identifiability(results, "ur10:8", "gip")


def test_real_repair_effects_scores_each_solve():
    ref = np.array([[1.0, 0.0], [-1.0, 2.0]])  # each joint's variance is 1
    qdd = ref + np.array([1.0, 2.0])  # squared errors 1 and 4: nMSE 1 and 4, median 2.5
    plain = qdd / 2  # the repaired q̈ twice the unrepaired one on every state
    t = tables.real_repair_effects([("ur10:8", "GIP (I2F)", "'clip'", qdd, plain, ref),
                                    ("ur10:8", "GIP (I2F)", "'nominal'", ValueError("B̂ is singular"), plain, ref),
                                    ("ur10:8", "GIP (I2F)", "False", qdd * np.nan, plain, ref)])
    assert t.header == ["setting", "estimator", "repair", "q̈ nMSE (median over joints)", "median size ratio",
                        "largest size ratio"]
    assert t.rows[0] == ["ur10:8", "GIP (I2F)", "'clip'", "2.5", "2", "2"]
    assert t.rows[1] == ["ur10:8", "GIP (I2F)", "'nominal'", "failed: B̂ is singular", "", ""]
    assert t.rows[2][3:] == ["nan", "nan", "nan"]  # a solve that blew up shows as such
    with pytest.raises(ValueError, match=r"must all be \(T, n\)"):
        tables.real_repair_effects([("ur10:8", "GIP (I2F)", "'clip'", qdd, plain, ref[:1])])
    with pytest.raises(TypeError, match="must be \\(setting, estimator, repair"):
        tables.real_repair_effects([("ur10:8", qdd)])


def test_real_error_by_distance_orders_settings(results):
    t = tables.real_error_by_distance(results, ("gip", "se_fd"))
    assert t.header == ["setting", "estimator", "distance quantile bin 1", "distance quantile bin 2",
                        "distance quantile bin 3"]
    # UR10 first, by training length (8 before 20), the novel split last; se_fd has no torque curve
    assert [r[0] for r in t.rows] == ["ur10:8", "ur10:20", "ur10:novel", "panda:2"]
    assert t.rows[0] == ["ur10:8", "GIP (I2F)", "0.11", "–", "27.7"]
    assert t.rows[3] == ["panda:2", "GIP (I2F)", "0.167", "0.907", "1.95"]
    acc = tables.real_error_by_distance(results, ["se_fd"], "acc")
    assert acc.rows[0] == ["ur10:8", "SE_FD", "0.5", "0.6", "0.7"]
    assert tables.real_error_by_distance(results, ["delan"]).header == ["setting", "estimator"]
    with pytest.raises(ValueError, match="what must be"):
        tables.real_error_by_distance(results, ["gip"], "jerk")
    with pytest.raises(ValueError, match="unknown estimator"):
        tables.real_error_by_distance(results, ["gipp"])


def test_real_k_step_table(results):
    t = tables.real_k_step(results, "ur10:8")
    assert t.header == ["model", "0.008 s", "0.096 s", "stopped at the longest"]
    assert t.rows == [["nominal model (RNEA / ABA)", "0.076", "14.5", "0 %"],
                      ["zero acceleration", "2.11e-05", "0.000253", "0 %"],
                      ["GIP (I2F)", "0.0123", "stopped", "25 %"]]  # the failed SE is left out
    with pytest.raises(ValueError, match="no k-step rollouts"):
        tables.real_k_step(results, "ur10:novel")
    with pytest.raises(ValueError, match="unknown setting"):
        tables.real_k_step(results, "ur10")


def test_real_identifiability_marks_the_fallback_serving_each_joint(results):
    import copy

    res = copy.deepcopy(results)
    idn = res["settings"]["ur10:8"]["estimators"]["gip"]["identifiability"]
    idn["fallback_served"] = ["se_fd", None]
    t = tables.real_identifiability(res, "ur10:8", ["gip"])
    assert t.rows[0][4] == "0.043 → SE_FD; 0.977"
    assert t.rows[1][4] == "1.3 ✓; 1.01"
    idn["fallback_served"] = ["zero", None]
    assert tables.real_identifiability(res, "ur10:8", ["gip"]).rows[0][4] == "0.043 → 0; 0.977"


def test_real_kernel_guard_names_the_joints_served_by_se(results):
    results["settings"]["ur10:8"]["estimators"]["gip"]["joint_kernels"] = ["se", "gip"]
    t = tables.real_kernel_guard(results, ["gip", "delan", "se"])
    header, rows = t
    assert header == ["setting", "GIP (I2F)", "DeLaN (I2F)", "SE (I2F)"]
    by = {r[0]: r[1:] for r in rows}
    assert by["ur10:8"] == ["1", "none", "—"] and by["panda:2"] == ["none", "none", "—"] and "SE" in t.caption
    with pytest.raises(TypeError):
        tables.real_kernel_guard(results, "gip")
    with pytest.raises(ValueError, match="unknown estimator"):
        tables.real_kernel_guard(results, ["nope"])
    with pytest.raises(ValueError, match="real_robots"):
        tables.real_kernel_guard({"rows": []})


def test_inertia_floor_is_the_lowest_floor_over_the_torque_models(results):
    results["inertia_floor"] = {"ur10": {"gip": {"8": [3.0, 0.5]}, "ls": {"8": [2.0, None], "20": [9.0, 9.0]}}}
    assert tables.inertia_floor(results, "ur10:8") == [2.0, 0.5]
    assert tables.inertia_floor(results, "panda:2") is None
    with pytest.raises(ValueError, match="<log>:<seconds>"):
        tables.inertia_floor(results, "ur10")


def test_real_claims_are_computed_from_the_results(results):
    results["inertia_floor"] = {"ur10": {"gip": {"8": [3.0, 0.5]}}}
    per = lambda v: {"8": v, "20": v}  # noqa: E731  (both replay lengths of the UR10)
    results["acc_nmse"] = {"ur10": {"gip": {"8": [0.5, 0.7], "20": [2.0, 2.0]}, "se_fd": per([1.0, 1.0]),
                                    "baseline:zero_acc": per([1.0, 1.0])}}
    results["torque_nmse"] = {"ur10": {"gip": {"8": [0.2, 0.4], "20": [4.0, 6.0]}, "se": per([1.0, 1.0]),
                                       "ls": per([2.0, 2.0]), "baseline:mean": per([1.1, 1.3]),
                                       "baseline:nominal": per([9.0, 9.0]), "baseline:nearest": per([1.5, 1.5])}}
    text = tables.real_claims(results, ["ur10:8"])
    lines = text.splitlines()
    assert ("* **I2F with GIP against SE_FD on q̈ (ur10)**: GIP better on 1 of 2 training lengths; at 20 s GIP's q̈ "
            "nMSE 2, SE_FD's 1, zero acceleration 1.") in lines
    assert "* **GIP's worst training length (ur10)**: 20 s, torque nMSE 5 (nearest training sample 1.5, LS 2)." in lines
    assert ("* **Joints no Inverse2Forward can predict with these torques (ur10:8)**: 1 (inertia floor above 1; floors "
            "3, 0.5).") in lines
    assert any(line.startswith("* **SE_FD against kNN_FD") for line in lines) is False  # no kNN_FD in this setting
    with pytest.raises(TypeError):
        tables.real_claims(results, "ur10:8")
    with pytest.raises(ValueError, match="unknown setting"):
        tables.real_claims(results, ["ur10:99"])
