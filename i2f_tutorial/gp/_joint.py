"""One GP per joint: the noise, the marginal likelihood, and the posterior it delegates to (eq. 4).

:class:`JointGP` is the zero-mean GP that every model of :mod:`i2f_tutorial.models` fits once per
joint: :meth:`JointGP.fit_hyperparameters` maximizes the exact marginal likelihood of a subset (Adam,
then L-BFGS); the posterior on all N rows is one object of :mod:`i2f_tutorial.gp.posteriors`, chosen by
name (:data:`~i2f_tutorial.gp.POSTERIORS`), which the mean, the components and the variances read.
"""
from __future__ import annotations

import copy
import math
import warnings

import gpytorch
import torch
from tqdm import tqdm

from ..kernels import gram_with_grad
from ._linalg import cho_solve, cholesky_with_jitter, flush_denormals
from .posteriors import (ExactPosterior, FeaturePosterior, InducingPosterior, Posterior, SVGPModel, fit_svgp,
                         posterior_class)
from .posteriors.base import FitKnobs

__all__ = ["JointGP"]

#: Loss an L-BFGS line search sees at a point where the marginal likelihood cannot be evaluated.
_FAILED_PROBE = 1e10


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
        posterior: the fitted :class:`~i2f_tutorial.gp.Posterior` (exact, weight space, inducing, ...), set by the
            ``fit_posterior*`` methods; :meth:`mean`, :meth:`variance` and the rest delegate to it. Its fields
            read through: ``x_train`` (N, d) (Z for an inducing posterior), ``alpha`` (N, 1), ``jitter``, ``chol``
            (the kept N x N factor or None), ``inducing`` (``(L_Z, L_B)`` or None), ``weights`` (w or None).
        y_mean, y_scale: the affine map of the targets: the GP models ``(y - y_mean) / y_scale``
            (set by the models when they standardize, see ``TrainingConfig.standardize``), so a
            constant offset or a unit change of the targets leaves the fit unchanged. ``noise()``,
            ``noise_var``, ``alpha`` and the kernel live in these standardized units; :meth:`mean`
            and :meth:`variance` return target units.
    """

    def __init__(self, kernel: gpytorch.kernels.Kernel, *, noise_floor: float, noise_std: float) -> None:
        super().__init__()
        self.kernel = kernel
        self.noise_floor = max(float(noise_floor), 0.0)
        init = max(noise_std**2 - self.noise_floor**2, self.noise_floor**2, 1e-24)
        like = next(iter(kernel.parameters()), None)  # the noise parameter takes the kernel's dtype and device
        self.log_noise_std = torch.nn.Parameter(torch.tensor(
            0.5 * math.log(init), dtype=torch.float64 if like is None else like.dtype, device=None if like is None else like.device))
        self.y_mean = 0.0
        self.y_scale = 1.0
        self.posterior: Posterior | None = None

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
    def _fitted(self) -> Posterior:
        if self.posterior is None:
            raise RuntimeError("this JointGP has no posterior yet: call one of its fit_posterior methods first")
        return self.posterior

    @property
    def x_train(self) -> torch.Tensor | None:
        """(N, d) the points the mean weights (training rows; Z for an inducing posterior), None before a fit."""
        return None if self.posterior is None else self.posterior.x_train

    @property
    def alpha(self) -> torch.Tensor | None:
        """(N, 1) the weights of the mean, ``(K + sigma^2 I)^-1 y`` for the exact posterior."""
        return None if self.posterior is None else self.posterior.alpha

    @property
    def jitter(self) -> float:
        """The jitter the posterior's Cholesky needed (0 when none)."""
        return 0.0 if self.posterior is None else self.posterior.jitter

    @property
    def chol(self) -> torch.Tensor | None:
        """The kept (N, N) Cholesky factor of an exact posterior, or None."""
        return None if self.posterior is None else self.posterior.chol

    @property
    def inducing(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(L_Z, L_B)`` of an inducing-point posterior (``L_Z L_Z^T = K_ZZ``, ``L_B L_B^T = K_ZZ + K_ZX K_XZ / sigma^2``), else None."""
        return None if self.posterior is None else self.posterior.inducing

    @property
    def weights(self) -> torch.Tensor | None:
        """The weight-space mean ``w`` (D F,) of a ``method="weight_space"`` posterior, else None."""
        return None if self.posterior is None else self.posterior.weights

    @flush_denormals()
    def fit_method(self, method: str | type[Posterior], x: torch.Tensor, y: torch.Tensor, knobs: FitKnobs, *,
                   keep_factor: bool = False, desc: str = "", progress: bool = False) -> Posterior:
        """Fit the posterior ``method`` (a key of :data:`~i2f_tutorial.gp.POSTERIORS`, or its class) on all rows
        (standardized targets y); returns it (also :attr:`posterior`)."""
        cls = posterior_class(method) if isinstance(method, str) else method
        self.posterior = cls.fit(self, x, y, knobs, keep_factor=keep_factor, desc=desc, progress=progress)
        return self.posterior

    @flush_denormals()
    def fit_posterior(self, x: torch.Tensor, y: torch.Tensor, *, keep_cholesky: bool, desc: str = "") -> None:
        """``alpha = (K(X, X) + sigma^2 I)^-1 y`` on all training rows, by one exact Cholesky (eq. 4,
        :class:`~i2f_tutorial.gp.ExactPosterior`); ``keep_cholesky`` keeps the N x N factor for variances."""
        self.posterior = ExactPosterior.fit(self, x, y, keep_factor=keep_cholesky, desc=desc)

    @flush_denormals()
    def fit_posterior_weight_space(self, x: torch.Tensor, y: torch.Tensor, *, desc: str = "",
                                   progress: bool = False) -> None:
        """The same posterior as :meth:`fit_posterior`, in the kernel's explicit feature space (GIP):
        Bayesian linear regression, no N x N matrix (:class:`~i2f_tutorial.gp.FeaturePosterior`).

        Raises:
            ValueError: the kernel has no explicit features, or too many (the message says how many).
        """
        self.posterior = FeaturePosterior.fit(self, x, y, desc=desc, progress=progress)

    @flush_denormals()
    def fit_posterior_inducing(self, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, *, desc: str = "",
                               progress: bool = False) -> None:
        """The sparse posterior of Titsias (2009) (SGPR; DTC predictive) on all N rows with M inducing inputs z
        (:meth:`InducingPosterior.fit_on <i2f_tutorial.gp.InducingPosterior.fit_on>`). ``K_ZZ`` gets a
        jitter of 1e-6 times its mean diagonal, as GPflow's SGPR does; afterwards ``x_train`` holds Z and
        ``alpha`` holds ``alpha_Z``, so every fast path of the mean runs on the M inducing inputs."""
        self.posterior = InducingPosterior.fit_on(self, x, y, z, desc=desc, progress=progress)

    @flush_denormals()
    def fit_posterior_svgp(self, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, *, batch_size: int = 1024,
                           epochs: int = 2, lr: float = 0.01, learn_inducing: bool = True, optimal_q: bool = True,
                           seed: int = 0, desc: str = "", progress: bool = False) -> tuple[SVGPModel, list[float]]:
        """GPyTorch's stochastic variational GP (SVGP, Hensman et al. 2013) on all N rows, by mini-batches,
        kept as an inducing posterior (:func:`~i2f_tutorial.gp.fit_svgp`, which documents every argument).

        Returns:
            ``(model, losses)``: the trained GPyTorch model (eval mode) and the negative ELBO per sample of every step.
        """
        self.posterior, model, history = fit_svgp(self, x, y, z, batch_size=batch_size, epochs=epochs, lr=lr,
                                                  learn_inducing=learn_inducing, optimal_q=optimal_q, seed=seed,
                                                  desc=desc, progress=progress)
        return model, history

    @flush_denormals()
    @torch.no_grad()
    def mean(self, xs: torch.Tensor) -> torch.Tensor:
        """Posterior mean ``y_mean + y_scale K(x*, X) alpha`` (eq. 4) in target units, (T,) for xs (T, d)
        (a weight-space posterior predicts ``phi(x*)^T w`` from :attr:`weights` instead)."""
        return self.y_mean + self.y_scale * self._fitted().mean(xs)

    @flush_denormals()
    @torch.no_grad()
    def components(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """This joint's ``(g_i, B_i, n_i)`` (eqs. 7-9) in standardized units, from the kernel's structured path."""
        return self._fitted().components(q, qd)

    @flush_denormals()
    @torch.no_grad()
    def factor(self, desc: str = "posterior") -> torch.Tensor:
        """The lower Cholesky factor of ``K(X, X) + (sigma^2 + jitter) I`` (the kept one, else computed anew)."""
        return self._fitted().factor(desc=desc)

    @flush_denormals()
    @torch.no_grad()
    def keep_factor(self, keep: bool = True, desc: str = "posterior") -> None:
        """Build (``keep=True``) or drop the factor the posterior's variances need (a no-op for inducing points)."""
        self._fitted().keep_factor(keep, desc)

    @flush_denormals()
    @torch.no_grad()
    def variance(self, xs: torch.Tensor, *, chunk: int, include_noise: bool = False) -> torch.Tensor:
        """Posterior variance ``y_scale^2 (k(x*, x*) - k*^T (K + sigma^2 I)^-1 k*)`` in target units, (T,), >= 0
        (:meth:`Posterior.variance <i2f_tutorial.gp.Posterior.variance>`; ``chunk`` kernel entries at once)."""
        return self._fitted().variance(xs, chunk=chunk, include_noise=include_noise) * self.y_scale**2

    @flush_denormals()
    @torch.no_grad()
    def covariance_blocks(self, xs: torch.Tensor, *, chunk: int) -> torch.Tensor:
        """Posterior covariance among the queries of each block, in target units (eq. 4).

        ``xs`` of shape (T, m, d) holds T blocks of m queries (e.g. the n + 2 Inverse2Forward
        queries of one state, which share q and are correlated); block t gets
        ``y_scale^2 (K(x_t, x_t) - V_t^T V_t)``, ``V_t = L^-1 K(X, x_t)`` for the exact posterior. Only the
        diagonal blocks of the full T m x T m covariance are formed.

        Returns:
            (T, m, m) symmetric positive semidefinite matrices (up to round-off).
        """
        return self._fitted().covariance_blocks(xs, chunk=chunk) * self.y_scale**2

    @flush_denormals()
    @torch.no_grad()
    def functional_variance(self, xs: torch.Tensor, a: torch.Tensor, *, chunk: int) -> torch.Tensor:
        """Posterior variance of one linear functional per block, ``sum_k a_tk f(x_tk)`` (eq. 4), in target units.

        The delta method of Inverse2Forward needs only ``a_t^T Sigma_t a_t`` (see
        :func:`~i2f_tutorial.inverse2forward.acceleration_covariance`); by linearity it is
        ``a^T K(x_t, x_t) a - |L^-1 K(X, x_t) a|^2`` for the exact posterior: one triangular solve of size N
        per block instead of m (equal to ``einsum("ta,tab,tb->t", a, covariance_blocks(xs), a)`` to round-off).

        Args:
            xs: (T, m, d) blocks of m queries. a: (T, m) the coefficients. chunk: kernel entries held at once.
        Returns:
            (T,) variances, >= 0.
        """
        return self._fitted().functional_variance(xs, a, chunk=chunk) * self.y_scale**2
