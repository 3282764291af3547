"""How good is a predicted uncertainty on q̈: coverage, negative log predictive density, reliability.

A model that returns a Gaussian prediction ``N(mean_t, C_t)`` of each test state's accelerations
(Inverse2Forward with ``return_cov=True``, :func:`~i2f_tutorial.inverse2forward.forward_dynamics`;
SE_FD's own predictive variance, :meth:`ForwardDynamicsGP.predict
<i2f_tutorial.models.ForwardDynamicsGP.predict>`) is *calibrated* when its central intervals
hold the truth as often as they claim: a 95 % interval should cover about 95 % of the test
states (the project calls 90-98 % well calibrated). :func:`calibration` measures, per joint, the
coverage of the central intervals ``mean ± z_l σ`` at nominal levels ``l`` (the points of a
reliability diagram) and the negative log predictive density (NLPD) of the truth, which
rewards sharp and honest uncertainty at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import numpy.typing as npt

from ._checks import as_real_array

__all__ = ["Calibration", "calibration", "DEFAULT_LEVELS", "WELL_CALIBRATED_95"]

#: Nominal levels of the central intervals scored by default (those of a reliability diagram).
DEFAULT_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.68, 0.7, 0.8, 0.9, 0.95, 0.99)
#: The band of observed coverage of nominal 95 % intervals that counts as well calibrated.
WELL_CALIBRATED_95 = (0.90, 0.98)


@dataclass(frozen=True)
class Calibration:
    """Calibration of Gaussian predictions of q̈ on a test set (see :func:`calibration`).

    Attributes:
        levels: (L,) nominal levels of the central intervals.
        coverage: (L, n) fraction of the scored test states whose error lies within
            ``± z_l σ`` (``σ`` the predicted marginal standard deviation), per joint.
        nlpd: mean NLPD per state (nats) of the joint Gaussian (the full covariance where given).
        nlpd_median: its median over the states (a few nearly singular covariances can dominate the mean).
        nlpd_per_joint: (n,) mean NLPD of each joint's marginal Gaussian (nats).
        z2_mean: mean squared standardized error ``eᵀC⁻¹e / n``; 1 for a calibrated model, above 1
            when it is overconfident.
        n_samples: test states scored. n_invalid: states left out because their covariance is
            not finite (a singular B̂) or not positive definite.
    """

    levels: np.ndarray
    coverage: np.ndarray
    nlpd: float
    nlpd_median: float
    nlpd_per_joint: np.ndarray
    z2_mean: float
    n_samples: int
    n_invalid: int

    def at(self, level: float) -> np.ndarray:
        """(n,) coverage of the nominal ``level`` (one of :attr:`levels`)."""
        hit = np.flatnonzero(np.isclose(self.levels, level))
        if hit.size == 0:
            raise ValueError(f"level {level!r} was not scored; scored levels: {self.levels.tolist()}")
        return self.coverage[hit[0]]

    def well_calibrated(self, band: tuple[float, float] = WELL_CALIBRATED_95) -> bool:
        """Whether every joint's 95 % interval covers a fraction within ``band`` of the test states."""
        c = self.at(0.95)
        return bool(np.all((c >= band[0]) & (c <= band[1])))

    def as_dict(self) -> dict:
        """JSON-friendly numbers."""
        return {"levels": self.levels.tolist(), "coverage": self.coverage.tolist(), "nlpd": self.nlpd,
                "nlpd_median": self.nlpd_median, "nlpd_per_joint": self.nlpd_per_joint.tolist(), "z2_mean": self.z2_mean,
                "n_samples": self.n_samples, "n_invalid": self.n_invalid}

    @classmethod
    def from_dict(cls, d: dict) -> "Calibration":
        """The inverse of :meth:`as_dict`."""
        return cls(np.asarray(d["levels"], dtype=float), np.asarray(d["coverage"], dtype=float), float(d["nlpd"]),
                   float(d["nlpd_median"]),
                   np.asarray(d["nlpd_per_joint"], dtype=float), float(d["z2_mean"]), int(d["n_samples"]),
                   int(d["n_invalid"]))


