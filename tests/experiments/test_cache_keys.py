"""Golden cache keys: the configuration every experiment hashes into its cache key, and its folder name.

``tests/golden/cache_config.json`` was written at commit f6ca469, before the experiments' seams were
redesigned (issue 22): for every registered experiment under every profile, :meth:`Experiment.cache_config`
at one and two torch threads, the folder name ``<profile>-<key>`` and the run key of ``results.json``;
also every seed of each profile's seed study, the combined folder of that study, a ``dtype`` knob as the
CLI sets it and an ``estimator_knobs`` override. A change here orphans every cached result: keep these
equal, or regenerate the file deliberately (``PYTHONPATH=$PWD python tests/experiments/test_cache_keys.py``) and say why.
The library version is replaced by ``<version>`` (a version bump is a deliberate cache miss).
"""
from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

import pytest

from i2f_tutorial import __version__
from i2f_tutorial.estimators import get_estimator
from i2f_tutorial.experiments import EXPERIMENTS, PROFILES, seed_config
from i2f_tutorial.experiments.cache import config_key

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "cache_config.json"


def _unversioned(obj):
    """``obj`` with every ``"version": __version__`` entry replaced by ``"<version>"``."""
    if isinstance(obj, dict):
        return {k: ("<version>" if k == "version" and v == __version__ else _unversioned(v)) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unversioned(v) for v in obj]
    return obj


def _entry(exp, prof_name: str, cfg, threads: int) -> dict:
    base = exp.cache_config(cfg, "cpu", threads=threads)
    prof_name = PROFILES[prof_name].label(exp.name, cfg)  # the book files the paper's configurations as the paper's
    version = getattr(exp, "results_version", 0)
    run_key = config_key({**base, "settings": list(cfg.settings), **({"results_version": version} if version else {})})
    return {"cache_config": _unversioned(base), "folder": f"{prof_name}-{config_key(base)}", "run_key": run_key}


def cases() -> dict:
    """name -> {cache_config, folder, run_key} of every case (see the module docstring)."""
    out = {}
    for prof_name, prof in PROFILES.items():
        for name, exp in EXPERIMENTS.items():
            if name not in prof.experiments:
                continue
            cfg = prof.experiment(name)
            for threads in (1, 2):
                out[f"{name}/{prof_name}/threads{threads}"] = _entry(exp, prof_name, cfg, threads)
            if name in prof.seed_studies:
                study = prof.seed_study(name)
                keys = []
                for s in study.seeds:
                    e = _entry(exp, prof_name, seed_config(study, s), 1)
                    out[f"{name}/{prof_name}/seed_study/seed{s}"] = e
                    keys.append(e["run_key"])
                combined = config_key({"experiment": name, "seeds": list(study.seeds), "runs": keys})
                filed = prof.label(name, study)
                out[f"{name}/{prof_name}/seed_study/combined"] = {"folder": f"{filed}-seeds-{combined}"}
            if not getattr(exp, "default_options", None) and cfg.inverse:  # the CLI's --dtype, models that are fitted
                dt = cfg.replace(inverse={**cfg.inverse, "dtype": "float32"}, forward={**cfg.forward, "dtype": "float32"})
                out[f"{name}/{prof_name}/dtype_float32"] = _entry(exp, prof_name, dt, 1)
                gps = [e for e in cfg.estimators if get_estimator(e).is_gp]  # the last GP: it takes "iterations"
                ek = cfg.replace(estimator_knobs={gps[-1]: {"iterations": 3}})
                out[f"{name}/{prof_name}/estimator_knobs"] = _entry(exp, prof_name, ek, 1)
    return out


def test_golden_file_covers_every_experiment_and_profile():
    golden = json.loads(GOLDEN.read_text())
    for prof_name, prof in PROFILES.items():
        for name in EXPERIMENTS:
            if name in prof.experiments:
                assert f"{name}/{prof_name}/threads1" in golden


def _golden() -> dict:
    return json.loads(GOLDEN.read_text()) if GOLDEN.is_file() else {}


@functools.lru_cache(maxsize=1)
def _now() -> dict:
    return cases()


@pytest.mark.parametrize("case", sorted(_golden()))
def test_cache_config_unchanged(case):
    golden = _golden()[case]
    now = _now()
    assert case in now, f"case {case} no longer exists"
    assert now[case] == golden


if __name__ == "__main__":  # regenerate (deliberately)
    GOLDEN.write_text(json.dumps(cases(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN} ({len(cases())} cases)", file=sys.stderr)


def test_the_knobs_of_a_request_key_the_cache_as_the_dtype_knob_did():
    """``knobs={"dtype": ...}`` (the CLI's ``--knob dtype=T`` and its alias ``--dtype T``) resolves to the
    configuration the CLI built by hand before, so its folder is the golden one."""
    from i2f_tutorial.experiments import RunRequest, get_experiment, get_profile

    golden = _golden()
    for name in ("dof_sweep", "large_data"):
        exp, prof = get_experiment(name), get_profile("smoke")
        cfg = RunRequest(knobs={"dtype": "float32"}).resolve(exp, prof)
        assert _entry(exp, "smoke", cfg, 1) == golden[f"{name}/smoke/dtype_float32"]
