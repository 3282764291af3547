"""The forward-model object: a model composed once into ``q̈ = f(q, q̇, τ)``, then called (private).

Public through :mod:`i2f_tutorial.inverse2forward` (:func:`forward_model`, :class:`ForwardModel`). Crocoddyl's
shape: compose once (``fm = forward_model(model, repair=..., rcond=...)``: the model is checked and, where a
kernel offers an exact compiled mean, compiled, once), then call ``fm.accel(q, qd, tau)`` (a typed
:class:`~i2f_tutorial.inverse2forward.ForwardResult`), ``fm.jacobian(...)`` (analytic where the model has
derivatives, forward differences otherwise, as crocoddyl's ``DifferentialActionModelNumDiff`` wraps a model) and
``fm.covariance(...)``. The rollouts, the closed loops and the MPC convert their model once at their entry and
then ask only a :class:`ForwardModel`, so they share one model check and one singular rule
(:func:`~i2f_tutorial.inverse2forward.singular_rows`).

Implementations: :class:`GenericForward` (Algorithm 1 on any inverse model: eqs. 7-9 by ``n + 2`` query sets or the
model's own ``components``, or a compiled mean), :class:`~i2f_tutorial.inverse2forward.CompiledForward` (a fitted GIP
or SE model as matrix products, analytic Jacobians), :class:`~i2f_tutorial.inverse2forward.RobotForward`
(Pinocchio's ABA and its derivatives) and :class:`LearnedForward` (a model of ``q̈`` itself, such as SE_FD, or a
plain acceleration function).
"""
from __future__ import annotations

import weakref
from typing import Any, Callable, ClassVar

import numpy as np
import numpy.typing as npt

from .._checks import as_batch, as_batches, check_number
from ..protocols import check_posterior
from ._covariance import acceleration_covariance
from ._queries import components
from ._repair import SolveReport
from ._solve import DEFAULT_RCOND, ForwardResult, solve_components

__all__ = ["ForwardModel", "GenericForward", "PartialForward", "LearnedForward", "FD_STEP"]

#: Relative step of :meth:`ForwardModel.jacobian`'s forward differences (as :class:`~i2f_tutorial.control.MPCTracker`'s).
FD_STEP = 1e-6


