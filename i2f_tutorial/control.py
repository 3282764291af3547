"""The learned forward model in a control loop: closed-loop simulation and model-predictive control.

A forward-dynamics model ``q̈ = f_FD(q, q̇, τ)`` (eq. 3) is what a simulator and a
model-predictive controller need. This module uses it in both roles:

* **closed-loop simulation** (:func:`closed_loop`): a tracking controller (:class:`PDGravity`,
  :class:`ComputedTorque`, or any callable) runs against a simulator, the true robot or a
  learned model. A learned simulator is judged by whether it predicts what the controller
  does on the true robot: compare the trajectories and tracking errors of both loops.
* **model-predictive control** (:class:`MPCTracker`): at every control step, optimize the
  torques over a short horizon against the learned forward model's predictions and apply
  the first one to the **true** robot. The optimizer is Crocoddyl's feasibility-driven
  differential dynamic programming (FDDP, Mastalli et al. 2020), the DDP solver of the
  Pinocchio ecosystem; this module supplies the dynamics (any forward model, its derivatives
  by finite differences, each node's in one batched call), the tracking cost and the
  bookkeeping (compute per step, model queries per second, fallbacks).

A tracking reference is a :class:`Reference` (positions, velocities, accelerations at the
control rate), usually cut from a test data set by :meth:`Reference.from_dataset`; several
segments of it are simulated side by side (``(S, T, n)`` arrays).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
import numpy.typing as npt

from ._checks import as_batch, check_number
from .rollout import METHODS, _batch_accel, _model_dof, batch_accel_fn, batch_step

__all__ = ["Reference", "PDGravity", "ComputedTorque", "ClosedLoop", "closed_loop", "MPCTracker", "MPCStats"]


@dataclass(frozen=True)
class Reference:
    """A tracking reference: ``S`` segments of ``T`` samples at ``rate`` Hz.

    Attributes:
        q, qd, qdd: positions, velocities and accelerations, shape ``(S, T, n)``.
        rate: control rate in Hz (one controller call per sample).
        start: index of each segment's first sample in the data set it was cut from, shape ``(S,)``.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    rate: float
    start: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=int))

    def __post_init__(self) -> None:
        arrs = [np.asarray(getattr(self, k), dtype=np.float64) for k in ("q", "qd", "qdd")]
        arrs = [a[None] if a.ndim == 2 else a for a in arrs]
        if arrs[0].ndim != 3 or any(a.shape != arrs[0].shape for a in arrs) or arrs[0].shape[1] < 2:
            raise ValueError("q, qd, qdd of a Reference must share one shape (S, T, n) or (T, n) with T >= 2; "
                             f"got {[np.shape(getattr(self, k)) for k in ('q', 'qd', 'qdd')]}")
        if not all(np.all(np.isfinite(a)) for a in arrs):
            raise ValueError("the reference holds NaN or inf")
        check_number("rate", self.rate, low=0.0)
        for k, a in zip(("q", "qd", "qdd"), arrs):
            object.__setattr__(self, k, a)
        start = np.asarray(self.start, dtype=int).reshape(-1)
        if start.shape != (arrs[0].shape[0],):
            start = np.zeros(arrs[0].shape[0], dtype=int)
        object.__setattr__(self, "start", start)

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(S, T, n)``."""
        return self.q.shape

    @property
    def dof(self) -> int:
        """Number of joints n."""
        return self.q.shape[2]

    @property
    def t(self) -> np.ndarray:
        """Sample times within a segment, s, shape ``(T,)``."""
        return np.arange(self.q.shape[1]) / self.rate

    @classmethod
    def from_dataset(cls, data: Any, seconds: float | None = None, *, segments: int = 1,
                     start: float = 0.0) -> "Reference":
        """Cut ``segments`` consecutive segments of ``seconds`` each from a data set.

        Args:
            data: a :class:`~i2f_tutorial.data.Dataset` (its ``q``, ``qd``, ``qdd`` and ``rate``).
            seconds: length of each segment (None: the rest of the data split evenly).
            segments: how many, one after the other from ``start``.
            start: time of the first segment's first sample, s.
        Raises:
            ValueError: segments that do not fit in the data, or non-positive sizes.
        """
        for name in ("q", "qd", "qdd", "rate"):
            if not hasattr(data, name):
                raise TypeError(f"data must be a Dataset (q, qd, qdd, rate), got {type(data).__name__}")
        segments = check_number("segments", segments, low=0, integer=True)
        check_number("start", start, low=0.0, strict=False)
        rate = float(data.rate)
        T_all = len(data.q)
        k0 = int(round(start * rate))
        if seconds is None:
            T = (T_all - k0) // segments
        else:
            check_number("seconds", seconds, low=0.0)
            T = int(round(seconds * rate))
        if T < 2 or k0 + segments * T > T_all:
            raise ValueError(f"{segments} segment(s) of {T} samples from sample {k0} do not fit in the data "
                             f"({T_all} samples at {rate:g} Hz)")
        starts = k0 + T * np.arange(segments)
        win = starts[:, None] + np.arange(T)[None, :]
        return cls(data.q[win], data.qd[win], data.qdd[win], rate, starts)


def _gains(name: str, value: npt.ArrayLike, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)) if np.ndim(value) == 0 else np.asarray(value, dtype=np.float64)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be a number or {n} numbers, finite and >= 0; got {value!r}")
    return np.array(arr)


class PDGravity:
    """PD feedback plus gravity compensation: ``τ = ĝ(q) + K_p (q_ref − q) + K_d (q̇_ref − q̇)``.

    Joint-space gains ignore the inertia coupling: a digital loop at rate ``1/h`` is unstable once
    ``h K_d`` approaches twice the smallest eigenvalue of ``B(q)`` (light, coupled joints). Where
    the inertia varies a lot, :class:`ComputedTorque` scales the gains by ``B`` and stays stable.

    Args:
        dof: number of joints.
        kp, kd: gains, a number or one per joint (N·m/rad, N·m·s/rad).
        gravity: the controller's gravity model ``ĝ(q)``: a :class:`~i2f_tutorial.robots.Robot`
            (its ``gravity``, eq. 1 at rest), a callable ``q -> g`` of shape ``(S, n)``, or None (PD only).
    """

    def __init__(self, dof: int, kp: npt.ArrayLike, kd: npt.ArrayLike, gravity: Any = None) -> None:
        self.dof = check_number("dof", dof, low=0, integer=True)
        self.kp, self.kd = _gains("kp", kp, self.dof), _gains("kd", kd, self.dof)
        if gravity is not None and not callable(getattr(gravity, "gravity", gravity)):
            raise TypeError(f"gravity must be a Robot, a callable q -> g or None, got {type(gravity).__name__}")
        if gravity is not None and _model_dof(gravity) not in (None, self.dof):
            raise ValueError(f"the gravity model has {_model_dof(gravity)} DoF, the controller {self.dof}")
        self._gravity = getattr(gravity, "gravity", gravity)

    def __call__(self, k: int, q: np.ndarray, qd: np.ndarray, ref: Reference) -> np.ndarray:
        """Torques ``(S, n)`` at step ``k`` of ``ref`` for the states ``q, qd`` of shape ``(S, n)``."""
        tau = self.kp * (ref.q[:, k] - q) + self.kd * (ref.qd[:, k] - qd)
        if self._gravity is not None:
            tau = tau + np.asarray(self._gravity(q), dtype=np.float64).reshape(q.shape)
        return tau


class ComputedTorque:
    """Computed-torque control with a nominal model: ``τ = ID(q, q̇, q̈_ref + K_p e + K_d ė)``, ``e = q_ref − q``.

    Args:
        model: the controller's inverse dynamics: a :class:`~i2f_tutorial.robots.Robot` (its
            ``inverse_dynamics``, RNEA) or a callable ``(q, qd, qdd) -> tau`` (e.g. a learned
            :class:`~i2f_tutorial.models.InverseDynamicsGP`).
        kp, kd: gains on the acceleration (1/s², 1/s), a number or one per joint.
    """

    def __init__(self, model: Any, kp: npt.ArrayLike, kd: npt.ArrayLike) -> None:
        fn = getattr(model, "inverse_dynamics", model)
        if not callable(fn):
            raise TypeError(f"model must be a Robot or a callable (q, qd, qdd) -> tau, got {type(model).__name__}")
        dof = _model_dof(model)
        if dof is None:
            raise ValueError("ComputedTorque needs a model with a known DoF (a Robot or a learned model)")
        self.dof = dof
        self.kp, self.kd = _gains("kp", kp, dof), _gains("kd", kd, dof)
        self._id = fn

    def __call__(self, k: int, q: np.ndarray, qd: np.ndarray, ref: Reference) -> np.ndarray:
        """Torques ``(S, n)`` at step ``k`` of ``ref`` for the states ``q, qd`` of shape ``(S, n)``."""
        a = ref.qdd[:, k] + self.kp * (ref.q[:, k] - q) + self.kd * (ref.qd[:, k] - qd)
        return np.asarray(self._id(q, qd, a), dtype=np.float64).reshape(q.shape)


@dataclass(frozen=True)
class ClosedLoop:
    """A closed-loop simulation (:func:`closed_loop`).

    Attributes:
        t: times in s, shape ``(T,)``.
        q, qd: simulated states, shape ``(S, T, n)``; NaN from where a segment stopped.
        tau: the controller's torques, shape ``(S, T, n)``: NaN after a stop and at the last sample
            (no step follows it).
        reference: the :class:`Reference` tracked.
        diverged_at: per segment, the first sample whose state or torque is missing (NaN): the step
            whose torque was not finite, or the step after the last finite state; -1: none; shape ``(S,)``.
        reason: per segment, why it stopped (None where it did not).
        controller_s: wall time of each controller call, s, shape ``(T - 1,)``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    reference: Reference
    diverged_at: np.ndarray
    reason: list
    controller_s: np.ndarray

    def tracking_error(self) -> np.ndarray:
        """``‖q(t) − q_ref(t)‖₂`` per segment and sample, rad, shape ``(S, T)`` (NaN after a stop)."""
        return np.linalg.norm(self.q - self.reference.q, axis=2)

    def rms_tracking_error(self) -> float:
        """Root mean square of :meth:`tracking_error` over every sample (inf if any segment stopped)."""
        e = self.tracking_error()
        return float("inf") if np.isnan(e).any() else float(np.sqrt(np.mean(e ** 2)))

    def distance_to(self, other: "ClosedLoop") -> np.ndarray:
        """``‖q(t) − q_other(t)‖₂``, shape ``(S, T)``: how far this loop is from another (e.g. the true robot's)."""
        if other.q.shape != self.q.shape:
            raise ValueError(f"closed loops of different shapes: {self.q.shape} and {other.q.shape}")
        return np.linalg.norm(self.q - other.q, axis=2)


