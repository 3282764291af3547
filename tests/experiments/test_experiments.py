"""The experiment runner: cache hits and misses, resumption, schema, CLI, profiles."""
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import i2f_tutorial
from i2f_tutorial import experiments, inverse2forward
from i2f_tutorial.experiments import cache, data_efficiency, dof_sweep, profiles, scoring

from conftest import TINY_KNOBS
TINY = profiles.ExperimentConfig(robot="panda", settings=(2, 3), train_duration=0.8, test_duration=0.4,
                                 inverse=TINY_KNOBS, forward=TINY_KNOBS)


class Counter:
    """Wraps scoring.fit_estimators (what Experiment.score_setting calls) and counts (and optionally fails) its calls."""

    def __init__(self, monkeypatch, module=scoring, fail_on=None):
        self.calls = []
        self.fail_on = fail_on
        real = module.fit_estimators

        def wrapped(robot, train, cfg, **kw):
            self.calls.append(robot.dof)
            if self.fail_on is not None and len(self.calls) == self.fail_on:
                raise KeyboardInterrupt("simulated interruption")
            return real(robot, train, cfg, **kw)

        monkeypatch.setattr(module, "fit_estimators", wrapped)


def _tiny(tmp_path, **kw):
    return dof_sweep.run(config=kw.pop("config", TINY), out=tmp_path / "run", progress=False, figures=False, **kw)


# ---------------------------------------------------------------------------- cache
def test_second_call_loads_without_recomputing(tmp_path, monkeypatch):
    c = Counter(monkeypatch)
    first = _tiny(tmp_path)
    assert first.computed == [2, 3] and not first.from_cache and c.calls == [2, 3]
    second = _tiny(tmp_path)
    assert second.from_cache and second.computed == [] and c.calls == [2, 3]
    assert second.results == first.results
    np.testing.assert_array_equal(second.error("gip", 3), first.error("gip", 3))
    # a subset of the settings: assembled from the per-setting files, still nothing computed
    third = _tiny(tmp_path, dofs=[3])
    assert third.computed == [] and third.loaded == [3] and c.calls == [2, 3]
    assert list(third.results["rmse"]["se"]) == ["3"]


def test_changed_setting_or_version_is_a_miss(tmp_path, monkeypatch):
    c = Counter(monkeypatch)
    cfg = TINY.replace(settings=(2,))
    _tiny(tmp_path, config=cfg)
    again = _tiny(tmp_path, config=cfg.replace(noise_std=0.02))
    assert again.computed == [2] and len(c.calls) == 2
    knobs = _tiny(tmp_path, config=cfg.replace(inverse={**TINY_KNOBS, "iterations": 3}))
    assert knobs.computed == [2] and len(c.calls) == 3
    # a changed default of the models (not set by the profile) is a miss too
    real = scoring.effective_knobs
    monkeypatch.setattr(scoring, "effective_knobs", lambda c: {**real(c), "gip": {**real(c)["gip"], "noise_floor": 1e-3}})
    default = _tiny(tmp_path, config=cfg)
    assert default.computed == [2] and len(c.calls) == 4
    monkeypatch.setattr(scoring, "effective_knobs", real)
    assert _tiny(tmp_path, config=cfg).computed == [] and len(c.calls) == 4
    monkeypatch.setattr(i2f_tutorial, "__version__", "0.0.0-test")
    new_version = _tiny(tmp_path, config=cfg)
    assert new_version.computed == [2] and len(c.calls) == 5
    assert new_version.results["version"] == "0.0.0-test"


def test_interrupted_run_resumes_and_leaves_no_partial_results(tmp_path, monkeypatch):
    Counter(monkeypatch, fail_on=2)
    with pytest.raises(KeyboardInterrupt):
        _tiny(tmp_path)
    folder = tmp_path / "run"
    assert not (folder / "results.json").exists()
    assert len(list((folder / "settings").glob("dof2-*.json"))) == 1
    assert not list((folder / "settings").glob("dof3-*"))
    assert not list(folder.rglob(".*tmp*")), "temporary files left behind"
    c = Counter(monkeypatch)
    resumed = _tiny(tmp_path)
    assert c.calls == [3] and resumed.computed == [3] and resumed.loaded == [2]
    assert json.loads((folder / "results.json").read_text())["key"] == resumed.results["key"]


