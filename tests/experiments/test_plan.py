"""The book profile, the book's list of runs and ``make reproduce`` (experiments.plan, runmode.profile)."""
from __future__ import annotations

import io

import pytest

from i2f_tutorial import book, experiments, runmode
from i2f_tutorial.experiments import __main__ as cli
from i2f_tutorial.experiments import plan, profiles
from i2f_tutorial.experiments.runner import RunRequest


# ---------------------------------------------------------------------------- the switches
def test_profile_switch(monkeypatch):
    monkeypatch.setenv("I2F_SMOKE", "1")
    monkeypatch.setenv("I2F_PROFILE", "paper")
    assert runmode.profile() == "smoke"  # the tests' switch wins
    monkeypatch.setenv("I2F_SMOKE", "0")
    assert runmode.profile() == "paper"
    monkeypatch.delenv("I2F_PROFILE")
    assert runmode.profile() == "book"
    assert runmode.pick(1, 2, paper=3) == 2 and runmode.pick(1, 2) == 2
    monkeypatch.setenv("I2F_PROFILE", "Paper ")
    assert runmode.pick(1, 2, paper=3) == 3 and runmode.pick(1, 2) == 2
    monkeypatch.setenv("I2F_PROFILE", "huge")
    with pytest.raises(ValueError, match="I2F_PROFILE must be one of book, paper"):
        runmode.profile()


def test_device_switch(monkeypatch):
    monkeypatch.delenv("I2F_DEVICE", raising=False)
    assert runmode.device() == "cpu"
    monkeypatch.setenv("I2F_DEVICE", "CUDA")
    assert runmode.device() == "cuda"
    monkeypatch.setenv("I2F_DEVICE", "tpu")
    with pytest.raises(ValueError, match="I2F_DEVICE must be cpu or cuda"):
        runmode.device()


# ---------------------------------------------------------------------------- the book profile
def test_book_profile_shares_the_paper_experiments():
    book_p, paper = profiles.PROFILES["book"], profiles.PROFILES["paper"]
    for name in ("dof_sweep", "data_efficiency"):
        assert book_p.experiment(name) is paper.experiment(name)  # the paper's sizes, exactly
        assert book_p.label(name) == "paper"
        assert book_p.label(name, paper.experiment(name).replace(settings=(2,))) == "paper"  # settings aside
        # a study at book size, or other estimators on the same data, is the book's own
        assert book_p.label(name, book_p.seed_study(name)) == "book"
        assert book_p.label(name, paper.experiment(name).replace(estimators=("lip",))) == "book"
    # a derived experiment on a subset of the paper's setups shares the paper's folder
    assert book_p.label("uncertainty") == "paper"
    assert set(book_p.experiment("uncertainty").settings) < set(paper.experiment("uncertainty").settings)
    for name in ("model_mismatch", "large_data", "real_robots"):
        assert book_p.label(name) == "book"
    assert max(book_p.experiment("large_data").settings) == 100_000
    assert paper.label("dof_sweep") == "paper" and profiles.PROFILES["smoke"].label("dof_sweep") == "smoke"


def test_book_profile_is_smaller_than_the_paper():
    book_p, paper = profiles.PROFILES["book"], profiles.PROFILES["paper"]
    for name in ("dof_sweep", "data_efficiency"):
        b, p = book_p.seed_study(name), paper.seed_study(name)
        assert b.seeds == p.seeds  # the same statistics, on less data
        assert b.train_duration * max(b.settings) <= p.train_duration * max(p.settings)
        assert b.inverse["n_subset"] < p.inverse["n_subset"]
    assert book_p.study("lagrangian", "dof_sweep").train_duration < paper.study("lagrangian", "dof_sweep").train_duration
    assert paper.study("lagrangian", "dof_sweep") is paper.experiment("dof_sweep") or \
        paper.study("lagrangian", "dof_sweep") == paper.experiment("dof_sweep")
    with pytest.raises(ValueError, match="no study 'huge'"):
        book_p.study("huge", "dof_sweep")


def test_an_experiment_without_a_book_configuration_runs_the_papers():
    class Toy(experiments.Experiment):
        name = "toy_for_the_book"

    cfg = profiles.ExperimentConfig(robot="panda", settings=(2,), train_duration=3.0, test_duration=2.0)
    try:
        experiments.register_experiment(Toy(), configs={"paper": cfg})
        assert profiles.PROFILES["book"].experiment("toy_for_the_book") is cfg
        assert profiles.PROFILES["book"].label("toy_for_the_book") == "paper"
    finally:
        for d in (profiles.PROFILES["paper"].experiments, profiles.PROFILES["book"].experiments, experiments.EXPERIMENTS):
            d.pop("toy_for_the_book", None)


