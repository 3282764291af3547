"""Matplotlib figures of the book: the style, data sets, rollouts and the chapters' other figures.

One style call per chapter (:func:`set_style`), then figures of a
:class:`~i2f_tutorial.data.Dataset` (:func:`plot_trajectory`, :func:`plot_spectrum`), of
simulated trajectories (:func:`plot_rollouts`, :func:`plot_open_loop`, :func:`plot_uncertainty_band`),
of a forward model's distribution at one state (:func:`plot_forward_distribution`), of the
acceleration filter's check on a real log (:func:`plot_filter_check`) and of learned energies
(:func:`plot_energies`). Estimators keep the colours of the registry
:mod:`i2f_tutorial.estimators` in every figure. Each function returns its ``Figure`` or
``Axes`` and never calls ``plt.show()``.

The experiments' figures live here too (:mod:`~i2f_tutorial.plots.results` for the experiments' results,
:mod:`~i2f_tutorial.plots.derived` for the forward-use and uncertainty setups, :mod:`~i2f_tutorial.plots.real`
for the real logs, :mod:`~i2f_tutorial.plots.style` for the colours and labels they share); each takes a
``results.json`` dict and is also :mod:`i2f_tutorial.experiments`' ``plot_*`` (the seed studies' figure,
:func:`~i2f_tutorial.experiments.seeds.plot_seeds`, sits with their statistics).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from .. import estimators

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..data import Dataset
    from ..rollout import Rollout

from .real import (BASELINE_LABELS, median_over_joints, plot_error_by_distance, plot_real_k_step,  # noqa: E402
                   plot_real_robots, real_table)
from .results import (plot_by_dof, plot_closed_loop, plot_data_efficiency, plot_error_distributions,  # noqa: E402
                      plot_k_step, plot_large_data, plot_mismatch, plot_reliability)

__all__ = ["set_style", "plot_trajectory", "plot_spectrum", "plot_rollouts", "plot_forward_distribution",
           "plot_uncertainty_band", "plot_filter_check", "plot_energies", "plot_open_loop",
           # the experiments' figures (results.py, derived.py) and the real logs' (real.py); also experiments.plot_*
           "plot_error_distributions", "plot_data_efficiency", "plot_by_dof", "plot_k_step", "plot_closed_loop",
           "plot_reliability", "plot_mismatch", "plot_large_data", "plot_real_robots", "plot_real_k_step",
           "plot_error_by_distance", "real_table", "BASELINE_LABELS", "median_over_joints"]


def _figure(fig: Figure | None, **kw: Any) -> Figure:
    if fig is not None:
        return fig
    import matplotlib.pyplot as plt

    return plt.figure(**kw)


def set_style() -> None:
    """Apply the book's matplotlib style (call once per chapter)."""
    import matplotlib as mpl

    mpl.rcParams.update(
        {
            "figure.figsize": (8.0, 4.5),
            "figure.dpi": 100,
            "savefig.dpi": 150,
            "figure.constrained_layout.use": True,
            "font.size": 10,
            "axes.titlesize": 10,
            "axes.labelsize": 10,
            "legend.fontsize": 8,
            "legend.frameon": False,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "lines.linewidth": 1.2,
        }
    )


def _check_dataset(ds: Dataset, fields: Sequence[str]) -> None:
    missing = [f for f in (*fields, "rate") if not hasattr(ds, f)]
    if missing:
        raise TypeError(f"ds must be a data.Dataset with fields {fields} and rate; missing {missing}")


def _joint_selection(joints: Sequence[int] | None, n: int) -> list[int]:
    sel = list(range(n)) if joints is None else [int(j) for j in joints]
    if not sel or any(not 0 <= j < n for j in sel):
        raise ValueError(f"joints must be indices in 0..{n - 1}, got {joints!r}")
    return sel


