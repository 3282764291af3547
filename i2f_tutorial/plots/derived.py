"""The figures of the derived experiments: k-step prediction errors and closed-loop tracking
(``forward_use``) and reliability diagrams (``uncertainty``), drawn from their ``results.json`` and
``errors.npz``."""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from .style import color_of as _color, figure_of as _figure, label_of as _label

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_k_step", "plot_closed_loop", "plot_reliability"]


def _setups(blocks: dict, setups: Sequence[str] | None, what: str) -> list[str]:
    """The setups to draw (all of ``blocks`` by default); a ValueError names an unknown one."""
    names = list(blocks) if setups is None else list(setups)
    for s in names:
        if s not in blocks:
            raise ValueError(f"no {what} results for setup {s!r}; there are {list(blocks)}")
    return names


def _setup_title(setup: str, source: dict | None) -> str:
    """``"PANDA, 3 DoF"`` / ``"UR10, 100 s of data"`` for a forward_use setup."""
    name, _, value = setup.partition(":")
    robot = (source or {}).get("robot", "").split("-")[0].upper() or name  # "panda-3dof" -> "PANDA"
    if name == "dof_sweep":
        return f"{robot}, {value} DoF"
    if name == "data_efficiency":
        return f"{robot}, {value} s of data"
    return f"{robot}, {setup}"


