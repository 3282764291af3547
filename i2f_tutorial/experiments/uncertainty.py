"""How honest is the uncertainty on q̈: calibration of Inverse2Forward's covariance and of SE_FD's variance.

The GP posterior of each joint's torques at the n + 2 query sets of a state is Gaussian and
correlated (same q); :func:`~i2f_tutorial.inverse2forward.forward_dynamics` with
``return_cov=True`` carries it through ``q̈ = B̂⁻¹(τ − n̂)`` to first order (the delta method),
and SE_FD has its own predictive variance. This experiment takes the models the paper's two
experiments fitted (from their caches, run first if missing) and measures, on ``test_points``
states of the test trajectory:

* **calibration** (:func:`~i2f_tutorial.uncertainty.calibration`): the coverage of the nominal
  central intervals (68 %, 95 %, and the levels of a reliability diagram) per joint, the NLPD
  of the true q̈, and the mean squared standardized error; once with the measured torques
  (the torque noise enters the covariance) and once with the noise-free ones (model error only);
* **the first-order check**: on ``mc_points`` of those states, the Monte Carlo spread of q̈
  under the joint posterior of ``(ĝ, B̂, n̂)``
  (:func:`~i2f_tutorial.inverse2forward.sample_forward_dynamics`) against the delta method's;
* **speed**: states per second of the mean-only Inverse2Forward (after a warm-up call: GIP builds its
  weight-space weights once per model) and of the one with covariance
  (each joint's Cholesky factor kept, :meth:`keep_cholesky
  <i2f_tutorial.models.InverseDynamicsGP.keep_cholesky>`, whose one-time cost is reported apart);
* **rollout bands** (of ``band_estimators``): from ``band_starts`` states, the open-loop rollout under the recorded torques
  with its first-order band (:func:`~i2f_tutorial.rollout.propagate_uncertainty`); how often the
  recorded positions after ``band_seconds`` lie within the band's 68 % and 95 % intervals.

With the option ``cov_method="nystrom"`` (every profile) the calibration uses
Inverse2Forward's covariance through a Nyström root of each joint's kernel matrix (``cov_tol``; per query
O(m²), independent of N, built once per model), beside the exact one: ``"approximation"`` holds the σ
errors against it and the exact calibration of the measured torques. The Monte Carlo check and the
bands stay exact.

``results.json`` schema (``<setup>`` a setting, ``<model>`` an estimator name)::

    {
      "calibration": {"<setup>": {"states": T, "<model>": {
          "measured": Calibration.as_dict(), "clean": Calibration.as_dict() (None for a real log: no noise-free torques),
          "mc": {"points", "samples", "median_rel_sd_diff", "max_rel_sd_diff"} (inverse models),
          "speed": {"mean_s", "cov_s", "factor_s", "ratio", "mean_states_per_s", "cov_states_per_s", "method",
                    "root_s" (nystrom)},
          "approximation" (inverse models, nystrom): {"method", "tol", "build_s", "exact_cov_s", "joints_with_root",
                    "pivots" (per joint; None: exact there, the root would not pay), "max_rel_sd_err",
                    "median_rel_sd_err", "max_rel_sd_err_clean", "measured_exact": Calibration.as_dict()},
          "band" (band_estimators): {"starts", "seconds", "integrated", "coverage_68", "coverage_95", "median_abs_z",
                   "median_sd_end"}}}},
      "sources": {...}, "timing": {"<setup>": {"wall_s", "phases_s"}}, ...bookkeeping
    }

``errors.npz`` holds ``z_<model>_<setup>``: the standardized errors ``(q̈̂ − q̈) / σ``, (T, n), measured torques.
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from ..estimators import get_estimator
from ..protocols import is_affine_in_acceleration
from ..uncertainty import DEFAULT_LEVELS, calibration
from .base import DerivedExperiment, DerivedOptions, parse_setup, register_experiment
from .options import check_positive_int, check_positive_number
from .profiles import ExperimentConfig
from .real_scoring import finite_or_none as _finite

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .runner import ExperimentRun

__all__ = ["Uncertainty", "UncertaintyOptions", "UNCERTAINTY", "DEFAULT_OPTIONS"]

@dataclass(frozen=True)
class UncertaintyOptions(DerivedOptions):
    """The sizes of the experiment and their defaults (``ExperimentConfig.options`` overrides any of them).

    Raises:
        ValueError: non-positive sizes or seconds, or levels outside (0, 1) or without 0.68 and 0.95.
    """

    profile: str = "paper"       # profile of the source experiments
    test_points: int = 300       # states of the test trajectory scored (evenly spaced)
    levels: tuple = DEFAULT_LEVELS  # nominal levels of the central intervals
    mc_points: int = 20          # states of the Monte Carlo check (the first of the scored ones, evenly spaced)
    mc_samples: int = 4000       # draws per state of the Monte Carlo check
    band_starts: int = 12        # open-loop rollouts whose uncertainty band is checked (start states along the test set)
    band_seconds: float = 0.5    # their horizon, s
    band_estimators: tuple = ("gip", "se_fd")  # models whose bands are checked (SE's n + 2 covariances per step cost 5x GIP's)
    cov_method: str = "exact"    # Inverse2Forward's covariance in the calibration: "exact" or "nystrom"
    cov_tol: float = 0.01        # "nystrom": the root's tolerance (inverse2forward.acceleration_covariance's cov_tol)

    key_if_changed = ("cov_method", "cov_tol")  # added later: at their defaults the cached runs' keys stay

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive_number("band_seconds", self.band_seconds)
        if self.cov_method not in ("exact", "nystrom"):
            raise ValueError(f"options['cov_method'] must be 'exact' or 'nystrom', got {self.cov_method!r}")
        check_positive_number("cov_tol", self.cov_tol)
        if self.cov_tol >= 1:
            raise ValueError(f"options['cov_tol'] must be in (0, 1), got {self.cov_tol!r}")
        for key in ("test_points", "mc_points", "mc_samples", "band_starts"):
            check_positive_int(key, getattr(self, key))
        lv = np.asarray(self.levels, dtype=float)
        if lv.ndim != 1 or lv.size == 0 or np.any((lv <= 0) | (lv >= 1)) or not {0.68, 0.95} <= set(lv.round(6)):
            raise ValueError(f"options['levels'] must be numbers in (0, 1) that include 0.68 and 0.95, got {self.levels!r}")


#: The options and their defaults, read-only (:class:`UncertaintyOptions`).
DEFAULT_OPTIONS: Mapping[str, Any] = UncertaintyOptions.defaults()


class Uncertainty(DerivedExperiment):
    """Calibration, Monte Carlo check and speed of the uncertainty on q̈ of the other experiments' models."""

    name = "uncertainty"
    help = "calibration of the predicted uncertainty on q̈ (Inverse2Forward's delta method, SE_FD's variance)"
    description = ("Propagates each inverse model's GP posterior through q̈ = B̂⁻¹(τ − n̂) (first order, with a "
                   "Monte Carlo check) and scores the coverage and NLPD of it and of SE_FD's own variance on test data.")
    Options = UncertaintyOptions
    default_options = DEFAULT_OPTIONS

    def validate(self, cfg: ExperimentConfig) -> None:
        """Settings, estimators and options.

        Raises:
            ValueError: as :meth:`DerivedExperiment.validate`, or non-positive sizes, or levels outside (0, 1).
        """
        super().validate(cfg)
        missing = [e for e in self.options(cfg).band_estimators if e not in cfg.estimators]
        if missing:
            raise ValueError(f"options['band_estimators'] names {missing}, which the configuration's estimators "
                             f"{list(cfg.estimators)} do not")

    def cache_config(self, cfg: ExperimentConfig, device: str, *, threads: int | None = None) -> dict:
        """The derived key plus the version of the covariance code (its paths change the last digits; 7: the rollout
        bands take the plain solve of eq. 3 on every joint, the solve their covariance is of, since 1720c77)."""
        return {**super().cache_config(cfg, device, threads=threads), "covariance_code": 7}

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """Joints times the source's training samples squared: the variances solve against each joint's N x N
        factor (a DoF-sweep setup's joints are its DoF; any other source counts as the UR10's six)."""
        name, value = parse_setup(setting)
        src = self._source_configs(cfg, name, self._profile(cfg))[0]
        seconds = float(value) if name == "data_efficiency" else src.train_duration
        joints = int(value) if name == "dof_sweep" else 6
        return joints * (seconds * src.rate) ** 2

    def compute(self, cfg: ExperimentConfig, setting: Any, context: dict, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Calibration, Monte Carlo check and speed of one setup."""
        from .. import inverse2forward as i2f

        report = status if status is not None else (lambda stage: None)
        o = self.options(cfg)
        setup = self.normalize(setting)
        t0 = time.perf_counter()
        robot, _, test, models = self.source_models(context, setup, cfg.estimators)
        phases = {"load": time.perf_counter() - t0}
        idx = np.unique(np.linspace(0, len(test) - 1, min(o.test_points, len(test))).round().astype(int))
        q, qd, qdd, tau = (getattr(test, k)[idx] for k in ("q", "qd", "qdd", "tau"))
        tau_true = None if test.tau_true is None else test.tau_true[idx]  # None: a real log, no clean calibration
        mc = np.unique(np.linspace(0, len(idx) - 1, min(o.mc_points, len(idx))).round().astype(int))
        levels = tuple(float(x) for x in o.levels)
        block: dict = {"states": int(len(idx)), "levels": list(levels)}
        arrays: dict[str, np.ndarray] = {}
        for name, model in models.items():
            report(f"{name}: uncertainty")
            t0 = time.perf_counter()
            entry: dict = {}
            if get_estimator(name).is_inverse:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # singular / non-PD B̂ are counted in the report
                    i2f.forward_dynamics(model, q[:2], qd[:2], tau[:2], warn=False)  # warm: one-time weight-space W
                    ts = time.perf_counter()
                    i2f.forward_dynamics(model, q, qd, tau, warn=False)
                    mean_s = time.perf_counter() - ts
                    ts = time.perf_counter()
                    model.keep_cholesky()
                    factor_s = time.perf_counter() - ts
                    ts = time.perf_counter()
                    mean, cov, rep = i2f.forward_dynamics(model, q, qd, tau, warn=False, return_cov=True,
                                                          return_report=True)
                    cov_s = time.perf_counter() - ts
                    mean_c, cov_c = (None, None) if tau_true is None else i2f.forward_dynamics(
                        model, q, qd, tau_true, warn=False, return_cov=True, include_noise=False)
                    samples = i2f.sample_forward_dynamics(model, q[mc], qd[mc], tau[mc], o.mc_samples, seed=0)
                    cov_exact = cov  # the delta method's, exact: the Monte Carlo check's reference
                    if o.cov_method == "nystrom":
                        approx = _nystrom(i2f, model, (q, qd, tau, tau_true, qdd), o.cov_tol, mean, cov, cov_c, levels, cov_s)
                        entry["approximation"], cov, cov_c, cov_s, build_s = approx
                with np.errstate(invalid="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN where every draw's B̂ is singular
                    d = samples - np.nanmean(samples, axis=0)
                    sd_mc = np.sqrt(np.nanmean(d * d, axis=0))
                    sd_delta = np.sqrt(np.einsum("tii->ti", cov_exact[mc]))
                    rel = np.abs(sd_mc / sd_delta - 1.0)
                    rel = rel[np.isfinite(rel)]
                entry["mc"] = {"points": int(len(mc)), "samples": int(o.mc_samples),
                               "median_rel_sd_diff": _finite(float(np.median(rel))) if rel.size else None,
                               "max_rel_sd_diff": _finite(float(np.max(rel))) if rel.size else None}
                method = "affine" if is_affine_in_acceleration(model) else "functional"
                entry["speed"] = {"mean_s": mean_s, "cov_s": cov_s, "factor_s": factor_s, "ratio": cov_s / mean_s,
                                  "mean_states_per_s": len(idx) / mean_s, "cov_states_per_s": len(idx) / cov_s,
                                  "method": method}
                if o.cov_method == "nystrom":  # the root's one-time build, and the method the calibration used
                    entry["speed"].update(method=f"nystrom (tol {o.cov_tol:g})", root_s=build_s)
                entry["singular"] = int(rep.singular)
                entry["not_pd"] = int(rep.not_pd)
            else:
                model.keep_cholesky()
                mean, var = model.predict(q, qd, tau, return_var=True, include_noise=True)
                mean_c, var_c = ((None, None) if tau_true is None else
                                 model.predict(q, qd, tau_true, return_var=True, include_noise=False))
                cov, cov_c = var, var_c
            if name in o.band_estimators:
                report(f"{name}: rollout bands")
                entry["band"] = _band_check(model, test, o.band_starts, o.band_seconds)
            model.keep_cholesky(False)
            entry["measured"] = _calibration(qdd, mean, cov, levels)
            entry["clean"] = (None if tau_true is None  # not available: no noise-free torques
                              else _calibration(qdd, mean_c, cov_c, levels))
            sd = np.sqrt(np.einsum("tii->ti", cov) if np.ndim(cov) == 3 else cov)
            arrays[f"z_{name}"] = ((mean - qdd) / sd).astype(np.float32)
            phases[name] = time.perf_counter() - t0
            block[name] = entry
        return {self.setting_name: setup, "calibration": block, "phases_s": phases,
                "source": {"setup": setup, "robot": robot.name, "dof": robot.dof}}, arrays

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        return self.assemble_blocks(cfg, per, ("calibration",))

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``reliability``: observed against nominal coverage, one panel per setup."""
        from ..plots.results import plot_reliability

        return self.draw_figure("reliability", plot_reliability, results, figsize=(11, 3.4))

    def summary(self, run: "ExperimentRun") -> str:
        """The base lines and each model's coverage of the nominal 95 % intervals."""
        lines = [super().summary(run)]
        for setup, block in run.results["calibration"].items():
            parts = []
            for m, v in block.items():
                if isinstance(v, dict) and "measured" in v:
                    if v["measured"] is None:
                        parts.append(f"{m} none (every B̂ singular)")
                        continue
                    c = np.asarray(v["measured"]["coverage"])[list(np.isclose(block["levels"], 0.95)).index(True)]
                    parts.append(f"{m} {100 * c.mean():.0f} %")
            lines.append(f"  95 % coverage {setup}: " + ", ".join(parts))
        return "\n".join(lines)


def _nystrom(i2f: Any, model: Any, states: tuple, tol: float, mean: np.ndarray, cov_exact: np.ndarray,
             cov_clean_exact: np.ndarray | None, levels: tuple[float, ...],
             exact_cov_s: float) -> tuple[dict, np.ndarray, np.ndarray | None, float, float]:
    """The calibration's covariances by the Nyström root (``cov_method="nystrom"``), beside the exact ones.

    Returns ``(report, cov, cov_clean, cov_s, build_s)``: the root's σ errors against the exact covariance
    (relative, per state and joint), the exact calibration of the measured torques for comparison, the
    time of one covariance call over the states (after the one-time build of the roots, ``build_s``).
    """
    q, qd, tau, tau_true, qdd = states
    kw = dict(warn=False, return_cov=True, cov_method="nystrom", cov_tol=tol)
    ts = time.perf_counter()
    i2f.forward_dynamics(model, q[:2], qd[:2], tau[:2], **kw)  # builds every joint's root once (cached)
    build_s = time.perf_counter() - ts
    ts = time.perf_counter()
    _, cov = i2f.forward_dynamics(model, q, qd, tau, **kw)
    cov_s = time.perf_counter() - ts
    cov_c = None if tau_true is None else i2f.forward_dynamics(model, q, qd, tau_true, include_noise=False, **kw)[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(np.sqrt(np.einsum("tii->ti", cov) / np.einsum("tii->ti", cov_exact)) - 1.0)
        rel_c = (None if cov_c is None else
                 np.abs(np.sqrt(np.einsum("tii->ti", cov_c) / np.einsum("tii->ti", cov_clean_exact)) - 1.0))
    ok, ok_c = rel[np.isfinite(rel)], None if rel_c is None else rel_c[np.isfinite(rel_c)]
    roots = [getattr(gp.posterior, "nystrom", None) for gp in model.gps_]  # None: that joint stayed exact (cheaper)
    report = {"method": "nystrom", "tol": float(tol), "build_s": build_s, "exact_cov_s": exact_cov_s,
              "joints_with_root": sum(r is not None for r in roots), "pivots": [None if r is None else r.k for r in roots],
              "max_rel_sd_err": _finite(float(ok.max())) if ok.size else None,
              "median_rel_sd_err": _finite(float(np.median(ok))) if ok.size else None,
              "max_rel_sd_err_clean": _finite(float(ok_c.max())) if ok_c is not None and ok_c.size else None,
              "measured_exact": _calibration(qdd, mean, cov_exact, levels)}
    return report, cov, cov_c, cov_s, build_s


def _band_check(model, test, starts: int, seconds: float) -> dict:
    """Open-loop rollouts with their first-order band (:func:`~i2f_tutorial.rollout.propagate_uncertainty`)
    from ``starts`` states of the test trajectory (side by side), against the recorded positions after ``seconds``."""
    from .. import rollout

    k = max(1, int(round(seconds * test.rate)))
    first = np.unique(np.linspace(0, len(test) - k - 1, starts).round().astype(int))
    tau = np.stack([test.tau[i : i + k + 1] for i in first])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ur = rollout.propagate_uncertainty(model, test.q[first], test.qd[first], tau, test.rate)
    sd_end = ur.q_std[:, -1]
    z = (ur.q[:, -1] - test.q[first + k]) / sd_end
    ok = np.all(np.isfinite(z), axis=1)
    az = np.abs(z[ok])
    return {"starts": int(len(first)), "seconds": float(k / test.rate), "integrated": int(ok.sum()),
            "coverage_68": (np.mean(az <= 1.0, axis=0).tolist() if ok.any() else None),
            "coverage_95": (np.mean(az <= 1.959964, axis=0).tolist() if ok.any() else None),
            "median_abs_z": (float(np.median(az)) if ok.any() else None),
            "median_sd_end": (float(np.median(sd_end[ok])) if ok.any() else None)}


def _calibration(truth, mean, cov, levels) -> dict | None:
    """:func:`~i2f_tutorial.uncertainty.calibration` as a dict; None where no state has a valid covariance."""
    try:
        return calibration(truth, mean, cov, levels=levels).as_dict()
    except ValueError as err:
        if "none of the" not in str(err):
            raise
        return None


#: The registered instance (``experiments.EXPERIMENTS["uncertainty"]``).
_PAPER = ExperimentConfig(
    robot="panda", settings=("dof_sweep:3", "dof_sweep:5", "data_efficiency:10", "data_efficiency:100"),
    train_duration=100.0, test_duration=100.0, options={"profile": "paper", "cov_method": "nystrom"})
UNCERTAINTY = register_experiment(Uncertainty(), configs={
    "paper": _PAPER,
    # the book: the two smallest of the paper run's setups (the same configuration, so the same cache folder)
    "book": _PAPER.replace(settings=("dof_sweep:3", "data_efficiency:10")),
    "smoke": ExperimentConfig(
        robot="panda", settings=("dof_sweep:3", "data_efficiency:3"), train_duration=3.0, test_duration=2.0,
        options={"profile": "smoke", "test_points": 60, "mc_points": 5, "mc_samples": 500, "band_starts": 4,
                 "band_seconds": 0.1, "cov_method": "nystrom"}),
})
