"""The tables of the paper's experiments and of the forward models in use (chapters 4-6).

Each function reads a run's ``results`` (``run.results`` of :mod:`~i2f_tutorial.experiments`; the ``forward_use``
ones through :class:`~i2f_tutorial.experiments.ForwardUseResults`) and returns a :class:`~i2f_tutorial.tables.Table`:

* the DoF sweep (chapter 4): :func:`acceleration_errors` (the paper's figure 2 as numbers), :func:`torque_rmse`
  (the paper's table 1, ours beside the paper's);
* the data efficiency (chapter 5): :func:`pooled_medians`, :func:`singular_counts`;
* both: :func:`reference_comparison` (today's paper-profile numbers beside those the book showed before); a block
  of a run over seeds is :func:`~i2f_tutorial.tables.derived.seed_statistics`;
* the forward model in use (chapter 6): :func:`k_step_prediction`, :func:`closed_loop_simulation`,
  :func:`mpc_tracking`.

The paper's published numbers come from where the experiments keep them (``experiments.PAPER_TABLE1``), the
earlier figures from :func:`~i2f_tutorial.experiments.reference_results`: computed beside ours, never typed here.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ._table import Table, fmt

if TYPE_CHECKING:
    from ..experiments.results import ForwardUseResults

__all__ = ["acceleration_errors", "torque_rmse", "reference_comparison", "pooled_medians", "singular_counts",
           "k_step_prediction", "closed_loop_simulation", "mpc_tracking"]

#: The cell of a number that is missing (a setting without it, a stopped run), as the chapters have it.
DASH = "–"


# -- reading the inputs ---------------------------------------------------------------------------------------
def _results(results: Any, experiment: str, *blocks: str) -> Mapping[str, Any]:
    """``results`` checked: a mapping of ``experiment`` (where it says) with every block in ``blocks``."""
    if not isinstance(results, Mapping):
        raise TypeError(f"expected the results of a {experiment} run (run.results, a mapping), "
                        f"got {type(results).__name__}")
    if results.get("experiment", experiment) != experiment:
        raise ValueError(f"expected the results of a {experiment} run, got those of {results['experiment']!r}")
    missing = [b for b in blocks if b not in results]
    if missing:
        raise ValueError(f"the results of a {experiment} run have the blocks {list(blocks)}; these lack {missing}")
    return results


def _estimators(results: Mapping[str, Any], block: str, estimators: Sequence[str] | None) -> list[str]:
    """The estimators to show: ``estimators`` (each one in ``results[block]``), else the run's configuration's
    (those in ``results[block]``), else the block's own order."""
    have = list(results[block])
    if estimators is None:
        configured = results.get("config", {}).get("estimators")
        return [e for e in configured if e in have] if configured else have
    if isinstance(estimators, str) or not isinstance(estimators, Sequence):
        raise TypeError(f"estimators: expected a list of estimator names, e.g. ['se', 'gip'], got {estimators!r}")
    unknown = [e for e in estimators if e not in have]
    if unknown:
        raise ValueError(f"unknown estimators {unknown} for the {block!r} block; the results have {have}")
    return list(estimators)


def _settings(results: Mapping[str, Any]) -> list[str]:
    """The run's settings as they key ``results.json`` (``"3"``, ``"2.5"``), in the configuration's order."""
    from ..experiments.runner import setting_str

    settings = results.get("config", {}).get("settings")
    if not settings:
        raise ValueError("the results have no config.settings (the DoFs or seconds of the run)")
    return [setting_str(s) for s in settings]


def _forward_use(results: Any) -> "ForwardUseResults":
    """``results`` as the typed view of a ``forward_use`` run (a view is returned as is)."""
    from ..experiments.results import ForwardUseResults

    if isinstance(results, ForwardUseResults):
        return results
    if not isinstance(results, Mapping):
        raise TypeError(f"expected the results of a forward_use run (run.results, or experiments.ForwardUseResults), "
                        f"got {type(results).__name__}")
    return ForwardUseResults(results)