def plot_k_step(results: dict, *, setups: Sequence[str] | None = None, fig: "Figure | None" = None,
                band: bool = True) -> "Figure":
    """k-step prediction error against the horizon (``forward_use`` results), one panel per setup.

    Each line is the median over the start states of ``‖q̂(t + k h) − q(t + k h)‖₂`` for one model
    (the true robot, black: the floor set by the torque noise and the integrator), the band its
    quartiles; log-log axes. A model whose integration stopped at more than half the start
    states has no median there (the line ends).

    Args:
        results: ``run.results`` of the ``forward_use`` experiment.
        setups: which setups (default: all, in the results' order).
        fig: figure to draw into (default: a new one). band: draw the quartile bands.
    Returns:
        The figure.
    Raises:
        ValueError: results without ``k_step`` (not a ``forward_use`` run), or an unknown setup.
    """
    if "k_step" not in results:
        raise ValueError("plot_k_step needs the results of the forward_use experiment (no 'k_step' block)")
    blocks = results["k_step"]
    names = _setups(blocks, setups, "k-step")
    fig = _figure(fig, figsize=(11, 6.5), layout="constrained")
    cols = min(3, len(names))
    rows = int(np.ceil(len(names) / cols))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, s in zip(axes.ravel(), names):
        b = blocks[s]
        h = np.asarray(b["horizons_s"])
        models = [m for m in b if isinstance(b[m], dict)]
        for m in models:
            med = np.array([np.nan if v is None else v for v in b[m]["median"]], dtype=float)
            color = "k" if m == "true" else _color(m)
            label = "true robot (floor)" if m == "true" else _label(m)
            ax.plot(h, med, "o-", color=color, label=label, ms=3, lw=1.4)
            if band:
                lo = np.array([np.nan if v is None else v for v in b[m]["q25"]], dtype=float)
                hi = np.array([np.nan if v is None else v for v in b[m]["q75"]], dtype=float)
                ax.fill_between(h, lo, hi, color=color, alpha=0.15, lw=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(_setup_title(s, results.get("sources", {}).get(s)), fontsize=10)
        ax.set_xlabel("horizon (s)")
        ax.grid(True, which="major", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("position error (rad)")
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    axes.ravel()[0].legend(fontsize=8, loc="upper left")
    return fig


def plot_reliability(results: dict, *, setups: Sequence[str] | None = None, which: str = "measured",
                     fig: "Figure | None" = None) -> "Figure":
    """Reliability diagram of the uncertainty on q̈ (``uncertainty`` results), one panel per setup.

    For each model, the fraction of test states whose error lies within the nominal central
    interval (averaged over the joints; the bars span the joints' range) against the nominal level.
    A calibrated model lies on the diagonal; below it the model is overconfident (its intervals
    are too narrow), above it underconfident. The grey band marks 90-98 % at the nominal 95 %.

    Args:
        results: ``run.results`` of the ``uncertainty`` experiment.
        setups: which setups (default: all). which: ``"measured"`` (noisy torques) or ``"clean"``.
        fig: figure to draw into (default: a new one).
    Returns:
        The figure.
    Raises:
        ValueError: results without ``calibration`` (not an ``uncertainty`` run), an unknown setup or ``which``.
    """
    if "calibration" not in results:
        raise ValueError("plot_reliability needs the results of the uncertainty experiment (no 'calibration' block)")
    if which not in ("measured", "clean"):
        raise ValueError(f"which must be 'measured' or 'clean', got {which!r}")
    blocks = results["calibration"]
    names = _setups(blocks, setups, "calibration")
    fig = _figure(fig, figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, s in zip(axes, names):
        b = blocks[s]
        ax.plot([0, 1], [0, 1], color="0.4", lw=0.8, ls="--")
        ax.fill_between([0.93, 0.97], [0.90, 0.90], [0.98, 0.98], color="0.85", lw=0)
        for m, v in b.items():
            if not isinstance(v, dict) or v.get(which) is None:
                continue
            lv = np.asarray(v[which]["levels"])
            cov = np.asarray(v[which]["coverage"])
            ax.errorbar(lv, cov.mean(axis=1), yerr=[cov.mean(axis=1) - cov.min(axis=1), cov.max(axis=1) - cov.mean(axis=1)],
                        fmt="o-", ms=3, lw=1.3, capsize=2, color=_color(m), label=_label(m))
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_aspect("equal")
        ax.set_title(_setup_title(s, results.get("sources", {}).get(s)), fontsize=10)
        ax.set_xlabel("nominal coverage")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("observed coverage")
    axes[0].legend(fontsize=8, loc="upper left")
    return fig


def plot_closed_loop(errors: dict, setups: Sequence[str], models: Sequence[str], *, rate: float = 100.0,
                     fig: "Figure | None" = None) -> "Figure":
    """Closed-loop tracking error against time in the segment (``forward_use``), one panel per setup.

    Each line is the median over the segments of the computed-torque loop's tracking error with one
    model as the simulator (``errors["cl_<model>_<setup>"]``, one row per segment; a stopped segment
    counts as an infinite error); the true robot in black; log scale.

    Args:
        errors: ``run.errors`` of a ``forward_use`` run. setups: its closed-loop setups.
        models: the models to draw (``"true"`` and estimator names). rate: the loop's rate, Hz.
        fig: figure to draw into (default: a new one).
    Raises:
        ValueError: no setups, or a setup or model without its array in ``errors``.
    """
    if not setups:
        raise ValueError("plot_closed_loop needs at least one closed-loop setup")
    for s in setups:
        for m in models:
            if f"cl_{m}_{s}" not in errors:
                raise ValueError(f"no closed-loop errors of model {m!r} on setup {s!r} (key 'cl_{m}_{s}')")
    fig = _figure(fig, figsize=(4.2 * len(setups), 3.4), layout="constrained")
    axes = fig.subplots(1, len(setups), squeeze=False)[0]
    for ax, s in zip(axes, setups):
        for m in models:
            e = np.asarray(errors[f"cl_{m}_{s}"], dtype=float)
            t = np.arange(e.shape[1]) / rate
            med = np.median(np.where(np.isnan(e), np.inf, e), axis=0)
            ax.plot(t, med, color="k" if m == "true" else _color(m), label="true robot" if m == "true" else _label(m))
        ax.set_yscale("log")
        ax.set_xlabel("time in the segment (s)")
        ax.set_title(s, fontsize=10)
    axes[0].set_ylabel("tracking error, median over segments (rad)")
    axes[0].legend(fontsize=8)
    return fig

