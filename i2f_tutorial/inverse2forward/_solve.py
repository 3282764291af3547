"""The solve of eq. 3, ``q̈ = B̂⁻¹(τ − n̂)``, with the library's one rule for a singular ``B̂`` (private).

Public through :mod:`i2f_tutorial.inverse2forward`. Every path that solves eq. 3 (the generic
:func:`~i2f_tutorial.inverse2forward.forward_dynamics`, the compiled model, the rollouts and the MPC) asks
:func:`singular_rows` which states have no unique ``q̈``: ``σ_min(B̂) <= rcond · σ_max(B̂)`` for the matrix
solved with (after any repair), or a ``B̂`` that is not finite. :func:`solve_components` is the solve itself,
with the repairs of :mod:`~i2f_tutorial.inverse2forward._repair`, and returns a typed :class:`ForwardResult`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._repair import COND_WARN, REPAIR_WARN_SHARE, SolveReport, repair_inertia, repair_solve

if TYPE_CHECKING:
    from ..robots import Robot

__all__ = ["ForwardResult", "singular_rows", "solve_components", "solve_warnings", "DEFAULT_RCOND"]

#: The default relative singular-value threshold of the solve (:func:`singular_rows`).
DEFAULT_RCOND = 1e-12


@dataclass(frozen=True)
class ForwardResult:
    """The accelerations of a batch of states and what the solve of eq. 3 met there.

    Attributes:
        qdd: ``(T, n)`` accelerations ``B̂⁻¹(τ − n̂)``; at a singular state the least-squares guess (see
            :meth:`masked` for NaN there instead).
        singular: ``(T,)`` the states whose ``B̂`` (as solved with, after any repair) is numerically singular
            (:func:`singular_rows`) or whose ``q̈`` is not finite.
        repaired: ``(T,)`` the states a repair changed (none without ``repair``).
        condition: ``(T,)`` the 2-norm condition number ``σ_max / σ_min`` of the ``B̂`` solved with
            (inf where singular); a large value says that ``τ − n̂``'s errors are amplified by as much.
        report: the batch's :class:`~i2f_tutorial.inverse2forward.SolveReport` (counts), or None for a model that
            solves no ``B̂`` (a robot's ABA, a learned forward model).
        B: ``(T, n, n)`` the inertia solved with (``B̂``, or its repair), or None where no ``B̂`` is solved.
        fallback: ``(n,)`` the joints whose ``q̈`` came from the fallback instead of ``B̂⁻¹`` (the per-joint
            mode of :func:`~i2f_tutorial.inverse2forward.forward_model` where the data do not determine ``B̂``:
            :class:`~i2f_tutorial.inverse2forward.PartialForward`); None where every joint was solved by eq. 3.
    """

    qdd: np.ndarray
    singular: np.ndarray
    repaired: np.ndarray
    condition: np.ndarray
    report: SolveReport | None = None
    B: np.ndarray | None = None
    fallback: np.ndarray | None = None

    def masked(self) -> np.ndarray:
        """``qdd`` with NaN rows at the singular states (what the rollouts and the MPC integrate)."""
        out = np.array(self.qdd, dtype=np.float64)
        out[self.singular] = np.nan
        return out


def singular_rows(B: np.ndarray, rcond: float = DEFAULT_RCOND) -> tuple[np.ndarray, np.ndarray]:
    """The one singular rule of the library: ``σ_min <= rcond · σ_max``, or a ``B`` that is not finite.

    Args:
        B: ``(T, n, n)`` matrices. rcond: relative threshold in [0, 1) (0: only an exact singularity).
    Returns:
        ``(singular (T,), s (T, n))``: the mask and the singular values (descending; NaN rows where ``B`` is not finite).
    """
    B = np.asarray(B, dtype=np.float64)
    finite = np.isfinite(B).all(axis=(1, 2))
    if finite.all():
        s = np.linalg.svd(B, compute_uv=False)
        return s[:, -1] <= rcond * s[:, 0], s
    s = np.full(B.shape[:2], np.nan)
    if finite.any():
        s[finite] = np.linalg.svd(B[finite], compute_uv=False)
    with np.errstate(invalid="ignore"):
        return ~finite | (s[:, -1] <= rcond * s[:, 0]), s


def solve_components(q: np.ndarray, B: np.ndarray, nh: np.ndarray, tau: np.ndarray, *, repair: bool | str = False,
                     rcond: float = DEFAULT_RCOND, nominal: "Robot | None" = None,
                     B_prior: np.ndarray | None = None) -> ForwardResult:
    """``q̈ = B̂⁻¹(τ − n̂)`` (eq. 3) from the components of eqs. 8-9, with the repairs of ``repair``.

    The arguments are checked by the callers (:func:`~i2f_tutorial.inverse2forward.forward_dynamics`,
    :func:`~i2f_tutorial.inverse2forward.forward_model`); the meaning of ``repair``, ``rcond``, ``nominal`` and
    ``B_prior`` is theirs. A state whose ``q̈`` comes out non-finite (huge ``B̂⁻¹`` or ``n̂``) is counted singular.

    Args:
        q: ``(T, n)`` positions (for ``nominal``'s inertia). B: ``(T, n, n)``. nh, tau: ``(T, n)``.
    Returns:
        A :class:`ForwardResult` with its :class:`~i2f_tutorial.inverse2forward.SolveReport`.
    """
    rhs = tau - nh
    with np.errstate(invalid="ignore", over="ignore"):
        sym = 0.5 * (B + np.swapaxes(B, 1, 2))
        finite = np.isfinite(sym).all(axis=(1, 2))
        if finite.all():
            lam_min = np.linalg.eigvalsh(sym)[:, 0]
        else:
            lam_min = np.full(len(B), np.nan)
            if finite.any():
                lam_min[finite] = np.linalg.eigvalsh(sym[finite])[:, 0]
        not_pd = int(np.sum(lam_min <= 0))
        norms = np.maximum(np.linalg.norm(B, axis=(1, 2)), np.finfo(float).tiny)
        asym = float(np.max(np.linalg.norm(B - np.swapaxes(B, 1, 2), axis=(1, 2)) / norms)) if len(B) else 0.0
    method = repair if isinstance(repair, str) else ("reflect" if repair else "none")
    raw_singular, s = singular_rows(B, rcond)
    fix = (lam_min <= 0) | raw_singular  # what needs_repair gives: not PD or singular before any repair
    if method in ("reflect", "clip"):
        B = repair_inertia(B, method=method)
        singular, s = singular_rows(B, rcond)
    else:
        singular = raw_singular
    qdd = np.empty_like(rhs)
    ok = ~singular
    if ok.any():
        qdd[ok] = np.linalg.solve(B[ok], rhs[ok][..., None])[..., 0]
    for t in np.flatnonzero(singular):
        qdd[t] = (np.linalg.lstsq(B[t], rhs[t], rcond=rcond)[0] if np.isfinite(B[t]).all()
                  else np.full(B.shape[1], np.nan))  # the same tolerance as the singularity test
    counts = {"capped": 0, "nominal": 0}  # what repair_solve changed
    if method in ("bounded", "nominal"):
        # the rows whose unrepaired q̈ is finite are repaired; the others stay singular
        good = np.isfinite(qdd).all(axis=1)
        prior = nominal.inertia(q) if nominal is not None else B_prior  # None: "bounded" without a prior
        if good.any():
            if not good.all():
                prior = None if prior is None else np.asarray(prior, dtype=np.float64)[good]
            B = B.copy()
            qdd[good], B[good], _, counts = repair_solve(B[good], rhs[good], qdd[good], method, B_prior=prior,
                                                         rcond=rcond, fix=fix[good])
        done = fix & good
        singular = singular & ~done
        if done.any():
            s[done] = np.linalg.svd(B[done], compute_uv=False)
    bad = ~np.isfinite(qdd).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        condition = np.where(singular, np.inf, s[:, 0] / s[:, -1])
    singular = singular | bad
    repaired = fix.copy() if repair else np.zeros(len(B), dtype=bool)
    report = SolveReport(len(q), int((singular & ~bad).sum()), not_pd, asym, bool(repair), method,
                         int(fix.sum()) if repair else 0, int(raw_singular.sum()), counts["capped"],
                         counts["nominal"])
    return ForwardResult(qdd, singular, repaired, condition, report, B)


def solve_warnings(result: ForwardResult) -> list[str]:
    """What :func:`~i2f_tutorial.inverse2forward.forward_dynamics` warns about for a solve: singular, not PD
    and unrepaired, ill-conditioned (above :data:`~i2f_tutorial.inverse2forward.COND_WARN`), mostly repaired.

    Returns:
        The message parts (empty: nothing to warn about).
    """
    report = result.report
    if report is None:
        return []
    unrepaired = 0 if report.repaired else report.not_pd
    msg = []
    if report.singular or unrepaired:
        msg.append(f"{report.singular} have a numerically singular B̂ (sigma_min <= rcond sigma_max; q̈ is the "
                   f"least-squares guess) and {unrepaired} a B̂ that is not positive definite; see "
                   "return_report=True, repair='bounded' or repair='nominal'")
    ill = ~result.singular & ~(result.condition <= COND_WARN)  # NaN-safe: a NaN condition counts as ill
    if ill.any():
        msg.append(f"{int(ill.sum())} have an ill-conditioned B̂ (condition number up to "
                   f"{float(np.max(result.condition[ill])):.3g}, warned above COND_WARN = {COND_WARN:g}: q̈ amplifies "
                   "the errors of τ − n̂ by that factor)")
    if report.repaired and report.n_repaired >= REPAIR_WARN_SHARE * report.n_samples:
        msg.append(f"{report.n_repaired} were repaired ({report.method!r}: {report.not_pd} not PD, "
                   f"{report.raw_singular} singular, {report.capped} capped, {report.nominal} on the nominal inertia): "
                   "the data do not determine the learned inertia there")
    return msg
