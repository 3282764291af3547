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
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
import numpy.typing as npt

from ._checks import NonFiniteOutput, as_batch

__all__ = ["METHODS", "HOLDS", "Rollout", "as_accel", "integrate", "simulate_models", "divergence", "hold_last_finite"]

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


def as_accel(model: Any, **i2f_kwargs: Any) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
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

        **i2f_kwargs: for inverse models, keyword arguments of
            :func:`~i2f_tutorial.inverse2forward.forward_dynamics` (e.g. ``repair=True``), plus
            ``kind="inverse"`` or ``kind="forward"`` to say what a plain callable is.
    Returns:
        A function of three ``(T, n)`` arrays returning ``(T, n)`` accelerations.
    """
    from . import inverse2forward
    from .robots import Robot

    kind = i2f_kwargs.pop("kind", None)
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
        def inverse(q, qd, tau):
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


def _accel_once(accel, q, qd, tau):
    out = np.asarray(accel(q[None], qd[None], tau[None]), dtype=np.float64)
    if out.shape != (1, q.shape[0]):
        out = out.reshape(-1)
        if out.shape != (q.shape[0],):
            raise ValueError(f"the acceleration function must return shape (T, n) = (1, {q.shape[0]}); got {np.shape(out)}")
        return out
    return out[0]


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
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    if not isinstance(rate, (int, float, np.floating, np.integer)) or not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
    if not np.isfinite(max_speed) or max_speed <= 0:
        raise ValueError(f"max_speed must be a positive number of rad/s, got {max_speed!r}")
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