def _model_labels() -> dict[str, str]:
    """Estimator name -> its label, and ``"true"`` -> ``"true robot"``."""
    from ..estimators import labels

    return {**labels(), "true": "true robot"}


# -- the DoF sweep (chapter 4) --------------------------------------------------------------------------------
def acceleration_errors(results: Mapping[str, Any], errors: Mapping[str, Any],
                        estimators: Sequence[str] | None = None) -> Table:
    """The acceleration error modules of the DoF sweep (the paper's figure 2 as numbers), per estimator and DoF.

    Per estimator the median and 90th percentile of :math:`|\\hat{\\ddot q}_i - \\ddot q_i|` pooled over joints and
    test samples, and for an inverse estimator the test samples whose :math:`\\hat B` is not positive definite (of
    the test samples) and singular; then the exact model fed with the measured torques (the noise floor) and each
    estimator fed with the noise-free torques, where the run has them.

    Args:
        results: ``run.results`` of the DoF sweep (blocks ``acc_error``, ``noise_floor``, ``config.settings``;
            ``acc_error_clean`` where the run has it).
        errors: ``run.errors``: ``"<estimator>_<dof>"`` -> the ``(T, n)`` error modules, whose ``T`` is the number
            of test samples the counts are out of.
        estimators: the estimators to show (default: the run's, in its configuration's order).
    Returns:
        The table (header ``estimator``, ``""``, then ``"<d> DoF"``), with its caption.
    Raises:
        TypeError: ``results`` or ``errors`` not a mapping, ``estimators`` not a list.
        ValueError: results of another experiment or without those blocks, an estimator the results lack, or no
            errors for an inverse estimator at a DoF.
    """
    from ..estimators import get_estimator, labels

    _results(results, "dof_sweep", "acc_error", "noise_floor", "config")
    if not isinstance(errors, Mapping):
        raise TypeError(f"errors: expected run.errors, a mapping '<estimator>_<dof>' -> (T, n) array, "
                        f"got {type(errors).__name__}")
    dofs = _settings(results)
    names = _estimators(results, "acc_error", estimators)
    math_labels = labels(math=True)

    def n_test(est: str, d: str) -> int:
        key = f"{est}_{d}"
        if key not in errors:
            raise ValueError(f"no errors for {key!r} (the test samples the counts are out of); "
                             f"errors has {sorted(errors)}")
        return int(np.shape(errors[key])[0])

    rows = []
    for est in names:
        acc = results["acc_error"][est]
        rows.append([math_labels.get(est, est), "median"] + [fmt(acc[d]["median"]) for d in dofs])
        rows.append(["", "90th percentile"] + [fmt(acc[d]["p90"]) for d in dofs])
        if get_estimator(est).is_inverse:
            rows.append(["", "samples with $\\hat B$ not PD"]
                        + [f"{acc[d]['not_pd']} / {n_test(est, d)}" for d in dofs])
            rows.append(["", "samples with $\\hat B$ singular"] + [str(acc[d]["singular"]) for d in dofs])
    floor = results["noise_floor"]
    rows.append(["exact model, measured τ", "median"] + [fmt(floor[d]["median"]) for d in dofs])
    clean = results.get("acc_error_clean", {})
    for est in names:
        if clean.get(est):
            rows.append([f"{math_labels.get(est, est)}, noise-free τ", "median"]
                        + [fmt(clean[est][d]["median"]) for d in dofs])
    return Table(["estimator", ""] + [f"{d} DoF" for d in dofs], rows,
                 caption="Acceleration error modules (rad/s²), pooled over joints and test samples. The last rows "
                         "feed the estimators the noise-free test torques instead of the measured ones:")


