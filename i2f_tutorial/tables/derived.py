"""The tables of the studies beyond the paper (chapter 7), from each experiment's ``run.results``.

* uncertainty (the ``uncertainty`` experiment): :func:`calibration_coverage` (coverage, NLPD and mean z² of
  Inverse2Forward's covariance and SE_FD's variance), :func:`delta_method_check` (Monte Carlo against the delta
  method), :func:`covariance_cost` (states per second with and without the covariance), :func:`nystrom_error`
  (the Nyström root against the exact covariance), :func:`rollout_bands` (open-loop rollouts within their band);
* seeds: :func:`seed_statistics` (one scalar block, mean [95 % interval] over seeds), :func:`paired_claims` (the
  paper's claims, paired across seeds);
* model mismatch (``model_mismatch``): :func:`mismatch_errors` (one robot's errors per estimator and training
  time), :func:`friction_identified` (the friction least squares identifies);
* plentiful data (``large_data``): :func:`large_data_rmse`, :func:`large_data_fit_time` (against the training
  samples N).

Missing numbers show as "–", as the chapter's tables always showed them.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterator, Mapping, Sequence

import numpy as np

from ._table import Table

if TYPE_CHECKING:
    from ..experiments import PairedComparison

__all__ = ["CALIBRATION_CAPTIONS", "calibration_coverage", "delta_method_check", "covariance_cost", "nystrom_error",
           "rollout_bands", "seed_statistics", "paired_claims", "mismatch_errors", "friction_identified",
           "large_data_rmse", "large_data_fit_time"]

#: The cell of a number that is missing (the chapter's en dash).
_MISSING = "–"

#: ``torques`` of :func:`calibration_coverage` -> the table's caption (the chapter's words).
CALIBRATION_CAPTIONS = {
    "measured": "**With the measured torques** (the torque noise is part of the prediction): coverage averaged over "
                "the joints [joint range]",
    "clean": "**With the noise-free torques** (the model's own error against its own posterior, without the noise "
             "term)",
}


# ----------------------------------------------------------------------------------------------------- helpers
def _label(name: str) -> str:
    """The estimator's plain label (``estimators.labels()``); ValueError for an unregistered name."""
    from ..estimators import ESTIMATORS

    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; registered: {sorted(ESTIMATORS)}")
    return ESTIMATORS[name].label


def _names(estimators: Sequence[str]) -> list[str]:
    """``estimators`` as a list, each registered; TypeError for one string instead of a sequence of names."""
    if isinstance(estimators, str) or not isinstance(estimators, Sequence):
        raise TypeError(f"estimators must be a sequence of estimator names, e.g. ['gip', 'se'], got {estimators!r}")
    for e in estimators:
        _label(e)
    return list(estimators)


def _pct(x: float) -> str:
    """A fraction as a whole percentage: ``0.953`` -> ``"95 %"``."""
    return f"{100 * x:.0f} %"


def _num(value: Any, spec: str) -> str:
    """``value`` formatted with ``spec``, "–" for None."""
    return _MISSING if value is None else format(value, spec)


def _coverage_cell(c: Mapping[str, Any] | None, level: float) -> str:
    """Coverage of the nominal ``level`` averaged over the joints, with the joint range; a note for no calibration."""
    from ..uncertainty import Calibration

    if c is None:
        return "– (every B̂ singular)"
    v = Calibration.from_dict(dict(c)).at(level)
    return f"{_pct(v.mean())} [{_pct(v.min())}-{_pct(v.max())}]"


