"""GPyTorch's stochastic variational GP (SVGP, Hensman et al. 2013), fitted into the inducing representation.

:func:`fit_svgp` trains GPyTorch's own SVGP on mini-batches and writes its q(u) as an
:class:`~i2f_tutorial.gp.InducingPosterior` (``inducing = (L_Z, L_B)`` with ``|L_B^-1 k|^2 = a^T S~ a``),
so every fast path of the mean and the variances reads it unchanged.
"""
from __future__ import annotations

import math
import warnings

import gpytorch
import torch
from tqdm import tqdm

from ..._checks import check_seed
from .._linalg import chol_of_inverse, cholesky_with_jitter, ql_lower
from .base import FitKnobs, PosteriorHost
from .inducing import INDUCING_CHUNK, InducingPosterior, inducing_inputs, inducing_kzz

__all__ = ["SVGPModel", "SVGPPosterior", "fit_svgp", "set_whitened_q"]


class SVGPModel(gpytorch.models.ApproximateGP):
    """GPyTorch's SVGP of :func:`fit_svgp`: zero mean, a given kernel, whitened q(u) on M inducing inputs.

    Args:
        kernel: the covariance (shared with the JointGP, not copied). z: (M, d) initial inducing inputs.
        learn_inducing: Z a parameter (else a buffer). jitter: ``jitter_val`` added to K_ZZ (and to k**).
    """

    def __init__(self, kernel: gpytorch.kernels.Kernel, z: torch.Tensor, *, learn_inducing: bool = True,
                 jitter: float | None = None):
        dist = gpytorch.variational.CholeskyVariationalDistribution(z.shape[0])
        strategy = gpytorch.variational.VariationalStrategy(self, z, dist, learn_inducing_locations=learn_inducing,
                                                            jitter_val=jitter)
        super().__init__(strategy)
        self.mean_module = gpytorch.means.ZeroMean()
        self.covar_module = kernel

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


@torch.no_grad()
def set_whitened_q(vd: gpytorch.variational.CholeskyVariationalDistribution, post: InducingPosterior) -> None:
    """Write the SGPR posterior ``post`` into ``vd`` as GPyTorch's whitened q(v):
    ``m~ = L_Z^T alpha_Z`` and ``C`` with ``C C^T = S~ = (G G^T)^-1``, ``G = L_Z^-1 L_B``."""
    Lz, LB = post.inducing
    vd.variational_mean.copy_((Lz.mT @ post.alpha)[:, 0])
    vd.chol_variational_covar.copy_(chol_of_inverse(torch.linalg.solve_triangular(Lz, LB, upper=False)))


