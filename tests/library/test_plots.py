"""Tests for i2f_tutorial.plots: figures of data sets and rollouts draw the data they are given."""
from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

from i2f_tutorial import estimators, plots
from i2f_tutorial.rollout import Rollout, divergence


def _fake_dataset(rate=100.0, seconds=40.0, n=3, seed=0):
    t = np.arange(int(seconds * rate)) / rate
    freqs = np.array([0.3, 0.6, 2.0])[:n]
    q = np.sin(2 * np.pi * t[:, None] * freqs)
    qd = 2 * np.pi * freqs * np.cos(2 * np.pi * t[:, None] * freqs)
    qdd = -((2 * np.pi * freqs) ** 2) * q
    tau_true = 3.0 * q
    tau = tau_true + 0.01 * np.random.default_rng(seed).standard_normal(q.shape)
    return SimpleNamespace(q=q, qd=qd, qdd=qdd, tau=tau, tau_true=tau_true, rate=rate), freqs


def test_plot_trajectory_draws_every_signal():
    import matplotlib.pyplot as plt

    plots.set_style()
    ds, _ = _fake_dataset()
    fig = plots.plot_trajectory(ds, seconds=5.0, joints=[0, 2])
    axes = fig.axes
    assert len(axes) == 4
    for ax in axes[:3]:
        assert len(ax.lines) == 2
        assert len(ax.lines[0].get_xdata()) == 500
    np.testing.assert_allclose(axes[1].lines[1].get_ydata(), ds.qd[:500, 2])
    # torques: true lines, then the noisy measurements as dots
    np.testing.assert_allclose(axes[3].lines[0].get_ydata(), ds.tau_true[:500, 0])
    np.testing.assert_allclose(axes[3].lines[2].get_ydata(), ds.tau[:500, 0])
    assert axes[3].lines[2].get_linestyle() == "None"
    assert len(fig.legends) == 1
    with pytest.raises(ValueError, match="joints"):
        plots.plot_trajectory(ds, joints=[3])
    with pytest.raises(TypeError, match="missing"):
        plots.plot_trajectory(SimpleNamespace(q=ds.q, rate=100.0))
    plt.close("all")


def test_plot_spectrum_peaks_at_signal_frequency():
    import matplotlib.pyplot as plt

    ds, freqs = _fake_dataset()
    ax = plots.plot_spectrum(ds, signal="q", cutoff=1.0)
    for line, f0 in zip(ax.lines[:3], freqs):
        f, p = line.get_xdata(), line.get_ydata()
        assert abs(f[np.argmax(p)] - f0) < 0.05
    cut = ax.lines[3]
    assert np.allclose(cut.get_xdata(), 1.0)
    with pytest.raises(ValueError, match="signal must be one of"):
        plots.plot_spectrum(ds, signal="x")
    plt.close("all")


def _rollout(q, rate=100.0, diverged_at=None):
    q = np.asarray(q, dtype=float)
    T = len(q)
    return Rollout(np.arange(T) / rate, q, np.zeros_like(q), np.zeros_like(q), "rk4", "zoh", diverged_at)


@pytest.fixture
def rollouts():
    t = np.arange(50) / 100.0
    ref = np.stack([np.sin(t), np.cos(t)], axis=1)
    stopped = ref + 0.01
    stopped[30:] = np.nan
    return {
        "true robot": _rollout(ref),
        estimators.labels()["gip"]: _rollout(ref + 1e-3 * t[:, None]),
        "my model": _rollout(ref - 0.02),
        "stopped": _rollout(stopped, diverged_at=30),
    }


def test_plot_rollouts_draws_positions_and_divergence(rollouts):
    fig = plots.plot_rollouts(rollouts, reference="true robot")
    axes = fig.axes
    assert len(axes) == 3  # two joints + the divergence panel
    labels = list(rollouts)
    for j, ax in enumerate(axes[:2]):
        assert [ln.get_label() for ln in ax.lines] == labels
        for ln, lab in zip(ax.lines, labels):
            np.testing.assert_array_equal(ln.get_ydata(), rollouts[lab].q[:, j])
        assert ax.lines[0].get_linestyle() == "-" and ax.lines[1].get_linestyle() == "--"
    div = axes[2]
    curves = [ln for ln in div.lines if ln.get_label() in labels]
    assert [ln.get_label() for ln in curves] == labels[1:]  # no curve for the reference itself
    d = divergence(rollouts["true robot"].q, rollouts["my model"].q)
    np.testing.assert_allclose(curves[1].get_ydata(), d)
    np.testing.assert_allclose(curves[1].get_ydata(), 0.02 * np.sqrt(2))
    # a dotted line at the last integrated sample of the stopped rollout
    (vline,) = [ln for ln in div.lines if ln.get_linestyle() == ":"]
    assert np.allclose(vline.get_xdata(), rollouts["stopped"].t[29])
    plt.close(fig)


