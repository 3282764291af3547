"""The training knobs of the per-joint GP models (private module; public as ``models.TrainingConfig``)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..gp.posteriors import POSTERIORS

__all__ = ["TrainingConfig", "POSTERIOR_METHODS", "METHODS", "DTYPES", "NOISE_FLOOR_WARN"]

#: a fit warns when ``noise_floor`` exceeds this share of a joint's target std (the floor then swamps the signal)
NOISE_FLOOR_WARN = 0.1

#: Floating-point types the models compute in (:attr:`TrainingConfig.dtype`): float64, the default, or float32.
DTYPES = ("float64", "float32")


def dtype_name(dtype: Any) -> str:
    """The :data:`DTYPES` name of ``dtype`` (a name, or ``torch.float64`` / ``torch.float32`` themselves).

    Raises:
        ValueError: any other value (the message lists the valid names).
    """
    name = str(dtype).removeprefix("torch.")
    if isinstance(dtype, bool) or name not in DTYPES:
        raise ValueError(f"unknown dtype {dtype!r}; valid dtypes: {DTYPES}")
    return name

#: How a model computes its posterior on all N samples (:attr:`TrainingConfig.method`): the built-in names of
#: :data:`~i2f_tutorial.gp.POSTERIORS` (a registered posterior adds its own name there).
POSTERIOR_METHODS = tuple(POSTERIORS)  # the built-in ones: taken before anything else registers
#: The old name of :data:`POSTERIOR_METHODS`.
METHODS = POSTERIOR_METHODS


@dataclass(frozen=True)
class TrainingConfig:
    """Every training knob of a per-joint GP model (validated on construction).

    Attributes:
        n_subset: size of the random subset used for the hyperparameters (default 1000).
        iterations: most Adam steps on the marginal likelihood per sample. lr: Adam learning rate.
        lbfgs_iterations: most L-BFGS iterations after Adam (0: none).
        tolerance: convergence criterion of both optimizers, in nats per sample: Adam stops once
            its lowest loss has improved by less than this over ``patience`` steps, L-BFGS once a
            step changes the loss by less (0, the default: run every iteration).
        patience: the window of Adam steps of the criterion.
        noise_floor: smallest noise std in target units (2e-4, as the authors' jitter; keeps
            GIP's Cholesky stable). It is absolute: for targets of a tiny scale (torques in kN·m, or
            ×1e-6) it swamps the signal, so a fit warns (``RuntimeWarning``) when it exceeds
            :data:`NOISE_FLOOR_WARN` (0.1) times a joint's target std (τ, or q̈ for a forward model,
            before any prior mean: a residual a good prior leaves near zero is not warned about).
        noise_init: initial noise std as a fraction of the target's std.
        min_samples: fewest training samples accepted.
        keep_cholesky: keep each joint's N x N Cholesky factor for posterior variances (None: if
            N <= 4000; else a variance request refactorizes).
        chunk: largest kernel block (entries) held at once for variances and autograd.
        seed: fixes the subset and the optimization; the same seed gives an identical model.
        standardize: fit each joint's GP to its targets minus their mean, divided by their std
            (over all N samples), and map predictions back. A constant offset or a change of units
            of the torques then leaves the errors unchanged (a zero-mean GP on raw targets does not:
            an offset of 1e6 N m multiplies GIP's error by about 1e5). ``noise_floor`` stays in target units.
        method: how the posterior on all N samples is computed (a name of :data:`~i2f_tutorial.gp.POSTERIORS`,
            :data:`POSTERIOR_METHODS` the built-in ones): ``"exact"`` (one
            N x N Cholesky, eq. 4), ``"weight_space"`` (GIP kernels: the same posterior as Bayesian
            linear regression on the kernel's explicit features, sufficient statistics summed over row
            chunks, memory independent of N), ``"inducing"`` (SGPR's sparse posterior, Titsias 2009,
            on ``n_inducing`` inducing inputs; any kernel) or ``"svgp"`` (GPyTorch's stochastic variational
            GP, Hensman et al. 2013: its ELBO by Adam on mini-batches, q(u) started at SGPR's optimum, the
            inducing inputs learned; any kernel). Hyperparameters come from the ``n_subset`` rows either way.
        n_inducing: inducing inputs of ``method="inducing"`` and ``"svgp"``: that many random training rows
            (None: ``n_subset``, the hyperparameter subset's own rows; svgp's starting Z).
        svgp_batch_size: rows per mini-batch of ``method="svgp"`` (default 1024).
        svgp_epochs: passes over the N rows of ``method="svgp"``, in shuffled mini-batches (default 2;
            0: SGPR's optimum on the initial Z, in GPyTorch's form).
        svgp_lr: Adam's learning rate on the ELBO of ``method="svgp"`` (default 0.01).
        learn_inducing: whether ``method="svgp"`` learns the inducing inputs Z (default True; False:
            only q(u) is trained, Z stays the random rows; with ``svgp_optimal_q`` that is SGPR's posterior).
        svgp_optimal_q: whether ``method="svgp"`` ends with q(u) at the ELBO's closed-form maximizer for
            the learned Z (Titsias 2009; default True) instead of Adam's stochastic q(u), which a few epochs
            leave far from it on nearly noise-free torques (see ``JointGP.fit_posterior_svgp``). The
            ``svgp_*`` knobs and ``learn_inducing`` enter :meth:`as_dict` only away from their defaults.
        min_lengthscale: the lengthscale guard of SE kernels (``"se"``, and SE_FD), as a share of each input
            column's std over the hyperparameter subset (default 0.3; 0: off). After the marginal-likelihood
            fit, if any lengthscale of eq. 5 fell below ``min_lengthscale`` times its column's std, the
            hyperparameters are fitted again from ``max(1, 2 min_lengthscale std)`` with every lengthscale held above
            that floor. A real log is one 1-D curve through state space whose residuals (friction, filtering,
            unmodelled effects) are correlated in time: the likelihood then prefers lengthscales far shorter
            than the data's spread that interpolate that residual along the curve and predict garbage off it
            (UR10, 78 s: lengthscales of 0.00-0.3 std, torque nMSE up to 25). On the simulated robots the
            learned lengthscales stay above 0.63 std (SE_FD) and 3 std (SE), so the guard never fires there and
            their fits are bit-identical. Omitted from :meth:`as_dict` at its default.
        qdd_noise_floor: a forward model (SE_FD) fitted on a log whose q̈ the library estimated holds each joint's
            noise std at least at the estimate's own in-band noise (``meta["qdd_noise_std"]``,
            :meth:`PerJointGP.target_noise_floors <i2f_tutorial.models.ForwardDynamicsGP.target_noise_floors>`;
            default True). Data without that entry (the simulated robots) are fitted as before. Omitted from
            :meth:`as_dict` at its default.
        kernel_guard: GIP's held-out guard on a log (an inverse model with kernel ``"gip"`` or ``"gip_friction"``
            fitted on a data set without noise-free torques, ``tau_true`` None; default True). After each joint's
            fit, its posterior is held out in five time blocks of the hyperparameter subset (same hyperparameters,
            :func:`~i2f_tutorial.models.heldout_errors`); where it predicts the blocks worse than their training
            mean, the joint is fitted again with SE (eq. 5) and keeps the kernel with the lower held-out error
            (``joint_kernels_``, ``kernel_guard_``). GIP's polynomial continues without bound off a real log's
            training curve (a real UR10: held-out nMSE 30-590 on five of six joints, test torque nMSE 2.7 against
            the training mean's 1.2). Simulated data sets (``tau_true`` given) are fitted as before. Omitted from
            :meth:`as_dict` at its default.
        dtype: the floating-point type every tensor of the model computes in (:data:`DTYPES`):
            ``"float64"`` (default) or ``"float32"`` (faster, far less accurate on nearly noise-free
            torques: ``benchmarks/bench_dtype.py``; ``torch.float32`` is accepted too). A knob, so the
            experiments take it like any other (``inverse=dict(dtype="float32")``, CLI ``--dtype``)
            and it keys their caches; omitted from :meth:`as_dict` at its default.
    """

    n_subset: int = 1000
    iterations: int = 100
    lr: float = 0.1
    lbfgs_iterations: int = 50
    tolerance: float = 0.0
    patience: int = 10
    noise_floor: float = 2e-4
    noise_init: float = 0.01
    min_samples: int = 10
    keep_cholesky: bool | None = None
    chunk: int = 2**22
    seed: int = 0
    standardize: bool = True
    method: str = "exact"
    n_inducing: int | None = None
    svgp_batch_size: int = 1024
    svgp_epochs: int = 2
    svgp_lr: float = 0.01
    learn_inducing: bool = True
    svgp_optimal_q: bool = True
    dtype: str = "float64"
    min_lengthscale: float = 0.3
    qdd_noise_floor: bool = True
    kernel_guard: bool = True

    def __post_init__(self) -> None:
        for name, lo in (("n_subset", 1), ("iterations", 0), ("lbfgs_iterations", 0), ("patience", 1),
                         ("min_samples", 1), ("chunk", 1), ("seed", 0), ("svgp_batch_size", 1), ("svgp_epochs", 0)):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
            object.__setattr__(self, name, int(val))
        for name in ("lr", "noise_init", "svgp_lr"):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {val!r}")
            object.__setattr__(self, name, float(val))
        for name in ("noise_floor", "tolerance", "min_lengthscale"):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {val!r}")
            object.__setattr__(self, name, float(val))
        for name in ("standardize", "learn_inducing", "svgp_optimal_q", "qdd_noise_floor", "kernel_guard"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.keep_cholesky not in (None, True, False):
            raise ValueError(f"keep_cholesky must be None, True or False, got {self.keep_cholesky!r}")
        object.__setattr__(self, "dtype", dtype_name(self.dtype))
        if not isinstance(self.method, str) or self.method not in POSTERIORS:
            raise ValueError(f"method must be one of {tuple(POSTERIORS)}, got {self.method!r}")
        if self.n_inducing is not None:
            if isinstance(self.n_inducing, bool) or not isinstance(self.n_inducing, (int, np.integer)) or self.n_inducing < 1:
                raise ValueError(f"n_inducing must be a positive integer or None, got {self.n_inducing!r}")
            object.__setattr__(self, "n_inducing", int(self.n_inducing))

    def keeps_cholesky(self, n_samples: int) -> bool:
        """Whether a fit on ``n_samples`` rows keeps its N x N factor: :attr:`keep_cholesky`, where None
        ``n_samples <= 4000``."""
        return n_samples <= 4000 if self.keep_cholesky is None else bool(self.keep_cholesky)

    @classmethod
    def knob_names(cls) -> tuple[str, ...]:
        """Names of every knob."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: Any) -> "TrainingConfig":
        """A copy with some knobs changed; an unknown knob is a ValueError naming the valid ones."""
        unknown = sorted(set(changes) - set(self.knob_names()))
        if unknown:
            raise ValueError(f"unknown training knob(s) {unknown}; valid knobs: {self.knob_names()}")
        return dataclasses.replace(self, **changes) if changes else self

    def as_dict(self) -> dict:
        """JSON-friendly dict of every knob (the experiments' cache keys use it); ``method``,
        ``n_inducing``, the ``svgp_*`` knobs, ``learn_inducing``, ``dtype``, ``min_lengthscale``, ``qdd_noise_floor`` and ``kernel_guard`` only where they differ
        from their defaults (so the keys of exact float64 models stay)."""
        d = dataclasses.asdict(self)
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for name in ("method", "n_inducing", "svgp_batch_size", "svgp_epochs", "svgp_lr", "learn_inducing",
                     "svgp_optimal_q", "dtype", "min_lengthscale", "qdd_noise_floor", "kernel_guard"):
            if d[name] == defaults[name]:
                del d[name]
        return d
