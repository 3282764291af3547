"""GIP under a stationary envelope (kernels.GIPEnvelopeKernel): its Gram matrix against the explicit product,
and its posterior mean bounded far from the data where GIP's polynomial is not."""
from __future__ import annotations

import numpy as np
import torch

from conftest import SMALL
from i2f_tutorial import data, inverse2forward, kernels, models


def test_the_gram_matrix_is_gip_times_the_envelope(panda3):
    ds = data.simulate(panda3, duration=1.0, noise_std=0.01, seed=3)
    x = torch.as_tensor(ds.x_inverse[:40])
    k = kernels.GIPEnvelopeKernel.for_joint(panda3, x, torch.as_tensor(ds.tau[:40, 0]))
    q, ell = x[:, :3], k.envelope.lengthscale.detach().reshape(-1)
    envelope = torch.exp(-0.5 * (((q[:, None, :] - q[None, :, :]) / ell) ** 2).sum(-1))
    explicit = k.gip.forward(x, x).detach() * envelope
    torch.testing.assert_close(k.forward(x, x).detach(), explicit, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(k.forward(x, x, diag=True).detach(), torch.diagonal(explicit), rtol=1e-12, atol=1e-12)
    # the envelope starts at three spreads of each position
    torch.testing.assert_close(ell, kernels.gip_envelope.ENVELOPE_START * q.std(0).clamp_min(0.1 / 3.0))


def test_far_from_the_data_the_mean_returns_to_the_prior(panda3):
    train = data.simulate(panda3, duration=2.0, noise_std=0.01, seed=0)
    far = data.simulate(panda3, duration=0.5, noise_std=0.01, seed=1)
    q = far.q + 1.5  # positions off the training curve (the envelope is on raw q, as SE is: not periodic)
    env = models.InverseDynamicsGP(panda3, "gip_env", **SMALL).fit(train)
    gip = models.InverseDynamicsGP(panda3, "gip", **SMALL).fit(train)
    scale = train.tau.std(0)
    e_env = np.abs(env(q, far.qd * 5.0, far.qdd * 5.0) - train.tau.mean(0)) / scale
    e_gip = np.abs(gip(q, far.qd * 5.0, far.qdd * 5.0) - train.tau.mean(0)) / scale
    assert e_env.max() < e_gip.max()
    # near the data it predicts the torques, and Inverse2Forward reads its components (generic path, eqs. 7-9)
    assert np.sqrt(np.mean((env(train.q, train.qd, train.qdd) - train.tau_true) ** 2)) < 0.2 * scale.mean()
    g, B, n = inverse2forward.components(env, train.q[:5], train.qd[:5])
    assert B.shape == (5, 3, 3) and np.all(np.isfinite(B))