def _calibration(results: Mapping[str, Any], estimators: Sequence[str]) -> tuple[Mapping[str, Any], list[str]]:
    """``results["calibration"]`` of the ``uncertainty`` experiment and the checked estimator names.

    Raises:
        ValueError: not the ``uncertainty`` experiment's results, or an estimator a setup has not scored.
    """
    if not isinstance(results, Mapping) or not isinstance(results.get("calibration"), Mapping):
        raise ValueError("expected the results of the uncertainty experiment (run.results, with 'calibration')")
    names = _names(estimators)
    cal = results["calibration"]
    for s, per in cal.items():
        for m in names:
            if not isinstance(per.get(m), Mapping):
                raise ValueError(f"setup {s!r} has no calibration of {m!r}; scored: "
                                 f"{[k for k, v in per.items() if isinstance(v, Mapping)]}")
    return cal, names


def _records(results: Mapping[str, Any], estimators: Sequence[str], key: str) -> Iterator[tuple[str, str, Mapping, Any]]:
    """``(setup, model, the model's calibration, its record key)`` for every setup and model of
    :func:`_calibration` whose ``key`` record is there (not None, not empty), setup by setup."""
    cal, names = _calibration(results, estimators)
    for s, per in cal.items():
        for m in names:
            if per[m].get(key):
                yield s, m, per[m], per[m][key]


def _experiment(results: Mapping[str, Any], keys: Sequence[str], name: str) -> None:
    """ValueError unless ``results`` is a mapping with every one of ``keys`` (the ``name`` experiment's results)."""
    if not isinstance(results, Mapping) or any(k not in results for k in keys):
        raise ValueError(f"expected the results of the {name} experiment (run.results, with "
                         f"{', '.join(repr(k) for k in keys)})")


# ------------------------------------------------------------------------------------------------- uncertainty
def calibration_coverage(results: Mapping[str, Any], estimators: Sequence[str], torques: str = "measured") -> Table:
    """Calibration on test data: per setup and model, the coverage of the nominal 68 % and 95 % intervals (mean over
    joints [joint range]), the median NLPD of the true q̈ and the mean squared standardized error.

    Args:
        results: ``run.results`` of the ``uncertainty`` experiment.
        estimators: the models shown, in order (e.g. ``["se_fd", "se", "gip"]``); each must be scored in every setup.
        torques: ``"measured"`` (the torque noise is part of the prediction) or ``"clean"`` (noise-free torques).
    Returns:
        The table, rows setup by setup, its caption :data:`CALIBRATION_CAPTIONS` ``[torques]``. A model without a
        calibration (every B̂ singular) shows "–".
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``uncertainty``'s results, an unknown estimator or one a setup has not scored, or an
            unknown ``torques``.
    """
    if torques not in CALIBRATION_CAPTIONS:
        raise ValueError(f"torques must be one of {tuple(CALIBRATION_CAPTIONS)}, got {torques!r}")
    cal, names = _calibration(results, estimators)
    rows = []
    for s, per in cal.items():
        for m in names:
            c = per[m][torques]
            rows.append([s, _label(m), _coverage_cell(c, 0.68), _coverage_cell(c, 0.95),
                         _MISSING if c is None else f"{c['nlpd_median']:.2f}",
                         _MISSING if c is None else f"{c['z2_mean']:.2f}"])
    return Table(["setup", "model", "68 % interval covers", "95 % interval covers", "NLPD median (nats)", "mean z²"],
                 rows, caption=CALIBRATION_CAPTIONS[torques])


def delta_method_check(results: Mapping[str, Any], estimators: Sequence[str]) -> Table:
    """Is the first-order propagation good enough: on a few scored states, the Monte Carlo spread of q̈ under the
    joint posterior of ``(ĝ, B̂, n̂)`` against the delta method's standard deviation (median and max of
    ``|σ_MC / σ_delta − 1|``).

    Args:
        results: ``run.results`` of the ``uncertainty`` experiment.
        estimators: the models shown, in order; a model without a Monte Carlo check (SE_FD) has no row.
    Returns:
        The table, rows setup by setup.
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``uncertainty``'s results, an unknown estimator or one a setup has not scored.
    """
    rows = [[s, _label(m), mc["points"], mc["samples"], _num(mc["median_rel_sd_diff"], ".3f"),
             _num(mc["max_rel_sd_diff"], ".3g")] for s, m, _, mc in _records(results, estimators, "mc")]
    return Table(["setup", "model", "states", "draws per state", "median |σ_MC / σ_delta − 1|", "max"], rows)