def torque_rmse(results: Mapping[str, Any]) -> Table:
    """The inverse-dynamics torque RMSEs of the DoF sweep beside the paper's table 1, with the ratio ours / paper.

    The same table as :func:`~i2f_tutorial.experiments.rmse_table`: per estimator of ``results["rmse"]`` a row
    ``ours`` (N·m, against the noise-free test torques), and where the paper's table 1
    (``experiments.PAPER_TABLE1``) has the estimator the rows ``paper`` and ``ours / paper``.

    Args:
        results: ``run.results`` of the DoF sweep (block ``rmse``: estimator -> DoF -> RMSE).
    Returns:
        The table (header ``estimator``, ``""``, then ``"<d> DoF"`` for every DoF of the block, in order).
    Raises:
        TypeError: ``results`` not a mapping. ValueError: results of another experiment, or without ``rmse``.
    """
    from ..experiments.dof_sweep import rmse_rows

    _results(results, "dof_sweep", "rmse")
    return Table(*rmse_rows(dict(results)))


# -- both paper experiments -----------------------------------------------------------------------------------
def reference_comparison(results: Mapping[str, Any]) -> tuple[Table, dict[str, float]]:
    """Today's paper-profile numbers beside the figures the book showed before the fits were made faster.

    The same comparison as :func:`~i2f_tutorial.experiments.compare_with_reference`, the earlier figures read from
    :func:`~i2f_tutorial.experiments.reference_results`. DoF sweep: each inverse estimator's torque RMSE and each
    estimator's median acceleration error, per DoF; data efficiency: each estimator's median acceleration error
    pooled over joints, per seconds of data. Three rows per quantity: now, before, now / before.

    Args:
        results: ``run.results`` of the DoF sweep or the data efficiency, paper profile.
    Returns:
        ``(table, largest ratio now / before per block)``, the blocks ``"rmse"`` and ``"acc_median"`` (DoF sweep)
        or ``"acc_median"`` (data efficiency), each rounded to 4 decimals.
    Raises:
        TypeError: ``results`` not a mapping.
        ValueError: results of another profile than ``paper`` (the earlier figures are its), or of an experiment
            with no earlier figures.
    """
    from ..experiments.reference import reference_rows

    if not isinstance(results, Mapping):
        raise TypeError(f"expected run.results of the dof_sweep or data_efficiency (a mapping), "
                        f"got {type(results).__name__}")
    if results.get("profile") != "paper":
        raise ValueError(f"the reference figures are the paper profile's; these results are {results.get('profile')!r}")
    experiment = results.get("experiment")
    if experiment not in ("dof_sweep", "data_efficiency"):
        raise ValueError(f"expected the results of 'dof_sweep' or 'data_efficiency', got those of {experiment!r}")
    _results(results, experiment, *(("rmse", "acc_error") if experiment == "dof_sweep" else ("median_all",)))
    header, rows, worst = reference_rows(dict(results))
    return Table(header, rows), worst


# -- the data efficiency (chapter 5) --------------------------------------------------------------------------
def pooled_medians(results: Mapping[str, Any], estimators: Sequence[str] | None = None) -> Table:
    """The median acceleration error pooled over joints (rad/s²), per estimator and seconds of training data.

    Args:
        results: ``run.results`` of the data efficiency (blocks ``median_all``, ``config.settings``).
        estimators: the estimators to show (default: the run's, in its configuration's order).
    Returns:
        The table (header ``estimator``, then ``"<s> s"``), with its caption.
    Raises:
        TypeError: ``results`` not a mapping, ``estimators`` not a list.
        ValueError: results of another experiment or without those blocks, an estimator the results lack.
    """
    from ..estimators import labels

    _results(results, "data_efficiency", "median_all", "config")
    secs = _settings(results)
    label = labels()
    rows = [[label.get(e, e)] + [fmt(results["median_all"][e][s]) for s in secs]
            for e in _estimators(results, "median_all", estimators)]
    return Table(["estimator"] + [f"{s} s" for s in secs], rows,
                 caption="Median error pooled over joints (rad/s²):")


