"""Exact GP regression per joint (private): hyperparameters on a subset, posterior on all data.

:class:`JointGP` is one exact GP (paper eq. 4); :class:`PerJointGP` is the base of the models in
:mod:`i2f_tutorial.models` (one JointGP per joint, validation, training loop, save/load).
"""
from __future__ import annotations

import copy
import math
import time
import warnings

import gpytorch
import numpy as np
import torch
from tqdm import tqdm

from ._checks import as_batches, unbatch
from .kernels import GIPKernel, dense_matrix, kernel_matmul, se_kernel

#: Number of jitter escalations tried before a Cholesky failure is an error.
MAX_JITTER_TRIES = 8


class JointGP(torch.nn.Module):
    """One exact, zero-mean GP with Gaussian noise: ``y = f(x) + e``, ``f ~ GP(0, k)`` (eq. 4).

    The noise variance is ``exp(2 log_noise_std) + noise_floor**2`` (log space, with a floor that
    keeps the Cholesky of low-rank kernels such as GIP stable).

    Args:
        kernel: a GPyTorch kernel (float64).
        noise_floor: smallest noise standard deviation (same units as y).
        noise_std: initial noise standard deviation.

    Attributes:
        x_train: (N, d) training inputs, set by :meth:`fit_posterior`.
        alpha: (N, 1) weights ``(K + sigma^2 I)^-1 y``, set by :meth:`fit_posterior`.
        jitter: jitter the Cholesky needed (0 when none).
        chol: the kept (N, N) Cholesky factor, or None.
        weight_space: GIP only. None (default) evaluates the mean as a linear model in the kernel's
            q-features when their number D is at most N; True or False forces it on or off.
    """

    def __init__(self, kernel: gpytorch.kernels.Kernel, *, noise_floor: float, noise_std: float):
        super().__init__()
        self.kernel = kernel
        self.noise_floor = max(float(noise_floor), 0.0)
        init = max(noise_std**2 - self.noise_floor**2, self.noise_floor**2, 1e-24)
        self.log_noise_std = torch.nn.Parameter(torch.tensor(0.5 * math.log(init), dtype=torch.float64))
        self.x_train: torch.Tensor | None = None  # (N, d), set by fit_posterior
        self.alpha: torch.Tensor | None = None  # (N, 1)
        self.chol: torch.Tensor | None = None  # (N, N) lower factor, kept only when asked
        self.jitter = 0.0
        self._weights: tuple | None = None  # (alpha it was built from, GIP weight-space W)
        self.weight_space: bool | None = None

    def noise(self) -> torch.Tensor:
        """Noise variance sigma^2 (a differentiable scalar)."""
        return (2.0 * self.log_noise_std).exp() + self.noise_floor**2

    @property
    def noise_var(self) -> float:
        """Current noise variance sigma^2."""
        return float(self.noise().detach())

    # -- hyperparameters --------------------------------------------------------------------------
    def _nll_step(self, x: torch.Tensor, y: torch.Tensor) -> float:
        """Negative log marginal likelihood per sample, with its gradient accumulated in ``.grad``.

        ``-log p(y) / M = (y^T alpha / 2 + sum log L_ii + M log(2 pi) / 2) / M`` and its gradient
        ``(1/2M) tr((K^-1 - alpha alpha^T) dK/dtheta)`` (Rasmussen & Williams eq. 5.9), obtained by
        back-propagating the surrogate ``sum(W * K)`` with ``W = (K^-1 - alpha alpha^T) / 2M`` held
        fixed: one Cholesky and one inverse, no autograd through the factorization.
        """
        m = x.shape[0]
        K = self.kernel.forward(x, x)
        noise = self.noise()
        with torch.no_grad():
            Kn = K.detach().clone()
            Kn.diagonal().add_(noise.detach())
            L, _ = _cholesky_with_jitter(Kn, desc="marginal likelihood", warn=False, tril=False)
            alpha = torch.cholesky_solve(y.reshape(-1, 1), L)
            nll = (0.5 * float(y @ alpha[:, 0]) + float(L.diagonal().log().sum())) / m + 0.5 * math.log(2 * math.pi)
            W = torch.cholesky_inverse(L)
            W.sub_(alpha @ alpha.T).mul_(0.5 / m)
        (torch.dot(W.reshape(-1), K.reshape(-1)) + noise * W.diagonal().sum()).backward()
        return nll

    def fit_hyperparameters(self, x, y, *, iterations: int, lr: float, lbfgs_iterations: int = 0,
                            progress: bool = True, desc: str = "") -> list[float]:
        """Maximize the exact marginal likelihood of ``(x, y)`` with Adam, then optionally L-BFGS.

        The loss is the negative log marginal likelihood divided by the number of samples (as
        GPyTorch's ``ExactMarginalLogLikelihood``). The parameters with the lowest loss seen are kept.

        Args:
            x: (M, d) training subset inputs. y: (M,) targets.
            iterations: Adam steps. lr: Adam learning rate.
            lbfgs_iterations: L-BFGS iterations after Adam (0: none).
            progress: show a tqdm bar. desc: its label.

        Returns:
            The loss per step (Adam steps, then L-BFGS function evaluations).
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

        bar = tqdm(range(iterations), desc=desc, disable=not progress, leave=False, mininterval=0.5)
        try:
            opt = torch.optim.Adam(params, lr=lr)
            for it in bar:
                val = step()
                if not math.isfinite(val) or any(not torch.isfinite(p.grad).all() for p in params):
                    warnings.warn(f"{desc}: non-finite marginal likelihood at Adam step {it}; stopping early",
                                  RuntimeWarning, stacklevel=3)
                    break
                opt.step()
                if it % 10 == 0:
                    bar.set_postfix(loss=f"{val:.4g}", noise=f"{math.sqrt(self.noise_var):.2e}")
            if lbfgs_iterations > 0:
                lbfgs = torch.optim.LBFGS(params, lr=1.0, max_iter=lbfgs_iterations, line_search_fn="strong_wolfe")
                lbfgs.step(lambda: torch.tensor(step(), dtype=torch.float64))
        except RuntimeError as err:  # a Cholesky beyond repair: keep the best parameters so far
            warnings.warn(f"{desc}: hyperparameter optimization stopped early ({err})", RuntimeWarning, stacklevel=3)
        finally:
            bar.close()
        self.load_state_dict(best[1])
        return history

    # -- posterior --------------------------------------------------------------------------------
    @torch.no_grad()
    def _gram(self, x: torch.Tensor, jitter: float = 0.0) -> torch.Tensor:
        """``K(x, x) + (sigma^2 + jitter) I`` as a dense tensor."""
        K = dense_matrix(self.kernel, x, x)
        K.diagonal().add_(self.noise_var + jitter)
        return K

    @torch.no_grad()
    def fit_posterior(self, x: torch.Tensor, y: torch.Tensor, *, keep_cholesky: bool, desc: str = "") -> None:
        """``alpha = (K(X, X) + sigma^2 I)^-1 y`` on all training rows, by one exact Cholesky (eq. 4).

        Args:
            x: (N, d) inputs. y: (N,) targets.
            keep_cholesky: keep the N x N factor for posterior variances (else recomputed on demand).
            desc: label used in warnings.
        """
        L, self.jitter = _cholesky_with_jitter(self._gram(x), desc=desc, rebuild=lambda: self._gram(x))
        alpha = torch.cholesky_solve(y.reshape(-1, 1), L)
        if not bool(torch.isfinite(alpha).all()):
            raise RuntimeError(f"{desc}: the posterior weights alpha are not finite")
        self.x_train, self.alpha = x, alpha
        self.chol = L if keep_cholesky else None

    @property
    def uses_weight_space(self) -> bool:
        """Whether the mean is evaluated in GIP's weight space.

        By default a GIP kernel uses it when its q-feature dimension D is at most N (the mean is
        then a cheaper linear model); ``weight_space`` overrides the choice. Other kernels: False.
        """
        if not isinstance(self.kernel, GIPKernel):
            return False
        if self.weight_space is not None:
            return bool(self.weight_space)
        return self.kernel.weight_space_dim <= self.x_train.shape[0]

    @torch.no_grad()
    def gip_products(self, q: torch.Tensor) -> torch.Tensor:
        """``P(q*, Q) @ (alpha * h(X))``, (T, n + 1 + n^2), for a GIP kernel (eqs. 4 and 6).

        The posterior mean is then ``sum_f h_f(x*) w_h,f R_f``, and Inverse2Forward's components are
        read off R (eqs. 7-9). When D <= N the weight-space form ``U(q*) @ W`` is used, with
        ``W = (M_1 (x) ... (x) M_n) U(Q)^T (alpha * h(X))`` built once and cached; otherwise the
        tiled N-sum :meth:`GIPKernel.position_matmul`. Both are the same sum, reordered.
        """
        k, X = self.kernel, self.x_train
        if not self.uses_weight_space:
            return k.position_matmul(q, k.split(X)[0], self.alpha * k.motion_features(X))
        if self._weights is None or self._weights[0] is not self.alpha:
            self._weights = (self.alpha, k.weight_space(k.split(X)[0], self.alpha * k.motion_features(X)))
        return k.weight_space_matmul(q, self._weights[1])

    @torch.no_grad()
    def mean(self, xs: torch.Tensor) -> torch.Tensor:
        """Posterior mean ``K(x*, X) alpha`` (eq. 4), (T,) for xs (T, d)."""
        if self.uses_weight_space:
            k = self.kernel
            R = self.gip_products(k.split(xs)[0])
            return (R * k.motion_features(xs) * k.motion_weights()).sum(-1)
        return kernel_matmul(self.kernel, xs, self.x_train, self.alpha)[:, 0]

    @torch.no_grad()
    def variance(self, xs: torch.Tensor, *, chunk: int, include_noise: bool = False) -> torch.Tensor:
        """Posterior variance ``k(x*, x*) - k*^T (K + sigma^2 I)^-1 k*``, (T,), clamped at 0."""
        L = self.chol
        if L is None:
            L, _ = _cholesky_with_jitter(self._gram(self.x_train, self.jitter), desc="posterior variance",
                                         rebuild=lambda: self._gram(self.x_train, self.jitter))
        N = self.x_train.shape[0]
        rows = max(1, chunk // N)
        out = torch.empty(xs.shape[0], dtype=xs.dtype, device=xs.device)
        for r in range(0, xs.shape[0], rows):
            xr = xs[r : r + rows]
            v = torch.linalg.solve_triangular(L, dense_matrix(self.kernel, self.x_train, xr), upper=False)
            kss = self.kernel.forward(xr, xr, diag=True)
            out[r : r + rows] = (kss - (v * v).sum(0)).clamp_min_(0.0)
        return out + self.noise_var if include_noise else out


def random_subset(n_total: int, n_subset: int, seed: int) -> np.ndarray:
    """Sorted indices of a random subset of ``min(n_subset, n_total)`` rows (fixed by ``seed``)."""
    if n_subset >= n_total:
        return np.arange(n_total)
    return np.sort(np.random.default_rng(seed).choice(n_total, size=n_subset, replace=False))


@torch.no_grad()
def _cholesky_with_jitter(K: torch.Tensor, *, desc: str, rebuild=None, warn: bool = True,
                          tril: bool = True) -> tuple[torch.Tensor, float]:
    """Lower Cholesky factor of the SPD matrix ``K``, computed in place; escalating jitter on failure.

    Tries ``K``, then ``K + j I`` with ``j = 1e-10 mean(diag K)`` growing tenfold, at most
    ``MAX_JITTER_TRIES`` times. Since the factorization overwrites ``K``, ``rebuild()`` must return a
    fresh copy for a retry (else a copy is kept before the first try).

    Returns:
        (L, jitter added); with ``tril=False`` the strict upper triangle of L is left as garbage
        (LAPACK solves read only the lower one). Raises RuntimeError when every try fails; warns when jitter was needed.
    """
    scale = float(K.diagonal().abs().mean())
    if not math.isfinite(scale):
        raise RuntimeError(f"{desc}: the kernel matrix has non-finite entries")
    backup = None if rebuild is not None else K.clone()
    jitter = 0.0
    info = torch.empty((), dtype=torch.int32, device=K.device)
    for attempt in range(MAX_JITTER_TRIES + 1):
        if attempt > 0:
            K = rebuild() if rebuild is not None else backup.clone()
            jitter = 1e-10 * scale if attempt == 1 else jitter * 10.0
            K.diagonal().add_(jitter)
        L, info = torch.linalg.cholesky_ex(K, out=(K, info))
        if int(info) == 0 and bool(torch.isfinite(L.diagonal()).all()):
            if jitter > 0 and warn:
                warnings.warn(f"{desc}: Cholesky of K + sigma^2 I needed jitter {jitter:.3g} on the diagonal",
                              RuntimeWarning, stacklevel=3)
            return (L.tril_() if tril else L), jitter
    raise RuntimeError(f"{desc}: K + sigma^2 I is not positive definite even with jitter {jitter:.3g}")


_FORMAT = 1


def _robot_signature(robot) -> dict:
    """What a prior mean depends on: inertial parameters and friction coefficients."""
    return {"parameters": torch.as_tensor(robot.parameters()), "viscous": torch.as_tensor(robot.viscous, dtype=torch.float64),
            "coulomb": torch.as_tensor(robot.coulomb, dtype=torch.float64)}


class PerJointGP:
    """Base of the models: one :class:`JointGP` per joint; validation, training loop, prediction, save/load.

    Subclasses name their inputs and target, their kernels and prior means, and implement
    ``_prior`` (the prior mean) and optionally ``_joint_inputs`` and ``_make_kernel``.
    """

    _inputs = ("q", "qd", "qdd")
    _target = "tau"
    _kernels: tuple[str, ...] = ("se",)
    _priors: tuple[str, ...] = ()

    def __init__(self, robot, kernel="se", *, prior_mean=None, nominal_robot=None, n_subset=1000,
                 iterations=100, lr=0.1, lbfgs_iterations=50, noise_floor=2e-4, noise_init=0.01, min_samples=10,
                 keep_cholesky=None, chunk=2**22, seed=0, device="cpu", progress=True):
        if not hasattr(robot, "dof") or not hasattr(robot, "joint_types"):
            raise TypeError(f"robot must be an i2f_tutorial.robots.Robot, got {type(robot).__name__}")
        if kernel not in self._kernels:
            raise ValueError(f"kernel must be one of {self._kernels} for {type(self).__name__}, got {kernel!r}")
        if prior_mean is not None and prior_mean not in self._priors:
            raise ValueError(f"prior_mean must be None or one of {self._priors}, got {prior_mean!r}")
        if nominal_robot is not None and nominal_robot.dof != robot.dof:
            raise ValueError(f"nominal_robot has {nominal_robot.dof} DoF, robot has {robot.dof}")
        for name, val, lo in (("n_subset", n_subset, 1), ("iterations", iterations, 0),
                              ("lbfgs_iterations", lbfgs_iterations, 0), ("min_samples", min_samples, 1),
                              ("chunk", chunk, 1)):
            if not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
        for name, val, lo in (("lr", lr, 0.0), ("noise_init", noise_init, 0.0)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > lo):
                raise ValueError(f"{name} must be a finite number > 0, got {val!r}")
        if not (isinstance(noise_floor, (int, float)) and math.isfinite(noise_floor) and noise_floor >= 0):
            raise ValueError(f"noise_floor must be a finite number >= 0, got {noise_floor!r}")
        self.robot = robot
        self.n = robot.dof
        self.kernel = kernel
        self.prior_mean = prior_mean
        self.nominal_robot = (nominal_robot or robot) if prior_mean else None
        self.config = dict(kernel=kernel, prior_mean=prior_mean, n_subset=int(n_subset), iterations=int(iterations),
                           lr=float(lr), lbfgs_iterations=int(lbfgs_iterations), noise_floor=float(noise_floor),
                           noise_init=float(noise_init),
                           min_samples=int(min_samples), keep_cholesky=keep_cholesky, chunk=int(chunk), seed=int(seed))
        self.device = torch.device(device)
        self.progress = bool(progress)
        self.gps_: list[JointGP] | None = None
        self.loss_history: list[list[float]] = []
        self.jitter_: list[float] = []
        self.timings_: dict[str, list[float]] = {"hyperparameters": [], "posterior": []}
        self.subset_: np.ndarray | None = None

    # -- subclass hooks -------------------------------------------------------------------------
    def _prior(self, arrays) -> np.ndarray:
        raise NotImplementedError

    def _joint_inputs(self, x: np.ndarray, arrays) -> list[np.ndarray]:
        """The GP input of every joint, (N, d_i) each; by default the concatenated inputs ``x``."""
        return [x] * self.n

    def _make_kernel(self, i: int, x_sub: torch.Tensor, y_sub: torch.Tensor):
        return se_kernel(x_sub.shape[1], target_std=float(y_sub.std()))

    # -- helpers --------------------------------------------------------------------------------
    def _t(self, a) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64, device=self.device)

    def _check_fitted(self):
        if self.gps_ is None:
            raise RuntimeError(f"this {type(self).__name__} is not fitted yet: call fit(dataset) first")

    def _validate(self, arrays: dict) -> tuple[list[np.ndarray], bool]:
        return as_batches(self.n, **arrays)

    def _dataset_arrays(self, dataset):
        names = self._inputs + (self._target,)
        missing = [k for k in names if not hasattr(dataset, k)]
        if missing:
            raise TypeError(f"dataset must have attributes {names} (an i2f_tutorial.data.Dataset); missing {missing}")
        arrays, _ = self._validate({f"dataset.{k}": getattr(dataset, k) for k in names})
        if arrays[0].shape[0] < self.config["min_samples"]:
            raise ValueError(f"dataset has {arrays[0].shape[0]} samples; at least min_samples = "
                             f"{self.config['min_samples']} are needed")
        return arrays[:-1], arrays[-1]

    # -- training -------------------------------------------------------------------------------
    def fit(self, dataset) -> "PerJointGP":
        """Fit one exact GP per joint on ``dataset`` (eq. 4).

        For each joint: hyperparameters by maximizing the exact marginal likelihood on a random
        subset of ``n_subset`` samples (the same subset for every joint, fixed by ``seed``) with
        ``iterations`` Adam steps at rate ``lr`` and ``lbfgs_iterations`` L-BFGS iterations; then
        ``alpha = (K + sigma^2 I)^-1 (y - m(X))`` on all N samples by one Cholesky. A failed
        Cholesky is retried with escalating jitter (a ``RuntimeWarning``; amounts in ``jitter_``).

        Args:
            dataset: an :class:`~i2f_tutorial.data.Dataset` (fields of shape (N, n)).

        Returns:
            self, with ``loss_history`` (per joint, per step), ``jitter_``, ``timings_`` (s) and
            ``subset_`` (indices of the hyperparameter subset).
        """
        inputs, target = self._dataset_arrays(dataset)
        x = np.concatenate(inputs, axis=1)
        y = target - self._prior(inputs) if self.prior_mean else target
        cfg = self.config
        self.subset_ = random_subset(x.shape[0], cfg["n_subset"], cfg["seed"])
        keep = cfg["keep_cholesky"]
        keep = x.shape[0] <= 4000 if keep is None else bool(keep)
        gps, hist, jit, tim = [], [], [], {"hyperparameters": [], "posterior": []}
        torch.manual_seed(cfg["seed"])
        for i, xi in enumerate(self._joint_inputs(x, inputs)):
            desc = f"{type(self).__name__}[{self.kernel}] joint {i + 1}/{self.n}"
            xi, yi = self._t(xi), self._t(y[:, i])
            xs, ys = xi[self.subset_], yi[self.subset_]
            std = float(ys.std()) if ys.numel() > 1 else 1.0
            std = std if std > 0 else 1.0
            gp = JointGP(self._make_kernel(i, xs, ys), noise_floor=cfg["noise_floor"], noise_std=cfg["noise_init"] * std).to(self.device)
            t0 = time.perf_counter()
            hist.append(gp.fit_hyperparameters(xs, ys, iterations=cfg["iterations"], lr=cfg["lr"],
                                               lbfgs_iterations=cfg["lbfgs_iterations"], progress=self.progress,
                                               desc=desc))
            t1 = time.perf_counter()
            gp.fit_posterior(xi, yi, keep_cholesky=keep, desc=desc)
            tim["hyperparameters"].append(t1 - t0)
            tim["posterior"].append(time.perf_counter() - t1)
            jit.append(gp.jitter)
            gps.append(gp)
        self.gps_, self.loss_history, self.jitter_, self.timings_ = gps, hist, jit, tim
        return self

    # -- prediction -----------------------------------------------------------------------------
    def _predict(self, arrays: dict, return_var: bool, include_noise: bool):
        self._check_fitted()
        inputs, was_1d = self._validate(arrays)
        x = np.concatenate(inputs, axis=1)
        mean = np.empty((x.shape[0], self.n))
        var = np.empty((x.shape[0], self.n)) if return_var else None
        for i, (gp, xi) in enumerate(zip(self.gps_, self._joint_inputs(x, inputs))):
            xi = self._t(xi)
            mean[:, i] = gp.mean(xi).cpu().numpy()
            if return_var:
                var[:, i] = gp.variance(xi, chunk=self.config["chunk"], include_noise=include_noise).cpu().numpy()
        if self.prior_mean:
            mean += self._prior(inputs)
        if return_var:
            return unbatch(mean, was_1d), unbatch(var, was_1d)
        return unbatch(mean, was_1d)

    @property
    def noise_std_(self) -> np.ndarray:
        """(n,) learned noise standard deviation per joint."""
        self._check_fitted()
        return np.array([math.sqrt(gp.noise_var) for gp in self.gps_])

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path) -> None:
        """Save hyperparameters, alpha, training inputs and config with ``torch.save``.

        Args:
            path: file path. Predictions of :meth:`load` are bit-identical.
        """
        self._check_fitted()
        nominal = self.nominal_robot
        state = {
            "format": _FORMAT, "class": type(self).__name__, "config": dict(self.config),
            "robot": {"name": self.robot.name, "dof": self.n, "joint_types": list(self.robot.joint_types)},
            "nominal": None if nominal is None else _robot_signature(nominal),
            "joints": [{"state": {k: v.cpu() for k, v in gp.state_dict().items()}, "x_train": gp.x_train.cpu(),
                        "alpha": gp.alpha.cpu(), "jitter": gp.jitter} for gp in self.gps_],
            "loss_history": self.loss_history, "timings": self.timings_,
            "subset": torch.as_tensor(self.subset_),
        }
        torch.save(state, path)

    @classmethod
    def load(cls, path, robot, nominal_robot=None, *, device="cpu"):
        """Load a model saved by :meth:`save` for ``robot`` (its DoF and joint types must match).

        Args:
            path: file written by :meth:`save`.
            robot: the robot the model was trained for.
            nominal_robot: the prior-mean robot if it was not ``robot`` (its inertial parameters
                and friction must equal the saved ones).
            device: torch device for the loaded tensors.

        Returns:
            The fitted model. Cholesky factors are not saved: a variance request refactorizes.
        """
        state = torch.load(path, map_location="cpu", weights_only=True)
        if state.get("class") != cls.__name__ or state.get("format") != _FORMAT:
            raise ValueError(f"{path} holds a {state.get('class')!r} (format {state.get('format')}), not a {cls.__name__}")
        saved = state["robot"]
        if robot.dof != saved["dof"] or list(robot.joint_types) != saved["joint_types"]:
            raise ValueError(f"robot has {robot.dof} DoF {robot.joint_types}; the model was saved for "
                             f"{saved['name']!r} with {saved['dof']} DoF {tuple(saved['joint_types'])}")
        cfg = dict(state["config"])
        kernel, prior = cfg.pop("kernel"), cfg.pop("prior_mean")
        model = cls(robot, kernel, prior_mean=prior, nominal_robot=nominal_robot, device=device, progress=False, **cfg)
        if state["nominal"] is not None:
            now = _robot_signature(model.nominal_robot)
            if any(not torch.equal(now[k], state["nominal"][k]) for k in now):
                raise ValueError("the nominal robot's inertial parameters or friction differ from the saved ones: "
                                 "pass the nominal_robot the model was trained with")
        gps = []
        for i, js in enumerate(state["joints"]):
            x_train = js["x_train"].to(model.device)
            gp = JointGP(model._make_kernel(i, x_train[:2], x_train[:2, 0]), noise_floor=cfg["noise_floor"],
                         noise_std=1.0).to(model.device)
            gp.load_state_dict(js["state"])
            gp.x_train, gp.alpha, gp.jitter = x_train, js["alpha"].to(model.device), js["jitter"]
            gps.append(gp)
        model.gps_, model.loss_history, model.timings_ = gps, state["loss_history"], state["timings"]
        model.jitter_ = [gp.jitter for gp in gps]
        model.subset_ = state["subset"].numpy()
        return model
