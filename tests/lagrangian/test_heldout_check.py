"""The Lagrangian models' held-out check in forward_model's default call: LIP and the function-space Lagrangian GP
are conditioned on other rows with their hyperparameters kept (``conditioned_on``, against the fitted posterior on
the same rows and against a fresh posterior solve), DeLaN is refitted on each half (``refitted_on``, against a
fresh fit with the same knobs)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from i2f_tutorial import data, inverse2forward, robots
from i2f_tutorial.lagrangian import DeLaNModel, LagrangianGP, LIPModel

SMALL_DELAN = dict(hidden=(16, 16), iterations=60, batch_size=128, progress=False)


@pytest.fixture(scope="module")
def sets():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        robot = robots.load("panda", dof=2)
        yield robot, data.simulate(robot, duration=4.0, seed=0), data.simulate(robot, duration=2.0, seed=1)
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module", params=["lip", "lagrangian_gp"])
def gp_model(request, sets):
    robot, train, _ = sets
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model = (LIPModel(robot, n_subset=60, lbfgs_iterations=10) if request.param == "lip"
                 else LagrangianGP(robot, "gip", n_subset=60, lbfgs_iterations=10)).fit(train)
    return model


def test_conditioned_on_the_training_rows_is_the_fitted_posterior(gp_model, sets):
    _, train, test = sets
    before = gp_model(test.q, test.qd, test.qdd)
    same = gp_model.conditioned_on(train.q, train.qd, train.qdd, train.tau)
    assert type(same) is type(gp_model) and same is not gp_model
    np.testing.assert_array_equal(same(test.q, test.qd, test.qdd), before)
    for a, b in zip(same.components(test.q, test.qd), gp_model.components(test.q, test.qd)):
        np.testing.assert_array_equal(a, b)


def test_conditioned_on_fewer_rows_keeps_the_hyperparameters_and_leaves_the_model(gp_model, sets):
    _, train, test = sets
    before = gp_model(test.q, test.qd, test.qdd)
    half = gp_model.conditioned_on(train.q[:200], train.qd[:200], train.qdd[:200], train.tau[:200])
    np.testing.assert_array_equal(half.noise_std_, gp_model.noise_std_)
    assert not np.allclose(half(test.q, test.qd, test.qdd), before, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(gp_model(test.q, test.qd, test.qdd), before)  # the fitted model is untouched
    # the posterior on those rows, solved directly: LIP's weight posterior mean, the GP's kernel weights
    rows = [torch.as_tensor(a[:200]) for a in (train.q, train.qd, train.qdd, train.tau)]
    if isinstance(gp_model, LIPModel):
        post = gp_model._posterior(*rows, torch.as_tensor(gp_model.prior_variance_), torch.as_tensor(gp_model.noise_std_))
        np.testing.assert_allclose(half.w_, post.mean.numpy(), rtol=1e-10, atol=1e-12)
    else:
        scale, pos = gp_model._hyper()
        K = gp_model.kernel_.cross(scale, pos, tuple(rows[:3]), tuple(rows[:3]))
        K = K + torch.diag(torch.as_tensor(gp_model.noise_std_).repeat(200) ** 2)
        alpha = torch.linalg.solve(K, rows[3].reshape(-1))
        Ks = gp_model.kernel_.cross(scale, pos, tuple(torch.as_tensor(a) for a in (test.q, test.qd, test.qdd)),
                                    tuple(rows[:3]))
        np.testing.assert_allclose(half(test.q, test.qd, test.qdd).reshape(-1), (Ks @ alpha).numpy(),
                                   rtol=1e-7, atol=1e-7 * float(np.abs(before).max()))


def test_conditioned_on_refuses_bad_rows(gp_model, sets):
    _, train, _ = sets
    with pytest.raises(ValueError, match="at least 2 rows"):
        gp_model.conditioned_on(train.q[:1], train.qd[:1], train.qdd[:1], train.tau[:1])
    with pytest.raises(ValueError):
        gp_model.conditioned_on(train.q[:, :1], train.qd[:, :1], train.qdd[:, :1], train.tau[:, :1])  # 1 DoF of 2
    bad = train.tau[:50].copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError):
        gp_model.conditioned_on(train.q[:50], train.qd[:50], train.qdd[:50], bad)


def test_the_default_call_checks_a_lagrangian_gp_held_out(gp_model):
    inside = inverse2forward.validated_identifiability(gp_model, heldout=False)
    held = inverse2forward.validated_identifiability(gp_model)
    assert "held out" not in inside.source and held.source == "fit sample, held out, validated"
    assert np.all(held.predicted_nmse >= 0) and not np.array_equal(held.predicted_nmse, inside.predicted_nmse)


def test_delan_refitted_on_is_a_fresh_fit_with_the_same_knobs(sets):
    robot, train, test = sets
    model = DeLaNModel(robot, **SMALL_DELAN).fit(train)
    before = model(test.q, test.qd, test.qdd)
    rows = slice(0, 200)
    refit = model.refitted_on(train.q[rows], train.qd[rows], train.qdd[rows], train.tau[rows])
    fresh = DeLaNModel(robot, **SMALL_DELAN).fit(train.subset(rows))
    assert refit is not model and refit.iterations == model.iterations and refit.hidden == model.hidden
    np.testing.assert_array_equal(refit(test.q, test.qd, test.qdd), fresh(test.q, test.qd, test.qdd))
    np.testing.assert_array_equal(model(test.q, test.qd, test.qdd), before)  # the fitted model is untouched
    with pytest.raises(ValueError):
        model.refitted_on(train.q[:, :1], train.qd[:, :1], train.qdd[:, :1], train.tau[:, :1])


def _counting(model, monkeypatch):
    seen, own = [], model.refitted_on

    def counting(q, qd, qdd, tau):
        seen.append(len(q))
        return own(q, qd, qdd, tau)

    monkeypatch.setattr(model, "refitted_on", counting)
    return seen


def test_the_default_call_refits_delan_on_each_half(sets, monkeypatch):
    """A DeLaN whose solve passes on its own rows is refitted on each half and checked on the other."""
    robot, train, _ = sets
    model = DeLaNModel(robot, hidden=(32, 32), iterations=300, batch_size=256, progress=False).fit(train)
    inside = inverse2forward.validated_identifiability(model, heldout=False)
    # measured: r = 11 and 21 on its own rows, 0.70 and 5.2 held out
    assert inside.determined.any() and "held out" not in inside.source
    seen = _counting(model, monkeypatch)
    held = inverse2forward.validated_identifiability(model)
    m = len(model.fit_sample_["q"])
    assert len(seen) == inverse2forward.REFIT_FOLDS == 2 and all(m // 2 - m // 50 <= k <= m // 2 for k in seen)
    assert held.source == "fit sample, held out, validated"
    assert not np.array_equal(held.predicted_nmse, inside.predicted_nmse)  # solved by the refits, not the model


def test_no_refit_where_no_joint_passes_on_the_models_own_rows(sets, monkeypatch):
    """Where the check on the model's own rows already hands every joint over, its verdict stands: no refit."""
    robot, _, _ = sets
    noisy = data.simulate(robot, duration=4.0, noise_std=100.0, seed=0)  # torques buried in noise: no inertia seen
    model = DeLaNModel(robot, **SMALL_DELAN).fit(noisy)  # measured in sample: r = 0.09 and 0.22, both below 1
    seen = _counting(model, monkeypatch)
    measure = inverse2forward.validated_identifiability(model)
    assert not seen and not measure.determined.any() and measure.source == "fit sample, validated"
    np.testing.assert_array_equal(measure.ratio, inverse2forward.validated_identifiability(model, heldout=False).ratio)