def test_default_folder_in_cache_root(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.ENV_VAR, str(tmp_path / "root"))
    assert cache.cache_root() == tmp_path / "root"
    run = dof_sweep.run("smoke", config=TINY.replace(settings=(2,)), progress=False, figures=False)
    assert run.folder.parent == tmp_path / "root" / "dof_sweep" and run.folder.name.startswith("smoke-")
    monkeypatch.delenv(cache.ENV_VAR)
    assert cache.cache_root().name == "i2f-tutorial"


def test_atomic_writes(tmp_path):
    p = cache.write_json(tmp_path / "a.json", {"x": np.float64(1.5), "y": np.arange(3), "z": float("nan")})
    assert json.loads(p.read_text()) == {"x": 1.5, "y": [0, 1, 2], "z": None}
    cache.write_npz(tmp_path / "b.npz", {"e": np.ones((2, 3))})
    assert cache.read_npz(tmp_path / "b.npz")["e"].shape == (2, 3)
    assert cache.config_key({"a": 1, "b": [1, 2]}) == cache.config_key({"b": (1, 2), "a": 1})
    assert cache.config_key({"a": 1}) != cache.config_key({"a": 2})
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.json", "b.npz"]
    # a label with a dot (2.5 s of data) keeps its key in the file name
    store = cache.SettingStore(tmp_path / "run", {"a": 1})
    (j1, n1), (j2, _) = store.paths("s2.5", 2.5), store.paths("s2.7", 2.7)
    assert j1 != j2 and j1.name.startswith("s2.5-") and j1.suffix == ".json" and n1.suffix == ".npz"


# ---------------------------------------------------------------------------- smoke profile end to end
def _check_stats(entry, with_b):
    assert set(entry) >= {"median", "p90", "not_pd"}
    assert 0 <= entry["median"] <= entry["p90"]
    if with_b:
        assert isinstance(entry["not_pd"], int) and entry["not_pd"] >= 0
    else:
        assert entry["not_pd"] is None


@pytest.fixture(scope="module")
def smoke_dof(tmp_path_factory):
    return dof_sweep.run("smoke", out=tmp_path_factory.mktemp("dof"), progress=False)


@pytest.fixture(scope="module")
def smoke_eff(tmp_path_factory):
    return data_efficiency.run("smoke", out=tmp_path_factory.mktemp("eff"), progress=False)


def test_smoke_dof_sweep_schema(smoke_dof):
    cfg = profiles.get_profile("smoke").experiment("dof_sweep")
    r = json.loads((smoke_dof.folder / "results.json").read_text())
    dofs = [str(d) for d in cfg.settings]
    for name in ("se", "gip"):
        assert list(r["rmse"][name]) == dofs
        assert all(isinstance(v, float) and v > 0 for v in r["rmse"][name].values())
        assert [len(r["rmse_per_joint"][name][d]) for d in dofs] == [int(d) for d in dofs]
    for name in ("se_fd", "se", "gip"):
        assert list(r["acc_error"][name]) == dofs
        for d in dofs:
            _check_stats(r["acc_error"][name][d], with_b=name != "se_fd")
    assert r["paper_rmse"]["gip"]["5"] == 0.0413 and r["profile"] == "smoke"
    assert all(r["timing"][d]["wall_s"] > 0 for d in dofs)
    assert r["version"] == i2f_tutorial.__version__ and r["config"]["settings"] == list(cfg.settings)
    z = np.load(smoke_dof.folder / "errors.npz")
    for d in cfg.settings:
        assert z[f"gip_{d}"].shape == (round(cfg.test_duration * cfg.rate), d)
        # the stored statistics are those of the stored error modules
        np.testing.assert_allclose(np.median(z[f"se_fd_{d}"]), r["acc_error"]["se_fd"][str(d)]["median"], rtol=1e-5)
    assert (smoke_dof.folder / "figures" / "error_distribution.png").stat().st_size > 10_000