def covariance_cost(results: Mapping[str, Any], estimators: Sequence[str]) -> Table:
    """What the covariance costs: states per second of Inverse2Forward with and without it, their ratio, the
    one-time Nyström root, the exact covariance's cost ratio and its one-time factorization, and the path taken.

    Args:
        results: ``run.results`` of the ``uncertainty`` experiment.
        estimators: the models shown, in order; a model without a speed record has no row.
    Returns:
        The table, rows setup by setup. Without an ``"approximation"`` record the exact cost ratio is the measured
        ratio.
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``uncertainty``'s results, an unknown estimator or one a setup has not scored.
    """
    rows = []
    for s, m, rec, sp in _records(results, estimators, "speed"):
        ap = rec.get("approximation") or {}
        exact_ratio = ap["exact_cov_s"] / sp["mean_s"] if ap else sp["ratio"]
        rows.append([s, _label(m), f"{sp['mean_states_per_s']:.0f}", f"{sp['cov_states_per_s']:.0f}",
                     f"{sp['ratio']:.1f}×", f"{sp['root_s']:.1f} s" if "root_s" in sp else _MISSING,
                     f"{exact_ratio:.0f}×", f"{sp['factor_s']:.1f} s", sp["method"]])
    return Table(["setup", "model", "states/s, mean only", "states/s, with covariance", "cost ratio", "one-time root",
                  "exact cost ratio", "one-time factorization", "path"], rows)


def nystrom_error(results: Mapping[str, Any], estimators: Sequence[str]) -> Table:
    """The Nyström root against the exact covariance on the calibration states: the joints on the root, the max and
    median relative σ error, and beside each other the 95 % coverage and median NLPD of the measured torques
    through the root and exactly.

    Args:
        results: ``run.results`` of the ``uncertainty`` experiment.
        estimators: the models shown, in order; a model without an ``"approximation"`` record has no row.
    Returns:
        The table, rows setup by setup; no rows where no model used the root (``cov_method="exact"``).
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``uncertainty``'s results, an unknown estimator or one a setup has not scored.
    """
    rows = []
    for s, m, rec, ap in _records(results, estimators, "approximation"):
        ex, ny = ap.get("measured_exact"), rec["measured"]
        joints = f"{ap['joints_with_root']} of {len(ap['pivots'])}" if "pivots" in ap else _MISSING
        rows.append([s, _label(m), joints,
                     _MISSING if ap["max_rel_sd_err"] is None else f"{100 * ap['max_rel_sd_err']:.3f} %",
                     _MISSING if ap["median_rel_sd_err"] is None else f"{100 * ap['median_rel_sd_err']:.4f} %",
                     _coverage_cell(ny, 0.95), _coverage_cell(ex, 0.95),
                     _MISSING if ny is None else f"{ny['nlpd_median']:.3f}",
                     _MISSING if ex is None else f"{ex['nlpd_median']:.3f}"])
    return Table(["setup", "model", "joints on the root", "σ error, max", "σ error, median", "95 % covers (Nyström)",
                  "95 % covers (exact)", "NLPD (Nyström)", "NLPD (exact)"], rows)