def closed_loop(simulator: Any, controller: Callable[[int, np.ndarray, np.ndarray, Reference], np.ndarray],
                reference: Reference, *, q0: npt.ArrayLike | None = None, qd0: npt.ArrayLike | None = None,
                method: str = "rk4", max_speed: float = 1e3, progress: bool = False) -> ClosedLoop:
    """Simulate a controller tracking ``reference`` on a simulator (the true robot or a learned model).

    At each sample ``k`` the controller sees the simulated state and returns the torques, held
    over the step (zero-order hold) while ``simulator``'s forward dynamics is integrated
    (``method``, as in :func:`~i2f_tutorial.rollout.integrate`). All segments of the reference
    run side by side (one simulator call per stage for all of them). A segment whose state
    goes non-finite or beyond ``max_speed``, or whose controller output is not finite, stops
    there (NaN from then on, the reason recorded); the others go on.

    Args:
        simulator: a robot, a learned model or an acceleration function (see
            :func:`~i2f_tutorial.rollout.as_accel`).
        controller: ``controller(k, q, qd, reference) -> tau`` with ``q, qd`` of shape
            ``(S, n)`` (:class:`PDGravity`, :class:`ComputedTorque`, :class:`MPCTracker`, ...).
        reference: the :class:`Reference` to track.
        q0, qd0: initial states, shape ``(S, n)`` or ``(n,)`` (default: the reference's first samples).
        method: ``"rk4"`` or ``"euler"``. max_speed: rad/s bound (see above).
        progress: a tqdm bar over the samples.
    Returns:
        A :class:`ClosedLoop`.
    Raises:
        ValueError: a simulator or controller of another DoF than the reference, non-finite
            initial states, an unknown method.
    """
    if not isinstance(reference, Reference):
        raise TypeError(f"reference must be a Reference (see Reference.from_dataset), got {type(reference).__name__}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_number("max_speed", max_speed, low=0.0)
    S, T, n = reference.shape
    for what, obj in (("simulator", simulator), ("controller", controller)):
        dof = _model_dof(obj)
        if dof is not None and dof != n:
            raise ValueError(f"the {what} has {dof} DoF, the reference {n}")
    if not callable(controller):
        raise TypeError(f"controller must be callable (k, q, qd, reference) -> tau, got {type(controller).__name__}")
    q = np.full((S, T, n), np.nan)
    qd = np.full((S, T, n), np.nan)
    tau = np.full((S, T, n), np.nan)
    for name, x0, dst, default in (("q0", q0, q, reference.q[:, 0]), ("qd0", qd0, qd, reference.qd[:, 0])):
        x0 = default if x0 is None else np.broadcast_to(as_batch(name, x0, n)[0], (S, n))
        if x0.shape != (S, n):
            raise ValueError(f"{name} must have shape ({S}, {n}) or ({n},), got {np.shape(x0)}")
        dst[:, 0] = x0
    accel = batch_accel_fn(simulator)
    h = 1.0 / reference.rate
    diverged = np.full(S, -1)
    reason: list = [None] * S
    alive = np.ones(S, dtype=bool)
    ctrl_s = np.zeros(max(T - 1, 0))
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=T - 1, desc=f"closed loop on {type(simulator).__name__}", unit="step", leave=False)

    def stop(rows, k, why):
        for s in rows:
            diverged[s], reason[s], alive[s] = k, f"t = {k * h:.3f} s: {why}", False

    sub, sub_rows = reference, np.arange(S)
    try:
        for k in range(T - 1):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            x, v = q[idx, k], qd[idx, k]
            if not np.array_equal(idx, sub_rows):  # the controller sees the segments still running
                sub, sub_rows = Reference(reference.q[idx], reference.qd[idx], reference.qdd[idx], reference.rate,
                                          reference.start[idx]), idx
            t0 = time.perf_counter()
            u = np.asarray(controller(k, x, v, sub), dtype=np.float64).reshape(len(idx), n)
            ctrl_s[k] = time.perf_counter() - t0
            bad = ~np.all(np.isfinite(u), axis=1)
            if bad.any():
                stop(idx[bad], k, "the controller returned a non-finite torque")
            tau[idx[~bad], k] = u[~bad]
            idx, x, v, u = idx[~bad], x[~bad], v[~bad], u[~bad]
            if idx.size == 0:
                continue
            x1, v1 = batch_step(accel, method, x, v, u, u, u, h)  # the torque held over the step
            with np.errstate(invalid="ignore"):
                finite = np.all(np.isfinite(x1), axis=1) & np.all(np.isfinite(v1), axis=1)
                fast = finite & (np.max(np.abs(v1), axis=1) > max_speed)
            ok = finite & ~fast
            q[idx[ok], k + 1], qd[idx[ok], k + 1] = x1[ok], v1[ok]
            stop(idx[~finite], k + 1, "non-finite state (the simulator cannot evaluate it)")
            stop(idx[fast], k + 1, f"speed above max_speed = {max_speed:g} rad/s")
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return ClosedLoop(reference.t, q, qd, tau, reference, diverged, reason, ctrl_s)


