"""Fixed-step simulation with a forward-dynamics model (the use the paper learns it for).

A forward-dynamics model ``q̈ = f_FD(q, q̇, τ)`` (eq. 3) turns a torque sequence into a
trajectory. This module integrates any such model at a fixed step, the true robot's ABA
and learned models alike, so their open-loop trajectories under the same torques can be
compared and animated:

* ``"euler"``: semi-implicit (symplectic) Euler, ``q̇ₖ₊₁ = q̇ₖ + h q̈ₖ``, ``qₖ₊₁ = qₖ + h q̇ₖ₊₁``;
* ``"rk4"``: the classic 4th-order Runge-Kutta method on the state ``(q, q̇)``.

Torques are held over each step (``hold="zoh"``, as a digital controller applies them) or
interpolated linearly between samples (``hold="linear"``, for reproducing a data set whose
torques are samples of a smooth signal).

:func:`as_accel` wraps the library's objects as accelerations ``(q, q̇, τ) -> q̈``: a
:class:`~i2f_tutorial.robots.Robot` (ABA), a forward-dynamics GP (its ``predict``) and an
inverse-dynamics model through Inverse2Forward (Algorithm 1). A learned model can send an
open-loop simulation far from its training data, where its predictions are poor or, for
a singular ``B̂``, huge: integration stops at the first non-finite state or one beyond
``max_speed``, and the rest of the rollout is NaN (see :attr:`Rollout.diverged_at`).

:func:`integrate_batch` integrates many initial states side by side (one model call per stage
for all of them), and :func:`k_step_errors` uses it for the comparison a user of a forward
model makes: from many start states along a recorded trajectory, integrate each model for
``k`` steps under the recorded torques and measure how far it is from the recorded states,
against the horizon ``k``. :func:`propagate_uncertainty` carries a model's uncertainty on q̈
(its GP posterior, first order) along an open-loop rollout: the band that grows with the horizon.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from ._checks import NonFiniteOutput, as_batch

__all__ = ["METHODS", "HOLDS", "Rollout", "BatchRollout", "KStepErrors", "UncertainRollout", "as_accel", "batch_accel_fn",
           "integrate", "integrate_batch", "batch_step", "simulate_models", "k_step_errors", "propagate_uncertainty",
           "divergence", "hold_last_finite"]

#: Integration methods accepted by :func:`integrate`.
METHODS = ("euler", "rk4")
#: Torque interpolation between samples accepted by :func:`integrate`.
HOLDS = ("zoh", "linear")


@dataclass(frozen=True)
class Rollout:
    """An integrated trajectory sampled at the torque samples' instants.

    Attributes:
        t: times in s, shape ``(T,)`` (``t[0] = 0``).
        q, qd: positions and velocities, shape ``(T, n)``; ``q[0], qd[0]`` is the initial
            state; NaN from the step where integration stopped.
        qdd: accelerations the model returned at ``(q[k], qd[k], tau[k])``, shape ``(T, n)``.
        method, hold: how it was integrated.
        diverged_at: index of the first NaN sample, or None if the whole horizon was integrated.
        reason: why integration stopped (None if it did not): the speed bound, a non-finite state
            or acceleration, or a degenerate learned model (a singular B̂ in Inverse2Forward).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    method: str
    hold: str
    diverged_at: int | None
    reason: str | None = None

    @property
    def rate(self) -> float:
        """Sampling rate in Hz."""
        return 1.0 / float(self.t[1] - self.t[0]) if len(self.t) > 1 else float("nan")

    def __len__(self) -> int:
        return len(self.t)