def rollout_bands(results: Mapping[str, Any], estimators: Sequence[str]) -> Table:
    """Open-loop rollouts with their first-order band: how many integrated, and how often the recorded positions at
    the end lie within 1σ and 2σ (averaged over joints), with the median ``|z|``.

    Args:
        results: ``run.results`` of the ``uncertainty`` experiment.
        estimators: the models shown, in order; a model without a ``"band"`` record has no row.
    Returns:
        The table, rows setup by setup; its caption gives the rollouts' length and number (those of the first
        record; no caption without one).
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``uncertainty``'s results, an unknown estimator or one a setup has not scored.
    """
    cal, names = _calibration(results, estimators)
    rows, first = [], None
    for s, per in cal.items():
        for m in names:
            b = per[m].get("band")
            if b is None:
                continue
            first = first or b
            rows.append([s, _label(m), f"{b['integrated']} of {b['starts']}",
                         _MISSING if b["coverage_68"] is None else _pct(np.mean(b["coverage_68"])),
                         _MISSING if b["coverage_95"] is None else _pct(np.mean(b["coverage_95"])),
                         _MISSING if b["median_abs_z"] is None else f"{b['median_abs_z']:.2f}"])
    caption = None if first is None else (
        f"Open-loop rollouts of {first['seconds']:g} s from {first['starts']} states of each test trajectory: how "
        "often the recorded positions at the end lie within the band (averaged over joints; a calibrated band: "
        "68 % and 95 %, median |z| 0.67)")
    return Table(["setup", "model", "rollouts integrated", "within 1σ", "within 2σ", "median |z|"], rows,
                 caption=caption)


# ------------------------------------------------------------------------------------------------------- seeds
def _leaf(tree: Mapping[str, Any], block: str | tuple[str, str], estimator: str, setting: Any) -> Any:
    """``tree[name][estimator][str(setting)]`` (``[key]`` too for a ``(name, key)`` block); None where absent."""
    name, sub = (block, None) if isinstance(block, str) else block
    v = tree.get(name, {}).get(estimator, {}).get(str(setting))
    if v is not None and sub is not None:
        v = v.get(sub) if isinstance(v, Mapping) else None
    return v


def seed_statistics(results: Mapping[str, Any], block: str | tuple[str, str], *, spec: str = ".4f",
                    caption: str | None = None) -> Table:
    """One scalar block of a run over seeds: rows estimators, columns settings, cells ``mean [95 % interval]`` of
    the mean over seeds (Student's t), the number of seeds in the header; the cells of
    :func:`i2f_tutorial.experiments.seed_table`.

    Args:
        results: ``run.results`` of a run over seeds (``seeds``, ``per_seed``, ``over_seeds``).
        block: a block name (``"rmse"``) or ``(name, key)`` for a dict there (``("acc_error_clean", "median")``).
        spec: the format spec of the numbers (``".4f"``, ``".4g"``). caption: Markdown above the table, or None.
    Returns:
        The table; "–" where the seeds have no number.
    Raises:
        TypeError: ``block`` neither a name nor a ``(name, key)`` pair.
        ValueError: not the results of a run over seeds, a block they do not hold, or a leaf that is not a number.
    """
    from ..experiments import seed_values

    if not (isinstance(block, str) or (isinstance(block, tuple) and len(block) == 2
                                       and all(isinstance(b, str) for b in block))):
        raise TypeError(f"block must be a name or a (name, key) pair, e.g. ('acc_error', 'median'), got {block!r}")
    _experiment(results, ("seeds", "per_seed", "over_seeds"), "run over seeds")
    name = block if isinstance(block, str) else block[0]
    first = results["per_seed"][str(results["seeds"][0])]
    if not first.get(name):
        raise ValueError(f"the seeds' results hold no block {name!r}; blocks: {sorted(first)}")
    ests = list(first[name])
    settings = list(first[name][ests[0]])
    seed_values(dict(results), block, ests[0], settings[0])  # a scalar leaf, or a clear error
    over = results["over_seeds"]
    rows = []
    for e in ests:
        row = [_label(e)]
        for st in settings:
            m, lo, hi = (_leaf(over[k], block, e, st) for k in ("mean", "ci95_low", "ci95_high"))
            row.append(_MISSING if m is None else f"{format(m, spec)} [{format(lo, spec)}, {format(hi, spec)}]")
        rows.append(row)
    title = block if isinstance(block, str) else "/".join(block)
    return Table([f"{title} ({len(results['seeds'])} seeds)"] + [str(s) for s in settings], rows, caption=caption)