# ---------------------------------------------------------------------------- the list of runs
@pytest.mark.parametrize("name", ["smoke", "book", "paper"])
def test_book_runs_cover_every_experiment_once(name):
    runs = experiments.book_runs(name)
    prof = profiles.PROFILES[name]
    assert {r.experiment for r in runs} == set(prof.experiments)
    keys = [(r.experiment, repr(r.config), r.workers) for r in runs]
    assert len(keys) == len(set(keys))
    derived = [i for i, r in enumerate(runs) if isinstance(experiments.get_experiment(r.experiment),
                                                            experiments.DerivedExperiment)]
    sources = [i for i, r in enumerate(runs) if r.experiment in ("dof_sweep", "data_efficiency") and not r.config.seeds
               and r.config == prof.experiment(r.experiment)]
    assert max(sources) < min(derived)  # the sources first
    titles = [r.title for r in runs]
    assert "dof_sweep seeds" in titles and "data_efficiency low noise" in titles
    assert all(r.chapter in range(1, 11) for r in runs)


def test_lagrangian_configs_are_chapter_9s():
    # the smoke profile's comparisons, as chapter 9 built them before they moved here (same cache keys)
    smoke = profiles.PROFILES["smoke"]
    lag = {"n_subset": 40, "lbfgs_iterations": 10}
    delan = {"iterations": 40, "hidden": (16, 16), "batch_size": 128}
    c = experiments.lagrangian_configs("smoke")
    dof = smoke.experiment("dof_sweep")
    assert c["dof_sweep_base"] == dof
    assert c["dof_sweep"] == dof.replace(estimators=("lip", "lse", "delan"),
                                         estimator_knobs={"lip": lag, "lse": lag, "delan": delan})
    de = smoke.experiment("data_efficiency")
    assert c["data_efficiency"] == de.replace(estimators=("lip", "lse"), estimator_knobs={"lip": lag, "lse": lag},
                                              settings=(2,))
    real = smoke.experiment("real_robots")
    assert c["real_robots"] == real.replace(estimators=("lip", "lse"),
                                            estimator_knobs={**real.estimator_knobs, "lip": lag, "lse": lag})
    assert c["forward_use"].settings == ("dof_sweep:3",)
    assert c["forward_use"].options["mpc_estimators"] == ("gip", "lip")
    assert experiments.lagrangian_configs("paper")["dof_sweep"].estimator_knobs == {}  # the defaults at full size


# ---------------------------------------------------------------------------- reproduce
def _recorder(calls):
    def run(profile, **kw):
        RunRequest(**kw)  # every keyword is one the runner takes
        calls.append((profile.name, kw["config"]))
        return type("Run", (), {"from_cache": True, "folder": "<folder>"})()
    return run


def test_reproduce_runs_the_list_in_order():
    calls, out = [], io.StringIO()
    done = experiments.reproduce("smoke", run=_recorder(calls), out=out, progress=False)
    assert [c for _, c in calls] == [r.config for r in experiments.book_runs("smoke")] == [r.config for r, _ in done]
    lines = out.getvalue().splitlines()
    n = len(calls)
    assert lines[0].startswith(f"[1/{n}] dof_sweep") and "cached in" in lines[1]
    assert lines[-1].startswith(f"reproduce [smoke]: {n} runs in")
    calls.clear()
    experiments.reproduce("smoke", only=["large-data"], run=_recorder(calls), out=io.StringIO())
    assert [c.settings for _, c in calls] == [profiles.PROFILES["smoke"].experiment("large_data").settings]


@pytest.mark.parametrize("kw, match", [
    ({"scheduler": "bogus"}, "scheduler must be one of"),
    ({"scheduler": "dask://127.0.0.1:1"}, "cannot reach the Dask scheduler"),
    ({"device": "tpu"}, "device must be one of"),
    ({"only": ["huge"]}, "does not run: \\['huge'\\]"),
    ({"workers": 0}, "workers"),
])
def test_reproduce_refuses_before_computing(kw, match):
    calls = []
    with pytest.raises(ValueError, match=match):
        experiments.reproduce("smoke", run=_recorder(calls), out=io.StringIO(), **kw)
    assert calls == []


