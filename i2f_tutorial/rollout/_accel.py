"""Accelerations ``(q, q̇, τ) -> q̈`` from robots and learned models, one row or a batch (private; see rollout)."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..inverse2forward import check_repair
from .._checks import NonFiniteOutput
from ..protocols import AccelerationFn, DynamicsModel, StructuredInverseModel, is_inverse, model_dof, model_kind
from ..protocols import ForwardDynamicsModel

__all__ = ["as_accel", "batch_accel_fn", "accel_batch", "rows_or_nan"]


def as_accel(model: DynamicsModel, *, singular: str = "raise", **i2f_kwargs: Any) -> AccelerationFn:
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

            What a model is comes from :func:`~i2f_tutorial.protocols.model_kind`.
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
    from ..inverse2forward import ForwardModel, forward_model
    from ..robots import Robot

    kind = i2f_kwargs.pop("kind", None)
    if "repair" in i2f_kwargs:
        check_repair(i2f_kwargs["repair"], "forward_dynamics (given to as_accel)")
    if singular not in ("raise", "nan"):
        raise ValueError(f"singular must be 'raise' or 'nan', got {singular!r}")
    if kind not in (None, "inverse", "forward"):
        raise ValueError(f"kind must be None, 'inverse' or 'forward', got {kind!r}")
    if isinstance(model, Robot):
        if i2f_kwargs:
            raise ValueError(f"keyword arguments {sorted(i2f_kwargs)} apply to inverse-dynamics models only")
        return model.forward_dynamics
    if isinstance(model, ForwardModel):
        if i2f_kwargs:
            raise ValueError(f"keyword arguments {sorted(i2f_kwargs)} go to the forward_model call that composed "
                             "this ForwardModel")
        return _composed(model, singular)
    if kind is None:
        kind = model_kind(model)
    cls = type(model).__name__
    if kind == "inverse":
        if not callable(model) and not isinstance(model, StructuredInverseModel):
            raise TypeError(f"inverse-dynamics model {cls} must be callable f(q, qd, qdd) or have components(q, qd)")
        dof = model_dof(model)
        if dof is not None:
            return _composed(forward_model(model, **i2f_kwargs), singular)  # composed once: checked once
        composed: dict[int, Callable] = {}  # a plain callable: composed once per width it is called with

        def inverse(q, qd, tau):
            n = np.shape(q)[-1]
            if n not in composed:
                composed[n] = _composed(forward_model(model, dof=n, **i2f_kwargs), singular)
            return composed[n](q, qd, tau)

        return inverse
    if i2f_kwargs:
        raise ValueError(f"keyword arguments {sorted(i2f_kwargs)} apply to inverse-dynamics models only")
    fn = model.predict if kind == "forward" and isinstance(model, ForwardDynamicsModel) and callable(model.predict) else model
    if not callable(fn):
        raise TypeError(f"model must be a Robot, a forward/inverse-dynamics model or a callable, got {cls}")
    return lambda q, qd, tau: np.asarray(fn(q, qd, tau), dtype=np.float64)


def _composed(fm: Any, singular: str) -> AccelerationFn:
    """The acceleration function of a composed :class:`~i2f_tutorial.inverse2forward.ForwardModel`: NaN rows at
    its singular states (``"nan"``), or a :class:`NonFiniteOutput` for the batch (``"raise"``)."""
    if singular == "nan":
        return lambda q, qd, tau: fm.predict_rows(*(np.asarray(a, dtype=np.float64) for a in (q, qd, tau)))

    def strict(q, qd, tau):
        res = fm.accel(q, qd, tau)
        if res.singular.any():
            raise NonFiniteOutput(f"the learned B̂ is singular at {int(res.singular.sum())} of {len(res.singular)} "
                                  "states (a degenerate model: Inverse2Forward has no unique q̈)")
        return res.qdd

    return strict


def batch_accel_fn(model: DynamicsModel, *, compiled: bool | str = "auto", trust: str = "auto") -> AccelerationFn:
    """:func:`as_accel` for batches: inverse models with ``singular="nan"``, so a singular ``B̂``
    costs only the rows that meet it (what :func:`integrate_batch` and :mod:`i2f_tutorial.control` use).

    Args:
        model: as :func:`as_accel`. compiled: for an inverse model, :func:`~i2f_tutorial.inverse2forward.forward_model`'s
            choice of the compiled mean (``"auto"``: where exact). Finite differences of the model (the MPC's
            ``derivatives="fd"``, the uncertainty bands) pass False: a difference quotient amplifies round-off by
            ``1 / step``, so they keep the model's own path to the last bit. trust: ``forward_model``'s (``"auto"``:
            the default call; the uncertainty bands pass ``"all"``: their covariance is that of the plain solve).
    """
    from ..inverse2forward import ForwardModel

    if is_inverse(model) and not isinstance(model, ForwardModel):
        return as_accel(model, singular="nan", **({} if compiled == "auto" else {"compiled": compiled}),
                        **({} if trust == "auto" else {"trust": trust}))
    return as_accel(model, singular="nan") if isinstance(model, ForwardModel) else as_accel(model)


def rows_or_nan(fn: Callable[[Any], np.ndarray], T: int, n: int) -> np.ndarray:
    """``fn(slice(None))`` of shape ``(T, n)``; if it raises ``NonFiniteOutput``, row by row with NaN for the rows that raise.

    Args:
        fn: evaluates the rows it is given (a slice) and returns their ``(rows, n)`` values.
        T, n: the shape of the full result.
    Returns:
        a ``(T, n)`` float64 array.
    """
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


def accel_batch(accel: AccelerationFn, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, *,
                strict: bool = False) -> np.ndarray:
    """Accelerations of a batch of states, NaN for the rows with non-finite inputs (never passed to ``accel``).

    Args:
        accel: a batched acceleration function (:func:`batch_accel_fn`, :func:`as_accel`).
        q, qd, tau: shape ``(S, n)``.
        strict: False (batches): the rows ``accel`` cannot evaluate (it raises ``NonFiniteOutput``)
            are NaN, so one bad trajectory never stops the others. True (one trajectory,
            :func:`~i2f_tutorial.rollout.integrate`): that error reaches the caller, and an ``(n,)``
            result of one row is accepted.
    Returns:
        ``(S, n)`` accelerations.
    Raises:
        ValueError: ``accel`` returned another shape.
    """
    S, n = q.shape
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1) & np.all(np.isfinite(tau), axis=1)
    if not ok.all():
        out = np.full((S, n), np.nan)
        if ok.any():
            out[ok] = accel_batch(accel, q[ok], qd[ok], tau[ok], strict=strict)
        return out
    if strict:
        out = np.asarray(accel(q, qd, tau), dtype=np.float64)
        if out.shape != (S, n):
            if out.reshape(-1).shape != (S * n,) or S != 1:
                raise ValueError(f"the acceleration function must return shape (T, n) = ({S}, {n}); got {np.shape(out)}")
            out = out.reshape(S, n)
        return out
    out = rows_or_nan(lambda rows: accel(q[rows], qd[rows], tau[rows]), S, n)
    if out.shape != (S, n):
        raise ValueError(f"the acceleration function must return shape (S, n) = ({S}, {n}); got {out.shape}")
    return out
