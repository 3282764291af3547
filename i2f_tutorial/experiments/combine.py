"""One ``results.json`` from runs of the same experiment and data with different estimators.

An estimator added after the fact (``lip``, ``lse``, yours) runs alone on a profile's data:
``experiments.run("dof_sweep", "paper", estimators=("lip",))`` trains and scores it on the same
trajectories as the profile's own run (the data depend on the configuration's data fields, not on the
estimators), under its own cache key, so the profile's models are not fitted again. :func:`merge_results`
then puts both runs' numbers side by side, as if one run had compared them all: the plots and tables of
the experiment modules take the merged dict as they take one run's.
"""
from __future__ import annotations

import copy
from typing import Any, Mapping

__all__ = ["merge_results", "DATA_FIELDS"]

#: The configuration fields that fix the data and the settings: runs merged must agree on all of them.
DATA_FIELDS = ("robot", "train_duration", "test_duration", "rate", "noise_std", "cutoff", "train_seed", "test_seed",
               "test_stride", "clean_torques", "options")
# fields every run carries about itself, not about an estimator: the first run's are kept
_OWN = ("experiment", "profile", "key", "version", "wall_s_this_call", "wall_s_total", "integrity")


def _merge(a: Any, b: Any) -> Any:
    if isinstance(a, dict) and isinstance(b, dict):
        out = dict(a)
        for k, v in b.items():
            out[k] = _merge(a[k], v) if k in a else copy.deepcopy(v)
        return out
    return a  # a number both runs computed (a baseline, the noise floor): the same data give the same value


def merge_results(base: Mapping[str, Any], *others: Mapping[str, Any]) -> dict:
    """``base``'s results with the estimators of ``others`` added (runs of one experiment on the same data).

    Every block keyed by estimator (``rmse``, ``acc_error``, per-setting ``estimators``, ...) gets the other runs'
    entries; numbers both runs have (baselines, noise floors) are ``base``'s; ``config["estimators"]`` lists them
    all, ``base``'s first; the settings are those the runs share (``config["settings"]``: ``base``'s order).

    Args:
        base: a run's ``results`` (:attr:`~i2f_tutorial.experiments.ExperimentRun.results`).
        others: results of the same experiment whose configurations agree on :data:`DATA_FIELDS`.
    Returns:
        A new dict (the inputs are not changed).
    Raises:
        TypeError: a result that is not a mapping. ValueError: another experiment, other data, an estimator in
            two runs, or no setting in common.
    """
    for r in (base, *others):
        if not isinstance(r, Mapping) or "config" not in r or "experiment" not in r:
            raise TypeError(f"merge_results takes runs' results dicts (ExperimentRun.results), got {type(r).__name__}")
    out = copy.deepcopy(dict(base))
    names = list(out["config"]["estimators"])
    settings = [str(s) for s in out["config"]["settings"]]
    for r in others:
        if r["experiment"] != base["experiment"]:
            raise ValueError(f"cannot merge a {r['experiment']!r} run into a {base['experiment']!r} run")
        diff = [f for f in DATA_FIELDS if base["config"].get(f) != r["config"].get(f)]
        if diff:
            raise ValueError(f"the runs have other data: they differ in {diff} "
                             f"({[(base['config'].get(f), r['config'].get(f)) for f in diff]})")
        twice = [e for e in r["config"]["estimators"] if e in names]
        if twice:
            raise ValueError(f"estimators {twice} are in both runs; merge runs of different estimators")
        names += list(r["config"]["estimators"])
        theirs = {str(s) for s in r["config"]["settings"]}
        settings = [s for s in settings if s in theirs]
        mine = {k: v for k, v in r.items() if k not in _OWN}
        out = _merge(out, mine)
    if not settings:
        raise ValueError("the runs have no setting in common")
    by_str = {str(s): s for s in base["config"]["settings"]}
    out["config"] = {**out["config"], "estimators": names, "settings": [by_str[s] for s in settings]}
    return out