def paired_claims(claims: Sequence[tuple[str, PairedComparison, bool]]) -> Table:
    """The paper's claims, paired across seeds: per claim the ratio A / B with its 95 % interval, the seeds with
    A < B, the paired t-test's p-value and the verdict.

    Args:
        claims: ``(claim, comparison, supported)`` per claim: its text (``"4 DoF, torque RMSE: GIP < SE"``), the
            :class:`~i2f_tutorial.experiments.PairedComparison` of A against B
            (:func:`~i2f_tutorial.experiments.paired_comparison`) and whether the claim holds (``a_below_b`` for
            "A < B", ``a_not_above_b`` for "A ≤ B").
    Returns:
        The table, one row per claim.
    Raises:
        TypeError: an entry that is not such a triple.
    """
    from ..experiments import PairedComparison

    if isinstance(claims, str) or not isinstance(claims, Sequence):
        raise TypeError(f"claims must be a sequence of (text, PairedComparison, supported) triples, got {claims!r}")
    rows = []
    for i, entry in enumerate(claims):
        if not (isinstance(entry, tuple) and len(entry) == 3 and isinstance(entry[0], str)
                and isinstance(entry[1], PairedComparison) and isinstance(entry[2], (bool, np.bool_))):
            raise TypeError(f"claim {i} must be (text, PairedComparison, supported: bool), got {entry!r}")
        text, pc, ok = entry
        rows.append([text, f"{pc.ratio:.3g} [{pc.ratio_ci95[0]:.3g}, {pc.ratio_ci95[1]:.3g}]", f"{pc.wins} of {pc.n}",
                     f"{pc.p_value:.2g}", "supported" if ok else "not supported"])
    return Table(["claim (A vs B)", "ratio A / B [95 %]", "seeds with A < B", "p (paired t)", "verdict"], rows)


# ---------------------------------------------------------------------------------------------- model mismatch
def mismatch_errors(results: Mapping[str, Any], robot: str, estimators: Sequence[str], *,
                    test_samples: float | None = None) -> Table:
    """One robot under model mismatch: per estimator the torque RMSE, the q̈ error median (noise-free torques) and
    the non-PD B̂ count, each at every training time.

    Args:
        results: ``run.results`` of the ``model_mismatch`` experiment. robot: a robot key (``"panda5"``).
        estimators: the estimators shown, in order (e.g. ``mm.config.estimators``).
        test_samples: the test samples per score, named in the caption (None: not named).
    Returns:
        The table, its caption the robot in bold (and the test samples).
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``model_mismatch``'s results, an unknown robot, or an estimator it has no score of.
    """
    _experiment(results, ("rmse", "acc_error", "acc_error_clean"), "model_mismatch")
    if robot not in results["acc_error"]:
        raise ValueError(f"unknown robot {robot!r}; robots: {list(results['acc_error'])}")
    names = _names(estimators)
    scored = results["acc_error"][robot]
    for e in names:
        if e not in scored:
            raise ValueError(f"{robot!r} has no score of {e!r}; scored: {list(scored)}")
    secs = sorted(scored[names[0]], key=float) if names else []
    rows = [[_label(e)] + [f"{results['rmse'][robot][e][s]:.4g}" for s in secs] +
            [f"{results['acc_error_clean'][robot][e][s]['median']:.4g}" for s in secs] +
            [f"{scored[e][s]['not_pd']}" for s in secs] for e in names]
    header = (["estimator"] + [f"τ RMSE, {s} s" for s in secs] + [f"q̈ median (clean τ), {s} s" for s in secs] +
              [f"non-PD B̂, {s} s" for s in secs])
    caption = f"**{robot}**" + ("" if test_samples is None else f" (test samples: {test_samples:.0f})")
    return Table(header, rows, caption=caption)