def plot_trajectory(
    ds: Dataset, *, seconds: float | None = None, joints: Sequence[int] | None = None, fig: Figure | None = None
) -> Figure:
    """Plot q, q̇, q̈ and τ of a dataset against time, one curve per joint.

    The torque panel shows the noise-free ``tau_true`` as lines and the measured
    ``tau`` (with its Gaussian noise) as dots; a real log (``tau_true`` None) shows
    the measured torques as lines.

    Args:
        ds: a :class:`~i2f_tutorial.data.Dataset` (fields ``q, qd, qdd, tau, tau_true``
            of shape ``(T, n)``, ``rate`` in Hz).
        seconds: plot only the first ``seconds`` s (default: all).
        joints: joint indices to plot (0-based; default all).
        fig: optional matplotlib figure to draw into.
    Returns:
        The matplotlib ``Figure`` (4 stacked axes sharing the time axis).
    """
    _check_dataset(ds, ("q", "qd", "qdd", "tau", "tau_true"))
    measured_only = ds.tau_true is None  # a real log: no noise-free torques
    q = np.asarray(ds.q)
    T, n = q.shape
    sel = _joint_selection(joints, n)
    m = T if seconds is None else int(min(T, max(1, round(float(seconds) * ds.rate))))
    t = np.arange(m) / float(ds.rate)
    fig = _figure(fig, figsize=(8.0, 7.0))
    axes = fig.subplots(4, 1, sharex=True)
    rows = [
        (ds.q, "$q$ [rad]"),
        (ds.qd, r"$\dot q$ [rad/s]"),
        (ds.qdd, r"$\ddot q$ [rad/s$^2$]"),
        (ds.tau if measured_only else ds.tau_true, r"$\tau$ [N$\cdot$m]"),
    ]
    for ax, (x, label) in zip(axes, rows):
        x = np.asarray(x)
        for j in sel:
            ax.plot(t, x[:m, j], color=f"C{j % 10}", label=f"joint {j + 1}")
        ax.set_ylabel(label)
    tau = np.asarray(ds.tau)
    for j in ([] if measured_only else sel):
        axes[3].plot(t, tau[:m, j], ".", ms=1.5, alpha=0.5, color=f"C{j % 10}")
    handles = list(axes[0].lines)
    handles += axes[3].plot([], [], "-", color="0.4", label="measured" if measured_only else "true")
    handles += [] if measured_only else axes[3].plot([], [], ".", color="0.4", label="measured (noisy)")
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 5))
    axes[-1].set_xlabel("time [s]")
    return fig