def test_plot_rollouts_default_colours_follow_the_registry(rollouts):
    fig = plots.plot_rollouts(rollouts)  # reference: the first
    colours = {ln.get_label(): ln.get_color() for ln in fig.axes[0].lines}
    assert colours["true robot"] == estimators.TRUTH_COLOR
    assert colours[estimators.labels()["gip"]] == estimators.colors()["gip"]
    assert colours["my model"] == "C1" and colours["stopped"] == "C2"
    plt.close(fig)
    fig = plots.plot_rollouts(rollouts, colors={"my model": "tab:purple"}, joints=[1])
    assert len(fig.axes) == 2
    colours = {ln.get_label(): ln.get_color() for ln in fig.axes[0].lines}
    assert colours["my model"] == "tab:purple" and colours["true robot"] == estimators.TRUTH_COLOR
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), rollouts["true robot"].q[:, 1])
    plt.close(fig)


def test_plot_rollouts_rejects_bad_arguments(rollouts):
    with pytest.raises(ValueError, match="non-empty"):
        plots.plot_rollouts({})
    with pytest.raises(ValueError, match="reference 'nope' is not among"):
        plots.plot_rollouts(rollouts, reference="nope")
    with pytest.raises(ValueError, match="joints"):
        plots.plot_rollouts(rollouts, joints=[2])
    plt.close("all")


# ---------------------------------------------------------------------------- the chapters' other figures
def test_plot_forward_distribution_draws_the_ellipse_of_the_covariance():
    rng = np.random.default_rng(0)
    cov = np.array([[2.0, 0.5], [0.5, 1.0]])
    draws = rng.multivariate_normal([1.0, -1.0], cov, size=500)
    fig, ax = plt.subplots()
    plots.plot_forward_distribution(ax, draws, np.array([1.0, -1.0]), cov, np.array([1.2, -0.8]), color="C1", title="t")
    ell = np.stack([ax.lines[0].get_xdata(), ax.lines[0].get_ydata()]) - np.array([[1.0], [-1.0]])
    # every point of the 95 % ellipse has Mahalanobis radius sqrt(5.991)
    r2 = np.einsum("in,ij,jn->n", ell, np.linalg.inv(cov), ell)
    np.testing.assert_allclose(r2, 5.991, rtol=1e-3)
    assert ax.get_title() == "t" and len(ax.collections) == 1
    with pytest.raises(ValueError, match="draws \\(S, 2\\)"):
        plots.plot_forward_distribution(ax, draws[:, :1], np.zeros(2), cov, np.zeros(2))
    with pytest.raises(ValueError, match="level"):
        plots.plot_forward_distribution(ax, draws, np.zeros(2), cov, np.zeros(2), level=1.0)
    plt.close(fig)


def test_plot_uncertainty_band_and_open_loop():
    t = np.linspace(0, 1, 11)
    fig, ax = plt.subplots()
    plots.plot_uncertainty_band(ax, t, np.sin(t), 0.1 * np.ones(11), np.cos(t), label="GIP")
    np.testing.assert_allclose(ax.lines[1].get_ydata(), np.cos(t))
    with pytest.raises(ValueError, match="one length"):
        plots.plot_uncertainty_band(ax, t, np.sin(t), np.ones(3), np.cos(t))
    plt.close(fig)
    q = np.stack([np.sin(t), np.cos(t)], axis=1)
    fig = plots.plot_open_loop(t, q, q + 0.1)
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), np.full(11, 0.1 * np.sqrt(2)))
    with pytest.raises(ValueError, match="one shape"):
        plots.plot_open_loop(t, q, q[:, :1])
    plt.close(fig)


def test_plot_filter_check_and_energies():
    from i2f_tutorial import logs

    ds, _ = _fake_dataset()
    fc = logs.filter_check(ds.qd, ds.rate, 5.0, joint=0)
    top, bottom = plots.plot_filter_check(fc, ds.qd, ds.rate, title="log, joint 1")
    assert top.get_title() == "log, joint 1" and len(bottom.lines) == 2  # no logged q̈: raw and estimated
    t = np.arange(50) / 10
    fig = plots.plot_energies(t, (np.ones(50), np.zeros(50)), {"gip": (np.ones(50), np.ones(50))})
    assert [len(ax.lines) for ax in fig.axes] == [2, 2]
    with pytest.raises(ValueError, match="gip's energies have 3"):
        plots.plot_energies(t, (np.ones(50), np.zeros(50)), {"gip": (np.ones(3), np.ones(3))})
    plt.close("all")