def test_smoke_saved_model_reproduces_errors(smoke_dof, panda3):
    cfg = smoke_dof.config
    robot = panda3
    assert smoke_dof.robot(3).name == robot.name and smoke_dof.robot(3).dof == 3
    _, test = experiments.datasets(cfg, robot)
    np.testing.assert_array_equal(cfg.datasets(robot)[1].tau, test.tau)
    gip = smoke_dof.load_model("gip", 3)
    qdd = inverse2forward.forward_dynamics(gip, test.q, test.qd, test.tau, warn=False)  # not-PD: counted in results
    np.testing.assert_allclose(np.abs(qdd - test.qdd), smoke_dof.error("gip", 3), rtol=1e-4, atol=1e-6)
    tau_hat = gip.predict(test.q, test.qd, test.qdd)
    rmse = np.sqrt(np.mean((tau_hat - test.tau_true) ** 2))
    assert rmse == pytest.approx(smoke_dof.results["rmse"]["gip"]["3"], rel=1e-9)
    with pytest.raises(ValueError):
        smoke_dof.load_model("nn", 3)


def test_smoke_data_efficiency_schema(smoke_eff):
    cfg = profiles.get_profile("smoke").experiment("data_efficiency")
    r = json.loads((smoke_eff.folder / "results.json").read_text())
    secs = [str(s) for s in cfg.settings]
    for name in ("se_fd", "se", "gip"):
        assert list(r["median"][name]) == secs
        assert all(len(v) == 6 and all(x >= 0 for x in v) for v in r["median"][name].values())
    for name in ("se", "gip"):
        assert all(isinstance(r["singular"][name][s], int) for s in secs)
        assert all(isinstance(r["not_pd"][name][s], int) for s in secs)
    assert set(r["match"]) >= {"per_joint", "all_joints", "pooled", "reference_seconds"}
    assert r["paper_seconds_to_match"] == 30 and len(r["noise_floor"]["median"]) == 6
    assert all(r["timing"][s]["wall_s"] > 0 for s in secs)
    assert (smoke_eff.folder / "figures" / "data_efficiency.png").is_file()
    assert smoke_eff.load_model("se_fd", max(cfg.settings)).n == 6
    # a setting as results.json keys it works too
    np.testing.assert_array_equal(smoke_eff.error("gip", secs[0]), smoke_eff.error("gip", cfg.settings[0]))
    # the smallest and the largest seconds keep their models (chapter 6 uses both), no other
    assert set(smoke_eff.model_dirs) == {min(cfg.settings), max(cfg.settings)}
    assert smoke_eff.load_model("gip", min(cfg.settings)).n == 6
    assert experiments.DataEfficiency().model_settings(cfg.replace(settings=(10, 20, 30))) == (10, 30)
    with pytest.raises(FileNotFoundError):
        smoke_eff.load_model("se_fd", 2.5)


def test_seconds_to_match_oracle():
    med = {"se_fd": {"10": [5.0, 5.0], "20": [4.0, 3.0]},
           "gip": {"10": [6.0, 2.0], "20": [3.9, 2.0]}}
    res = {"median": med, "median_all": {"se_fd": {"10": 5.0, "20": 3.5}, "gip": {"10": 4.0, "20": 2.9}}}
    m = experiments.seconds_to_match(res)
    assert m["per_joint"] == [20, 10] and m["all_joints"] == 20 and m["pooled"] == 20 and m["reference_seconds"] == 20
    assert experiments.seconds_to_match(res, at=10)["per_joint"] == [20, 10]
    res["median"]["se_fd"]["10"] = [1.0, 5.0]
    m = experiments.seconds_to_match(res, at=10)
    assert m["per_joint"] == [None, 10] and m["all_joints"] is None
    with pytest.raises(ValueError):
        experiments.seconds_to_match(res, estimator="nn")


def test_rmse_table_shows_paper_and_ratio():
    res = {"rmse": {"se": {"2": 0.0202}, "gip": {"2": 0.0016}}}
    table = experiments.rmse_table(res)
    assert "0.0101" in table and "2.00" in table and "1.00" in table
    assert experiments.PAPER_TABLE1["se"][4] == 0.2282


