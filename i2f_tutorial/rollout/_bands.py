"""First-order uncertainty bands of open-loop rollouts (private; see :mod:`i2f_tutorial.rollout`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ._accel import accel_batch, batch_accel_fn
from .._checks import as_batch
from ._integrator import StopBook, batch_step, check_scheme, fd_jacobian, fd_points, finite_rows
from ..protocols import ForwardPosteriorModel, PosteriorModel, check_posterior, is_inverse

__all__ = ["UncertainRollout", "propagate_uncertainty", "accel_and_covariance"]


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


def accel_and_covariance(model: PosteriorModel | ForwardPosteriorModel, q: np.ndarray, qd: np.ndarray,
                         tau: np.ndarray, *, cov_method: str = "auto", cov_rank: int | None = None,
                         cov_tol: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean acceleration and its two covariances at S states, as :func:`propagate_uncertainty` uses them.

    For an inverse model, Inverse2Forward's q̈ (Algorithm 1), the model part of its covariance
    (:func:`~i2f_tutorial.inverse2forward.acceleration_covariance` without noise) and the torque-noise
    part ``B̂⁻¹ diag(σ²) B̂⁻ᵀ``; for a forward model, its predictive mean, variance and noise.

    Args:
        model: a posterior inverse model or a forward model with a variance. q, qd, tau: ``(S, n)``.
        cov_method, cov_rank, cov_tol: the inverse model's covariance, as in
            :func:`~i2f_tutorial.inverse2forward.acceleration_covariance`; ``"root"`` and ``"nystrom"`` also serve a
            forward GP (its variances through the approximate root, :func:`~i2f_tutorial.gp.variance_roots.root_variances`).
    Returns:
        ``(q̈, C_model, C_noise)`` of shapes ``(S, n)``, ``(S, n, n)``, ``(S, n, n)``; both covariances NaN
        at a state whose B̂ is singular (the test of forward_dynamics).
    """
    from .. import inverse2forward as i2f

    if is_inverse(model):
        g, B, nh = i2f.components(model, q, qd)
        a = i2f.forward_dynamics(None, q, qd, tau, precomputed=(g, B, nh), warn=False)
        sv = np.linalg.svd(B, compute_uv=False)
        singular = sv[:, -1] <= 1e-12 * sv[:, 0]
        cm = i2f.acceleration_covariance(model, q, qd, a, B, include_noise=False, singular=singular, method=cov_method,
                                         rank=cov_rank, tol=cov_tol)
        cn = np.full_like(cm, np.nan)
        ok = ~singular
        if ok.any():
            Binv = np.linalg.inv(B[ok])
            cn[ok] = (Binv * (np.asarray(model.noise_std_) ** 2)[None, None, :]) @ np.swapaxes(Binv, 1, 2)
        return a, cm, cn
    if cov_method in ("root", "nystrom"):
        from ..gp.variance_roots import root_variances

        with root_variances(model, rank=cov_rank, tol=cov_tol, method=cov_method):
            a, var = model.predict(q, qd, tau, return_var=True)
    elif cov_method != "auto" or cov_rank is not None or cov_tol is not None:
        raise ValueError(f"a forward model's variance takes cov_method 'auto', 'root' or 'nystrom' (cov_rank / cov_tol "
                         f"with those only), got cov_method={cov_method!r}, cov_rank={cov_rank!r}, cov_tol={cov_tol!r}")
    else:
        a, var = model.predict(q, qd, tau, return_var=True)
    S, n = q.shape
    return np.asarray(a), np.asarray(var)[:, :, None] * np.eye(n), np.broadcast_to(np.diag(np.asarray(model.noise_std_) ** 2), (S, n, n))


def _check_cov(model: PosteriorModel | ForwardPosteriorModel, method: str, rank: int | None, tol: float | None) -> None:
    """Raise ``ValueError`` for a covariance method, rank or tolerance :func:`accel_and_covariance` refuses."""
    from .. import inverse2forward as i2f
    from ..gp.variance_roots import ROOT_METHODS, root_variances

    allowed = i2f.COV_METHODS if is_inverse(model) else ("auto", *ROOT_METHODS)
    if method not in allowed:
        raise ValueError(f"cov_method must be one of {allowed}, got {method!r}")
    if method in ROOT_METHODS:
        with root_variances(model, rank=rank, tol=tol, method=method):  # checks the posteriors and the range (N)
            pass
    elif rank is not None or tol is not None:
        raise ValueError(f"cov_rank / cov_tol apply to cov_method='root' or 'nystrom' only, got cov_method={method!r}")


