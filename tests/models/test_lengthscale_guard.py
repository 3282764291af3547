"""The ``min_lengthscale`` guard of SE kernels (TrainingConfig.min_lengthscale, issue: GPs below a 10-NN on real logs).

A log is one 1-D curve through state space with residuals correlated in time; there the marginal likelihood
picks lengthscales far below the inputs' spread that interpolate the residual along the curve. The guard
refits with every lengthscale held above ``min_lengthscale`` times its column's std; where the learned
lengthscales are already above that floor (the simulated robots) it leaves the fit bit-identical.
"""
import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter1d

from i2f_tutorial import models, robots
from i2f_tutorial.data import Dataset

FAST = dict(n_subset=200, iterations=60, lbfgs_iterations=20, progress=False)


def curve_log(n=400, seed=0):
    """A 2-DoF black-box 'log': one curve through (q, qd, qdd) and torques with a time-correlated residual."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 12.0, n)
    q = np.stack([np.sin(0.7 * t), 0.5 * np.sin(1.3 * t + 0.4)], 1)
    qd = np.gradient(q, t, axis=0)
    qdd = np.gradient(qd, t, axis=0)
    resid = gaussian_filter1d(rng.normal(size=(n, 2)), 3, axis=0)
    resid = resid / resid.std(0)  # a residual correlated over a few samples (friction, filtering, ...)
    tau = np.stack([3 * np.sin(q[:, 0]) + qdd[:, 0], 2 * np.cos(q[:, 1]) + 0.5 * qd[:, 1]], 1) + resid
    return Dataset(q=q, qd=qd, qdd=qdd, tau=tau)


def lengthscales(m, j):
    return m.gps_[j].kernel.base_kernel.lengthscale.detach().numpy().ravel()


def test_guard_holds_lengthscales_above_the_floor():
    torch.set_num_threads(1)
    log = curve_log()
    bb = robots.black_box(2)
    x = np.hstack([log.q, log.qd, log.qdd])
    off = models.InverseDynamicsGP(bb, "se", min_lengthscale=0.0, **FAST).fit(log)
    on = models.InverseDynamicsGP(bb, "se", **FAST).fit(log)
    sub = x[on.subset_]
    floor = 0.3 * sub.std(0, ddof=1)
    # without the guard the likelihood goes below the floor on this curve (the failure the guard is for)
    assert any((lengthscales(off, j) < floor).any() for j in range(2))
    for j in range(2):
        assert (lengthscales(on, j) >= floor * (1 - 1e-9)).all()
    assert any(gp.lengthscale_guard for gp in on.gps_)
    assert not any(gp.lengthscale_guard for gp in off.gps_)


def test_guard_is_inactive_where_lengthscales_are_long():
    """A smooth function on well-spread inputs: the guard does not fire, the fit is bit-identical to the unguarded one."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(1)
    q, qd, qdd = (rng.uniform(-1, 1, size=(200, 1)) for _ in range(3))
    log = Dataset(q=q, qd=qd, qdd=qdd, tau=np.sin(q) + 0.5 * qd + qdd + 0.01 * rng.normal(size=q.shape))
    bb = robots.black_box(1)
    a = models.InverseDynamicsGP(bb, "se", **FAST).fit(log)
    b = models.InverseDynamicsGP(bb, "se", min_lengthscale=0.0, **FAST).fit(log)
    assert not a.gps_[0].lengthscale_guard
    np.testing.assert_array_equal(lengthscales(a, 0), lengthscales(b, 0))
    np.testing.assert_array_equal(a(q, qd, qdd), b(q, qd, qdd))


def test_min_lengthscale_knob():
    assert models.TrainingConfig().min_lengthscale == 0.3
    assert "min_lengthscale" not in models.TrainingConfig().as_dict()  # cache keys of default models unchanged
    assert models.TrainingConfig(min_lengthscale=0.5).as_dict()["min_lengthscale"] == 0.5
    with pytest.raises(ValueError):
        models.TrainingConfig(min_lengthscale=-1.0)