# ---------------------------------------------------------------------------- profiles and bad input
def test_profiles_and_bad_names(monkeypatch, tmp_path):
    monkeypatch.setenv("I2F_SMOKE", "1")
    assert profiles.get_profile().name == "smoke"
    monkeypatch.setenv("I2F_SMOKE", "0")
    monkeypatch.delenv("I2F_PROFILE", raising=False)
    assert profiles.get_profile().name == "book"  # the default full size: make book's
    monkeypatch.setenv("I2F_PROFILE", "paper")
    paper = profiles.get_profile()
    assert paper.name == "paper"
    dof, eff = paper.experiment("dof_sweep"), paper.experiment("data-efficiency")
    assert dof.settings == (2, 3, 4, 5) and eff.settings == tuple(range(10, 101, 10))
    assert dof.train_duration == 100.0 and dof.noise_std == 0.01
    assert dof.estimators == eff.estimators == ("se_fd", "se", "gip")
    with pytest.raises(ValueError, match="profile"):
        profiles.get_profile("huge")
    with pytest.raises(ValueError, match="profile"):
        dof_sweep.run("huge", out=tmp_path)
    with pytest.raises(ValueError, match="robot"):
        dof_sweep.run(config=TINY.replace(robot="nao"), out=tmp_path)
    with pytest.raises(ValueError, match="robot"):
        data_efficiency.run(config=profiles.get_profile("smoke").experiment("data_efficiency").replace(robot="nao"),
                            out=tmp_path)
    with pytest.raises(ValueError, match="DoF"):
        dof_sweep.run(config=TINY, dofs=[2, 9], out=tmp_path)
    with pytest.raises(ValueError, match="exceed"):
        data_efficiency.run("smoke", seconds=[2, 400], out=tmp_path)
    with pytest.raises(ValueError, match="device"):
        dof_sweep.run(config=TINY, device="tpu", out=tmp_path)
    with pytest.raises(ValueError, match="experiment"):
        experiments.run("flying", out=tmp_path)
    with pytest.raises(ValueError, match="knobs"):
        dof_sweep.run(config=TINY.replace(inverse={"bogus_knob": 1}), out=tmp_path)
    with pytest.raises(ValueError, match="seeds?"):
        dof_sweep.run(config=TINY.replace(test_seed=TINY.train_seed), out=tmp_path)
    assert not list(tmp_path.iterdir()), "a rejected configuration must not write anything"