def _accel_cov_rows(model: PosteriorModel | ForwardPosteriorModel, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                    **cov: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`accel_and_covariance` of a batch; where the model raises (a non-finite output), row by row, NaN for the rows that do."""
    try:
        return accel_and_covariance(model, q, qd, tau, **cov)
    except ValueError:  # non-finite model output (LinAlgError is a ValueError): find the rows, stop only them
        S, n = q.shape
        a, cm, cn = np.full((S, n), np.nan), np.full((S, n, n), np.nan), np.full((S, n, n), np.nan)
        for s in range(S):
            try:
                a[s], cm[s], cn[s] = (np.asarray(x)[0] for x in accel_and_covariance(model, q[s:s + 1], qd[s:s + 1],
                                                                                     tau[s:s + 1], **cov))
            except ValueError:
                pass
        return a, cm, cn


def propagate_uncertainty(model: PosteriorModel | ForwardPosteriorModel, q0: npt.ArrayLike, qd0: npt.ArrayLike, tau: npt.ArrayLike, rate: float, *,
                          hold: str = "linear", include_noise: bool = True, eps: float = 1e-6, cov_method: str = "auto",
                          cov_rank: int | None = None, cov_tol: float | None = None) -> UncertainRollout:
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
        cov_method, cov_rank, cov_tol: how ``C_k`` is computed (:func:`accel_and_covariance`): ``"root"`` builds each
            joint's rank-k root once (on the first step) and every step's variances cost O(N k) instead of O(N²);
            ``"nystrom"`` its DTC root on m pivoted rows, O(m²) per step and state.
    Returns:
        an :class:`UncertainRollout` of T samples (its arrays with a leading axis S for several starts);
        a start whose rollout or band becomes non-finite (a singular B̂, a diverging model) is NaN from there;
        the other starts go on (each start stops on its own).
    Raises:
        TypeError: a model without a posterior. ValueError: bad shapes or non-finite inputs.
    """
    if is_inverse(model):
        check_posterior(model)
    elif not isinstance(model, ForwardPosteriorModel):
        raise TypeError(f"propagate_uncertainty needs a model with a posterior (an InverseDynamicsGP or a "
                        f"ForwardDynamicsGP), got {type(model).__name__}")
    check_scheme("rk4", hold, rate, 1e3)
    _check_cov(model, cov_method, cov_rank, cov_tol)  # before the loop: a bad value must not read as a failed row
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
    # finite differences: the model's own path to the last bit; the plain solve, whose covariance C_k is
    accel = batch_accel_fn(model, compiled=False, trust="all")
    q, qd = np.full((S, T, n), np.nan), np.full((S, T, n), np.nan)
    Cm, Cn = np.full((S, T, 2 * n, 2 * n), np.nan), np.full((S, T, 2 * n, 2 * n), np.nan)
    q[:, 0], qd[:, 0] = q0_, qd0_
    Cm[:, 0], Cn[:, 0] = 0.0, 0.0
    M, P = np.zeros((S, 2 * n, n)), np.zeros((S, 2 * n, 2 * n))
    G = np.concatenate([h * h * np.eye(n), h * np.eye(n)])
    I = np.eye(n)
    book = StopBook(S, T, h)  # a start whose rollout or band turns non-finite stops there (NaN on); the others go on
    for k in range(T - 1):
        idx = book.running()
        if idx.size == 0:
            break
        x, v, u = q[idx, k], qd[idx, k], tau[idx, k]
        m = len(idx)
        a, cm, cn = _accel_cov_rows(model, x, v, u, cov_method=cov_method, cov_rank=cov_rank, cov_tol=cov_tol)
        # Jacobian of the mean acceleration, one batched call: every state and its 2n perturbations
        Z, steps = fd_points(np.concatenate([x, v], axis=1), eps)
        A = accel_batch(accel, Z[..., :n].reshape(-1, n), Z[..., n:].reshape(-1, n),
                        np.repeat(u, 2 * n + 1, axis=0)).reshape(m, 2 * n + 1, n)
        Jz = fd_jacobian(A, steps)[1]  # (m, n, 2n): d q̈_i / d q_j, then d q̈_i / d q̇_j
        Aq, Av = Jz[:, :, :n], Jz[:, :, n:]
        J = np.block([[I + h * h * Aq, h * I + h * h * Av], [h * Aq, I + h * Av]])
        sym = 0.5 * (cm + np.swapaxes(cm, 1, 2))
        good_c = finite_rows(sym)
        if good_c.all():
            lam, U = np.linalg.eigh(sym)
        else:  # the starts whose covariance could not be formed (a singular B̂) stop below
            lam, U = np.full((m, n), np.nan), np.full((m, n, n), np.nan)
            if good_c.any():
                lam[good_c], U[good_c] = np.linalg.eigh(sym[good_c])
        M[idx] = J @ M[idx] + G @ (U * np.sqrt(np.maximum(lam, 0.0))[:, None, :])
        P[idx] = J @ P[idx] @ np.swapaxes(J, 1, 2) + (G @ cn @ G.T if include_noise else 0.0)
        t1 = tau[idx, k + 1] if hold == "linear" else u
        x1, v1 = batch_step(accel, "rk4", x, v, u, 0.5 * (u + t1), t1, h)  # the mean: RK4, as integrate
        c1 = M[idx] @ np.swapaxes(M[idx], 1, 2)
        ok = book.screen(idx, k + 1, x1, v1, 1e3, also_ok=finite_rows(c1, P[idx]) & good_c)
        good = idx[ok]
        q[good, k + 1], qd[good, k + 1] = x1[ok], v1[ok]
        Cm[good, k + 1], Cn[good, k + 1] = c1[ok], P[good]
    out = UncertainRollout(np.arange(T) * h, q, qd, Cm + Cn, Cm, Cn)
    if one:
        out = UncertainRollout(out.t, q[0], qd[0], out.cov[0], Cm[0], Cn[0])
    return out