def test_reproduce_command_line(capsys):
    assert cli.main(["reproduce", "--profile", "book", "--list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert len(listed) == len(experiments.book_runs("book")) and "large_data" in listed[3]
    assert cli.main(["reproduce", "--scheduler", "dask://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot reach the Dask scheduler")
    assert cli.main(["reproduce", "--device", "cuda"] if not __import__("torch").cuda.is_available()
                    else ["reproduce", "--scheduler", "bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")


def test_profile_note():
    run = lambda e, p: type("Run", (), {"experiment": e, "profile": p})()  # noqa: E731
    paper_only = book.profile_note(run("dof_sweep", "paper"))
    assert "`dof_sweep`: the **paper** profile" in paper_only and "make reproduce" not in paper_only
    mixed = book.profile_note(run("dof_sweep", "paper"), run("large_data", "book"), run("uncertainty", "book"))
    assert "`large_data`, `uncertainty`: the **book** profile" in mixed and "`make reproduce`" in mixed
    with pytest.raises(ValueError, match="at least one"):
        book.profile_note()


def _numbers(tree):
    """A results block without its timings (``wall_s_total``, ``median_step_s``, ``timing``, ...) and checksums."""
    if isinstance(tree, dict):
        return {k: _numbers(v) for k, v in tree.items()
                if not (str(k).endswith("_s") or "wall_s" in str(k) or k in ("timing", "integrity"))}
    return [_numbers(v) for v in tree] if isinstance(tree, list) else tree


def test_prefetch_computes_in_one_pool_what_the_runs_then_load(tmp_path, monkeypatch):
    # a source, a derived experiment on it and a seed study: the prefetch computes every setting in one pool
    # of workers (the derived one after its sources); the runs then compute nothing, and their numbers are
    # those of runs made one after another in an empty cache (one torch thread per setting either way)
    runs = [r for r in experiments.book_runs("smoke") if r.title in ("dof_sweep", "forward_use", "dof_sweep seeds")]
    assert len(runs) == 3
    monkeypatch.setenv("I2F_CACHE_DIR", str(tmp_path / "packed"))
    out = io.StringIO()
    n = experiments.prefetch(runs, "smoke", workers=2, progress=False, out=out)
    # dof_sweep 2 + 3 (seed 0 is the single run), seeds 1 and 2 of setting 3, data_efficiency 2 + 3 (forward_use's
    # second source), then forward_use's two setups
    assert n == 2 + 2 + 2 + 2, out.getvalue()
    assert "prefetch [smoke]: 6 settings of 3 runs in 2 processes" in out.getvalue()
    packed = {r.title: experiments.run(r.experiment, "smoke", config=r.config, workers=2, progress=False) for r in runs}
    assert all(not p.computed for p in packed.values())
    assert experiments.prefetch(runs, "smoke", workers=2, progress=False, out=io.StringIO()) == 0  # all cached
    monkeypatch.setenv("I2F_CACHE_DIR", str(tmp_path / "plain"))
    for r in runs:
        plain = experiments.run(r.experiment, "smoke", config=r.config, workers=2, progress=False)
        assert plain.computed and plain.results["key"] == packed[r.title].results["key"]
        for block in ("rmse", "acc_error", "k_step", "per_seed"):
            if block in plain.results:
                assert _numbers(plain.results[block]) == _numbers(packed[r.title].results[block]), (r.title, block)
    assert experiments.prefetch(runs, "smoke", workers=1, progress=False) == 0  # no workers: nothing to pack


def test_map_many_orders_the_groups_costliest_first_and_interleaves_on_request(tmp_path):
    from i2f_tutorial.experiments import get_experiment
    from i2f_tutorial.experiments.executors import ProcessExecutor

    smoke = profiles.PROFILES["smoke"]
    dof, eff = get_experiment("dof_sweep"), get_experiment("data_efficiency")
    groups = [(dof, [(smoke.experiment("dof_sweep"), d, tmp_path, {}, None) for d in (2, 3, 5)]),
              (eff, [(smoke.experiment("data_efficiency"), s, tmp_path, {}, None) for s in (2, 30)])]
    ex = ProcessExecutor(2)
    _, labels = ex._payloads(groups, force=False)
    assert labels == [dof.label(5), dof.label(3), dof.label(2), eff.label(30), eff.label(2)]
    _, labels = ex._payloads(groups, force=False, interleave=True)
    assert labels == [dof.label(5), eff.label(30), dof.label(3), eff.label(2), dof.label(2)]