# ---------------------------------------------------------------------------- CLI
def test_cli_help_subprocess():
    out = subprocess.run([sys.executable, "-m", "i2f_tutorial.experiments", "--help"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and "dof-sweep" in out.stdout and "data-efficiency" in out.stdout


def test_cli_tiny_run(tmp_path, capsys, monkeypatch):
    from i2f_tutorial.experiments.__main__ import main

    with pytest.raises(SystemExit) as e:
        main(["dof-sweep", "--help"])
    assert e.value.code == 0 and "--profile" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["dof-sweep", "--profile", "huge"])
    assert e.value.code == 2
    smoke = profiles.PROFILES["smoke"]
    monkeypatch.setitem(profiles.PROFILES, "smoke", profiles.Profile("smoke", {**smoke.experiments, "dof_sweep": TINY}))
    args = ["dof-sweep", "--dof", "2", "--profile", "smoke", "--out", str(tmp_path / "cli"), "--no-progress", "--no-figures"]
    assert main(args) == 0
    r = json.loads((tmp_path / "cli" / "results.json").read_text())
    assert list(r["rmse"]["gip"]) == ["2"] and "loaded" in capsys.readouterr().out
    assert main(args) == 0 and "loaded from cache" in capsys.readouterr().out
    assert main(["data-efficiency", "--seconds", "500", "--profile", "smoke", "--out", str(tmp_path / "x")]) == 2


# ---------------------------------------------------------------------------- hardening: arguments, CLI, warnings
@pytest.mark.parametrize("call, name", [
    (lambda out: experiments.run_dof_sweep(config=TINY, dofs=2, out=out), "dofs"),
    (lambda out: experiments.run_dof_sweep(config=TINY, dofs="23", out=out), "dofs"),
    (lambda out: experiments.run_data_efficiency("smoke", seconds=30, out=out), "seconds"),
    (lambda out: experiments.run("dof_sweep", config=TINY, settings=3, out=out), "settings"),
    (lambda out: experiments.run_dof_sweep(config=TINY, estimators="gip", out=out), "estimators"),
])
def test_a_single_value_where_a_list_is_expected_is_named(call, name, tmp_path):
    with pytest.raises(TypeError, match=rf"^{name} must be a list, e\.g\. {name}=\["):
        call(tmp_path / "out")
    assert not list(tmp_path.iterdir())


def _cli(capsys, args):
    from i2f_tutorial.experiments.__main__ import main

    code = main(args)
    err = capsys.readouterr().err
    return code, err


def _assert_one_error_line(err, *words):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    assert all(w in lines[0] for w in words), lines[0]


def _writable(folder):
    try:
        (folder / ".probe").write_text("x")
        (folder / ".probe").unlink()
        return True
    except OSError:
        return False


@pytest.fixture
def readonly_dir(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    if _writable(d):  # root ignores the mode bits; sysfs refuses new files even to root
        d.chmod(0o755)
        d = Path("/sys")
        if not d.is_dir() or _writable(d):
            pytest.skip("no read-only folder on this machine")
    yield d
    if d != Path("/sys"):
        d.chmod(0o755)


def test_cli_out_is_checked_before_any_fit(tmp_path, capsys, monkeypatch, readonly_dir):
    c = Counter(monkeypatch)
    smoke = profiles.PROFILES["smoke"]
    monkeypatch.setitem(profiles.PROFILES, "smoke", profiles.Profile("smoke", {**smoke.experiments, "dof_sweep": TINY}))
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    common = ["dof-sweep", "--profile", "smoke", "--no-progress", "--no-figures"]
    code, err = _cli(capsys, common + ["--out", str(a_file)])
    assert code == 2
    _assert_one_error_line(err, str(a_file), "existing file")
    code, err = _cli(capsys, common + ["--out", str(a_file / "sub")])
    assert code == 2
    _assert_one_error_line(err, str(a_file / "sub"), "inside", "existing file")
    code, err = _cli(capsys, common + ["--out", str(readonly_dir)])
    assert code == 2
    _assert_one_error_line(err, "cannot write into the result folder", str(readonly_dir))
    assert c.calls == [], "the folder must be checked before the first fit"
    assert a_file.read_text() == "not a folder"
    with pytest.raises(NotADirectoryError, match="existing file"):
        dof_sweep.run(config=TINY, out=a_file, progress=False)
    with pytest.raises(OSError, match="cannot write into"):
        dof_sweep.run(config=TINY, out=readonly_dir, progress=False)
    assert c.calls == []


def test_cli_errors_are_one_line(tmp_path, capsys, monkeypatch):
    import torch

    c = Counter(monkeypatch)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    out = str(tmp_path / "x")
    code, err = _cli(capsys, ["dof-sweep", "--device", "cuda", "--profile", "smoke", "--out", out])
    assert code == 2
    _assert_one_error_line(err, "cuda", "use device 'cpu'")
    with pytest.raises(ValueError, match="sees no CUDA GPU"):
        dof_sweep.run(config=TINY, device="cuda", out=out)
    code, err = _cli(capsys, ["dof-sweep", "--dof", "9", "--profile", "smoke", "--out", out])
    assert code == 2
    _assert_one_error_line(err, "DoFs")
    with pytest.raises(SystemExit) as e:  # argparse's own usage errors: status 2 as well
        _cli(capsys, ["dof-sweep", "--device", "tpu"])
    assert e.value.code == 2
    assert c.calls == [] and not (tmp_path / "x").exists()


def test_cli_error_subprocess(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    out = subprocess.run([sys.executable, "-m", "i2f_tutorial.experiments", "dof-sweep", "--profile", "smoke",
                          "--out", str(a_file), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and out.stdout == ""
    _assert_one_error_line(out.stderr, "existing file", str(a_file))


class _SingularInverseModel:
    """An 'inverse-dynamics model' whose B̂ is zero everywhere: every sample is singular."""

    def components(self, q, qd):
        T, n = q.shape
        return np.zeros((T, n)), np.zeros((T, n, n)), np.zeros((T, n))

    def predict(self, q, qd, qdd):
        return np.zeros_like(q)


def test_scoring_records_singular_counts_without_warning(panda2):
    from i2f_tutorial import data

    test = data.simulate(panda2, 0.2, seed=2)
    model = _SingularInverseModel()
    with pytest.warns(RuntimeWarning, match="singular"):  # what forward_dynamics does by default
        inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        numbers, _ = scoring.score_estimators({"gip": model}, test)
    assert numbers["gip"]["singular"] == len(test)
