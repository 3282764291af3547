"""The experiments' figures, drawn from their ``results.json`` / ``errors.npz``.

The paper's two figures (error distributions against the DoF, accuracy against the seconds of
data), the model-mismatch and large-data figures; the derived
experiments' k-step and reliability figures are :mod:`~i2f_tutorial.plots.derived`
(re-exported here). Colours and labels come from the estimator registry
(:mod:`~i2f_tutorial.plots.style`). Rollouts are drawn by
:func:`i2f_tutorial.plots.plot_rollouts`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..estimators import FLOOR_COLOR
from .style import color_of as _color, figure_of as _figure, label_of as _label, patch as _patch
from .style import run_estimators as _estimators
from .derived import plot_closed_loop, plot_k_step, plot_reliability

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_error_distributions", "plot_data_efficiency", "plot_by_dof", "plot_k_step", "plot_closed_loop",
           "plot_reliability", "plot_mismatch", "plot_large_data"]


def _settings(errors: dict, prefix: str) -> list:
    out = []
    for k in errors:
        if k.startswith(prefix + "_"):
            out.append(k[len(prefix) + 1 :])
    return sorted(set(out), key=float)


def plot_error_distributions(errors: dict[str, np.ndarray], results: dict | None = None, *,
                             dofs: Sequence[int] | None = None, estimators: Sequence[str] | None = None,
                             fig: "Figure | None" = None, whis: tuple[float, float] = (5, 95)) -> "Figure":
    """The paper's figure 2: distribution of ``|q̈̂_i − q̈_i|`` per joint, per DoF, per estimator.

    Box plots on a log axis (a box spans the quartiles, the line is the median, the whiskers
    the ``whis`` percentiles; outliers are not drawn). A grey tick per joint marks the
    median error of the exact model fed with the measured torques (the noise floor).

    Args:
        errors: ``run.errors`` of the DoF sweep: ``"<est>_<dof>" -> (T, dof)`` arrays.
        results: ``run.results`` (optional; adds the not-PD counts of the inverse estimators to
            the titles, and names the run's estimators).
        dofs: DoFs to draw (default: all in ``errors``).
        estimators: estimator names to draw (default: the run's, else the registered ones in ``errors``).
        fig: matplotlib figure to draw into (default: a new one).
        whis: whisker percentiles.
    Returns:
        The matplotlib ``Figure``.
    """
    if estimators is None:
        estimators = _estimators(results, sorted({k.rsplit("_", 1)[0] for k in errors} - {"floor"}))
    estimators = list(estimators)
    dofs = [str(d) for d in (dofs if dofs is not None else _settings(errors, estimators[0]))]
    if not dofs:
        raise ValueError("errors holds no DoF sweep arrays named '<estimator>_<dof>'")
    fig = _figure(fig, figsize=(3.0 * len(dofs) + 1, 4.0))
    axes = fig.subplots(1, len(dofs), sharey=True, squeeze=False)[0]
    width = 0.8 / len(estimators)
    for ax, d in zip(axes, dofs):
        n = int(d)
        for k, name in enumerate(estimators):
            err = np.asarray(errors[f"{name}_{d}"], dtype=float)
            pos = np.arange(n) + (k - (len(estimators) - 1) / 2) * width
            bp = ax.boxplot([np.maximum(err[:, i], 1e-12) for i in range(n)], positions=pos, widths=0.9 * width,
                            whis=whis, showfliers=False, patch_artist=True, manage_ticks=False)
            for box in bp["boxes"]:
                box.set(facecolor=_color(name), alpha=0.7, linewidth=0.6)
            for part in ("medians", "whiskers", "caps"):
                for line in bp[part]:
                    line.set(color="k" if part == "medians" else _color(name), linewidth=0.8)
        if f"floor_{d}" in errors:
            fl = np.median(np.asarray(errors[f"floor_{d}"], dtype=float), axis=0)
            ax.plot(np.arange(n), fl, "_", ms=18, mew=2, color=FLOOR_COLOR)
        ax.set_yscale("log")
        ax.set_xticks(np.arange(n), [f"{i + 1}" for i in range(n)])
        ax.set_xlabel("joint")
        title = f"{d} DoF"
        if results is not None:
            counts = [f"{_label(e).split(' ')[0]}: {results['acc_error'][e][d]['not_pd']}" for e in estimators
                      if results["acc_error"].get(e, {}).get(d) and results["acc_error"][e][d]["not_pd"] is not None]
            if counts:
                title += "\nnot-PD B̂: " + ", ".join(counts)
        ax.set_title(title)
    axes[0].set_ylabel(r"$|\hat{\ddot q}_i - \ddot q_i|$ [rad/s$^2$]")
    handles = [_patch(_color(e), _label(e)) for e in estimators]
    if any(k.startswith("floor_") for k in errors):
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], marker="_", ms=12, mew=2, ls="", color=FLOOR_COLOR, label="noise floor (median)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles))
    return fig


def plot_data_efficiency(results: dict, *, estimators: Sequence[str] | None = None, fig: "Figure | None" = None,
                         floor: bool = True, torques: str = "measured") -> "Figure":
    """The paper's figure 1: median ``|q̈̂_i − q̈_i|`` per joint vs the seconds of training data.

    Args:
        results: ``run.results`` of the data-efficiency experiment.
        estimators: estimator names to draw (default: the run's).
        fig: matplotlib figure to draw into (default: a new one).
        floor: draw the noise floor (the exact model's median error with the measured torques;
            only with ``torques="measured"``).
        torques: ``"measured"`` (the estimators fed with the measured test torques, as the paper)
            or ``"clean"`` (fed with the noise-free ones: ``results["median_clean"]``).
    Returns:
        The matplotlib ``Figure`` (one panel per joint, log y axis).
    """
    if torques not in ("measured", "clean"):
        raise ValueError(f"torques must be 'measured' or 'clean', got {torques!r}")
    med = results["median"] if torques == "measured" else results.get("median_clean")
    estimators = list(estimators) if estimators is not None else _estimators(results, list(results["median"]))
    if not med or not med.get(estimators[0]):
        raise ValueError(f"results hold no medians for torques={torques!r} (run with config.clean_torques=True)")
    floor = floor and torques == "measured"
    secs = sorted(med[estimators[0]], key=float)
    x = np.array([float(s) for s in secs])
    n = len(med[estimators[0]][secs[0]])
    rows = 1 if n <= 3 else 2
    cols = int(np.ceil(n / rows))
    fig = _figure(fig, figsize=(3.3 * cols, 2.8 * rows + 0.6))
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False)).ravel()
    for i in range(n):
        ax = axes[i]
        for name in estimators:
            y = [med[name][s][i] for s in secs]
            ax.plot(x, y, "o-", ms=3, color=_color(name), label=_label(name))
        if floor and "noise_floor" in results:
            ax.axhline(results["noise_floor"]["median"][i], color=FLOOR_COLOR, ls="--", lw=1, label="noise floor")
        ax.set_yscale("log")
        ax.set_title(f"joint {i + 1}")
        if i % cols == 0:
            ax.set_ylabel("median error [rad/s$^2$]")
        if i >= n - cols:
            ax.set_xlabel("training data [s]")
    for ax in axes[n:]:
        ax.set_visible(False)
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", ncol=len(lab))
    return fig


def plot_by_dof(results: dict, *, highlight: Sequence[str] = (), fig: "Figure | None" = None) -> "Figure":
    """A DoF sweep's torque RMSE (inverse estimators) and q̈ error median (noise-free τ) against the DoF.

    Args:
        results: ``run.results`` of a ``dof_sweep`` run (or :func:`~i2f_tutorial.experiments.merge_results`
            of several on the same data). highlight: estimators drawn with thicker lines.
        fig: figure to draw into (default: a new one).
    Raises:
        ValueError: results without ``rmse`` and ``acc_error_clean`` (not a DoF sweep).
    """
    from ..estimators import get_estimator

    if "rmse" not in results or "acc_error_clean" not in results:
        raise ValueError("plot_by_dof needs the results of a dof_sweep run (no 'rmse' / 'acc_error_clean' block)")
    dofs = [str(d) for d in results["config"]["settings"]]
    x = [int(d) for d in dofs]
    fig = _figure(fig, figsize=(11, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    for e in results["config"]["estimators"]:
        kw = dict(color=_color(e), marker="o", label=_label(e), lw=2.0 if e in highlight else 1.2)
        axes[1].semilogy(x, [results["acc_error_clean"][e][d]["median"] for d in dofs], **kw)
        if get_estimator(e).is_inverse:
            axes[0].semilogy(x, [results["rmse"][e][d] for d in dofs], **kw)
    axes[0].set(title="torque RMSE", xlabel="DoF", ylabel="N·m", xticks=x)
    axes[1].set(title="q̈ error median (noise-free τ)", xlabel="DoF", ylabel="rad/s²", xticks=x)
    axes[1].legend(fontsize=8)
    return fig


def plot_mismatch(results: dict, *, fig: "Figure | None" = None, clean: bool = True) -> "Figure":
    """Torque RMSE and q̈ error median against the training seconds (``model_mismatch`` results), per robot.

    Args:
        results: ``run.results`` of the ``model_mismatch`` experiment.
        fig: figure to draw into (default: a new one).
        clean: the q̈ errors with the noise-free torques (model error only; ``False``: measured torques).
    Returns:
        The figure.
    Raises:
        ValueError: results without ``rmse`` per robot (not a ``model_mismatch`` run).
    """
    if "mismatch" not in results or "rmse" not in results:
        raise ValueError("plot_mismatch needs the results of the model_mismatch experiment")
    robots = list(results["acc_error"])
    fig = _figure(fig, figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(2, len(robots), squeeze=False)
    acc = results["acc_error_clean" if clean else "acc_error"]
    for c, r in enumerate(robots):
        for row, (block, ylabel) in enumerate([(results["rmse"].get(r, {}), "torque RMSE (N·m)"),
                                               (acc[r], f"q̈ error median{' (noise-free τ)' if clean else ''} (rad/s²)")]):
            ax = axes[row, c]
            for e in [x for x in _estimators(results, list(block)) if x in block]:
                secs = sorted(block[e], key=float)
                vals = [block[e][s] if row == 0 else block[e][s]["median"] for s in secs]
                ax.plot([float(s) for s in secs], vals, "o-", color=_color(e), label=_label(e), ms=4, lw=1.4)
            if row == 1:
                fl = results["noise_floor"][r]
                secs = sorted(fl, key=float)
                if not clean:
                    ax.plot([float(s) for s in secs], [fl[s]["median"] for s in secs], "--", color=FLOOR_COLOR,
                            label="noise floor")
                ax.set_xlabel("training data (s)")
            ax.set_yscale("log")
            ax.grid(True, which="major", alpha=0.3)
            if c == 0:
                ax.set_ylabel(ylabel)
        dof = len(results["mismatch"][r]["mass_factors"])
        axes[0, c].set_title(f"{r.upper().rstrip('0123456789') if r.startswith('panda') else r.upper()}, {dof} DoF",
                             fontsize=10)
    handles, labels = axes[0, -1].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside lower center", ncol=4)
    return fig


def plot_large_data(results: dict, *, fig: "Figure | None" = None, clean: bool = True,
                    paper: dict | None = None) -> "Figure":
    """Torque RMSE, q̈ error median and fit time against the training-set size N (``large_data`` results).

    Args:
        results: ``run.results`` of the ``large_data`` experiment.
        fig: figure to draw into (default: a new one).
        clean: the q̈ errors with the noise-free torques (model error only; ``False``: measured torques).
        paper: optional ``{estimator: torque RMSE}`` at the paper's N (its table 1, 3 DoF), drawn as
            stars at ``results["paper_n"]``.
    Returns:
        The figure.
    Raises:
        ValueError: results without ``fit_s`` per estimator (not a ``large_data`` run).
    """
    if "fit_s" not in results or "paper_n" not in results:
        raise ValueError("plot_large_data needs the results of the large_data experiment")
    fig = _figure(fig, figsize=(12, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    acc = results["acc_error_clean" if clean else "acc_error"]
    blocks = [(results["rmse"], lambda v: v, "torque RMSE (N·m)"),
              (acc, lambda v: v["median"], f"q̈ error median{' (noise-free τ)' if clean else ''} (rad/s²)"),
              (results["fit_s"], lambda v: v, "fit time (s)")]
    # the exact posterior as open circles, so a weight-space curve on top of it (the same posterior) leaves it visible
    marker = {"exact": dict(marker="o", ms=8, mfc="none", mew=1.4), "weight_space": dict(marker="s", ms=4),
              "inducing": dict(marker="^", ms=5), "svgp": dict(marker="v", ms=5)}
    for ax, (block, value, title) in zip(axes, blocks):
        for e in [x for x in _estimators(results, list(block)) if x in block]:
            ns = sorted(block[e], key=int)
            style = marker.get(results.get("methods", {}).get(e, "exact"), marker["exact"])
            ax.plot([int(n) for n in ns], [value(block[e][n]) for n in ns], "-", color=_color(e), label=_label(e),
                    lw=1.4, **style)
        ax.axvline(results["paper_n"], color="0.6", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("training samples N")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
    for e, v in (paper or {}).items():
        axes[0].plot([results["paper_n"]], [v], "*", color=_color(e), ms=11, mec="k", mew=0.6,
                     label=f"{_label(e)}, paper")
    if not clean:
        fl = results["noise_floor"]
        ns = sorted(fl, key=int)
        axes[1].plot([int(n) for n in ns], [fl[n]["median"] for n in ns], "--", color=FLOOR_COLOR, label="noise floor")
    for ax in axes:
        ax.text(results["paper_n"], 0.02, " paper's N", transform=ax.get_xaxis_transform(), fontsize=8, color="0.4",
                va="bottom")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside lower center", ncol=6)
    return fig