class ForwardModel:
    """A forward-dynamics model ``q̈ = f(q, q̇, τ)`` (eq. 3), composed once by
    :func:`~i2f_tutorial.inverse2forward.forward_model`.

    It is also a :class:`~i2f_tutorial.protocols.ForwardDynamicsModel` (``dynamics = "forward"``, :meth:`predict`), so
    everything that takes a forward model takes it.

    Attributes:
        dof: the number of joints. robot: the robot it models (None for a plain function).
        analytic: whether :meth:`jacobian` is analytic (False: forward differences of :meth:`accel`).
        path: what computes it, for reports: ``"generic"``, ``"compiled"``, ``"robot"``, ``"learned"`` or
            ``"partial"`` (:class:`PartialForward`).
        identifiability: how well the data determine ``B̂`` per joint
            (:class:`~i2f_tutorial.inverse2forward.Identifiability`), where ``forward_model`` measured it; else None.
    """

    dynamics: ClassVar[str] = "forward"
    analytic: ClassVar[bool] = False
    path: ClassVar[str] = ""
    dof: int
    robot: Any = None
    identifiability: Any = None

    # -- what an implementation provides ------------------------------------------------------------------------
    def _accel(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> ForwardResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def _jac(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._fd_jacobian(q, qd, tau, FD_STEP)

    # -- the interface ------------------------------------------------------------------------------------------
    def _rows(self, *arrays: npt.ArrayLike) -> tuple[list[np.ndarray], bool]:
        one = np.ndim(arrays[0]) == 1
        q, _ = as_batch("q", arrays[0])
        if q.shape[1] != self.dof:
            raise ValueError(f"q must have {self.dof} columns (this model's DoF), got shape {np.shape(arrays[0])}")
        names = ("q", "qd", "tau")[: len(arrays)]
        rows, _ = as_batches(self.dof, **dict(zip(names, [q, *arrays[1:]])))
        return list(rows), one

    def accel(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> ForwardResult:
        """``q̈`` of a batch and what the solve met there (:class:`~i2f_tutorial.inverse2forward.ForwardResult`).

        Args:
            q, qd, tau: ``(T, n)`` (or ``(n,)`` for one state): rad, rad/s, N·m.
        Raises:
            ValueError: shapes other than ``(T, n)`` with one T and this model's n, NaN or inf in the inputs.
        """
        (q, qd, tau), _ = self._rows(q, qd, tau)
        return self._accel(q, qd, tau)

    def predict(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, return_var: bool = False) -> np.ndarray:
        """Accelerations ``(T, n)`` (``(n,)`` for one state), NaN at the states where eq. 3 has no unique solution.

        Raises:
            ValueError: bad shapes or values (as :meth:`accel`), or ``return_var`` (use :meth:`covariance`).
        """
        if return_var:
            raise ValueError(f"{type(self).__name__}.predict gives the mean; use covariance(q, qd, tau) for its spread")
        (q, qd, tau), one = self._rows(q, qd, tau)
        a = self._accel(q, qd, tau).masked()
        return a[0] if one else a

    def __call__(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """``predict(q, qd, tau)``."""
        return self.predict(q, qd, tau)

    def predict_rows(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """:meth:`predict` without the input checks, for callers that checked once (the integrators, the MPC):
        ``(S, n)`` float64 rows in, ``(S, n)`` out, NaN for non-finite inputs or singular states."""
        ok = np.isfinite(q).all(axis=1) & np.isfinite(qd).all(axis=1) & np.isfinite(tau).all(axis=1)
        if ok.all():
            return self._accel(q, qd, tau).masked()
        out = np.full(q.shape, np.nan)
        if ok.any():
            out[ok] = self._accel(q[ok], qd[ok], tau[ok]).masked()
        return out

    def jacobian(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(q̈ (T, n), J (T, n, 3n))`` with ``J = [∂q̈/∂q, ∂q̈/∂q̇, ∂q̈/∂τ]``: analytic where :attr:`analytic`,
        else forward differences of :meth:`accel` (relative step :data:`FD_STEP`); NaN rows where eq. 3 has no solution.

        Raises:
            ValueError: bad shapes or values (as :meth:`accel`).
        """
        (q, qd, tau), _ = self._rows(q, qd, tau)
        return self._jac(q, qd, tau)

    def covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, **options: Any
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``(q̈ (T, n), cov (T, n, n))``: the accelerations and their covariance from the model's posterior.

        Raises:
            TypeError: a model without a posterior (a robot, a compiled or plain model).
        """
        raise TypeError(f"{type(self).__name__} ({self.path} path) has no posterior: covariance needs a GP model "
                        "(forward_model of an InverseDynamicsGP or a ForwardDynamicsGP)")

    def _fd_jacobian(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, step: float
                     ) -> tuple[np.ndarray, np.ndarray]:
        T, n = q.shape
        z = np.concatenate([q, qd, tau], axis=1)  # (T, 3n)
        h = step * np.maximum(1.0, np.abs(z))  # (T, 3n)
        Z = np.repeat(z[:, None, :], 3 * n + 1, axis=1)  # (T, 3n + 1, 3n)
        idx = np.arange(3 * n)
        Z[:, 1 + idx, idx] += h
        flat = Z.reshape(-1, 3 * n)
        A = self.predict_rows(flat[:, :n], flat[:, n:2 * n], flat[:, 2 * n:]).reshape(T, 3 * n + 1, n)
        a0 = A[:, 0]
        J = np.swapaxes((A[:, 1:] - a0[:, None, :]) / h[:, :, None], 1, 2)  # (T, n, 3n)
        return a0, J

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dof={self.dof}, path={self.path!r})"


class GenericForward(ForwardModel):
    """Inverse2Forward on any inverse model (Algorithm 1): the components of eqs. 7-9, then eq. 3.

    The components come from the model's own ``components(q, qd)`` where it has them, else from one call of
    the ``n + 2`` query sets (:func:`~i2f_tutorial.inverse2forward.components`), or from ``mean``, a compiled
    mean that agrees with them (``forward_model`` checks it). The solve is
    :func:`~i2f_tutorial.inverse2forward.solve_components`: the repair, ``rcond`` and the singular rule of
    :func:`~i2f_tutorial.inverse2forward.forward_dynamics`.

    Args:
        model: the inverse model (checked by the caller). dof: its DoF. repair, rcond, nominal, B_prior: as in
            :func:`~i2f_tutorial.inverse2forward.forward_dynamics` (checked by the caller).
        mean: a compiled mean with ``components(q, qd)`` (None: the model's own path).
    """

    path = "generic"

    def __init__(self, model: Any, dof: int, *, repair: bool | str = False, rcond: float = DEFAULT_RCOND,
                 nominal: Any = None, B_prior: npt.ArrayLike | None = None, mean: Any = None) -> None:
        self.model, self.dof = model, int(dof)
        self.robot = getattr(model, "robot", None)
        self.repair, self.rcond, self.nominal = repair, float(rcond), nominal
        self.B_prior = B_prior  # checked where it is used (repair_inertia: a TypeError or ValueError naming it)
        self._mean = mean
        if mean is not None:
            self.path = "compiled"

    def components(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ĝ (T, n), B̂ (T, n, n), n̂ (T, n))`` of eqs. 7-9."""
        (q, qd), _ = self._rows(q, qd)
        return self._components(q, qd)

    def _components(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._mean is not None:
            return self._mean.components(q, qd)
        return components(self.model, q, qd)

    def _accel(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> ForwardResult:
        return self.solve(q, self._components(q, qd), tau)

    def solve(self, q: np.ndarray, comps: tuple[np.ndarray, np.ndarray, np.ndarray], tau: np.ndarray) -> ForwardResult:
        """Eq. 3 with components already extracted at ``q`` (e.g. to solve for several torque sequences)."""
        _, B, nh = (np.asarray(c, dtype=np.float64) for c in comps)
        return solve_components(q, B, nh, tau, repair=self.repair, rcond=self.rcond, nominal=self.nominal,
                                B_prior=self.B_prior)

    def covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, **options: Any
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``(q̈, cov)``: the accelerations and their first-order (delta-method) covariance from the model's
        posterior (:func:`~i2f_tutorial.inverse2forward.acceleration_covariance`; NaN at singular states).

        Args:
            q, qd, tau: ``(T, n)``. options: ``include_noise`` (default True), ``cov_method`` (``"auto"``),
                ``cov_rank``, ``cov_tol``, as in :func:`~i2f_tutorial.inverse2forward.forward_dynamics`.
        Raises:
            TypeError: a model without a posterior. ValueError: unknown options (and what the covariance refuses).
        """
        check_posterior(self.model)
        unknown = set(options) - {"include_noise", "cov_method", "cov_rank", "cov_tol"}
        if unknown:
            raise ValueError(f"unknown covariance options {sorted(unknown)}; known: include_noise, cov_method, "
                             "cov_rank, cov_tol")
        (q, qd, tau), _ = self._rows(q, qd, tau)
        # the model's own components: the covariance is the model's, and so is the q̈ it is linearized at
        result = self.solve(q, components(self.model, q, qd), tau)
        cov = acceleration_covariance(self.model, q, qd, result.qdd, result.B,
                                      include_noise=options.get("include_noise", True),
                                      method=options.get("cov_method", "auto"), singular=result.singular,
                                      rank=options.get("cov_rank"), tol=options.get("cov_tol"))
        return result.qdd, cov


class PartialForward(GenericForward):
    """Inverse2Forward where the data determine ``B̂`` only on some joints: eq. 3 on those, a fallback on the rest.

    With ``D`` the trusted (determined) joints and ``U`` the others, ``q̈_U`` is the fallback's (0, or a nominal
    robot's ABA, or a forward model's prediction) and ``q̈_D`` solves the rows ``D`` of eq. 3 given it,

        ``B̂_DD q̈_D = (τ − n̂)_D − B̂_DU q̈_U``,

    through the same repaired, singular-aware solve as every other path
    (:func:`~i2f_tutorial.inverse2forward.solve_components`; ``B̂_DD`` is a principal block, PD where ``B̂`` is).
    :func:`~i2f_tutorial.inverse2forward.forward_model` builds it when its measure
    (:func:`~i2f_tutorial.inverse2forward.identifiability`) finds undetermined joints. Each
    :class:`~i2f_tutorial.inverse2forward.ForwardResult` says which joints fell back (``fallback``); its
    ``condition`` and ``B`` are those of the block solved (``B`` full-size, the block as solved with). The
    covariance of this mode is not implemented (a TypeError).

    Args:
        model, dof, repair, rcond, nominal, B_prior, mean: as :class:`GenericForward` (``nominal``/``B_prior``
            enter the solve by their ``DD`` block). trusted: ``(n,)`` bool, the joints solved by eq. 3.
        fallback: None (``q̈_U = 0``) or a :class:`ForwardModel` whose ``q̈_U`` is used.
        identifiability: the measure that chose ``trusted`` (or None where the caller chose).
    """

    path = "partial"

    def __init__(self, model: Any, dof: int, trusted: np.ndarray, *, fallback: "ForwardModel | None" = None,
                 repair: bool | str = False, rcond: float = DEFAULT_RCOND, nominal: Any = None,
                 B_prior: npt.ArrayLike | None = None, mean: Any = None, identifiability: Any = None) -> None:
        super().__init__(model, dof, repair=repair, rcond=rcond, nominal=nominal, B_prior=B_prior, mean=mean)
        self.path = "partial"
        self.trusted = np.asarray(trusted, dtype=bool).copy()
        self.trusted.setflags(write=False)
        self.fallback, self.identifiability = fallback, identifiability

    def _accel(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> ForwardResult:
        return self.solve(q, self._components(q, qd), tau, qd=qd)

    def fallback_accel(self, q: np.ndarray, qd: np.ndarray | None, tau: np.ndarray) -> np.ndarray:
        """``(T, n)`` the fallback's accelerations (zeros without a fallback model)."""
        if self.fallback is None:
            return np.zeros_like(tau)
        if qd is None:
            raise ValueError("PartialForward.solve needs qd= for its fallback model")
        return np.asarray(self.fallback.predict_rows(q, qd, tau), dtype=np.float64)

    def solve(self, q: np.ndarray, comps: tuple[np.ndarray, np.ndarray, np.ndarray], tau: np.ndarray,
              qd: np.ndarray | None = None, fallback_qdd: np.ndarray | None = None) -> ForwardResult:
        """``B̂_DD q̈_D = (τ − n̂)_D − B̂_DU q̈_U`` with components already extracted at ``q`` (``qd``: for a
        fallback model; ``fallback_qdd``: the fallback's ``(T, n)`` q̈ given instead, as the held-out check has it)."""
        _, B, nh = (np.asarray(c, dtype=np.float64) for c in comps)
        T, n = nh.shape
        D, U = np.flatnonzero(self.trusted), np.flatnonzero(~self.trusted)
        qdd = np.empty((T, n))
        qdd[:, U] = (self.fallback_accel(q, qd, tau) if fallback_qdd is None else fallback_qdd)[:, U]
        bad_u = ~np.isfinite(qdd[:, U]).all(axis=1)
        B_out = B.copy()
        if len(D) == 0:
            singular = bad_u
            return ForwardResult(qdd, singular, np.zeros(T, dtype=bool), np.ones(T),
                                 SolveReport(T, 0, 0, 0.0, bool(self.repair), "none"), B_out, ~self.trusted.copy())
        B_dd = B[:, D][:, :, D]
        with np.errstate(invalid="ignore", over="ignore"):
            coupling = np.einsum("tij,tj->ti", B[:, D][:, :, U], np.where(np.isfinite(qdd[:, U]), qdd[:, U], 0.0))
        prior = None
        if self.nominal is not None:
            prior = np.asarray(self.nominal.inertia(q), dtype=np.float64)
        elif self.B_prior is not None:
            prior = np.asarray(self.B_prior, dtype=np.float64)
        if prior is not None:
            if prior.shape != (T, n, n):
                raise ValueError(f"B_prior must have shape (T, n, n) = {(T, n, n)}, got {prior.shape}")
            prior = prior[:, D][:, :, D]
        sub = solve_components(q, B_dd, nh[:, D] + coupling, tau[:, D], repair=self.repair, rcond=self.rcond,
                               B_prior=prior)
        qdd[:, D] = sub.qdd
        B_out[np.ix_(np.arange(T), D, D)] = sub.B
        singular = sub.singular | bad_u
        return ForwardResult(qdd, singular, sub.repaired, sub.condition, sub.report, B_out, ~self.trusted.copy())

    def covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, **options: Any
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Not implemented for the per-joint fallback mode: a TypeError (``forward_model(..., trust="all")`` has it)."""
        raise TypeError("PartialForward (the per-joint fallback of forward_model) has no covariance; compose with "
                        "trust='all' for the posterior covariance of the plain solve of eq. 3")

    def __repr__(self) -> str:
        fb = [int(j) + 1 for j in np.flatnonzero(~self.trusted)]
        return f"PartialForward(dof={self.dof}, fallback joints={fb}, fallback={type(self.fallback).__name__})"


class LearnedForward(ForwardModel):
    """A model of ``q̈`` itself (a forward-dynamics GP such as SE_FD, or any acceleration function
    ``(q, q̇, τ) -> q̈``) in the :class:`ForwardModel` interface: no ``B̂`` is solved, so a state is singular
    only where the model's prediction is not finite.

    Args:
        fn: the model's ``predict`` or the function. dof: its DoF. model: the model (for :meth:`covariance`).
    """

    path = "learned"

    def __init__(self, fn: Callable[..., Any], dof: int, model: Any = None) -> None:
        self._fn, self.dof, self.model = fn, int(dof), model
        self.robot = getattr(model, "robot", None)

    def _accel(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> ForwardResult:
        a = np.asarray(self._fn(q, qd, tau), dtype=np.float64)
        if a.shape != q.shape:
            if a.size != q.size:
                raise ValueError(f"the forward model must return shape (T, n) = {q.shape}; got {a.shape}")
            a = a.reshape(q.shape)
        bad = ~np.isfinite(a).all(axis=1)
        return ForwardResult(a, bad, np.zeros(len(a), dtype=bool), np.ones(len(a)), None)

    def covariance(self, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, **options: Any
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``(q̈, cov)`` from the model's predictive variance (``predict(..., return_var=True)``; diagonal:
        one GP per joint), plus its learned noise unless ``include_noise=False``.

        Raises:
            TypeError: a model without a predictive variance.
        """
        if self.model is None or not hasattr(self.model, "noise_std_"):
            raise TypeError(f"this forward model ({type(self.model).__name__}) has no posterior variance")
        include_noise = bool(options.pop("include_noise", True))
        if options:
            raise ValueError(f"unknown options {sorted(options)} (a forward GP takes include_noise only)")
        mean, var = self.model.predict(q, qd, tau, return_var=True)
        var = np.asarray(var, dtype=np.float64)
        if include_noise:
            var = var + np.asarray(self.model.noise_std_, dtype=np.float64) ** 2
        cov = np.zeros(var.shape + (var.shape[-1],))
        idx = np.arange(var.shape[-1])
        cov[..., idx, idx] = var
        return np.asarray(mean, dtype=np.float64), cov


class CompileCache:
    """One compiled mean per fitted model, found again while the model's posteriors are the same objects
    (a refit makes new ones, and so a new compilation)."""

    def __init__(self) -> None:
        self._store: "weakref.WeakKeyDictionary[Any, tuple[tuple, Any]]" = weakref.WeakKeyDictionary()

    def get(self, model: Any, build: Callable[[], Any]) -> Any:
        """The cached value for ``model``, or ``build()`` stored under it."""
        token = tuple(id(getattr(gp, "posterior", None)) for gp in getattr(model, "gps_", None) or ())
        try:
            hit = self._store.get(model)
        except TypeError:  # not weak-referenceable: no cache
            return build()
        if hit is not None and hit[0] == token:
            return hit[1]
        value = build()
        try:
            self._store[model] = (token, value)
        except TypeError:
            pass
        return value


def check_rcond(rcond: float) -> float:
    """``rcond`` as a float in (0, 1), else a ValueError."""
    check_number("rcond", rcond, low=0.0)
    if rcond >= 1.0:
        raise ValueError(f"rcond must be in (0, 1): a relative singular-value threshold, got {rcond!r}")
    return float(rcond)
