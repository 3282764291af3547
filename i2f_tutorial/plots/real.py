"""Figures and tables of the ``real_robots`` experiment (chapter 8).

Every function reads ``run.results`` of :mod:`~i2f_tutorial.experiments.real_robots`; a baseline is
keyed ``"baseline:<name>"`` (``mean``, ``zero_acc``, ``nominal``) and drawn dashed and grey.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .style import color_of, figure_of, label_of

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["BASELINE_LABELS", "plot_real_robots", "plot_real_k_step", "plot_error_by_distance", "real_table",
           "median_over_joints"]

#: Baseline key -> label in the figures and tables.
BASELINE_LABELS = {"baseline:mean": "training-target mean", "baseline:zero_acc": "zero acceleration",
                   "baseline:nominal": "nominal model (RNEA / ABA)",
                   "baseline:nearest": "nearest training sample"}
_ACC_TOP = 1e9
_BASE_STYLE = {"baseline:mean": ":", "baseline:zero_acc": "-.", "baseline:nominal": "--", "baseline:nearest": (0, (1, 3))}


def _check(results: dict) -> None:
    if "torque_nmse" not in results or "settings" not in results:
        raise ValueError("this figure needs the results of the real_robots experiment (run.results)")


def _style(name: str) -> dict:
    if name in BASELINE_LABELS:
        return {"color": "0.4", "ls": _BASE_STYLE[name], "label": BASELINE_LABELS[name], "marker": ""}
    return {"color": color_of(name), "ls": "-", "label": label_of(name), "marker": "o"}


def median_over_joints(values: Sequence[Any] | None) -> float:
    """Median of a per-joint list (None entries skipped; NaN when nothing is left)."""
    v = [x for x in (values or []) if x is not None]
    return float(np.median(v)) if v else float("nan")


def plot_real_robots(results: dict, *, fig: "Figure | None" = None) -> "Figure":
    """Torque nMSE and q̈ nMSE (median over joints) against the training seconds, one column per log.

    Raises:
        ValueError: not the results of ``real_robots``.
    """
    _check(results)
    logs = sorted({k.split(":")[0] for k in results["settings"]}, key=lambda s: s != "ur10")
    fig = figure_of(fig, figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(2, len(logs), squeeze=False)
    for c, log in enumerate(logs):
        for row, (block, ylabel) in enumerate([(results["torque_nmse"], "torque nMSE (median over joints)"),
                                               (results["acc_nmse"], "q̈ nMSE (median over joints)")]):
            ax = axes[row, c]
            for name, per in block.get(log, {}).items():
                secs = sorted((x for x in per if x != "novel"), key=float)  # the novel split is no training length
                ax.plot([float(s) for s in secs], [median_over_joints(per[s]) for s in secs], ms=4, lw=1.3,
                        **_style(name))
            ax.set_yscale("log")
            ax.grid(True, which="major", alpha=0.3)
            if row == 1 and ax.get_ylim()[1] > _ACC_TOP:  # an exploding B̂⁻¹ would flatten every other curve
                ax.set_ylim(top=_ACC_TOP)
                ax.text(0.01, 0.99, f"axis cut at {_ACC_TOP:.0e}", transform=ax.transAxes, va="top", fontsize=7)
            if c == 0:
                ax.set_ylabel(ylabel)
            if row == 1:
                ax.set_xlabel("training data (s)")
        axes[0, c].set_title(f"real {log.upper() if log == 'ur10' else log.capitalize()}", fontsize=10)
    handles, labels = [], []
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside right center", fontsize=8)
    return fig


def plot_real_k_step(results: dict, setting: str, *, fig: "Figure | None" = None) -> "Figure":
    """Median k-step position error against the horizon for one setting (e.g. ``"ur10:78"``).

    Raises:
        ValueError: not the results of ``real_robots``, or a setting without k-step rollouts.
    """
    _check(results)
    block = results["settings"].get(setting, {}).get("kstep", {})
    if "horizons_s" not in block:
        raise ValueError(f"no k-step rollouts for setting {setting!r}; settings: {sorted(results['settings'])}")
    fig = figure_of(fig, figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    h = block["horizons_s"]
    for label, e in block.items():
        if not isinstance(e, dict) or e.get("status") != "ok":
            continue
        name = f"baseline:{label}" if label in ("nominal", "zero_acc") else label
        vals = [np.inf if v is None else v for v in e["median"]]
        ax.plot(h, vals, ms=4, lw=1.3, **_style(name))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("horizon (s)")
    ax.set_ylabel("median ‖q̂ − q‖ (rad)")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def plot_error_by_distance(results: dict, setting: str, what: str = "torque", *,
                           fig: "Figure | None" = None) -> "Figure":
    """nMSE per bin of the test states' distance to the nearest training state (``what``: ``"torque"`` or ``"acc"``).

    Raises:
        ValueError: not the results of ``real_robots``, an unknown setting or ``what``.
    """
    _check(results)
    if setting not in results["settings"]:
        raise ValueError(f"unknown setting {setting!r}; settings: {sorted(results['settings'])}")
    if what not in ("torque", "acc"):
        raise ValueError(f"what must be 'torque' or 'acc', got {what!r}")
    p = results["settings"][setting]
    edges = p["distance"]["edges"]
    mid = list(range(len(edges) - 1))  # one tick per bin (quantile bins: their widths differ by orders)
    fig = figure_of(fig, figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    rows = {"baseline:nominal": p["baselines"]["nominal"], **p["estimators"]}
    for name, e in rows.items():
        curve = (e.get("by_distance") or {}).get(what)
        if e.get("status", "ok") != "ok" or curve is None:
            continue
        ax.plot(mid, [np.nan if v is None else v for v in curve], ms=4, lw=1.3, **_style(name))
    ax.set_yscale("log")
    ax.set_xticks(mid, [f"{a:.2g}–{b:.2g}" for a, b in zip(edges[:-1], edges[1:])])
    ax.set_xlabel("distance to the nearest training state (standardized q, q̇), quantile bins")
    ax.set_ylabel(f"{'torque' if what == 'torque' else 'q̈'} nMSE")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


#: What :func:`real_table` shows.
REAL_TABLES = ("torque", "acc", "acc_logged", "acc_all", "acc_logged_all")


def real_table(results: dict, setting: str, what: str = "torque") -> tuple[list[str], list[list[str]]]:
    """``(header, rows)`` of one setting for :func:`i2f_tutorial.book.show_table`: nMSE per joint, the
    median over joints and (``what="acc"``) the not-PD and singular B̂ counts; baselines first.

    Args:
        results: ``run.results``. setting: e.g. ``"ur10:78"``.
        what: ``"torque"``, ``"acc"`` (against the estimated q̈: the default ``forward_model`` call of the inverse
            models) or ``"acc_logged"`` (UR10: the logged q̈); ``"acc_all"`` / ``"acc_logged_all"``: the inverse models'
            solve of eq. 3 on every joint (the experiment's ``repair``).
    Raises:
        ValueError: an unknown setting or ``what``.
    """
    _check(results)
    if setting not in results["settings"]:
        raise ValueError(f"unknown setting {setting!r}; settings: {sorted(results['settings'])}")
    if what not in REAL_TABLES:
        raise ValueError(f"what must be one of {REAL_TABLES}, got {what!r}")
    p = results["settings"][setting]
    n = p["dof"]
    header = ["estimator", *[f"joint {j + 1}" for j in range(n)], "median"]
    if what != "torque":
        header += ["not PD", "singular"]
    rows = []
    entries = {**{f"baseline:{b}": v for b, v in p["baselines"].items()}, **p["estimators"]}
    for name, e in entries.items():
        label = BASELINE_LABELS.get(name, label_of(name).replace("$_{FD}$", "_FD"))
        if e.get("status", "ok") != "ok":
            rows.append([label, *(["failed"] * n), e.get("error", "")[:60]] + (["", ""] if what != "torque" else []))
            continue
        if what not in e:
            continue
        v = e[what]["nmse_per_joint"]
        row = [label, *[("n/a" if x is None else f"{x:.3g}") for x in v], f"{median_over_joints(v):.3g}"]
        if what != "torque":
            row += ["" if e.get("not_pd") is None else str(e["not_pd"]),
                    "" if e.get("singular") is None else str(e["singular"])]
        rows.append(row)
    return header, rows