def singular_counts(results: Mapping[str, Any], n_test: int, estimators: Sequence[str] | None = None) -> Table:
    """The test samples where Inverse2Forward met a singular or a not positive definite :math:`\\hat B`, per inverse
    estimator and seconds of training data.

    Args:
        results: ``run.results`` of the data efficiency (blocks ``singular``, ``not_pd``, ``config.settings``).
        n_test: the number of test samples the counts are out of (``run.error("gip", s).shape[0]``).
        estimators: the inverse estimators to show (default: those of the run, in its configuration's order).
    Returns:
        The table (header ``estimator``, ``""``, then ``"<s> s"``), with its caption.
    Raises:
        TypeError: ``results`` not a mapping, ``n_test`` not an integer, ``estimators`` not a list.
        ValueError: results of another experiment or without those blocks, an estimator the results lack,
            ``n_test`` below 1.
    """
    from ..estimators import labels

    _results(results, "data_efficiency", "singular", "not_pd", "config")
    if isinstance(n_test, bool) or not isinstance(n_test, (int, np.integer)):
        raise TypeError(f"n_test: expected the number of test samples (an int), got {n_test!r}")
    if n_test < 1:
        raise ValueError(f"n_test: expected the number of test samples (at least 1), got {n_test}")
    secs = _settings(results)
    math_labels = labels(math=True)
    rows = []
    for e in _estimators(results, "singular", estimators):
        rows.append([math_labels.get(e, e), "$\\hat B$ singular"] + [str(results["singular"][e][s]) for s in secs])
        rows.append(["", "$\\hat B$ not PD"] + [str(results["not_pd"][e][s]) for s in secs])
    return Table(["estimator", ""] + [f"{s} s" for s in secs], rows,
                 caption=f"Test samples (of {n_test}) where Inverse2Forward met a singular or indefinite $\\hat B$:")


# -- the forward model in use (chapter 6) ---------------------------------------------------------------------
def k_step_prediction(results: "ForwardUseResults | Mapping[str, Any]", at_s: Sequence[float] = (0.1,)) -> Table:
    """The median k-step position error (rad) of every model at a few horizons, with its ratio to the true robot's
    (the floor), and the share of starts whose integration had stopped by the longest horizon.

    Args:
        results: ``run.results`` of ``forward_use``, or its :class:`~i2f_tutorial.experiments.ForwardUseResults`.
        at_s: the horizons to show (s) besides the longest, those the run has (default: 0.1 s); the longest alone
            where it has none of them. The horizons and the models are those of the first setup.
    Returns:
        The table (header ``setup``, ``model``, ``"<h> s"`` per horizon, ``stopped``), with its caption; a model
        that stopped at a horizon reads ``stopped`` there.
    Raises:
        TypeError: ``results`` neither, ``at_s`` not a list of numbers.
        ValueError: results of another experiment or without k-step results.
    """
    fu = _forward_use(results)
    if isinstance(at_s, (str, bytes)) or not isinstance(at_s, Sequence) or not all(
            isinstance(h, (int, float)) and not isinstance(h, bool) for h in at_s):
        raise TypeError(f"at_s: expected a list of horizons in seconds, e.g. [0.1], got {at_s!r}")
    setups = fu.setups
    if not setups:
        raise ValueError("these forward_use results have no k-step setups")
    first = fu.k_step(setups[0])
    hz = np.array(first.horizons_s, dtype=float)
    picks = [i for i, h in enumerate(hz) if np.isclose(h, [*at_s, hz[-1]]).any()] or [len(hz) - 1]
    models = list(first.models)
    label = _model_labels()
    rows = []
    for s in setups:
        b = fu.k_step(s).models
        floor = b["true"].median
        for m in models:
            cells = []
            for i in picks:
                v = b[m].median[i]
                if v is None:
                    cells.append("stopped")
                else:
                    cells.append(fmt(v) if m == "true" else f"{fmt(v)} ({v / floor[i]:.1f}×)")
            rows.append([s if m == models[0] else "", label.get(m, m)] + cells + [f"{100 * b[m].stopped[-1]:.0f} %"])
    return Table(["setup", "model"] + [f"{hz[i]:g} s" for i in picks] + ["stopped"], rows,
                 caption="Median position error (rad) after the horizon, and in brackets its ratio to the true "
                         "robot's (the floor); the last column: starts whose integration had stopped by the longest "
                         "horizon.")