def plot_spectrum(
    ds: Dataset,
    *,
    signal: str = "q",
    cutoff: float | None = 1.0,
    joints: Sequence[int] | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Power spectral density (Welch) of one signal per joint, with the cut-off frequency.

    Welch segments of about 20 s (resolution ~0.05 Hz, or the whole record if shorter).

    Args:
        ds: a :class:`~i2f_tutorial.data.Dataset`.
        signal: ``"q"``, ``"qd"``, ``"qdd"``, ``"tau"`` or ``"tau_true"``.
        cutoff: frequency in Hz drawn as a vertical line (the reference trajectory's
            low-pass cut-off), or None.
        joints: joint indices (0-based; default all).
        ax: optional matplotlib axes.
    Returns:
        The matplotlib ``Axes``.
    """
    import matplotlib.pyplot as plt
    from scipy.signal import welch

    signals = ("q", "qd", "qdd", "tau", "tau_true")
    if signal not in signals:
        raise ValueError(f"signal must be one of {signals}, got {signal!r}")
    _check_dataset(ds, (signal,))
    if getattr(ds, signal) is None:
        raise ValueError(f"{signal} is not available for this data set (a real log has only the measured tau)")
    x = np.asarray(getattr(ds, signal))
    T, n = x.shape
    sel = _joint_selection(joints, n)
    fs = float(ds.rate)
    nperseg = int(min(T, 2 ** int(np.ceil(np.log2(20.0 * fs)))))  # ~0.05 Hz resolution
    f, p = welch(x[:, sel], fs=fs, nperseg=nperseg, axis=0)
    if ax is None:
        _, ax = plt.subplots(figsize=(7.0, 3.5))
    for k, j in enumerate(sel):
        ax.semilogy(f[1:], p[1:, k], color=f"C{j % 10}", label=f"joint {j + 1}")
    top = float(np.max(p[1:]))
    low = float(np.min(p[1:]))
    if top > 0:  # keep ten decades below the peak, not the round-off floor
        ax.set_ylim(max(low, top * 1e-10) / 2, top * 2)
    if cutoff is not None:
        ax.axvline(float(cutoff), color="k", ls="--", lw=1, label=f"cut-off {float(cutoff):g} Hz")
    units = {"q": "rad²/Hz", "qd": "(rad/s)²/Hz", "qdd": "(rad/s²)²/Hz", "tau": "(N·m)²/Hz", "tau_true": "(N·m)²/Hz"}
    ax.set_xscale("log")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"PSD of {signal} [{units[signal]}]")
    ax.legend(ncol=2)
    return ax


def _default_colors(labels: Sequence[str], reference: str) -> dict[str, Any]:
    """The reference in TRUTH_COLOR, estimators by their registry colour, the rest C1, C2, ..."""
    by_label = {}
    for e in estimators.ESTIMATORS.values():
        by_label.setdefault(e.label, e.color)
        by_label.setdefault(e.math_label, e.color)
    out, k = {}, 0
    for lab in labels:
        if lab == reference:
            out[lab] = estimators.TRUTH_COLOR
        elif lab in by_label:
            out[lab] = by_label[lab]
        else:
            k += 1
            out[lab] = f"C{k}"
    return out


def plot_rollouts(
    rollouts: Mapping[str, Rollout],
    *,
    reference: str | None = None,
    joints: Sequence[int] | None = None,
    colors: Mapping[str, Any] | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Joint trajectories of several rollouts and their divergence from a reference rollout.

    Args:
        rollouts: label -> :class:`~i2f_tutorial.rollout.Rollout`, all on the same time grid
            (``q`` of shape ``(T, n)`` in rad, ``t`` of shape ``(T,)`` in s).
        reference: label of the reference, e.g. ``"true robot"`` (default: the first).
        joints: joint indices to draw (0-based; default all).
        colors: label -> matplotlib colour, overriding the defaults: the reference in
            :data:`~i2f_tutorial.estimators.TRUTH_COLOR`, a label equal to an estimator's
            label (e.g. ``"GIP (I2F)"``, see :func:`~i2f_tutorial.estimators.labels`) in that
            estimator's colour, any other label in C1, C2, ...
        fig: matplotlib figure to draw into (default: a new one).
    Returns:
        The matplotlib ``Figure``: one panel per joint with ``q_i(t)`` [rad] (the reference
        solid, the others dashed), and a last panel with ``‖q(t) − q_ref(t)‖`` [rad] on a log
        axis (a dotted vertical line where a rollout's integration stopped).
    Raises:
        ValueError: no rollouts, or ``reference`` not among them.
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
    sel = _joint_selection(joints, n)
    colors = {**_default_colors(labels, reference), **(colors or {})}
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


# --------------------------------------------------------------------------- the chapters' other figures
def plot_forward_distribution(ax: "Axes", draws: np.ndarray, mean: np.ndarray, cov: np.ndarray, truth: np.ndarray, *,
                              color: Any = "C0", title: str | None = None, level: float = 0.95) -> "Axes":
    """Monte Carlo draws of q̈ at one state against the delta method's ellipse (two joints).

    Args:
        ax: the axes to draw into.
        draws: ``(S, 2)`` draws of (q̈₁, q̈₂) (:func:`~i2f_tutorial.inverse2forward.sample_forward_dynamics`).
        mean: ``(2,)`` the delta method's mean; cov: ``(2, 2)`` its covariance
            (:func:`~i2f_tutorial.inverse2forward.forward_dynamics` with ``return_cov=True``).
        truth: ``(2,)`` the true q̈. color: the draws' colour. title: the axes' title.
        level: the ellipse's probability (0.95: the chi-square quantile 5.991 with 2 degrees of freedom).
    Raises:
        ValueError: shapes other than these, or a level outside (0, 1).
    """
    draws, mean, cov, truth = (np.asarray(a, dtype=float) for a in (draws, mean, cov, truth))
    if draws.ndim != 2 or draws.shape[1] != 2 or mean.shape != (2,) or cov.shape != (2, 2) or truth.shape != (2,):
        raise ValueError(f"plot_forward_distribution takes draws (S, 2), mean (2,), cov (2, 2) and truth (2,), got "
                         f"{draws.shape}, {mean.shape}, {cov.shape} and {truth.shape}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    ax.scatter(draws[:, 0], draws[:, 1], s=2, alpha=0.25, color=color, label="Monte Carlo draws")
    lam, V = np.linalg.eigh(cov)
    th = np.linspace(0, 2 * np.pi, 200)
    r2 = -2.0 * np.log1p(-level)  # the chi-square quantile with 2 degrees of freedom
    ell = mean[:, None] + V @ (np.sqrt(np.maximum(lam, 0.0) * r2)[:, None] * np.stack([np.cos(th), np.sin(th)]))
    ax.plot(ell[0], ell[1], "k-", lw=1.2, label=f"delta method, {100 * level:.0f} %")
    ax.plot(*truth, "*", color="k", ms=12, label="true q̈")
    if title is not None:
        ax.set_title(title, fontsize=9)
    ax.set_xlabel("q̈₁ (rad/s²)")
    ax.set_ylabel("q̈₂ (rad/s²)")
    ax.legend(fontsize=8)
    return ax


def plot_uncertainty_band(ax: "Axes", t: np.ndarray, mean: np.ndarray, std: np.ndarray, truth: np.ndarray, *,
                          color: Any = "C0", label: str = "model", title: str | None = None) -> "Axes":
    """One joint of an open-loop rollout with its ±2σ band beside the recorded trajectory.

    Args:
        ax: the axes. t: ``(T,)`` times, s. mean, std: ``(T,)`` the rollout's mean and standard
            deviation of q (:func:`~i2f_tutorial.rollout.propagate_uncertainty`). truth: ``(T,)`` the
            recorded q. color, label: the model's. title: the axes' title.
    Raises:
        ValueError: arrays of different lengths.
    """
    t, mean, std, truth = (np.asarray(a, dtype=float) for a in (t, mean, std, truth))
    if not t.ndim == mean.ndim == std.ndim == truth.ndim == 1 or not len(t) == len(mean) == len(std) == len(truth):
        raise ValueError(f"plot_uncertainty_band takes four 1-D arrays of one length, got {t.shape}, {mean.shape}, "
                         f"{std.shape} and {truth.shape}")
    ax.fill_between(t, mean - 2 * std, mean + 2 * std, color=color, alpha=0.25, lw=0, label="± 2σ")
    ax.plot(t, mean, color=color, lw=1.4, label=f"{label} mean")
    ax.plot(t, truth, "k--", lw=1.0, label="recorded")
    if title is not None:
        ax.set_title(title, fontsize=9)
    return ax


def plot_filter_check(check: Any, qd: np.ndarray, rate: float, *, title: str = "", axes: Sequence["Axes"] | None = None,
                      seconds: float = 3.0) -> Sequence["Axes"]:
    """The acceleration filter's check on one joint of a log: spectra (top) and a stretch of q̈ (bottom).

    Args:
        check: a :class:`~i2f_tutorial.logs.FilterCheck` (:func:`~i2f_tutorial.logs.filter_check`).
        qd: ``(T, n)`` the log's velocities (they pick the stretch: the middle of the moving samples).
        rate: the log's rate, Hz. title: the top axes' title.
        axes: two axes, top and bottom (default: a new figure with both).
        seconds: length of the stretch shown, s.
    Returns:
        The two axes.
    """
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(2, 1, figsize=(5.5, 6), layout="constrained")
    top, bottom = axes
    fc = check
    top.semilogy(fc.freqs, fc.psd_raw, color="0.6", label="central difference of q̇")
    if fc.psd_given is not None:
        top.semilogy(fc.freqs, fc.psd_given, color="C3", alpha=0.6, label="logged q̈")
    top.semilogy(fc.freqs, fc.psd_estimated, color="C0", label="estimated q̈")
    top.axvline(fc.cutoff, color="k", ls="--", lw=1, label=f"cut-off {fc.cutoff:g} Hz")
    top.set_xlabel("frequency (Hz)")
    top.set_ylabel("PSD ((rad/s²)²/Hz)")
    top.set_title(title, fontsize=10)
    top.legend(fontsize=7)
    qd = np.asarray(qd, dtype=float)
    moving = np.flatnonzero(np.abs(qd).sum(1) > 0.05)
    k0 = int(moving[len(moving) // 2]) if moving.size else 0
    sl = slice(k0, min(len(qd), k0 + int(seconds * rate)))
    t = np.arange(len(qd))[sl] / rate
    bottom.plot(t, fc.qdd_raw[sl], color="0.6", lw=0.8, label="central difference of q̇")
    if fc.qdd_given is not None:
        bottom.plot(t, fc.qdd_given[sl], color="C3", lw=0.6, alpha=0.6, label="logged q̈")
    bottom.plot(t, fc.qdd_estimated[sl], color="C0", lw=1.4, label="estimated q̈")
    bottom.set_xlabel("time (s)")
    bottom.set_ylabel("q̈ (rad/s²)")
    bottom.legend(fontsize=7)
    return axes


def plot_energies(t: np.ndarray, truth: tuple[np.ndarray, np.ndarray], learned: Mapping[str, tuple[np.ndarray, np.ndarray]],
                  *, fig: "Figure | None" = None) -> "Figure":
    """Kinetic and potential energy along a trajectory: the truth (black) and each learned model (dashed).

    Args:
        t: ``(T,)`` times, s. truth: ``(T_kin, V_pot)`` from Pinocchio. learned: estimator name ->
            its ``(T̂, V̂)`` (V̂ with its mean offset removed: no torque sees it). fig: figure to draw into.
    Raises:
        ValueError: an array whose length is not ``len(t)``.
    """
    t = np.asarray(t, dtype=float)
    for name, (kin, pot) in {"truth": truth, **learned}.items():
        if len(kin) != len(t) or len(pot) != len(t):
            raise ValueError(f"plot_energies: {name}'s energies have {len(kin)} and {len(pot)} samples, t has {len(t)}")
    fig = _figure(fig, figsize=(11, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, k in zip(axes, (0, 1)):
        ax.plot(t, truth[k], color="k", lw=2.5, label="Pinocchio")
        for name, pair in learned.items():
            ax.plot(t, pair[k], color=estimators.colors().get(name), lw=1.2, ls="--", label=estimators.labels().get(name, name))
    axes[0].set(title="kinetic energy T", xlabel="t (s)", ylabel="J")
    axes[1].set(title="potential energy V (up to a constant)", xlabel="t (s)", ylabel="J")
    axes[0].legend()
    return fig


def plot_open_loop(t: np.ndarray, q_log: np.ndarray, q_model: np.ndarray, *, color: Any = "C0",
                   fig: "Figure | None" = None) -> "Figure":
    """An open-loop rollout against the log: the joints (logged solid, rollout dashed) and the position error.

    Args:
        t: ``(T,)`` times, s. q_log, q_model: ``(T, n)`` the logged and the simulated positions.
        color: the error curve's colour (the model's). fig: figure to draw into.
    Raises:
        ValueError: shapes that differ, or not ``(len(t), n)``.
    """
    from ..rollout import divergence

    q_log, q_model = np.asarray(q_log, dtype=float), np.asarray(q_model, dtype=float)
    if q_log.shape != q_model.shape or q_log.ndim != 2 or len(q_log) != len(t):
        raise ValueError(f"plot_open_loop takes q_log and q_model of one shape (len(t), n), got {q_log.shape} and "
                         f"{q_model.shape} with len(t) = {len(t)}")
    fig = _figure(fig, figsize=(11, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for j in range(q_log.shape[1]):
        axes[0].plot(t, q_log[:, j], color=f"C{j}", lw=1.6)
        axes[0].plot(t, q_model[:, j], color=f"C{j}", ls="--", lw=1.0)
    axes[0].set_xlabel("time (s)")
    axes[0].set_ylabel("q (rad): logged solid, rollout dashed")
    axes[1].plot(t, divergence(q_log, q_model), color=color)
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("‖q̂ − q‖ (rad)")
    return fig

