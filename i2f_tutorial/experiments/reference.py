"""Earlier results of the paper profile, kept so the book can show how a change of the code moved its numbers.

``reference/paper-before-issue-9.json`` holds the figures of both experiments at the paper's
sizes as the book showed them before the fits were made faster (fixed iteration counts, raw
targets, one process with two threads); its ``meta`` block says which code computed them and
how. :func:`compare_with_reference` puts today's numbers beside them, computed, never typed.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..book import md_table
from ..estimators import labels

__all__ = ["REFERENCE_FILE", "reference_results", "reference_rows", "compare_with_reference"]

#: The file of earlier results (inside the package).
REFERENCE_FILE = Path(__file__).with_name("reference") / "paper-before-issue-9.json"


@lru_cache(maxsize=1)
def _load() -> dict:
    return json.loads(REFERENCE_FILE.read_text())


def reference_results(experiment: str) -> dict:
    """The earlier paper-profile figures of ``experiment`` (``"dof_sweep"`` or ``"data_efficiency"``), with ``meta``.

    Raises:
        ValueError: no earlier figures for that experiment.
    """
    ref = _load()
    key = experiment.replace("-", "_")
    if key not in ref:
        raise ValueError(f"no reference results for {experiment!r}; there are {[k for k in ref if k != 'meta']}")
    return {**ref[key], "meta": ref["meta"]}


def _row(label: str, what: str, now: list, before: list) -> list[list[str]]:
    fmt = lambda v: "–" if v is None else f"{v:.4g}"  # noqa: E731
    ratio = ["–" if a is None or b is None or b == 0 else f"{a / b:.2f}" for a, b in zip(now, before)]
    return [[label, f"{what}, now"] + [fmt(v) for v in now], ["", "before"] + [fmt(v) for v in before],
            ["", "now / before"] + ratio]


def _note_worst(worst: dict[str, float], block: str, now: list, before: list) -> None:
    """Keep the largest ratio now / before of ``block`` (cells missing on either side skipped)."""
    ratios = [a / b for a, b in zip(now, before) if a and b]
    worst[block] = max([worst.get(block, 0.0), *ratios])


def reference_rows(results: dict) -> tuple[list[str], list[list[str]], dict[str, float]]:
    """Today's ``results`` beside the reference figures of the same experiment, with the ratios.

    DoF sweep: the torque RMSE of each inverse estimator (table 1) and the median acceleration
    error of each estimator, per DoF. Data efficiency: each estimator's median acceleration error
    pooled over joints, per seconds of data.

    Args:
        results: ``run.results`` of the paper profile.
    Returns:
        ``(header, rows, largest ratio now / before per block)``.
    Raises:
        ValueError: results of another profile (the reference is the paper profile's).
    """
    if results.get("profile") != "paper":
        raise ValueError(f"the reference figures are the paper profile's; these results are {results.get('profile')!r}")
    ref = reference_results(results["experiment"])
    text = labels()
    rows, worst = [], {}
    if results["experiment"] == "dof_sweep":
        cols = sorted({int(d) for per in results["acc_error"].values() for d in per})
        for est, per in results["rmse"].items():
            if est in ref["rmse"]:
                now = [per.get(str(d)) for d in cols]
                before = [ref["rmse"][est].get(str(d)) for d in cols]
                rows += _row(text.get(est, est), "torque RMSE", now, before)
                _note_worst(worst, "rmse", now, before)
        for est, per in results["acc_error"].items():
            if est in ref["acc_error"]:
                now = [per.get(str(d), {}).get("median") for d in cols]
                before = [ref["acc_error"][est].get(str(d), {}).get("median") for d in cols]
                rows += _row(text.get(est, est), "median |q̈ error|", now, before)
                _note_worst(worst, "acc_median", now, before)
        head = [f"{d} DoF" for d in cols]
    else:
        cols = sorted({s for per in results["median_all"].values() for s in per}, key=float)
        for est, per in results["median_all"].items():
            if est in ref["median_all"]:
                now = [per.get(s) for s in cols]
                before = [ref["median_all"][est].get(s) for s in cols]
                rows += _row(text.get(est, est), "median |q̈ error|", now, before)
                _note_worst(worst, "acc_median", now, before)
        head = [f"{s} s" for s in cols]
    return ["estimator", ""] + head, rows, {k: float(np.round(v, 4)) for k, v in worst.items()}


def compare_with_reference(results: dict) -> tuple[str, dict[str, float]]:
    """:func:`reference_rows` as ``(Markdown table, largest ratio now / before per block)`` (``tables.reference_comparison``
    is the same with a :class:`~i2f_tutorial.tables.Table`)."""
    header, rows, worst = reference_rows(results)
    return md_table(header, rows), worst