@dataclass
class MPCStats:
    """Bookkeeping of an :class:`MPCTracker` since its last :meth:`~MPCTracker.reset`.

    Attributes:
        steps: control steps computed. queries: states the model evaluated.
        compute_s: wall time of each control step, s. model_s: of it, time in the model.
        fallbacks: ``(step, reason)`` of the steps whose optimization met non-finite
            predictions (the previous plan's torque was applied instead).
    """

    steps: int = 0
    queries: int = 0
    compute_s: list = field(default_factory=list)
    model_s: float = 0.0
    fallbacks: list = field(default_factory=list)

    @property
    def queries_per_s(self) -> float:
        """Model queries per second of model time."""
        return self.queries / self.model_s if self.model_s > 0 else float("nan")

    @property
    def median_step_s(self) -> float:
        """Median wall time of one control step, s."""
        return float(np.median(self.compute_s)) if self.compute_s else float("nan")


def _node_class():
    """The Crocoddyl action model of one horizon step (defined on first use: crocoddyl loads lazily)."""
    import crocoddyl

    class _TrackingNode(crocoddyl.ActionModelAbstract):
        """``x' = (q + h q̇', q̇')``, ``q̇' = q̇ + h f(q, q̇, u)`` (semi-implicit Euler on the model), cost
        ``w_q ‖q − q_ref‖² + w_qd ‖q̇ − q̇_ref‖² + w_u ‖u‖²``; the dynamics and their forward-difference
        derivatives come from :meth:`MPCTracker._linearize` (one model call for many nodes)."""

        def __init__(self, owner: "MPCTracker") -> None:
            n = owner.dof
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(2 * n), n, 0)
            self.owner = owner
            self.xref = np.zeros(2 * n)
            self.w = np.r_[np.full(n, owner.w_q), np.full(n, owner.w_qd)]

        def calc(self, data, x, u=None):
            x = np.asarray(x)
            e = x - self.xref
            data.cost = float(self.w @ (e * e))
            if u is None:  # the terminal node
                data.xnext[:] = x
                return
            u = np.asarray(u)
            data.cost += self.owner.w_u * float(u @ u)
            data.xnext[:] = self.owner._linearize(x, u)[0]

        def calcDiff(self, data, x, u=None):
            n = self.owner.dof
            x = np.asarray(x)
            data.Lx[:] = 2 * self.w * (x - self.xref)
            data.Lxx[:] = np.diag(2 * self.w)
            if u is None:
                return
            u = np.asarray(u)
            data.Lu[:] = 2 * self.owner.w_u * u
            data.Luu[:] = 2 * self.owner.w_u * np.eye(n)
            data.Lxu[:] = 0.0
            _, Fx, Fu = self.owner._linearize(x, u)
            data.Fx[:] = Fx
            data.Fu[:] = Fu

    return _TrackingNode