def as_accel(model: Any, *, singular: str = "raise", **i2f_kwargs: Any) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """A batched acceleration function ``(q, q̇, τ) -> q̈`` from a robot or a learned model.

    Args:
        model: one of

            * a :class:`~i2f_tutorial.robots.Robot`: its ``forward_dynamics`` (Pinocchio's ABA, eq. 3);
            * a forward-dynamics model with ``predict(q, qd, tau)`` (e.g.
              :class:`~i2f_tutorial.models.ForwardDynamicsGP`, the SE_FD baseline);
            * an inverse-dynamics model with ``predict(q, qd, qdd)`` (e.g.
              :class:`~i2f_tutorial.models.InverseDynamicsGP`) or any callable
              ``f(q, qd, qdd) -> tau`` marked by ``kind="inverse"``: wrapped by
              :func:`~i2f_tutorial.inverse2forward.forward_dynamics` (Algorithm 1, eqs. 7-9);
            * any other callable ``(q, qd, tau) -> qdd``, used as is.

        singular: what an inverse model's acceleration is at a state whose learned ``B̂`` is
            singular (Inverse2Forward has no unique q̈ there): ``"raise"`` (a
            ``NonFiniteOutput`` error for the whole batch; :func:`integrate` stops) or ``"nan"``
            (NaN rows for those states only; :func:`integrate_batch` stops just them).
        **i2f_kwargs: for inverse models, keyword arguments of
            :func:`~i2f_tutorial.inverse2forward.forward_dynamics` (e.g. ``repair=True``), plus
            ``kind="inverse"`` or ``kind="forward"`` to say what a plain callable is.
    Returns:
        A function of three ``(T, n)`` arrays returning ``(T, n)`` accelerations.
    """
    from . import inverse2forward
    from .robots import Robot

    kind = i2f_kwargs.pop("kind", None)
    if singular not in ("raise", "nan"):
        raise ValueError(f"singular must be 'raise' or 'nan', got {singular!r}")
    if kind not in (None, "inverse", "forward"):
        raise ValueError(f"kind must be None, 'inverse' or 'forward', got {kind!r}")
    if isinstance(model, Robot):
        if i2f_kwargs:
            raise ValueError(f"keyword arguments {sorted(i2f_kwargs)} apply to inverse-dynamics models only")
        return model.forward_dynamics
    if kind is None and getattr(model, "dynamics", None) in ("inverse", "forward"):
        kind = model.dynamics  # the models say what they learn (InverseDynamicsGP, ForwardDynamicsGP)
    if kind is None and callable(getattr(model, "components", None)):
        kind = "inverse"
    cls = type(model).__name__
    if kind == "inverse":
        if not callable(model) and not callable(getattr(model, "components", None)):
            raise TypeError(f"inverse-dynamics model {cls} must be callable f(q, qd, qdd) or have components(q, qd)")
        rcond = i2f_kwargs.get("rcond", 1e-12)

        def inverse(q, qd, tau):
            if singular == "nan":
                comps = inverse2forward.components(model, q, qd)
                qdd = _rows_or_nan(lambda rows: inverse2forward.forward_dynamics(
                    None, q[rows], qd[rows], tau[rows], precomputed=tuple(c[rows] for c in comps), warn=False,
                    **i2f_kwargs), len(q), q.shape[1])
                repair = i2f_kwargs.get("repair", False)
                B = comps[1] if not repair else inverse2forward.repair_inertia(
                    comps[1], method=repair if isinstance(repair, str) else "reflect")
                sv = np.linalg.svd(B, compute_uv=False)
                qdd[sv[:, -1] <= rcond * sv[:, 0]] = np.nan  # the test forward_dynamics applies
                return qdd
            qdd, rep = inverse2forward.forward_dynamics(model, q, qd, tau, return_report=True, warn=False, **i2f_kwargs)
            if rep.singular:
                raise NonFiniteOutput(f"the learned B̂ is singular at {rep.singular} of {rep.n_samples} states "
                                      "(a degenerate model: Inverse2Forward has no unique q̈)")
            return qdd

        return inverse
    if i2f_kwargs:
        raise ValueError(f"keyword arguments {sorted(i2f_kwargs)} apply to inverse-dynamics models only")
    fn = getattr(model, "predict", None) if kind == "forward" else None
    fn = fn if callable(fn) else model
    if not callable(fn):
        raise TypeError(f"model must be a Robot, a forward/inverse-dynamics model or a callable, got {cls}")
    return lambda q, qd, tau: np.asarray(fn(q, qd, tau), dtype=np.float64)


def _rows_or_nan(fn: Callable[[Any], np.ndarray], T: int, n: int) -> np.ndarray:
    """``fn(slice(None))`` of shape ``(T, n)``; if it raises ``NonFiniteOutput``, row by row with NaN for the rows that raise."""
    try:
        return np.array(fn(slice(None)), dtype=np.float64)
    except NonFiniteOutput:
        rows = []
        for t in range(T):
            try:
                rows.append(np.asarray(fn(slice(t, t + 1)), dtype=np.float64).reshape(-1))
            except NonFiniteOutput:
                rows.append(None)
        return np.array([np.full(n, np.nan) if r is None else r for r in rows]).reshape(T, n)


def _accel_once(accel, q, qd, tau):
    out = np.asarray(accel(q[None], qd[None], tau[None]), dtype=np.float64)
    if out.shape != (1, q.shape[0]):
        out = out.reshape(-1)
        if out.shape != (q.shape[0],):
            raise ValueError(f"the acceleration function must return shape (T, n) = (1, {q.shape[0]}); got {np.shape(out)}")
        return out
    return out[0]