def fit_svgp(host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, *, batch_size: int = 1024,
             epochs: int = 2, lr: float = 0.01, learn_inducing: bool = True, optimal_q: bool = True,
             seed: int = 0, chunk: int = INDUCING_CHUNK, desc: str = "",
             progress: bool = False) -> tuple[InducingPosterior, SVGPModel, list[float]]:
    """GPyTorch's stochastic variational GP (SVGP, Hensman et al. 2013) on all N rows, by mini-batches.

    The model is GPyTorch's own (:class:`SVGPModel`: ``ApproximateGP``, ``CholeskyVariationalDistribution``,
    whitened ``VariationalStrategy``, ``ZeroMean`` since the targets are standardized, this GP's kernel),
    trained on GPyTorch's ``VariationalELBO`` (Hensman et al. 2013, eq. 4 there):
    ``ELBO = sum_i E_q(f_i)[log N(y_i | f_i, sigma^2)] - KL(q(u) || p(u))``, its sum estimated on shuffled
    mini-batches of ``batch_size`` rows (``N / |B|`` times the batch's sum; GPyTorch divides by N), by Adam
    at rate ``lr`` for ``epochs`` passes over the N rows (a ``torch.Generator`` seeded with ``seed`` draws the
    batches: the same seed gives identical numbers). Whitening (Matthews 2017): ``u = f(Z) = L_Z v`` with
    ``L_Z L_Z^T = K_ZZ + jitter I``, ``p(v) = N(0, I)``, ``q(v) = N(m~, S~)``, ``S~ = C C^T``; then
    ``q(f*)`` has mean ``k_Z*^T L_Z^-T m~`` and variance ``k** - a^T a + a^T S~ a``, ``a = L_Z^-1 k_Z*``.

    q(v) starts at SGPR's optimum on the initial Z (:meth:`InducingPosterior.fit_on`; Titsias 2009: the
    ELBO's maximizer over q(u) for fixed Z, ``mu_u = K_ZZ alpha_Z``, ``Sigma_u = sigma^2 K_ZZ S^-1 K_ZZ``),
    whitened: ``m~ = L_Z^T alpha_Z``, ``S~ = G^-T G^-1`` with ``G = L_Z^-1 L_B``. The epochs then mainly move
    Z (with ``learn_inducing``; q(v) follows it). With ``optimal_q`` (the default) q(v) is set at the end to
    the same closed-form maximizer for the learned Z and written into GPyTorch's distribution: on nearly
    noise-free torques (sigma^2 of 1e-5 to 1e-7 in standardized units) the ELBO is so stiff in q(u)
    (curvature ``K_ZX K_XZ / sigma^2``) that a few epochs of mini-batch Adam leave q(u) far from its
    optimum, test errors 3 to 100 times SGPR's (2-DoF PANDA, N = 1,500, M = 60), while the learned Z
    does raise the bound. ``optimal_q=False`` keeps Adam's q(v) as trained.

    Trained: q(v) and Z only. The kernel's hyperparameters stay the exact marginal likelihood's of the
    subset (as for every method; a noisy mini-batch ELBO over few epochs would add little and make the
    methods incomparable), and the ``GaussianLikelihood`` is initialized to and kept at this GP's noise:
    the ELBO's trace term ``-tr(K_XX - Q_XX) / 2 sigma^2`` pulls sigma up where M is small, and
    ``include_noise`` predictions and the SGPR start use this GP's sigma. ``K_ZZ``'s jitter is
    :meth:`InducingPosterior.fit_on`'s, 1e-6 times its mean diagonal (GPyTorch's ``jitter_val``).

    Afterwards q(v) is in the inducing representation that every fast path reads (mean, variance,
    ``covariance_blocks``, ``functional_variance``, Inverse2Forward's components, save/load): ``x_train``
    the learned Z, ``alpha = L_Z^-T m~`` and ``inducing = (L_Z, L_B)`` with ``L_B = L_Z H``,
    ``H H^T = S~^-1``, so that ``|L_B^-1 k|^2 = a^T H^-T H^-1 a = a^T S~ a`` (L_Z from the final Z).
    ``H^-1`` is the lower factor of the QL decomposition ``C^T = Q H^-1`` (:func:`~i2f_tutorial.gp.ql_lower`:
    ``H^-T H^-1 = C C^T``, no inverse of C: Adam's C can have a condition number of 1e14, where
    inverting it costs four digits of the variances).
    GPyTorch's own predictive (``model(x*)``, eval mode) adds ``jitter_val`` to ``k**``; this does not.

    Args:
        x: (N, d) inputs. y: (N,) targets (standardized). z: (M, d) initial inducing inputs.
        batch_size: rows per mini-batch. epochs: passes over the N rows (0: SGPR's optimum, GPyTorch's form).
        lr: Adam's learning rate. learn_inducing: train Z (else a buffer: only q(v) moves).
        optimal_q: end with q(v)'s closed-form optimum for the learned Z (else Adam's q(v)).
        seed: seeds the batches' shuffling. chunk: kernel entries per row block of the SGPR fits.
        desc: label of warnings and the bar. progress: a tqdm bar over steps.
    Returns:
        ``(posterior, model, losses)``: the inducing posterior, the trained GPyTorch model (eval mode; ``model.likelihood`` its likelihood)
        and the negative ELBO per sample of every step.
    """
    kernel = host.kernel
    N = x.shape[0]
    post = InducingPosterior.fit_on(host, x, y, z, chunk=chunk, desc=desc, progress=progress)  # q(u)'s start: SGPR's optimum
    model = SVGPModel(kernel, z, learn_inducing=learn_inducing, jitter=inducing_kzz(kernel, z)[1]).to(device=z.device, dtype=z.dtype)
    strategy = model.variational_strategy
    vd = strategy._variational_distribution
    set_whitened_q(vd, post)
    strategy.variational_params_initialized.fill_(1)  # else GPyTorch resets q(v) to the prior on its first call
    lik = gpytorch.likelihoods.GaussianLikelihood(noise_constraint=gpytorch.constraints.GreaterThan(0.0))
    lik = lik.to(device=z.device, dtype=z.dtype)
    lik.noise = torch.tensor(host.noise_var, dtype=z.dtype, device=z.device)
    lik.requires_grad_(False)
    model.likelihood = lik
    params = [vd.variational_mean, vd.chol_variational_covar] + ([strategy.inducing_points] if learn_inducing else [])
    frozen = [(p, p.requires_grad) for p in kernel.parameters()]
    for p, _ in frozen:
        p.requires_grad_(False)
    mll = gpytorch.mlls.VariationalELBO(lik, model, num_data=N)
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(check_seed("seed", seed))
    steps = math.ceil(N / batch_size)
    history: list[float] = []
    good = [p.detach().clone() for p in params]  # the last parameters with a finite ELBO
    bar = tqdm(total=epochs * steps, desc=f"{desc} svgp", unit="step", disable=not progress, leave=False,
               mininterval=0.5)
    model.train()
    lik.train()
    try:
        for _ in range(epochs):
            perm = torch.randperm(N, generator=gen).to(x.device)
            for s in range(steps):
                idx = perm[s * batch_size : (s + 1) * batch_size]
                opt.zero_grad(set_to_none=True)
                loss = -mll(model(x[idx]), y[idx])
                val = float(loss.detach())
                if not math.isfinite(val):
                    raise RuntimeError(f"non-finite ELBO at step {len(history)}")
                good = [p.detach().clone() for p in params]
                loss.backward()
                opt.step()
                history.append(val)
                bar.update(1)
                if len(history) % 10 == 0:
                    bar.set_postfix(nelbo=f"{val:.4g}")
    except RuntimeError as err:  # a K_ZZ beyond repair or a diverging step: keep the last good parameters
        warnings.warn(f"{desc}: SVGP training stopped early ({err})", RuntimeWarning, stacklevel=3)
        with torch.no_grad():
            for p, g in zip(params, good):
                p.copy_(g)
    finally:
        bar.close()
        for p, req in frozen:
            p.requires_grad_(req)
        model.eval()  # also clears GPyTorch's caches (its K_ZZ factor of the last step's Z)
        lik.eval()
    zf = strategy.inducing_points.detach().clone()
    if optimal_q and epochs > 0:  # q(v) <- its closed-form optimum for the learned Z (Titsias 2009)
        post = InducingPosterior.fit_on(host, x, y, zf, chunk=chunk, desc=desc, progress=progress)
        strategy.jitter_val = inducing_kzz(kernel, zf)[1]
        set_whitened_q(vd, post)
        strategy._clear_cache()
    with torch.no_grad():
        if optimal_q or epochs == 0:  # the last fit_posterior_inducing was on zf: its L_Z serves
            Lz = post.inducing[0]
        else:
            Lz, _ = cholesky_with_jitter(inducing_kzz(kernel, zf)[0], desc=f"{desc} svgp K_ZZ", tril=True)
        alpha = torch.linalg.solve_triangular(Lz.mT, vd.variational_mean.detach().reshape(-1, 1), upper=True)
        Hinv = ql_lower(vd.chol_variational_covar.detach().tril().mT)  # H^-T H^-1 = C C^T = S~
        LB = Lz @ torch.linalg.solve_triangular(Hinv, torch.eye(Hinv.shape[0], dtype=Hinv.dtype, device=Hinv.device),
                                                upper=False)  # L_Z H
    if not (bool(torch.isfinite(alpha).all()) and bool(torch.isfinite(LB).all())):
        raise RuntimeError(f"{desc}: the SVGP posterior is not finite (a singular q(u) covariance)")
    return InducingPosterior(kernel, zf, alpha, noise_var=host.noise_var, inducing=(Lz.contiguous(), LB)), model, history


class SVGPPosterior(InducingPosterior):
    """``method="svgp"``: :func:`fit_svgp` from SGPR's optimum on the random inducing inputs, kept in the
    inducing representation (every variance and fast path is the inducing posterior's)."""

    method = "svgp"

    @classmethod
    def fit(cls, host: PosteriorHost, x: torch.Tensor, y: torch.Tensor, knobs: FitKnobs, *, keep_factor: bool = False,
            desc: str = "", progress: bool = False) -> "SVGPPosterior":
        """GPyTorch's SVGP with the config's ``svgp_*`` knobs and ``learn_inducing``."""
        post, _, _ = fit_svgp(host, x, y, inducing_inputs(x, knobs), batch_size=knobs.svgp_batch_size,
                              epochs=knobs.svgp_epochs, lr=knobs.svgp_lr, learn_inducing=knobs.learn_inducing,
                              optimal_q=knobs.svgp_optimal_q, seed=knobs.seed, chunk=knobs.chunk, desc=desc,
                              progress=progress)
        return cls(post.kernel, post.x_train, post.alpha, noise_var=post.noise_var, inducing=post.inducing)