class MPCTracker:
    """Model-predictive tracking control with a (learned) forward-dynamics model, solved by DDP.

    At control step ``k`` the controller solves, from the measured state ``x_k = (q_k, q̇_k)``,

    ``min_u Σ_{j=0}^{H-1} [w_q ‖q_{k+j} − q_ref,k+j‖² + w_qd ‖q̇_{k+j} − q̇_ref,k+j‖² + w_u ‖u_j‖²] + (same at k+H)``

    subject to the model's dynamics ``q̇_{j+1} = q̇_j + h f(q_j, q̇_j, u_j)``, ``q_{j+1} = q_j + h q̇_{j+1}``
    (``f``: the forward model, ``h = 1 / rate``), with Crocoddyl's FDDP solver warm-started from
    the previous step's plan shifted by one step, and returns ``u_0``. The model is queried in
    batches: the derivatives of all horizon steps at the warm start in one call of
    ``H (3n + 1)`` states (forward differences), then each point the solver's line search tries
    in one call of ``3n + 1`` states. The same controller with the true robot as ``model`` is MPC
    with the exact model, the reference the learned ones are compared with.

    The first step starts from zero torques and runs ``warmup`` iterations (no model is asked
    for a gravity guess: SE_FD has none). A step at which any prediction of the model is not
    finite (it left its domain, e.g. a singular ``B̂`` in Inverse2Forward), or whose solution is
    not, applies the previous plan's torque for that instant instead; :attr:`stats` records it
    and a ``RuntimeWarning`` says so.

    Args:
        model: the controller's forward model (anything :func:`~i2f_tutorial.rollout.as_accel`
            accepts: a :class:`~i2f_tutorial.robots.Robot`, an I2F model, SE_FD).
        rate: control rate, Hz (that of the reference).
        horizon: prediction horizon H, control steps (>= 1).
        iterations: DDP iterations per control step (>= 1; warm-started, one is usually enough).
        warmup: DDP iterations at the first step.
        w_q, w_qd, w_u: cost weights (1/rad², s²/rad², 1/(N·m)²).
        fd_step: relative step of the finite differences.
        u_max: torque limits ``|u_i| <= u_max_i`` (N·m, a number or one per joint; e.g. the
            robot's ``model.effortLimit``), enforced by Crocoddyl's box-constrained FDDP; None:
            unbounded.
    Raises:
        ValueError: a model without a known DoF, non-positive horizon, iterations, weights or limits.
    """

    def __init__(self, model: Any, rate: float, *, horizon: int = 10, iterations: int = 1, warmup: int = 30,
                 w_q: float = 1e4, w_qd: float = 10.0, w_u: float = 1e-4, fd_step: float = 1e-6,
                 u_max: npt.ArrayLike | None = None) -> None:
        dof = _model_dof(model)
        if dof is None:
            raise ValueError("MPCTracker needs a model with a known DoF (a Robot or a learned model)")
        self.dof = dof
        self.model = model
        self.rate = check_number("rate", rate, low=0.0)
        self.horizon = check_number("horizon", horizon, low=0, integer=True)
        self.iterations = check_number("iterations", iterations, low=0, integer=True)
        self.warmup = check_number("warmup", warmup, low=0, integer=True)
        self.w_q = check_number("w_q", w_q, low=0.0)
        self.w_qd = check_number("w_qd", w_qd, low=0.0, strict=False)
        self.w_u = check_number("w_u", w_u, low=0.0)
        self.fd_step = check_number("fd_step", fd_step, low=0.0)
        self.u_max = None if u_max is None else _gains("u_max", u_max, dof)
        if self.u_max is not None and np.any(self.u_max <= 0):
            raise ValueError(f"u_max must be positive torque limits, got {u_max!r}")
        self._accel = batch_accel_fn(model)
        self.reset()

    def reset(self) -> None:
        """Forget the plan and the statistics (call before tracking a new reference)."""
        self._solver = None
        self._cache: dict = {}
        self._step_queries = self._step_nonfinite = 0
        self._ref: Reference | None = None
        self._k_last = -1
        self.stats = MPCStats()

    def _step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The model's discrete dynamics for a batch of states ``(B, 2n)`` and torques ``(B, n)``."""
        n = self.dof
        q, qd = X[:, :n], X[:, n:]
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            a = _batch_accel(self._accel, q, qd, U)
        self.stats.model_s += time.perf_counter() - t0
        self.stats.queries += len(X)
        self._step_queries += len(X)
        self._step_nonfinite += int(np.sum(~np.all(np.isfinite(a), axis=1)))
        qd1 = qd + a / self.rate
        return np.concatenate([q + qd1 / self.rate, qd1], axis=1)

    def _linearize(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x', ∂x'/∂x, ∂x'/∂u)`` at one node, from the cache :meth:`_prefill` filled or one model call."""
        key = (x.tobytes(), u.tobytes())
        hit = self._cache.get(key)
        if hit is None:
            self._prefill([x], [u])
            hit = self._cache[key]
        return hit

    def _prefill(self, xs: Sequence[np.ndarray], us: Sequence[np.ndarray]) -> None:
        """Dynamics and forward-difference derivatives at the nodes ``(xs[j], us[j])``: one model call of ``m (3n + 1)`` states."""
        n = self.dof
        xs = [np.asarray(x, dtype=np.float64) for x in xs]
        us = [np.asarray(u, dtype=np.float64) for u in us]
        m = len(xs)
        Xs, Us, steps = [], [], []
        for x, u in zip(xs, us):
            X = np.repeat(x[None], 1 + 3 * n, 0)
            U = np.repeat(u[None], 1 + 3 * n, 0)
            eps = self.fd_step * np.maximum(1.0, np.abs(np.r_[x, u]))
            X[1 + np.arange(2 * n), np.arange(2 * n)] += eps[:2 * n]
            U[1 + 2 * n + np.arange(n), np.arange(n)] += eps[2 * n:]
            Xs.append(X), Us.append(U), steps.append(eps)
        Y = self._step(np.concatenate(Xs), np.concatenate(Us)).reshape(m, 1 + 3 * n, 2 * n)
        for j in range(m):
            D = (Y[j, 1:] - Y[j, 0]) / steps[j][:, None]
            self._cache[(xs[j].tobytes(), us[j].tobytes())] = (Y[j, 0], D[:2 * n].T.copy(), D[2 * n:].T.copy())

    def _build(self, ref: Reference) -> None:
        import crocoddyl

        Node = _node_class()
        self._nodes = [Node(self) for _ in range(self.horizon + 1)]
        n = self.dof
        if self.u_max is not None:
            for node in self._nodes[:-1]:
                node.u_lb, node.u_ub = -self.u_max, self.u_max.copy()
        x0 = np.r_[ref.q[0, 0], ref.qd[0, 0]]
        self._problem = crocoddyl.ShootingProblem(x0, self._nodes[:-1], self._nodes[-1])
        self._solver = (crocoddyl.SolverFDDP if self.u_max is None else crocoddyl.SolverBoxFDDP)(self._problem)
        self._xs = [x0.copy() for _ in range(self.horizon + 1)]
        self._us = [np.zeros(n) for _ in range(self.horizon)]
        self._ref = ref

    def __call__(self, k: int, q: np.ndarray, qd: np.ndarray, ref: Reference) -> np.ndarray:
        """The torque ``(1, n)`` at step ``k`` of ``ref`` (one segment) for the state ``q, qd`` of shape ``(1, n)``.

        Raises:
            ValueError: a reference of several segments or another DoF, a non-finite state, or
                steps out of order (call :meth:`reset` to start again).
        """
        if not isinstance(ref, Reference) or ref.shape[0] != 1 or ref.dof != self.dof:
            raise ValueError(f"MPCTracker tracks one segment of a {self.dof}-DoF Reference; got "
                             f"{getattr(ref, 'shape', type(ref).__name__)}")
        q = np.asarray(q, dtype=np.float64).reshape(1, self.dof)
        qd = np.asarray(qd, dtype=np.float64).reshape(1, self.dof)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ValueError(f"the state at step {k} is not finite: q = {q[0]}, qd = {qd[0]}")
        if self._solver is None or (self._ref is not ref and not _same_ref(self._ref, ref)):
            if self._solver is not None and k != 0:
                raise ValueError("a new reference: call reset() and start at step 0")
            self.reset()
            self._build(ref)
        if k != self._k_last + 1:
            raise ValueError(f"steps must come in order: expected step {self._k_last + 1}, got {k} (reset() to restart)")
        self._k_last = k
        t0 = time.perf_counter()
        T = ref.q.shape[1]
        for j, node in enumerate(self._nodes):
            kk = min(k + j, T - 1)  # past the end of the reference: hold its last sample
            node.xref = np.r_[ref.q[0, kk], ref.qd[0, kk]]
        x = np.r_[q[0], qd[0]]
        self._problem.x0 = x
        self._xs[0] = x
        self._cache = {}
        self._step_queries = self._step_nonfinite = 0
        self._prefill(self._xs[:-1], self._us)  # the solver's first linearization, all nodes in one call
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                self._solver.solve(self._xs, self._us, self.warmup if k == 0 else self.iterations, False)
                us = [np.array(u) for u in self._solver.us]
                xs = [np.array(v) for v in self._solver.xs]
                ok = all(np.all(np.isfinite(u)) for u in us) and all(np.all(np.isfinite(v)) for v in xs)
            except (RuntimeError, ValueError, ArithmeticError) as err:  # the solver gave up on non-finite values
                ok, why = False, str(err)
            else:
                why = "non-finite plan"
        bad = self._step_nonfinite
        if ok and not bad:
            u = us[0]
            self._us = us[1:] + [us[-1]]  # warm start of the next step: the plan shifted by one
            self._xs = xs[1:] + [xs[-1]]
        else:
            # the model left its domain during this step: apply the previous plan's torque, never a
            # plan computed from non-finite predictions (Crocoddyl rejects such candidates, but a
            # linearization with NaN derivatives leaves nothing it could improve on)
            u = self._us[0] if np.all(np.isfinite(self._us[0])) else np.zeros(self.dof)
            if self.u_max is not None:
                u = np.clip(u, -self.u_max, self.u_max)
            self._us = self._us[1:] + [self._us[-1]]
            self._xs = [x.copy() for _ in range(self.horizon + 1)]
            what = f"{bad} of {self._step_queries} predictions" if bad else why
            msg = f"the model's predictions were not finite ({what}): the previous plan's torque is applied"
            self.stats.fallbacks.append((k, msg))
            warnings.warn(f"MPCTracker step {k}: {msg}", RuntimeWarning, stacklevel=2)
        self.stats.steps += 1
        self.stats.compute_s.append(time.perf_counter() - t0)
        return u[None]


def _same_ref(a: Reference | None, b: Reference) -> bool:
    return a is not None and a.q.shape == b.q.shape and np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd)
