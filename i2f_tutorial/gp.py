"""One exact GP per joint: hyperparameters by marginal likelihood, posterior by one Cholesky (eq. 4).

:class:`JointGP` is the exact, zero-mean GP that every model of :mod:`i2f_tutorial.models` fits
once per joint: :meth:`JointGP.fit_hyperparameters` maximizes the exact marginal likelihood of a
subset (Adam, then L-BFGS), :meth:`JointGP.fit_posterior` computes ``alpha = (K + sigma^2 I)^-1 y``
on all N rows with one Cholesky (escalating jitter when needed, :func:`cholesky_with_jitter`).
Any GPyTorch kernel works; a kernel of :mod:`i2f_tutorial.kernels` brings its own fast paths.
"""
from __future__ import annotations

import contextlib
import copy
import math
import warnings
from typing import Callable, Iterator

import gpytorch
import numpy as np
import torch
from tqdm import tqdm

from .kernels import dense_matrix, gram_upper, gram_with_grad, posterior_mean

__all__ = ["JointGP", "cho_solve", "cholesky_with_jitter", "flush_denormals", "random_subset", "MAX_JITTER_TRIES"]

#: Number of jitter escalations tried before a Cholesky failure is an error.
MAX_JITTER_TRIES = 8
#: Loss an L-BFGS line search sees at a point where the marginal likelihood cannot be evaluated.
_FAILED_PROBE = 1e10


def _flushing_denormals() -> bool:
    tiny = torch.finfo(torch.float64).tiny
    return float(torch.tensor(tiny / 4, dtype=torch.float64) * 1.0) == 0.0


@contextlib.contextmanager
def flush_denormals() -> Iterator[None]:
    """Within the block, CPU arithmetic flushes subnormal floats (``|x| < 2.2e-308``) to zero.

    An SE kernel with short lengthscales fills K with entries like ``exp(-800)``, and the
    Cholesky makes more of them; float64 arithmetic on subnormals is many times slower on x86
    (one UR10 joint's Cholesky at N = 10,000 on one thread: 22.9 s, 10.6 s flushed). What they
    change in any result is below 1e-300 in absolute terms. The previous mode is restored on exit
    (no effect where the CPU has no such mode). Also usable as a decorator.
    """
    before = _flushing_denormals()
    if not before:
        torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if not before:
            torch.set_flush_denormal(False)