def closed_loop_simulation(results: "ForwardUseResults | Mapping[str, Any]") -> Table:
    """The computed-torque loop with every model as the simulator: its RMS tracking error, its RMS distance to the
    true robot's loop (rad) and the segments that stopped, per setup.

    Args:
        results: ``run.results`` of ``forward_use``, or its :class:`~i2f_tutorial.experiments.ForwardUseResults`.
            The models are those of the first k-step setup.
    Returns:
        The table (header ``setup``, ``simulator``, ``RMS tracking``, ``RMS distance to true``,
        ``segments stopped``), its caption naming the controller and the segments; "–" where a segment stopped.
    Raises:
        TypeError: ``results`` neither. ValueError: results of another experiment, or without closed-loop setups.
    """
    fu = _forward_use(results)
    cl_setups = fu.closed_loop_setups
    if not cl_setups:
        raise ValueError("these forward_use results have no closed-loop setups")
    models = list(fu.k_step(fu.setups[0]).models)
    label = _model_labels()
    rows = []
    for s in cl_setups:
        b = fu.closed_loop(s)
        for m in models:
            e = b.models[m]
            rows.append([s if m == models[0] else "", label.get(m, m), fmt(e.rms_tracking, missing=DASH),
                         fmt(e.rms_distance_to_true, missing=DASH), f"{e.stopped} / {b.segments}"])
    b0 = fu.closed_loop(cl_setups[0])
    return Table(["setup", "simulator", "RMS tracking", "RMS distance to true", "segments stopped"], rows,
                 caption=f"{b0.controller}; {b0.segments} segments of {b0.segment_s:g} s. RMS tracking error and "
                         "RMS distance to the true closed loop, rad ('–': some segment stopped, see the last "
                         "column):")


def mpc_tracking(results: "ForwardUseResults | Mapping[str, Any]") -> Table:
    """MPC of the true robot with every model inside: RMS tracking error (against MPC with the exact model), the
    model's derivatives, compute per control step, model queries per step and per second, and fallbacks.

    Args:
        results: ``run.results`` of ``forward_use``, or its :class:`~i2f_tutorial.experiments.ForwardUseResults`.
    Returns:
        The table (header ``setup``, ``MPC model``, ``RMS tracking``, ``derivatives``, ``ms / step``,
        ``queries / step``, ``queries / s``, ``fallbacks``), with its caption; a run that stopped reads
        ``stopped at <t> s``.
    Raises:
        TypeError: ``results`` neither. ValueError: results of another experiment, or without MPC setups.
    """
    fu = _forward_use(results)
    mpc_setups = fu.mpc_setups
    if not mpc_setups:
        raise ValueError("these forward_use results have no MPC setups")
    label = _model_labels()
    rows = []
    for s in mpc_setups:
        b = fu.mpc(s)
        exact = b.models["true"].rms_tracking
        for m, e in b.models.items():
            track = fmt(e.rms_tracking) if e.rms_tracking is not None else f"stopped at {e.stopped_at_s:g} s"
            rel = "" if e.rms_tracking is None or m == "true" or exact is None else f" ({e.rms_tracking / exact:.2f}×)"
            rows.append([s if m == next(iter(b.models)) else "", "exact" if m == "true" else label.get(m, m),
                         track + rel, e.derivatives or "fd",
                         fmt(None if e.median_step_s is None else 1e3 * e.median_step_s, ".1f", DASH),
                         fmt(e.queries_per_step, ".0f", DASH), fmt(e.queries_per_s, ",.0f", DASH), str(e.fallbacks)])
    b0 = fu.mpc(mpc_setups[0])
    return Table(["setup", "MPC model", "RMS tracking", "derivatives", "ms / step", "queries / step", "queries / s",
                  "fallbacks"], rows,
                 caption=f"Tracking {b0.seconds:g} s of the test trajectory, horizon {b0.horizon} steps: RMS tracking "
                         "error of the true robot (rad; in brackets against MPC with the exact model), the model's "
                         "derivatives, compute per control step on this machine, model queries per step and per "
                         "second of model time, and steps that fell back on the previous plan because the model's "
                         "predictions were not finite:")
