"""Figures of the two experiments and of the rollouts (drawn from ``results.json`` / ``errors.npz``)."""
from __future__ import annotations

import numpy as np

from .estimators import ESTIMATORS, LABELS

__all__ = ["ESTIMATOR_COLORS", "plot_error_distributions", "plot_data_efficiency", "plot_rollouts"]

#: One colour per estimator, matching :data:`i2f_tutorial.viz.GHOST_COLORS` (orange, green, red).
ESTIMATOR_COLORS = {"se_fd": "#ff7f0e", "gip": "#2ca02c", "se": "#d62728"}
_FLOOR_COLOR = "0.45"


def _figure(fig, **kw):
    if fig is not None:
        return fig
    import matplotlib.pyplot as plt

    return plt.figure(**kw)


def _settings(errors: dict, prefix: str) -> list:
    out = []
    for k in errors:
        if k.startswith(prefix + "_"):
            out.append(k[len(prefix) + 1 :])
    return sorted(set(out), key=float)


def plot_error_distributions(errors: dict, results: dict | None = None, *, dofs=None, estimators=ESTIMATORS,
                             fig=None, whis=(5, 95)):
    """The paper's figure 2: distribution of ``|q̈̂_i − q̈_i|`` per joint, per DoF, per estimator.

    Box plots on a log axis (a box spans the quartiles, the line is the median, the whiskers
    the ``whis`` percentiles; outliers are not drawn). A grey tick per joint marks the
    median error of the exact model fed with the measured torques (the noise floor).

    Args:
        errors: ``run.errors`` of the DoF sweep: ``"<est>_<dof>" -> (T, dof)`` arrays.
        results: ``run.results`` (optional; adds the not-PD counts to the titles).
        dofs: DoFs to draw (default: all in ``errors``).
        estimators: estimator names to draw.
        fig: matplotlib figure to draw into (default: a new one).
        whis: whisker percentiles.
    Returns:
        The matplotlib ``Figure``.
    """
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
                box.set(facecolor=ESTIMATOR_COLORS.get(name, "C0"), alpha=0.7, linewidth=0.6)
            for part in ("medians", "whiskers", "caps"):
                for line in bp[part]:
                    line.set(color="k" if part == "medians" else ESTIMATOR_COLORS.get(name, "C0"), linewidth=0.8)
        if f"floor_{d}" in errors:
            fl = np.median(np.asarray(errors[f"floor_{d}"], dtype=float), axis=0)
            ax.plot(np.arange(n), fl, "_", ms=18, mew=2, color=_FLOOR_COLOR)
        ax.set_yscale("log")
        ax.set_xticks(np.arange(n), [f"{i + 1}" for i in range(n)])
        ax.set_xlabel("joint")
        title = f"{d} DoF"
        if results is not None:
            counts = [f"{LABELS[e].split(' ')[0]}: {results['acc_error'][e][d]['not_pd']}"
                      for e in ("se", "gip") if e in estimators and results["acc_error"].get(e, {}).get(d)]
            if counts:
                title += "\nnot-PD B̂: " + ", ".join(counts)
        ax.set_title(title)
    axes[0].set_ylabel(r"$|\hat{\ddot q}_i - \ddot q_i|$ [rad/s$^2$]")
    handles = [_patch(ESTIMATOR_COLORS.get(e, "C0"), LABELS.get(e, e)) for e in estimators]
    if any(k.startswith("floor_") for k in errors):
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], marker="_", ms=12, mew=2, ls="", color=_FLOOR_COLOR, label="noise floor (median)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles))
    return fig


def _patch(color, label):
    from matplotlib.patches import Patch

    return Patch(facecolor=color, alpha=0.7, label=label)


def plot_data_efficiency(results: dict, *, estimators=ESTIMATORS, fig=None, floor: bool = True,
                         torques: str = "measured"):
    """The paper's figure 1: median ``|q̈̂_i − q̈_i|`` per joint vs the seconds of training data.

    Args:
        results: ``run.results`` of the data-efficiency experiment.
        estimators: estimator names to draw.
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
            ax.plot(x, y, "o-", ms=3, color=ESTIMATOR_COLORS.get(name, "C0"), label=LABELS.get(name, name))
        if floor and "noise_floor" in results:
            ax.axhline(results["noise_floor"]["median"][i], color=_FLOOR_COLOR, ls="--", lw=1, label="noise floor")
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


def plot_rollouts(rollouts: dict, *, reference: str | None = None, joints=None, colors=None, fig=None):
    """Joint trajectories of several rollouts and their divergence from a reference rollout.

    Args:
        rollouts: label -> :class:`~i2f_tutorial.rollout.Rollout` (same time grid).
        reference: label of the reference (default: the first).
        joints: joint indices to draw (0-based; default all).
        colors: label -> matplotlib colour (default: black for the reference, then C1, C2, ...).
        fig: matplotlib figure to draw into (default: a new one).
    Returns:
        The matplotlib ``Figure``: one panel per joint with ``q_i(t)``, and a last panel with
        ``‖q(t) − q_ref(t)‖`` on a log axis.
    """
    from ..rollout import divergence

    if not rollouts:
        raise ValueError("rollouts must be a non-empty mapping label -> Rollout")
    labels = list(rollouts)
    reference = labels[0] if reference is None else reference
    if reference not in rollouts:
        raise ValueError(f"reference {reference!r} is not among the rollouts {labels}")
    ref = rollouts[reference]
    n = ref.q.shape[1]
    sel = list(range(n)) if joints is None else [int(j) for j in joints]
    default = {lab: ("k" if lab == reference else f"C{k}") for k, lab in enumerate(labels)}
    colors = {**default, **(colors or {})}
    fig = _figure(fig, figsize=(8.0, 1.6 * (len(sel) + 1) + 0.5))
    axes = fig.subplots(len(sel) + 1, 1, sharex=True, squeeze=False)[:, 0]
    for ax, j in zip(axes, sel):
        for lab in labels:
            r = rollouts[lab]
            ax.plot(r.t, r.q[:, j], color=colors[lab], lw=1.6 if lab == reference else 1.2,
                    ls="-" if lab == reference else "--", label=lab)
        ax.set_ylabel(f"$q_{j + 1}$ [rad]")
    ax = axes[-1]
    for lab in labels:
        if lab == reference:
            continue
        r = rollouts[lab]
        d = divergence(ref.q, r.q)
        ax.semilogy(r.t, np.maximum(d, 1e-12), color=colors[lab], label=lab)
        if r.diverged_at is not None:
            ax.axvline(r.t[r.diverged_at - 1], color=colors[lab], ls=":", lw=1)
    ax.set_ylabel(r"$\|q - q_{\mathrm{ref}}\|$ [rad]")
    ax.set_title(f"divergence from {reference}", fontsize=9)
    ax.set_xlabel("time [s]")
    axes[0].legend(ncol=len(labels), loc="upper left")
    return fig