class JointGP(torch.nn.Module):
    """One exact, zero-mean GP with Gaussian noise: ``y = f(x) + e``, ``f ~ GP(0, k)`` (eq. 4).

    The noise variance is ``exp(2 log_noise_std) + noise_floor**2`` (log space, with a floor that
    keeps the Cholesky of low-rank kernels such as GIP stable).

    Args:
        kernel: a GPyTorch kernel, float64 (the default) or float32; the noise parameter takes its
            dtype and device (``.to(device=..., dtype=...)`` moves the whole GP), and every tensor the
            GP computes follows its inputs' dtype and device.
        noise_floor: smallest noise standard deviation (same units as y).
        noise_std: initial noise standard deviation.

    Attributes:
        x_train: (N, d) training inputs, set by :meth:`fit_posterior`.
        alpha: (N, 1) weights ``(K + sigma^2 I)^-1 y``, set by :meth:`fit_posterior`.
        jitter: jitter the Cholesky needed (0 when none).
        chol: the kept (N, N) Cholesky factor, or None.
        y_mean, y_scale: the affine map of the targets: the GP models ``(y - y_mean) / y_scale``
            (set by the models when they standardize, see ``TrainingConfig.standardize``), so a
            constant offset or a unit change of the targets leaves the fit unchanged. ``noise()``,
            ``noise_var``, ``alpha`` and the kernel live in these standardized units; :meth:`mean`
            and :meth:`variance` return target units.
    """

    def __init__(self, kernel: gpytorch.kernels.Kernel, *, noise_floor: float, noise_std: float):
        super().__init__()
        self.kernel = kernel
        self.noise_floor = max(float(noise_floor), 0.0)
        init = max(noise_std**2 - self.noise_floor**2, self.noise_floor**2, 1e-24)
        like = next(iter(kernel.parameters()), None)  # the noise parameter takes the kernel's dtype and device
        self.log_noise_std = torch.nn.Parameter(torch.tensor(
            0.5 * math.log(init), dtype=torch.float64 if like is None else like.dtype, device=None if like is None else like.device))
        self.x_train: torch.Tensor | None = None  # (N, d), set by fit_posterior
        self.alpha: torch.Tensor | None = None  # (N, 1)
        self.chol: torch.Tensor | None = None  # (N, N) lower factor, kept only when asked
        self.jitter = 0.0
        self.y_mean = 0.0
        self.y_scale = 1.0
        #: ``(L_Z, L_B)`` of an inducing-point posterior (:meth:`fit_posterior_inducing`: ``L_Z L_Z^T = K_ZZ``,
        #: ``L_B L_B^T = K_ZZ + K_ZX K_XZ / sigma^2``), else None.
        self.inducing: tuple[torch.Tensor, torch.Tensor] | None = None
        #: The weight-space mean ``w`` (D F,) of a ``method="weight_space"`` posterior
        #: (:meth:`fit_posterior_weight_space`), else None: the mean and the components come from it.
        self.weights: torch.Tensor | None = None

    def noise(self) -> torch.Tensor:
        """Noise variance sigma^2 (a differentiable scalar)."""
        return (2.0 * self.log_noise_std).exp() + self.noise_floor**2

    @property
    def noise_var(self) -> float:
        """Current noise variance sigma^2 (standardized units)."""
        return float(self.noise().detach())

    @property
    def noise_std(self) -> float:
        """Learned noise standard deviation in target units (``sqrt(noise_var) * y_scale``)."""
        return math.sqrt(self.noise_var) * self.y_scale

    # -- hyperparameters --------------------------------------------------------------------------
    def _nll_step(self, x: torch.Tensor, y: torch.Tensor) -> float:
        """Negative log marginal likelihood per sample, with its gradient accumulated in ``.grad``.

        ``-log p(y) / M = (y^T alpha / 2 + sum log L_ii + M log(2 pi) / 2) / M`` and its gradient
        ``(1/2M) tr((K^-1 - alpha alpha^T) dK/dtheta)`` (Rasmussen & Williams eq. 5.9), obtained by
        contracting ``dK/dtheta`` with ``W = (K^-1 - alpha alpha^T) / 2M``
        (:func:`~i2f_tutorial.kernels.gram_with_grad`: the kernel's closed form, or autograd of
        ``sum(W * K)``): one Cholesky and one inverse, no autograd through the factorization.
        """
        m = x.shape[0]
        K, kernel_backward = gram_with_grad(self.kernel, x)
        noise = self.noise()
        with torch.no_grad():
            Kn = K.clone()
            Kn.diagonal().add_(noise.detach())
            L, _ = cholesky_with_jitter(Kn, desc="marginal likelihood", warn=False, tril=False)
            alpha = cho_solve(L, y.reshape(-1, 1))
            nll = (0.5 * float(y @ alpha[:, 0]) + float(L.diagonal().log().sum())) / m + 0.5 * math.log(2 * math.pi)
            W = torch.cholesky_inverse(L)
            W.sub_(alpha @ alpha.T).mul_(0.5 / m)
        kernel_backward(W)  # the kernel's closed form where it has one (gram_with_grad), else autograd
        (noise * W.diagonal().sum()).backward()
        return nll

    @flush_denormals()
    def fit_hyperparameters(self, x: torch.Tensor, y: torch.Tensor, *, iterations: int, lr: float, lbfgs_iterations: int = 0,
                            tolerance: float = 0.0, patience: int = 10, progress: bool = True,
                            desc: str = "") -> list[float]:
        """Maximize the exact marginal likelihood of ``(x, y)`` with Adam, then optionally L-BFGS.

        The loss is the negative log marginal likelihood divided by the number of samples (as
        GPyTorch's ``ExactMarginalLogLikelihood``). The parameters with the lowest loss seen are kept.

        Args:
            x: (M, d) training subset inputs. y: (M,) targets.
            iterations: most Adam steps. lr: Adam learning rate.
            lbfgs_iterations: most L-BFGS iterations after Adam (0: none).
            tolerance: convergence criterion (loss per sample, nats): Adam stops once the lowest
                loss has improved by less than ``tolerance`` over the last ``patience`` steps, and
                L-BFGS once a step changes the loss by less (its ``tolerance_change``). 0: run
                every iteration.
            patience: the window of Adam steps the criterion looks back over.
            progress: show a tqdm bar. desc: its label.

        Returns:
            The loss per step (Adam steps, then L-BFGS function evaluations; NaN where a line search
            probed hyperparameters at which the likelihood cannot be evaluated, see below).

        An Adam step whose loss is not finite ends the optimization (a warning). A line-search
        probe of L-BFGS that overflows the kernel or is not positive definite (its extrapolation
        multiplies the step up to tenfold: with GIP's product of n + 1 factors in exp(raw)
        hyperparameters, the kernel overflows float64 there) is answered with a very high loss,
        so the search shortens the step and goes on.
        """
        params = [p for p in self.parameters() if p.requires_grad]
        history: list[float] = []
        best = [math.inf, copy.deepcopy(self.state_dict())]

        def step() -> float:
            for p in params:
                p.grad = None
            val = self._nll_step(x, y)
            history.append(val)
            if math.isfinite(val) and val < best[0]:
                best[0], best[1] = val, copy.deepcopy(self.state_dict())
            return val

        def probe() -> float:
            """An L-BFGS evaluation. Its line search extrapolates (up to 10x per try) and can probe
            hyperparameters whose kernel overflows or is not positive definite; such a point is
            reported as a very high loss with zero gradient, so the search backs off to a shorter
            step instead of ending the optimization (recorded as NaN in the loss history)."""
            try:
                return step()
            except RuntimeError:
                for p in params:
                    p.grad = torch.zeros_like(p)
                history.append(math.nan)
                return _FAILED_PROBE

        bar = tqdm(range(iterations), desc=desc, disable=not progress, leave=False, mininterval=0.5)
        try:
            opt = torch.optim.Adam(params, lr=lr)
            lowest: list[float] = []  # lowest loss after each Adam step
            for it in bar:
                val = step()
                if not math.isfinite(val) or any(not torch.isfinite(p.grad).all() for p in params):
                    warnings.warn(f"{desc}: non-finite marginal likelihood at Adam step {it}; stopping early",
                                  RuntimeWarning, stacklevel=3)
                    break
                lowest.append(best[0])
                if tolerance > 0 and len(lowest) > patience and lowest[-1 - patience] - lowest[-1] < tolerance:
                    break  # converged: the last `patience` steps improved the loss by less than `tolerance`
                opt.step()
                if it % 10 == 0:
                    bar.set_postfix(loss=f"{val:.4g}", noise=f"{math.sqrt(self.noise_var):.2e}")
            if lbfgs_iterations > 0:
                change = {"tolerance_change": tolerance} if tolerance > 0 else {}
                lbfgs = torch.optim.LBFGS(params, lr=1.0, max_iter=lbfgs_iterations, line_search_fn="strong_wolfe",
                                          **change)
                lbfgs.step(lambda: torch.tensor(probe(), dtype=torch.float64))
        except RuntimeError as err:  # a Cholesky beyond repair: keep the best parameters so far
            warnings.warn(f"{desc}: hyperparameter optimization stopped early ({err})", RuntimeWarning, stacklevel=3)
        finally:
            bar.close()
        self.load_state_dict(best[1])
        return history

    # -- posterior --------------------------------------------------------------------------------
    @torch.no_grad()
    def _gram(self, x: torch.Tensor, jitter: float = 0.0) -> torch.Tensor:
        """``K(x, x) + (sigma^2 + jitter) I``, upper triangle only (all the Cholesky reads: :func:`~i2f_tutorial.kernels.gram_upper`)."""
        K = gram_upper(self.kernel, x)
        K.diagonal().add_(self.noise_var + jitter)
        return K

    @flush_denormals()
    @torch.no_grad()
    def fit_posterior(self, x: torch.Tensor, y: torch.Tensor, *, keep_cholesky: bool, desc: str = "") -> None:
        """``alpha = (K(X, X) + sigma^2 I)^-1 y`` on all training rows, by one exact Cholesky (eq. 4).

        Args:
            x: (N, d) inputs. y: (N,) targets.
            keep_cholesky: keep the N x N factor for posterior variances (else recomputed on demand).
            desc: label used in warnings.
        """
        # the solve reads only the factor's triangle: zero the rest only for a factor that is kept
        L, self.jitter = cholesky_with_jitter(self._gram(x), desc=desc, rebuild=lambda: self._gram(x), tril=keep_cholesky)
        alpha = cho_solve(L, y.reshape(-1, 1))
        if not bool(torch.isfinite(alpha).all()):
            raise RuntimeError(f"{desc}: the posterior weights alpha are not finite")
        self.x_train, self.alpha, self.weights = x, alpha, None
        self.chol = L if keep_cholesky else None

    @flush_denormals()
    @torch.no_grad()
    def fit_posterior_weight_space(self, x: torch.Tensor, y: torch.Tensor, *, desc: str = "",
                                   progress: bool = False) -> None:
        """The same posterior as :meth:`fit_posterior`, in the kernel's explicit feature space (GIP):
        Bayesian linear regression with chunked sufficient statistics, no N x N matrix, memory
        independent of N (:meth:`GIPKernel.weight_space_solve <i2f_tutorial.kernels.GIPKernel.weight_space_solve>`).
        Keeps the weight-space mean in :attr:`weights`: :meth:`mean` and :meth:`components` read it
        (at 10^6 rows the sum over alpha cancels to a few per cent); ``alpha`` serves the rest.

        Raises:
            ValueError: the kernel has no explicit features, or too many (the message says how many).
        """
        post = getattr(self.kernel, "weight_space_solve", None)
        if not callable(post):
            raise ValueError(f"method='weight_space' needs a kernel with a finite feature space (GIP, GIP with "
                             f"friction); {type(self.kernel).__name__} has none: use method='exact'")
        bar = tqdm(total=x.shape[0], desc=f"{desc} weight space", unit="row", unit_scale=True, disable=not progress,
                   leave=False, mininterval=0.5)
        try:
            w, alpha = post(x, y, self.noise_var, progress=bar.update)
        finally:
            bar.close()
        if not (bool(torch.isfinite(alpha).all()) and bool(torch.isfinite(w).all())):
            raise RuntimeError(f"{desc}: the weight-space posterior weights are not finite")
        self.x_train, self.alpha, self.chol, self.jitter = x, alpha.reshape(-1, 1), None, 0.0
        self.weights = w

    @flush_denormals()
    @torch.no_grad()
    def fit_posterior_inducing(self, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, *, desc: str = "",
                               progress: bool = False) -> None:
        """The sparse posterior of Titsias (2009) (SGPR; DTC predictive) on all N rows with M inducing inputs z.

        For fixed inducing inputs and hyperparameters, SGPR's optimal posterior predicts
        ``mean(x*) = K(x*, Z) alpha_Z`` with ``alpha_Z = S^-1 K_ZX y``, ``S = sigma^2 K_ZZ + K_ZX K_XZ``, and
        ``var(x*) = k(x*, x*) - k_Z*^T K_ZZ^-1 k_Z* + sigma^2 k_Z*^T S^-1 k_Z*`` (GPyTorch's
        ``InducingPointKernel`` in an ``ExactGP`` gives the same numbers, with its
        ``sgpr_diagonal_correction`` off, while holding the N x M matrix ``K_XZ``). Here ``S`` and ``alpha_Z`` come from a QR of the stacked ``[sigma L_Z^T; K_XZ]``
        updated over row chunks (the stable least-squares form; the normal equations square the
        condition number): O(N M^2) time, O(M^2 + chunk) memory, whatever N. ``K_ZZ`` gets a jitter of 1e-6 times its mean diagonal
        (inducing inputs close together make it near singular), as GPflow's SGPR does.
        Afterwards ``x_train`` holds Z and ``alpha`` holds ``alpha_Z``, so every fast path of the mean
        (Inverse2Forward's components included) runs on the M inducing inputs.

        Args:
            x: (N, d) inputs. y: (N,) targets. z: (M, d) inducing inputs (e.g. a subset of x).
            desc: label of warnings and the bar. progress: show a tqdm bar over the rows.
        """
        noise = self.noise_var
        sigma = math.sqrt(noise)
        M = z.shape[0]
        Lz, _ = cholesky_with_jitter(self._inducing_kzz(z)[0], desc=f"{desc} inducing K_ZZ", tril=True)
        # alpha_Z solves min |y - K_XZ a|^2 + sigma^2 a^T K_ZZ a: the least-squares problem of the stacked
        # [sigma L_Z^T; K_XZ] a = [0; y], by a QR updated chunk by chunk (TSQR). Its R gives S = R^T R without
        # forming K_ZX K_XZ, whose condition number is the square of K_XZ's (with the small noise of
        # nearly noise-free torques, a Cholesky of S itself fails).
        R = sigma * Lz.T.contiguous()
        qty = torch.zeros(M, dtype=x.dtype, device=x.device)
        rows = max(1, self.kernel_chunk(M))
        bar = tqdm(total=x.shape[0], desc=f"{desc} inducing", unit="row", unit_scale=True, disable=not progress,
                   leave=False, mininterval=0.5)
        try:
            for r in range(0, x.shape[0], rows):
                kxz = dense_matrix(self.kernel, x[r : r + rows], z)
                Q, R = torch.linalg.qr(torch.cat([R, kxz]))
                qty = Q.T @ torch.cat([qty, y[r : r + rows]])
                bar.update(kxz.shape[0])
        finally:
            bar.close()
        sign = torch.where(R.diagonal() < 0, -1.0, 1.0).to(R.dtype)
        R, qty = sign.unsqueeze(-1) * R, sign * qty
        alpha = torch.linalg.solve_triangular(R, qty.unsqueeze(-1), upper=True)
        if not bool(torch.isfinite(alpha).all()):
            raise RuntimeError(f"{desc}: the inducing-point weights are not finite")
        Ls = R.T.contiguous()  # L_S L_S^T = S = sigma^2 K_ZZ + K_ZX K_XZ
        # variances: k** - |L_Z^-1 k|^2 + |L_B^-1 k|^2 with L_B = L_S / sigma
        self.x_train, self.alpha, self.chol, self.jitter, self.weights = z, alpha, None, 0.0, None
        self.inducing = (Lz, Ls / math.sqrt(noise))

    @flush_denormals()
    def fit_posterior_svgp(self, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, *, batch_size: int = 1024,
                           epochs: int = 2, lr: float = 0.01, learn_inducing: bool = True, optimal_q: bool = True,
                           seed: int = 0, desc: str = "", progress: bool = False) -> tuple["SVGPModel", list[float]]:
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

        q(v) starts at SGPR's optimum on the initial Z (:meth:`fit_posterior_inducing`; Titsias 2009: the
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
        :meth:`fit_posterior_inducing`'s, 1e-6 times its mean diagonal (GPyTorch's ``jitter_val``).

        Afterwards q(v) is in the inducing representation that every fast path reads (mean, variance,
        ``covariance_blocks``, ``functional_variance``, Inverse2Forward's components, save/load): ``x_train``
        the learned Z, ``alpha = L_Z^-T m~`` and ``inducing = (L_Z, L_B)`` with ``L_B = L_Z H``,
        ``H H^T = S~^-1``, so that ``|L_B^-1 k|^2 = a^T H^-T H^-1 a = a^T S~ a`` (L_Z from the final Z).
        ``H^-1`` is the lower factor of the QL decomposition ``C^T = Q H^-1`` (:func:`_ql_lower`:
        ``H^-T H^-1 = C C^T``, no inverse of C: Adam's C can have a condition number of 1e14, where
        inverting it costs four digits of the variances).
        GPyTorch's own predictive (``model(x*)``, eval mode) adds ``jitter_val`` to ``k**``; this does not.

        Args:
            x: (N, d) inputs. y: (N,) targets (standardized). z: (M, d) initial inducing inputs.
            batch_size: rows per mini-batch. epochs: passes over the N rows (0: SGPR's optimum, GPyTorch's form).
            lr: Adam's learning rate. learn_inducing: train Z (else a buffer: only q(v) moves).
            optimal_q: end with q(v)'s closed-form optimum for the learned Z (else Adam's q(v)).
            seed: seeds the batches' shuffling. desc: label of warnings and the bar. progress: a tqdm bar over steps.
        Returns:
            ``(model, losses)``: the trained GPyTorch model (eval mode; ``model.likelihood`` its likelihood)
            and the negative ELBO per sample of every step.
        """
        N = x.shape[0]
        self.fit_posterior_inducing(x, y, z, desc=desc, progress=progress)  # q(u)'s start: SGPR's optimum
        model = SVGPModel(self.kernel, z, learn_inducing=learn_inducing, jitter=self._inducing_kzz(z)[1]).to(device=z.device, dtype=z.dtype)
        strategy = model.variational_strategy
        vd = strategy._variational_distribution
        self._set_whitened_q(vd)
        strategy.variational_params_initialized.fill_(1)  # else GPyTorch resets q(v) to the prior on its first call
        lik = gpytorch.likelihoods.GaussianLikelihood(noise_constraint=gpytorch.constraints.GreaterThan(0.0))
        lik = lik.to(device=z.device, dtype=z.dtype)
        lik.noise = torch.tensor(self.noise_var, dtype=z.dtype, device=z.device)
        lik.requires_grad_(False)
        model.likelihood = lik
        params = [vd.variational_mean, vd.chol_variational_covar] + ([strategy.inducing_points] if learn_inducing else [])
        frozen = [(p, p.requires_grad) for p in self.kernel.parameters()]
        for p, _ in frozen:
            p.requires_grad_(False)
        mll = gpytorch.mlls.VariationalELBO(lik, model, num_data=N)
        opt = torch.optim.Adam(params, lr=lr)
        gen = torch.Generator().manual_seed(int(seed))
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
            self.fit_posterior_inducing(x, y, zf, desc=desc, progress=progress)
            strategy.jitter_val = self._inducing_kzz(zf)[1]
            self._set_whitened_q(vd)
            strategy._clear_cache()
        with torch.no_grad():
            if optimal_q or epochs == 0:  # the last fit_posterior_inducing was on zf: its L_Z serves
                Lz = self.inducing[0]
            else:
                Lz, _ = cholesky_with_jitter(self._inducing_kzz(zf)[0], desc=f"{desc} svgp K_ZZ", tril=True)
            alpha = torch.linalg.solve_triangular(Lz.mT, vd.variational_mean.detach().reshape(-1, 1), upper=True)
            Hinv = _ql_lower(vd.chol_variational_covar.detach().tril().mT)  # H^-T H^-1 = C C^T = S~
            LB = Lz @ torch.linalg.solve_triangular(Hinv, torch.eye(Hinv.shape[0], dtype=Hinv.dtype, device=Hinv.device),
                                                    upper=False)  # L_Z H
        if not (bool(torch.isfinite(alpha).all()) and bool(torch.isfinite(LB).all())):
            raise RuntimeError(f"{desc}: the SVGP posterior is not finite (a singular q(u) covariance)")
        self.x_train, self.alpha, self.chol, self.jitter = zf, alpha, None, 0.0
        self.inducing = (Lz.contiguous(), LB)
        return model, history

    @torch.no_grad()
    def _inducing_kzz(self, z: torch.Tensor) -> tuple[torch.Tensor, float]:
        """``(K_ZZ + j I, j)``, K_ZZ symmetrized and ``j = 1e-6 mean(diag K_ZZ)``: the jitter inducing inputs
        close together need (as GPflow's SGPR adds), also GPyTorch's ``jitter_val`` in :meth:`fit_posterior_svgp`."""
        Kzz = dense_matrix(self.kernel, z, z)
        Kzz = 0.5 * (Kzz + Kzz.mT)
        jitter = 1e-6 * float(Kzz.diagonal().mean())
        Kzz.diagonal().add_(jitter)
        return Kzz, jitter

    @torch.no_grad()
    def _set_whitened_q(self, vd: gpytorch.variational.CholeskyVariationalDistribution) -> None:
        """Write the current SGPR posterior (:meth:`fit_posterior_inducing`) into ``vd`` as GPyTorch's whitened q(v):
        ``m~ = L_Z^T alpha_Z`` and ``C`` with ``C C^T = S~ = (G G^T)^-1``, ``G = L_Z^-1 L_B``."""
        Lz, LB = self.inducing
        vd.variational_mean.copy_((Lz.mT @ self.alpha)[:, 0])
        vd.chol_variational_covar.copy_(_chol_of_inverse(torch.linalg.solve_triangular(Lz, LB, upper=False)))

    def kernel_chunk(self, m: int) -> int:
        """Rows of a kernel block against m points held at once (about 2^22 entries)."""
        return max(1, 2**22 // max(m, 1))

    def _block_prior(self, xr: torch.Tensor, m: int) -> torch.Tensor:
        """The prior covariance ``K(x_t, x_t)`` of each block of m consecutive queries of ``xr``, (R, m, m)."""
        R = xr.shape[0] // m
        kss = dense_matrix(self.kernel, xr, xr).reshape(R, m, R, m)
        return torch.diagonal(kss, dim1=0, dim2=2).permute(2, 0, 1)

    def _inducing_terms(self, kzx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(V1, V2) = (L_Z^-1 k, L_B^-1 k)``: the posterior covariance reduction is ``V1^T V1 - V2^T V2``."""
        Lz, LB = self.inducing
        return (torch.linalg.solve_triangular(Lz, kzx, upper=False),
                torch.linalg.solve_triangular(LB, kzx, upper=False))

    @flush_denormals()
    @torch.no_grad()
    def mean(self, xs: torch.Tensor) -> torch.Tensor:
        """Posterior mean ``y_mean + y_scale K(x*, X) alpha`` (eq. 4) in target units, (T,) for xs (T, d).

        ``K(x*, X) alpha`` goes through the kernel's fastest path (:func:`~i2f_tutorial.kernels.posterior_mean`);
        a weight-space posterior predicts ``phi(x*)^T w`` from :attr:`weights` instead.
        """
        if self.weights is not None:
            return self.y_mean + self.y_scale * self.kernel.weight_space_mean(xs, self.weights)
        return self.y_mean + self.y_scale * posterior_mean(self.kernel, xs, self.x_train, self.alpha)

    @flush_denormals()
    @torch.no_grad()
    def components(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """This joint's ``(g_i, B_i, n_i)`` (eqs. 7-9) in standardized units, from the kernel's
        structured path (``kernel.components``; from :attr:`weights` for a weight-space posterior)."""
        if self.weights is not None:
            return self.kernel.weight_space_components(q, qd, self.weights)
        return self.kernel.components(q, qd, self.x_train, self.alpha)

    @flush_denormals()
    @torch.no_grad()
    def factor(self, desc: str = "posterior") -> torch.Tensor:
        """The lower Cholesky factor of ``K(X, X) + (sigma^2 + jitter) I`` (the kept one, else computed anew)."""
        if self.inducing is not None:
            raise RuntimeError("an inducing-point posterior has no N x N factor (its variances use L_Z and L_B)")
        if self.chol is not None:
            return self.chol
        L, _ = cholesky_with_jitter(self._gram(self.x_train, self.jitter), desc=desc,
                                    rebuild=lambda: self._gram(self.x_train, self.jitter))
        return L

    @flush_denormals()
    @torch.no_grad()
    def variance(self, xs: torch.Tensor, *, chunk: int, include_noise: bool = False) -> torch.Tensor:
        """Posterior variance ``y_scale^2 (k(x*, x*) - k*^T (K + sigma^2 I)^-1 k*)`` in target units, (T,), >= 0.

        A kernel with explicit features smaller than the data (GIP at few joints,
        :meth:`GIPKernel.weight_space_root <i2f_tutorial.kernels.GIPKernel.weight_space_root>`) gives the same
        numbers in weight space, without the N x N factor.
        """
        if self.inducing is not None:
            v1, v2 = self._inducing_terms(dense_matrix(self.kernel, self.x_train, xs))
            kss = self.kernel.forward(xs, xs, diag=True)
            out = (kss - (v1 * v1).sum(0) + (v2 * v2).sum(0)).clamp_min_(0.0)
            out = out + self.noise_var if include_noise else out
            return out * self.y_scale**2
        noise = self.noise_var + self.jitter
        ws = getattr(self.kernel, "weight_space_root", None)
        V = ws(xs, self.x_train, noise) if callable(ws) else None
        if V is not None:
            out = noise * (V * V).sum(0)
            out = out + self.noise_var if include_noise else out
            return out * self.y_scale**2
        L = self.factor(desc="posterior variance")
        N = self.x_train.shape[0]
        rows = max(1, chunk // N)
        out = torch.empty(xs.shape[0], dtype=xs.dtype, device=xs.device)
        for r in range(0, xs.shape[0], rows):
            xr = xs[r : r + rows]
            v = torch.linalg.solve_triangular(L, dense_matrix(self.kernel, self.x_train, xr), upper=False)
            kss = self.kernel.forward(xr, xr, diag=True)
            out[r : r + rows] = (kss - (v * v).sum(0)).clamp_min_(0.0)
        out = out + self.noise_var if include_noise else out
        return out * self.y_scale**2


    @flush_denormals()
    @torch.no_grad()
    def covariance_blocks(self, xs: torch.Tensor, *, chunk: int) -> torch.Tensor:
        """Posterior covariance among the queries of each block, in target units (eq. 4).

        ``xs`` of shape (T, m, d) holds T blocks of m queries (e.g. the n + 2 Inverse2Forward
        queries of one state, which share q and are correlated); block t gets
        ``y_scale^2 (K(x_t, x_t) - V_t^T V_t)``, ``V_t = L^-1 K(X, x_t)``. Blocks are independent
        computations: only their diagonal blocks of the full T m x T m covariance are formed. The cost
        is one triangular solve per query, O(N^2) (the kept Cholesky factor, else one refactorization
        per call).

        Returns:
            (T, m, m) symmetric positive semidefinite matrices (up to round-off).
        """
        T, m, d = xs.shape
        if self.inducing is not None:
            out = torch.empty(T, m, m, dtype=xs.dtype, device=xs.device)
            rows = max(1, self.kernel_chunk(self.x_train.shape[0] * m))
            for r in range(0, T, rows):
                xr = xs[r : r + rows].reshape(-1, d)
                R = xr.shape[0] // m
                v1, v2 = (v.reshape(-1, R, m) for v in self._inducing_terms(dense_matrix(self.kernel, self.x_train, xr)))
                kss = self._block_prior(xr, m)
                c = kss - torch.einsum("nra,nrb->rab", v1, v1) + torch.einsum("nra,nrb->rab", v2, v2)
                c = 0.5 * (c + c.mT)
                c.diagonal(dim1=1, dim2=2).clamp_min_(0.0)
                out[r : r + rows] = c
            return out * self.y_scale**2
        noise = self.noise_var + self.jitter
        ws = getattr(self.kernel, "weight_space_root", None)
        V = ws(xs.reshape(-1, d), self.x_train, noise) if callable(ws) else None
        if V is not None:  # explicit features smaller than the data: noise V^T V per block (Woodbury)
            V = V.reshape(V.shape[0], T, m)
            c = noise * torch.einsum("fta,ftb->tab", V, V)
            return 0.5 * (c + c.mT) * self.y_scale**2
        L = self.factor(desc="posterior covariance")
        N = self.x_train.shape[0]
        rows = max(1, chunk // (N * m))
        out = torch.empty(T, m, m, dtype=xs.dtype, device=xs.device)
        for r in range(0, T, rows):
            xr = xs[r : r + rows].reshape(-1, d)
            R = xr.shape[0] // m
            v = torch.linalg.solve_triangular(L, dense_matrix(self.kernel, self.x_train, xr), upper=False)
            v = v.reshape(N, R, m)
            kss = self._block_prior(xr, m)
            c = kss - torch.einsum("nra,nrb->rab", v, v)
            c = 0.5 * (c + c.mT)
            c.diagonal(dim1=1, dim2=2).clamp_min_(0.0)
            out[r : r + rows] = c
        return out * self.y_scale**2


    @flush_denormals()
    @torch.no_grad()
    def functional_variance(self, xs: torch.Tensor, a: torch.Tensor, *, chunk: int) -> torch.Tensor:
        """Posterior variance of one linear functional per block, ``sum_k a_tk f(x_tk)`` (eq. 4), in target units.

        The delta method of Inverse2Forward needs only ``a_t^T Sigma_t a_t`` (see
        :func:`~i2f_tutorial.inverse2forward.acceleration_covariance`), not the whole block covariance of
        :meth:`covariance_blocks`; by linearity it is ``a^T K(x_t, x_t) a - |L^-1 K(X, x_t) a|^2``: the
        combined vector ``K(X, x_t) a`` is formed first, so each block costs one triangular solve of
        size N instead of m (equal to ``einsum("ta,tab,tb->t", a, covariance_blocks(xs), a)`` to round-off).

        Args:
            xs: (T, m, d) blocks of m queries. a: (T, m) the coefficients. chunk: kernel entries held at once.
        Returns:
            (T,) variances, >= 0.
        """
        T, m, d = xs.shape
        if a.shape != (T, m):
            raise ValueError(f"a must have shape {(T, m)} (one coefficient per query of each block), got {tuple(a.shape)}")
        if self.inducing is not None:
            out = torch.empty(T, dtype=xs.dtype, device=xs.device)
            rows = max(1, self.kernel_chunk(self.x_train.shape[0] * m))
            for r in range(0, T, rows):
                xr, ar = xs[r : r + rows].reshape(-1, d), a[r : r + rows]
                R = ar.shape[0]
                kx = torch.einsum("nrm,rm->nr", dense_matrix(self.kernel, self.x_train, xr).reshape(-1, R, m), ar)
                v1, v2 = self._inducing_terms(kx)
                kss = self._block_prior(xr, m)
                red = (v1 * v1).sum(0) - (v2 * v2).sum(0)
                out[r : r + rows] = (torch.einsum("ra,rab,rb->r", ar, kss, ar) - red).clamp_min_(0.0)
            return out * self.y_scale**2
        noise = self.noise_var + self.jitter
        ws = getattr(self.kernel, "weight_space_root", None)
        V = ws(xs.reshape(-1, d), self.x_train, noise) if callable(ws) else None
        if V is not None:  # explicit features smaller than the data: noise |V a|^2 per block (Woodbury)
            v = torch.einsum("ftm,tm->ft", V.reshape(V.shape[0], T, m), a)
            return noise * (v * v).sum(0) * self.y_scale**2
        L = self.factor(desc="posterior variance")
        N = self.x_train.shape[0]
        rows = max(1, chunk // (N * m))
        out = torch.empty(T, dtype=xs.dtype, device=xs.device)
        for r in range(0, T, rows):
            xr = xs[r : r + rows].reshape(-1, d)
            ar = a[r : r + rows]
            R = ar.shape[0]
            kx = dense_matrix(self.kernel, self.x_train, xr).reshape(N, R, m)
            v = torch.linalg.solve_triangular(L, torch.einsum("nrm,rm->nr", kx, ar), upper=False)
            kss = self._block_prior(xr, m)
            out[r : r + rows] = (torch.einsum("ra,rab,rb->r", ar, kss, ar) - (v * v).sum(0)).clamp_min_(0.0)
        return out * self.y_scale**2


class SVGPModel(gpytorch.models.ApproximateGP):
    """GPyTorch's SVGP of :meth:`JointGP.fit_posterior_svgp`: zero mean, a given kernel, whitened q(u) on M inducing inputs.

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


def _chol_of_inverse(L: torch.Tensor) -> torch.Tensor:
    """The lower factor C of ``(L L^T)^-1`` for a lower triangular, invertible L, without forming either matrix.

    ``(L L^T)^-1 = L^-T L^-1``; with the QR ``L^-1 = Q R`` it is ``R^T R``, so ``C = R^T`` (rows of R
    sign-flipped to a positive diagonal).
    """
    eye = torch.eye(L.shape[-1], dtype=L.dtype, device=L.device)
    _, R = torch.linalg.qr(torch.linalg.solve_triangular(L, eye, upper=False))
    sign = torch.where(R.diagonal() < 0, -1.0, 1.0).to(R.dtype)
    return (sign.unsqueeze(-1) * R).mT.contiguous()


def _ql_lower(A: torch.Tensor) -> torch.Tensor:
    """The lower triangular L (positive diagonal) of the QL decomposition ``A = Q L`` of a square A: ``L^T L = A^T A``.

    With J the reversal permutation, the QR ``J A J = Q' R`` gives ``A = (J Q' J)(J R J)``, J R J lower.
    """
    _, R = torch.linalg.qr(A.flip(-2, -1))
    L = R.flip(-2, -1)
    sign = torch.where(L.diagonal() < 0, -1.0, 1.0).to(L.dtype)
    return (sign.unsqueeze(-1) * L).contiguous()


def random_subset(n_total: int, n_subset: int, seed: int) -> np.ndarray:
    """Sorted indices of a random subset of ``min(n_subset, n_total)`` rows (fixed by ``seed``)."""
    if n_subset >= n_total:
        return np.arange(n_total)
    return np.sort(np.random.default_rng(seed).choice(n_total, size=n_subset, replace=False))


def cho_solve(L: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(L L^T)^-1 b`` for a lower Cholesky factor L, by two triangular solves (as LAPACK potrs).

    Bit-identical to ``torch.cholesky_solve(b, L)`` on the column-major factors of
    :func:`cholesky_with_jitter`, which copies L (0.75 GiB at N = 10,000); this copies nothing and
    reads only L's lower triangle.
    """
    z = torch.linalg.solve_triangular(L, b, upper=False)
    return torch.linalg.solve_triangular(L.mT, z, upper=True)


@torch.no_grad()
def cholesky_with_jitter(K: torch.Tensor, *, desc: str, rebuild: Callable[[], torch.Tensor] | None = None, warn: bool = True,
                          tril: bool = True) -> tuple[torch.Tensor, float]:
    """Lower Cholesky factor of the SPD matrix ``K``, computed in place; escalating jitter on failure.

    Tries ``K``, then ``K + j I`` with ``j = 1e-10 mean(diag K)`` (float64; float32 starts at its
    machine epsilon, 1.2e-7, below which jitter rounds away) growing tenfold, at most
    ``MAX_JITTER_TRIES`` times. Since the factorization overwrites ``K``, ``rebuild()`` must return a
    fresh copy for a retry (else a copy is kept before the first try).

    Returns:
        (L, jitter added): L is column-major (a transposed view of K's storage, as LAPACK wants
        it); with ``tril=False`` its strict upper triangle is left as garbage (LAPACK solves read
        only the lower one). Raises RuntimeError when every try fails; warns when jitter was needed.
    """
    scale = float(K.diagonal().abs().mean())
    if not math.isfinite(scale):
        raise RuntimeError(f"{desc}: the kernel matrix has non-finite entries")
    backup = None if rebuild is not None else K.clone()
    jitter = 0.0
    # float64: 1e-10 (as always); float32: its machine epsilon, since smaller jitter rounds away
    start = max(1e-10, torch.finfo(K.dtype).eps)
    info = torch.empty((), dtype=torch.int32, device=K.device)
    for attempt in range(MAX_JITTER_TRIES + 1):
        if attempt > 0:
            K = rebuild() if rebuild is not None else backup.clone()
            jitter = start * scale if attempt == 1 else jitter * 10.0
            K.diagonal().add_(jitter)
        # K is symmetric, so its transpose view is the same matrix in column-major (LAPACK) order:
        # factorizing that view in place spares torch two N x N copies and an out-of-place tril
        # (about 40 % of the time at N = 10,000), with bit-identical results.
        F = K.mT
        L, info = torch.linalg.cholesky_ex(F, out=(F, info))
        if int(info) == 0 and bool(torch.isfinite(L.diagonal()).all()):
            if jitter > 0 and warn:
                warnings.warn(f"{desc}: Cholesky of K + sigma^2 I needed jitter {jitter:.3g} on the diagonal",
                              RuntimeWarning, stacklevel=3)
            return (L.tril_() if tril else L), jitter
    hint = "" if K.dtype == torch.float64 else (
        f" in {str(K.dtype).removeprefix('torch.')}, whose round-off (about {torch.finfo(K.dtype).eps:.0e} of the "
        "largest eigenvalue) exceeds the noise: use dtype='float64'")
    raise RuntimeError(f"{desc}: K + sigma^2 I is not positive definite even with jitter {jitter:.3g}{hint}")