def friction_identified(results: Mapping[str, Any]) -> Table:
    """The friction least squares identifies: per robot and training time the true and the identified viscous and
    Coulomb coefficients (mean over joints [range]).

    Args:
        results: ``run.results`` of the ``model_mismatch`` experiment.
    Returns:
        The table, rows robot by robot, its caption saying what the cells are.
    Raises:
        ValueError: not ``model_mismatch``'s results (no ``friction`` block).
    """
    _experiment(results, ("friction",), "model_mismatch")

    def spread(v: Sequence[float]) -> str:
        return f"{np.mean(v):.4g} [{np.min(v):.3g}, {np.max(v):.3g}]"

    rows = []
    for r, fr in results["friction"].items():
        for s, v in fr["ls"].items():
            rows.append([r, s, f"{fr['true']['viscous']:g}", spread(v["viscous"]), f"{fr['true']['coulomb']:g}",
                         spread(v["coulomb"])])
    return Table(["robot", "seconds", "true F_v", "LS F_v", "true F_c", "LS F_c"], rows,
                 caption="Friction identified by least squares (mean over joints [range]):")


# ------------------------------------------------------------------------------------------------- large data
def _samples(results: Mapping[str, Any]) -> list[int]:
    """Every training-set size N any estimator was fitted at, ascending."""
    return sorted({int(n) for per in results["rmse"].values() for n in per})


def large_data_rmse(results: Mapping[str, Any], estimators: Sequence[str],
                    paper: Mapping[str, float] | None = None) -> Table:
    """Torque RMSE against the training samples N: one row per estimator (with its posterior), one column per N;
    the paper's table 1 in its column where the results reach the paper's N.

    Args:
        results: ``run.results`` of the ``large_data`` experiment.
        estimators: the estimators shown, in order (e.g. ``ld.config.estimators``).
        paper: estimator -> the paper's table 1 RMSE at the results' DoF (e.g. ``{"gip": ..., "se": ...}``), rows
            "paper, table 1" under the others; None: no such rows.
    Returns:
        The table; "–" where an estimator is not fitted at an N. Its caption names the DoF.
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``large_data``'s results, or an unknown estimator.
    """
    _experiment(results, ("rmse", "methods", "paper_n", "dof"), "large_data")
    names = _names(estimators)
    for e in names:
        if e not in results["methods"]:
            raise ValueError(f"{e!r} was not fitted; estimators: {list(results['methods'])}")
    ns = _samples(results)
    rows = [[_label(e), results["methods"][e].replace("_", " ")] +
            [_num(results["rmse"].get(e, {}).get(str(n)), ".4f") for n in ns] for e in names]
    if paper and results["paper_n"] in ns:
        rows += [[_label(e), "paper, table 1"] + [f"{v:.4f}" if n == results["paper_n"] else "" for n in ns]
                 for e, v in paper.items()]
    return Table(["estimator", "posterior"] + [f"N = {n:,}" for n in ns], rows,
                 caption=f"**Torque RMSE (N·m), {results['dof']}-DoF PANDA, against the training samples N**")


def large_data_fit_time(results: Mapping[str, Any], estimators: Sequence[str]) -> Table:
    """Fit time (hyperparameters and posterior, all joints) against the training samples N, in whole seconds.

    Args:
        results: ``run.results`` of the ``large_data`` experiment.
        estimators: the estimators shown, in order.
    Returns:
        The table; "–" where an estimator is not fitted at an N.
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``large_data``'s results, or an unknown estimator.
    """
    _experiment(results, ("rmse", "fit_s"), "large_data")
    names = _names(estimators)
    ns = _samples(results)
    rows = [[_label(e)] + [_num(results["fit_s"].get(e, {}).get(str(n)), ".0f") for n in ns] for e in names]
    return Table(["estimator"] + [f"N = {n:,}" for n in ns], rows,
                 caption="**Fit time (s)**, hyperparameters and posterior, all joints")