def calibration(truth: npt.ArrayLike, mean: npt.ArrayLike, cov: npt.ArrayLike, *,
                levels: tuple[float, ...] = DEFAULT_LEVELS) -> Calibration:
    """Coverage of central intervals and NLPD of Gaussian predictions ``N(mean_t, C_t)`` of ``truth``.

    Args:
        truth: (T, n) true values (e.g. the test set's noise-free q̈).
        mean: (T, n) predicted means.
        cov: (T, n, n) predicted covariances, or (T, n) variances (independent joints, e.g. SE_FD).
        levels: nominal levels in (0, 1) of the central intervals to score.
    Returns:
        a :class:`Calibration`.
    Raises:
        TypeError: non-numeric input (a string). ValueError: shapes that disagree, non-finite truth or
            means, levels outside (0, 1) or NaN,
            or no state with a valid covariance.
    """
    truth, mean = as_real_array("truth", truth, "(T, n)"), as_real_array("mean", mean, "(T, n)")
    cov = as_real_array("cov", cov, "(T, n, n) or (T, n)")
    if truth.ndim != 2 or mean.shape != truth.shape:
        raise ValueError(f"truth and mean must have the same shape (T, n), got {truth.shape} and {mean.shape}")
    T, n = truth.shape
    if cov.shape == (T, n):
        cov = cov[:, :, None] * np.eye(n)
    if cov.shape != (T, n, n):
        raise ValueError(f"cov must have shape (T, n, n) = {(T, n, n)} or variances (T, n) = {(T, n)}, got {cov.shape}")
    if not (np.all(np.isfinite(truth)) and np.all(np.isfinite(mean))):
        raise ValueError("truth and mean must be finite")
    lv = as_real_array("levels", levels, "(L,)")
    if lv.ndim != 1 or lv.size == 0 or not np.all((lv > 0) & (lv < 1)):  # NaN fails "inside", so is refused
        raise ValueError(f"levels must be numbers in (0, 1) (not NaN), got {levels!r}")
    valid = np.all(np.isfinite(cov), axis=(1, 2))
    chol = np.full_like(cov, np.nan)
    if valid.any():
        L, info = _cholesky(cov[valid])
        chol[valid] = L
        idx = np.flatnonzero(valid)
        valid[idx[~info]] = False
    if not valid.any():
        raise ValueError(f"none of the {T} states has a finite, positive-definite covariance")
    e = (truth - mean)[valid]
    C, L = cov[valid], chol[valid]
    sd = np.sqrt(np.einsum("tii->ti", C))
    z = np.array([NormalDist().inv_cdf(0.5 + 0.5 * l) for l in lv])
    coverage = np.mean(np.abs(e)[None] <= z[:, None, None] * sd[None], axis=1)  # (L, n)
    w = np.linalg.solve(L, e[..., None])[..., 0]  # L⁻¹ e: eᵀC⁻¹e = |w|²
    maha = np.sum(w * w, axis=1)
    logdet = 2.0 * np.sum(np.log(np.einsum("tii->ti", L)), axis=1)
    nlpd = 0.5 * (maha + logdet + n * math.log(2 * math.pi))
    nlpd_j = 0.5 * ((e / sd) ** 2 + 2.0 * np.log(sd) + math.log(2 * math.pi))
    return Calibration(lv, coverage, float(np.mean(nlpd)), float(np.median(nlpd)), np.mean(nlpd_j, axis=0), float(np.mean(maha) / n),
                       int(valid.sum()), int(T - valid.sum()))


def _cholesky(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched lower Cholesky factors and a mask of the matrices that have one (PD)."""
    out = np.full_like(C, np.nan)
    ok = np.zeros(len(C), dtype=bool)
    try:
        out[:] = np.linalg.cholesky(C)
        ok[:] = True
    except np.linalg.LinAlgError:
        for t in range(len(C)):
            try:
                out[t] = np.linalg.cholesky(C[t])
                ok[t] = True
            except np.linalg.LinAlgError:
                pass
    return out, ok