def _check_scheme(method: str, hold: str, rate: float, max_speed: float) -> None:
    """The integration arguments shared by :func:`integrate` and :func:`integrate_batch`."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    if not isinstance(rate, (int, float, np.floating, np.integer)) or not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
    if not np.isfinite(max_speed) or max_speed <= 0:
        raise ValueError(f"max_speed must be a positive number of rad/s, got {max_speed!r}")


def integrate(
    model: Any,
    q0: npt.ArrayLike,
    qd0: npt.ArrayLike,
    tau: npt.ArrayLike,
    rate: float,
    *,
    method: str = "rk4",
    hold: str = "zoh",
    max_speed: float = 1e3,
) -> Rollout:
    """Integrate ``q̈ = f_FD(q, q̇, τ)`` at a fixed step under a torque sequence.

    Args:
        model: a robot, a learned model or an acceleration function (see :func:`as_accel`;
            pass ``as_accel(model, repair=True)`` to forward options to Inverse2Forward).
        q0, qd0: initial positions and velocities, shape ``(n,)``.
        tau: torques, shape ``(T, n)`` in N·m, sample ``k`` applied at ``t = k / rate``.
        rate: sampling rate in Hz (the step is ``h = 1 / rate``).
        method: ``"euler"`` (semi-implicit Euler, one model call per step) or ``"rk4"`` (four).
        hold: ``"zoh"`` holds ``tau[k]`` over step k; ``"linear"`` interpolates to ``tau[k+1]``
            (RK4's mid-step torque is then the average of both).
        max_speed: integration stops when any speed exceeds this (rad/s) or the state is not finite.
    Returns:
        A :class:`Rollout` with ``T`` samples; ``q[k]`` is the state at ``t = k / rate``.
    Raises:
        ValueError: bad shapes, non-finite inputs, unknown ``method``/``hold``, non-positive rate.
    """
    _check_scheme(method, hold, rate, max_speed)
    q0_, was_1d = as_batch("q0", q0)
    if not was_1d:
        raise ValueError(f"q0 must have shape (n,), got shape {np.shape(q0)}")
    n = q0_.shape[1]
    qd0_, was_1d = as_batch("qd0", qd0, n)
    if not was_1d:
        raise ValueError(f"qd0 must have shape ({n},), got shape {np.shape(qd0)}")
    tau, _ = as_batch("tau", tau, n)
    accel = as_accel(model)
    T = tau.shape[0]
    h = 1.0 / float(rate)
    q = np.full((T, n), np.nan)
    qd = np.full((T, n), np.nan)
    qdd = np.full((T, n), np.nan)
    q[0], qd[0] = q0_[0], qd0_[0]
    diverged, reason = None, None

    def tau_at(k, frac):
        if hold == "zoh" or frac == 0.0 or k + 1 >= T:
            return tau[k]
        return (1.0 - frac) * tau[k] + frac * tau[k + 1]

    for k in range(T):
        x, v = q[k], qd[k]
        try:
            a, x1, v1 = _step(accel, method, x, v, tau[k], tau_at(k, 0.5), tau_at(k, 1.0), h)
        except NonFiniteOutput as err:  # the model cannot give an acceleration here
            diverged, reason = k + 1 if k + 1 < T else None, f"t = {k * h:.3f} s: {err}"
            break
        if not np.all(np.isfinite(a)):
            diverged, reason = k + 1 if k + 1 < T else None, f"t = {k * h:.3f} s: non-finite acceleration"
            break
        qdd[k] = a
        if k + 1 == T:
            break
        if not (np.all(np.isfinite(x1)) and np.all(np.isfinite(v1))):
            diverged, reason = k + 1, f"t = {(k + 1) * h:.3f} s: non-finite state"
            break
        if np.max(np.abs(v1)) > max_speed:
            diverged, reason = k + 1, f"t = {(k + 1) * h:.3f} s: speed {np.max(np.abs(v1)):.3g} rad/s above max_speed"
            break
        q[k + 1], qd[k + 1] = x1, v1
    return Rollout(np.arange(T) * h, q, qd, qdd, method, hold, diverged, reason)


def _step(accel, method: str, x: np.ndarray, v: np.ndarray, t0: np.ndarray, tm: np.ndarray, t1: np.ndarray,
          h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step: (acceleration at the start, next position, next velocity)."""
    a = _accel_once(accel, x, v, t0)
    if not np.all(np.isfinite(a)):
        return a, x, v
    if method == "euler":
        v1 = v + h * a
        return a, x + h * v1, v1
    k1v, k1a = v, a
    k2v = v + 0.5 * h * k1a
    k2a = _accel_once(accel, x + 0.5 * h * k1v, k2v, tm)
    k3v = v + 0.5 * h * k2a
    k3a = _accel_once(accel, x + 0.5 * h * k2v, k3v, tm)
    k4v = v + h * k3a
    k4a = _accel_once(accel, x + h * k3v, k4v, t1)
    x1 = x + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    v1 = v + h / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return a, x1, v1


@dataclass(frozen=True)
class BatchRollout:
    """Trajectories of many initial states integrated side by side (:func:`integrate_batch`).

    Attributes:
        t: times in s, shape ``(T,)``.
        q, qd: positions and velocities, shape ``(S, T, n)``; NaN from the step where a
            trajectory stopped.
        method, hold: how they were integrated.
        diverged_at: shape ``(S,)``: index of each trajectory's first NaN sample, -1 where the
            whole horizon was integrated.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    method: str
    hold: str
    diverged_at: np.ndarray

    def __len__(self) -> int:
        return self.q.shape[0]


def _batch_accel(accel, q, qd, tau) -> np.ndarray:
    """Accelerations of a batch; NaN for rows with non-finite inputs and rows the model cannot
    evaluate (it raises NonFiniteOutput), so one bad trajectory never stops the others."""
    S, n = q.shape
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1) & np.all(np.isfinite(tau), axis=1)
    if not ok.all():
        out = np.full((S, n), np.nan)
        if ok.any():
            out[ok] = _batch_accel(accel, q[ok], qd[ok], tau[ok])
        return out
    out = _rows_or_nan(lambda rows: accel(q[rows], qd[rows], tau[rows]), S, n)
    if out.shape != (S, n):
        raise ValueError(f"the acceleration function must return shape (S, n) = ({S}, {n}); got {out.shape}")
    return out


def batch_step(accel: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray], method: str, x: np.ndarray,
               v: np.ndarray, t0: np.ndarray, tm: np.ndarray, t1: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of semi-implicit Euler or RK4 for a batch of states (no checks: a hot path).

    Args:
        accel: a batched acceleration function (e.g. :func:`batch_accel_fn`).
        method: ``"euler"`` or ``"rk4"``. x, v: positions and velocities, shape ``(S, n)``.
        t0, tm, t1: torques at the start, middle and end of the step, shape ``(S, n)``
            (equal for a zero-order hold). h: the step, s.
    Returns:
        ``(x', v')``, shape ``(S, n)``; NaN rows where the model could not be evaluated.
    """
    a = _batch_accel(accel, x, v, t0)
    if method == "euler":
        v1 = v + h * a
        return x + h * v1, v1
    k2v = v + 0.5 * h * a
    k2a = _batch_accel(accel, x + 0.5 * h * v, k2v, tm)
    k3v = v + 0.5 * h * k2a
    k3a = _batch_accel(accel, x + 0.5 * h * k2v, k3v, tm)
    k4v = v + h * k3a
    k4a = _batch_accel(accel, x + h * k3v, k4v, t1)
    return x + h / 6.0 * (v + 2 * k2v + 2 * k3v + k4v), v + h / 6.0 * (a + 2 * k2a + 2 * k3a + k4a)


def batch_accel_fn(model: Any) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """:func:`as_accel` for batches: inverse models with ``singular="nan"``, so a singular ``B̂``
    costs only the rows that meet it (what :func:`integrate_batch` and :mod:`i2f_tutorial.control` use)."""
    return as_accel(model, singular="nan") if _is_inverse(model) else as_accel(model)


def integrate_batch(
    model: Any,
    q0: npt.ArrayLike,
    qd0: npt.ArrayLike,
    tau: npt.ArrayLike,
    rate: float,
    *,
    method: str = "rk4",
    hold: str = "zoh",
    max_speed: float = 1e3,
) -> BatchRollout:
    """Integrate ``S`` initial states at once, each under its own torque sequence.

    The same schemes as :func:`integrate`, with one model call per stage for every trajectory
    still running (a GP evaluates a batch far faster than its rows one by one). A trajectory
    stops, NaN from there on, at the first non-finite acceleration or state or speed beyond
    ``max_speed``; the others go on.

    Args:
        model: a robot, a learned model or an acceleration function (see :func:`as_accel`;
            inverse models are wrapped with ``singular="nan"``, so a singular ``B̂`` stops only
            the trajectories that meet it).
        q0, qd0: initial states, shape ``(S, n)``.
        tau: torques, shape ``(S, T, n)`` in N·m (``tau[s, k]`` applied at ``t = k / rate``).
        rate: sampling rate in Hz. method, hold, max_speed: as in :func:`integrate`.
    Returns:
        A :class:`BatchRollout` with ``q``, ``qd`` of shape ``(S, T, n)``.
    Raises:
        ValueError: bad shapes, non-finite inputs, unknown ``method``/``hold``, non-positive rate.
    """
    _check_scheme(method, hold, rate, max_speed)
    q0_, _ = as_batch("q0", q0)
    S, n = q0_.shape
    qd0_, _ = as_batch("qd0", qd0, n)
    if qd0_.shape != (S, n):
        raise ValueError(f"qd0 must have the shape of q0, ({S}, {n}); got {qd0_.shape}")
    tau = np.asarray(tau, dtype=np.float64)
    if tau.ndim != 3 or tau.shape[0] != S or tau.shape[2] != n or tau.shape[1] < 1:
        raise ValueError(f"tau must have shape (S, T, n) = ({S}, T, {n}) with T >= 1; got {tau.shape}")
    if not np.all(np.isfinite(tau)):
        raise ValueError("tau holds NaN or inf")
    accel = batch_accel_fn(model)
    T = tau.shape[1]
    h = 1.0 / float(rate)
    q = np.full((S, T, n), np.nan)
    qd = np.full((S, T, n), np.nan)
    q[:, 0], qd[:, 0] = q0_, qd0_
    diverged = np.full(S, -1)
    alive = np.ones(S, dtype=bool)
    for k in range(T - 1):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        x, v = q[idx, k], qd[idx, k]
        t0 = tau[idx, k]
        t1 = tau[idx, k + 1] if hold == "linear" else t0
        x1, v1 = batch_step(accel, method, x, v, t0, 0.5 * (t0 + t1), t1, h)
        with np.errstate(invalid="ignore"):
            ok = np.all(np.isfinite(x1), axis=1) & np.all(np.isfinite(v1), axis=1) & (np.max(np.abs(v1), axis=1) <= max_speed)
        q[idx[ok], k + 1], qd[idx[ok], k + 1] = x1[ok], v1[ok]
        stop = idx[~ok]
        diverged[stop] = k + 1
        alive[stop] = False
    return BatchRollout(np.arange(T) * h, q, qd, method, hold, diverged)


def _model_dof(model: Any) -> int | None:
    """The DoF a robot or a learned model (through its ``robot``) has; None for a plain callable."""
    dof = getattr(model, "dof", None)
    if dof is None:
        dof = getattr(getattr(model, "robot", None), "dof", None)
    return None if dof is None else int(dof)


def _is_inverse(model: Any) -> bool:
    return getattr(model, "dynamics", None) == "inverse" or (
        getattr(model, "dynamics", None) is None and callable(getattr(model, "components", None)))


@dataclass(frozen=True)
class KStepErrors:
    """k-step prediction errors of several models (:func:`k_step_errors`).

    Attributes:
        horizons: the horizons in s, shape ``(H,)``. steps: the same in samples, shape ``(H,)``.
        starts: indices of the start states in the data set, shape ``(S,)``.
        errors: model label -> ``‖q̂(t_s + k h) − q(t_s + k h)‖₂`` (rad) for each start and
            horizon, shape ``(S, H)``; NaN where the model's trajectory had stopped.
        velocity_errors: the same for the velocities (rad/s).
    """

    horizons: np.ndarray
    steps: np.ndarray
    starts: np.ndarray
    errors: dict
    velocity_errors: dict

    def quantiles(self, label: str, qs: Sequence[float] = (0.25, 0.5, 0.75), velocity: bool = False) -> np.ndarray:
        """Quantiles over the start states per horizon, shape ``(len(qs), H)``; a stopped trajectory
        counts as an infinite error (order statistics, no interpolation)."""
        err = (self.velocity_errors if velocity else self.errors)[label]
        return np.quantile(np.where(np.isnan(err), np.inf, err), qs, axis=0, method="inverted_cdf")

    def median(self, label: str, velocity: bool = False) -> np.ndarray:
        """Median error over the start states per horizon, shape ``(H,)`` (inf once more than half stopped)."""
        return self.quantiles(label, (0.5,), velocity)[0]

    def stopped(self, label: str) -> np.ndarray:
        """Fraction of the start states whose trajectory had stopped, per horizon, shape ``(H,)``."""
        return np.mean(np.isnan(self.errors[label]), axis=0)


def k_step_errors(
    models: Mapping[str, Any],
    data: Any,
    horizons: Sequence[float],
    *,
    starts: int | Sequence[int] = 100,
    method: str = "rk4",
    hold: str = "linear",
    max_speed: float = 1e3,
) -> KStepErrors:
    """k-step prediction error of each model against the horizon, from many start states.

    From each start state ``(q_s, q̇_s)`` of a recorded trajectory, integrate every model
    (:func:`integrate_batch`, all starts side by side) for ``k`` steps under the recorded
    torques ``τ_s, ..., τ_{s+k}`` and compare with the recorded ``q_{s+k}``, ``q̇_{s+k}``.
    The true robot under the same measured torques is the floor: torque noise and the
    integration error alone.

    Args:
        models: label -> model (anything :func:`as_accel` accepts), e.g. ``{"true robot":
            robot, "GIP (I2F)": gip, "SE_FD": se_fd}``.
        data: a :class:`~i2f_tutorial.data.Dataset` (``q``, ``qd``, ``tau``, ``rate``).
        horizons: horizons in s (each rounded to whole samples, at least one), e.g.
            ``(0.01, 0.05, 0.1, 0.5, 1.0)``.
        starts: the number of start states (evenly spaced over the trajectory, each leaving
            room for the longest horizon) or their indices.
        method, hold, max_speed: as in :func:`integrate` (``hold="linear"``: the recorded
            torques are samples of a smooth signal).
    Returns:
        A :class:`KStepErrors`.
    Raises:
        ValueError: no models, horizons not positive or longer than the data, bad starts, a
            model of another DoF than the data.
    """
    if not isinstance(models, Mapping) or not models:
        raise ValueError("models must be a non-empty mapping label -> model")
    for name in ("q", "qd", "tau", "rate"):
        if not hasattr(data, name):
            raise TypeError(f"data must be a Dataset (with q, qd, tau and rate), got {type(data).__name__}")
    rate = float(data.rate)
    T, n = data.q.shape
    hz = np.asarray(horizons, dtype=np.float64).reshape(-1)
    if hz.size == 0 or not np.all(np.isfinite(hz)) or np.any(hz <= 0):
        raise ValueError(f"horizons must be positive numbers of seconds, got {horizons!r}")
    steps = np.maximum(1, np.round(hz * rate).astype(int))
    K = int(steps.max())
    if K >= T:
        raise ValueError(f"the longest horizon ({K} samples) must be shorter than the data ({T} samples)")
    if isinstance(starts, (int, np.integer)) and not isinstance(starts, bool):
        if starts < 1:
            raise ValueError(f"starts must be a positive number of start states or their indices, got {starts}")
        idx = np.unique(np.linspace(0, T - 1 - K, int(starts)).round().astype(int))
    else:
        idx = np.asarray(starts)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0 or idx.max() > T - 1 - K:
            raise ValueError(f"start indices must be integers in [0, {T - 1 - K}] (the longest horizon must fit), got {starts!r}")
    for label, m in models.items():
        dof = _model_dof(m)
        if dof is not None and dof != n:
            raise ValueError(f"model {label!r} has {dof} DoF, the data {n}")
    window = idx[:, None] + np.arange(K + 1)[None, :]
    tau = data.tau[window]
    errors, verrors = {}, {}
    for label, m in models.items():
        ro = integrate_batch(m, data.q[idx], data.qd[idx], tau, rate, method=method, hold=hold, max_speed=max_speed)
        errors[label] = np.linalg.norm(ro.q[:, steps] - data.q[window[:, steps]], axis=2)
        verrors[label] = np.linalg.norm(ro.qd[:, steps] - data.qd[window[:, steps]], axis=2)
    return KStepErrors(steps / rate, steps, idx, errors, verrors)


def simulate_models(models: Mapping[str, object], q0: npt.ArrayLike, qd0: npt.ArrayLike, tau: npt.ArrayLike, rate: float,
                    **kwargs: Any) -> dict[str, Rollout]:
    """Integrate several models from the same initial state under the same torques.

    Args:
        models: ``label -> model`` (anything :func:`as_accel` accepts), e.g. ``{"true": robot,
            "GIP (I2F)": gip_model, "SE_FD": fd_model}``.
        q0, qd0, tau, rate, kwargs: as in :func:`integrate`.
    Returns:
        ``label -> Rollout`` in the order of ``models``.
    """
    if not isinstance(models, Mapping) or not models:
        raise ValueError("models must be a non-empty mapping label -> model")
    return {label: integrate(m, q0, qd0, tau, rate, **kwargs) for label, m in models.items()}


def divergence(reference: npt.ArrayLike, other: npt.ArrayLike) -> np.ndarray:
    """Euclidean distance between two joint-position trajectories over time.

    Args:
        reference, other: positions, shape ``(T, n)`` (e.g. ``Rollout.q``); NaN propagates.
    Returns:
        ``‖other_t − reference_t‖₂`` for each t, shape ``(T,)`` (rad).
    """
    ref = np.asarray(reference, dtype=np.float64)
    oth = np.asarray(other, dtype=np.float64)
    if ref.ndim != 2 or ref.shape != oth.shape:
        raise ValueError(f"reference and other must have the same shape (T, n); got {ref.shape} and {oth.shape}")
    return np.linalg.norm(oth - ref, axis=1)


def hold_last_finite(q: npt.ArrayLike) -> np.ndarray:
    """Replace the NaN tail of a stopped rollout by its last finite sample (for animations).

    Args:
        q: shape ``(T, n)`` with ``q[0]`` finite.
    Returns:
        A copy of shape ``(T, n)`` without NaN.
    """
    q = np.array(q, dtype=np.float64)
    if q.ndim != 2 or not np.all(np.isfinite(q[0])):
        raise ValueError(f"q must have shape (T, n) with a finite first row, got shape {q.shape}")
    bad = ~np.all(np.isfinite(q), axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        q[k:] = q[k - 1]
    return q


@dataclass(frozen=True)
class UncertainRollout:
    """A rollout with its first-order uncertainty (:func:`propagate_uncertainty`).

    Attributes:
        t: times in s, shape ``(T,)``.
        q, qd: the mean trajectory, shape ``(T, n)`` (RK4 on the model's mean); ``(S, T, n)`` for S starts.
        cov: covariance of the state ``(q, q̇)``, shape ``(T, 2n, 2n)`` (``(S, T, 2n, 2n)``): ``cov_model + cov_noise``.
        cov_model: the part from the model's posterior, treated as one error function along the
            trajectory (fully correlated in time).
        cov_noise: the part from the torque noise, fresh at every step (independent in time).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    cov: np.ndarray
    cov_model: np.ndarray
    cov_noise: np.ndarray

    @property
    def q_std(self) -> np.ndarray:
        """(T, n) standard deviation of each position (``(S, T, n)`` for several starts)."""
        n = self.q.shape[-1]
        return np.sqrt(np.maximum(np.einsum("...ii->...i", self.cov[..., :n, :n]), 0.0))

    def __len__(self) -> int:
        return len(self.t)


def _accel_cov(model: Any, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q̈, model covariance, torque-noise covariance) of S states, shapes (S, n), (S, n, n), (S, n, n)."""
    from . import inverse2forward as i2f

    if _is_inverse(model):
        g, B, nh = i2f.components(model, q, qd)
        a = i2f.forward_dynamics(None, q, qd, tau, precomputed=(g, B, nh), warn=False)
        cm = i2f.acceleration_covariance(model, q, qd, a, B, include_noise=False)
        Binv = np.linalg.inv(B)
        cn = (Binv * (np.asarray(model.noise_std_) ** 2)[None, None, :]) @ np.swapaxes(Binv, 1, 2)
        return a, cm, cn
    a, var = model.predict(q, qd, tau, return_var=True)
    S, n = q.shape
    return np.asarray(a), np.asarray(var)[:, :, None] * np.eye(n), np.broadcast_to(np.diag(np.asarray(model.noise_std_) ** 2), (S, n, n))


def propagate_uncertainty(model: Any, q0: npt.ArrayLike, qd0: npt.ArrayLike, tau: npt.ArrayLike, rate: float, *,
                          hold: str = "linear", include_noise: bool = True, eps: float = 1e-6) -> UncertainRollout:
    """Open-loop rollout of a model's mean with its first-order uncertainty band.

    The mean is integrated with RK4 (as :func:`integrate`; at 100 Hz semi-implicit Euler alone
    would be off by several centiradians after half a second). Its errors are propagated through
    the semi-implicit Euler step ``q̇ₖ₊₁ = q̇ₖ + h q̈ₖ``, ``qₖ₊₁ = qₖ + h q̇ₖ₊₁`` (first order in h):
    a state error ``δx = (δq, δq̇)`` and an acceleration error ``δa`` give
    ``δxₖ₊₁ = Jₖ δxₖ + G δaₖ``, with ``Jₖ`` the step's Jacobian (``∂q̈/∂q`` and ``∂q̈/∂q̇`` by
    forward differences of the mean, one batched model call of 2n + 1 states) and
    ``G = [h² I; h I]``. The acceleration error has two parts, treated differently:

    * the model's error (its posterior covariance ``C_k``, :func:`~i2f_tutorial.inverse2forward.acceleration_covariance`
      with ``include_noise=False``, or SE_FD's variance) is a smooth function of the state, so
      along one trajectory it is nearly the same error: one draw ``ξ ~ N(0, I)`` for the whole
      horizon, ``δaₖ = chol(C_k) ξ``, giving ``Mₖ₊₁ = Jₖ Mₖ + G chol(C_k)`` and ``Mₖ Mₖᵀ``;
    * the torque noise (``B̂⁻¹ diag(σ²) B̂⁻ᵀ``, or SE_FD's learned noise) is fresh at every step:
      ``Pₖ₊₁ = Jₖ Pₖ Jₖᵀ + G N_k Gᵀ``.

    Several start states go side by side (``q0`` of shape ``(S, n)``, ``tau`` ``(S, T, n)``): one
    model call per step for all of them, so a posterior variance's triangular solves read the
    N x N factor once for every trajectory.

    Args:
        model: an inverse-dynamics model with a posterior (``query_covariance``), or a forward
            model with ``predict(..., return_var=True)`` (SE_FD).
        q0, qd0: initial state, shape ``(n,)`` (or ``(S, n)``); it is known exactly (zero initial covariance).
        tau: torques, shape ``(T, n)`` (or ``(S, T, n)``), sample k applied over step k.
        rate: sampling rate in Hz. hold: ``"linear"`` (default: the torques are samples of a smooth
            signal, as in the data sets) or ``"zoh"``, as in :func:`integrate`.
        include_noise: add the torque-noise part. eps: relative step of the finite differences.
    Returns:
        an :class:`UncertainRollout` of T samples (its arrays with a leading axis S for several starts);
        a start whose rollout or band becomes non-finite (a singular B̂, a diverging model) is NaN from there.
    Raises:
        TypeError: a model without a posterior. ValueError: bad shapes or non-finite inputs.
    """
    from . import inverse2forward as i2f

    if _is_inverse(model):
        i2f._check_posterior(model)
    elif not callable(getattr(model, "predict", None)) or not hasattr(model, "noise_std_"):
        raise TypeError(f"propagate_uncertainty needs a model with a posterior (an InverseDynamicsGP or a "
                        f"ForwardDynamicsGP), got {type(model).__name__}")
    _check_scheme("rk4", hold, rate, 1e3)
    q0_, one = as_batch("q0", q0)
    n = q0_.shape[1]
    qd0_, one_v = as_batch("qd0", qd0, n)
    if one != one_v or qd0_.shape != q0_.shape:
        raise ValueError(f"q0 and qd0 must have the same shape, (n,) or (S, n); got {np.shape(q0)} and {np.shape(qd0)}")
    tau = np.asarray(tau, dtype=np.float64)
    S = q0_.shape[0]
    if (one and tau.ndim != 2) or (not one and (tau.ndim != 3 or tau.shape[0] != S)) or tau.shape[-1] != n:
        raise ValueError(f"tau must have shape (T, {n}) for one start or (S, T, {n}) for S = {S} starts; got shape "
                         f"{tau.shape}")
    tau = tau[None] if one else tau
    if not np.all(np.isfinite(tau)):
        raise ValueError("tau holds NaN or inf")
    T, h = tau.shape[1], 1.0 / float(rate)
    accel = batch_accel_fn(model)
    q, qd = np.full((S, T, n), np.nan), np.full((S, T, n), np.nan)
    Cm, Cn = np.full((S, T, 2 * n, 2 * n), np.nan), np.full((S, T, 2 * n, 2 * n), np.nan)
    q[:, 0], qd[:, 0] = q0_, qd0_
    Cm[:, 0], Cn[:, 0] = 0.0, 0.0
    M, P = np.zeros((S, 2 * n, n)), np.zeros((S, 2 * n, 2 * n))
    G = np.concatenate([h * h * np.eye(n), h * np.eye(n)])
    I = np.eye(n)
    live = np.ones(S, dtype=bool)  # a start whose rollout or band turns non-finite stops there (NaN on)
    for k in range(T - 1):
        idx = np.flatnonzero(live)
        if idx.size == 0:
            break
        x, v, u = q[idx, k], qd[idx, k], tau[idx, k]
        m = len(idx)
        try:
            a, cm, cn = _accel_cov(model, x, v, u)
        except ValueError:  # non-finite model output (e.g. a singular B̂): these starts stop
            live[idx] = False
            break
        # Jacobian of the mean acceleration, one batched call: every state and its 2n perturbations
        dq = eps * np.maximum(1.0, np.abs(x))  # (m, n)
        dv = eps * np.maximum(1.0, np.abs(v))
        Q = np.concatenate([x[:, None], x[:, None] + dq[:, :, None] * I, np.broadcast_to(x[:, None], (m, n, n))], axis=1)
        V = np.concatenate([v[:, None], np.broadcast_to(v[:, None], (m, n, n)), v[:, None] + dv[:, :, None] * I], axis=1)
        A = _batch_accel(accel, Q.reshape(-1, n), V.reshape(-1, n), np.repeat(u, 2 * n + 1, axis=0)).reshape(m, 2 * n + 1, n)
        Aq = np.swapaxes((A[:, 1 : n + 1] - A[:, :1]) / dq[:, :, None], 1, 2)  # (m, n, n): d q̈_i / d q_j
        Av = np.swapaxes((A[:, n + 1 :] - A[:, :1]) / dv[:, :, None], 1, 2)
        J = np.block([[I + h * h * Aq, h * I + h * h * Av], [h * Aq, I + h * Av]])
        lam, U = np.linalg.eigh(0.5 * (cm + np.swapaxes(cm, 1, 2)))
        M[idx] = J @ M[idx] + G @ (U * np.sqrt(np.maximum(lam, 0.0))[:, None, :])
        P[idx] = J @ P[idx] @ np.swapaxes(J, 1, 2) + (G @ cn @ G.T if include_noise else 0.0)
        t1 = tau[idx, k + 1] if hold == "linear" else u
        x1, v1 = batch_step(accel, "rk4", x, v, u, 0.5 * (u + t1), t1, h)  # the mean: RK4, as integrate
        c1 = M[idx] @ np.swapaxes(M[idx], 1, 2)
        ok = (np.all(np.isfinite(x1), axis=1) & np.all(np.isfinite(v1), axis=1) & np.all(np.isfinite(c1), axis=(1, 2))
              & np.all(np.isfinite(P[idx]), axis=(1, 2)) & (np.max(np.abs(v1), axis=1) <= 1e3))
        good = idx[ok]
        q[good, k + 1], qd[good, k + 1] = x1[ok], v1[ok]
        Cm[good, k + 1], Cn[good, k + 1] = c1[ok], P[good]
        live[idx[~ok]] = False
    out = UncertainRollout(np.arange(T) * h, q, qd, Cm + Cn, Cm, Cn)
    if one:
        out = UncertainRollout(out.t, q[0], qd[0], out.cov[0], Cm[0], Cn[0])
    return out
