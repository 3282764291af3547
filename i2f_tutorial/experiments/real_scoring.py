"""Scoring on a real robot's log: measured torques only, baselines, distance to the data, k-step rollouts.

A real log has no noise-free torques (``Dataset.tau_true`` is None) and no true model, so every
number here is against what was *measured*: the logged torques, and the logged (UR10) or
estimated (filtered and differentiated, :func:`i2f_tutorial.logs.estimate_acceleration`) q̈.

* :func:`torque_errors`, :func:`acc_errors`: RMSE and normalized MSE per joint (the mean squared
  error over the variance of the measured signal on the test segment: 1 is as good as predicting
  the test segment's own mean, a baseline no model knows);
* :func:`baselines`: the training-target mean (torques and q̈), zero acceleration (q̈ = 0), the
  nominal rigid-body model (RNEA for torques, ABA for q̈) and the nearest training sample's torque;
* :func:`state_distance`, :func:`error_by_distance`: how far each test state lies from the nearest
  training state, in the (q, q̇) space standardized by the training data, and how an error grows with it;
* :func:`fit_safely`, :func:`score_model`: one estimator fitted and scored, a failure recorded with
  its message instead of raised (the other estimators go on);
* :func:`k_step_block`: k-step open-loop prediction of the logged trajectory under the logged torques.
"""
from __future__ import annotations

import math
import time
import warnings
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..estimators import get_estimator
from ..protocols import torques_follow_from_components
from .scoring import error_stats, fit_estimators

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot
    from .profiles import ExperimentConfig

__all__ = ["finite_or_none", "nmse_per_joint", "torque_errors", "acc_errors", "baselines", "state_distance",
           "error_by_distance", "nearest_training_sample", "fit_safely", "score_model", "k_step_block", "zero_acceleration"]


def finite_or_none(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None (JSON has no inf or NaN), lists and dicts recursively."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def nmse_per_joint(pred: np.ndarray, target: np.ndarray) -> list:
    """``mean((pred − target)²) / var(target)`` per joint (a joint that does not vary: None)."""
    pred, target = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.ndim != 2:
        raise ValueError(f"pred and target must have the same shape (T, n), got {pred.shape} and {target.shape}")
    var = np.var(target, axis=0)
    mse = np.mean((pred - target) ** 2, axis=0)
    return [float(m / v) if v > 0 else None for m, v in zip(mse, var)]


def torque_errors(tau_hat: np.ndarray, tau: np.ndarray) -> dict:
    """Torque RMSE (pooled and per joint, N·m) and nMSE per joint against the measured torques ``tau``."""
    d = np.asarray(tau_hat, dtype=np.float64) - np.asarray(tau, dtype=np.float64)
    return {"rmse": float(np.sqrt(np.mean(d**2))), "rmse_per_joint": np.sqrt(np.mean(d**2, axis=0)).tolist(),
            "nmse_per_joint": nmse_per_joint(tau_hat, tau), "against": "measured torques"}


def acc_errors(qdd_hat: np.ndarray, qdd: np.ndarray) -> dict:
    """q̈ error modules' :func:`~i2f_tutorial.experiments.scoring.error_stats`, RMSE and nMSE per joint."""
    qdd_hat = np.asarray(qdd_hat, dtype=np.float64)
    d = qdd_hat - qdd
    return {**error_stats(np.abs(d)), "rmse_per_joint": np.sqrt(np.mean(d**2, axis=0)).tolist(),
            "nmse_per_joint": nmse_per_joint(qdd_hat, qdd)}


def zero_acceleration(q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The zero-acceleration forward model ``(q, q̇, τ) -> 0`` (a rollout keeps the velocity)."""
    return np.zeros_like(np.asarray(q, dtype=np.float64))


def baselines(nominal: "Robot", train: "Dataset", test: "Dataset", references: Mapping[str, np.ndarray], *,
              distance: np.ndarray | None = None, edges: Sequence[float] | None = None) -> dict:
    """The baselines of every real-data table on ``test``.

    Args:
        nominal: the nominal rigid-body model (vendor kinematics and inertia).
        train, test: the data sets. references: name -> q̈ to score against (e.g. ``{"acc": test.qdd}``).
        distance, edges: per-sample distances to the training data and bin edges: the nominal model's errors
            by distance are added as ``out["nominal"]["by_distance"]`` (:func:`error_by_distance`).
    Returns:
        ``{"mean": {"torque", <ref>...}, "zero_acc": {<ref>...}, "nominal": {"torque", <ref>...},
        "nearest": {"torque"}}``: the training-target mean (torques and q̈), q̈ = 0, the nominal RNEA
        and ABA, and the torque of the nearest training sample (:func:`nearest_training_sample`: where
        even that errs, the torques at one state differ between training and test, and no function
        of the state can predict them).
    """
    T = len(test)
    out: dict = {"mean": {"torque": torque_errors(np.tile(train.tau.mean(0), (T, 1)), test.tau)},
                 "zero_acc": {}}
    rnea = nominal.inverse_dynamics(test.q, test.qd, test.qdd)
    out["nominal"] = {"torque": torque_errors(rnea, test.tau)}
    out["nearest"] = {"torque": torque_errors(train.tau[nearest_training_sample(train, test)], test.tau)}
    aba = nominal.forward_dynamics(test.q, test.qd, test.tau)
    for ref, qdd in references.items():
        out["mean"][ref] = acc_errors(np.tile(train.qdd.mean(0), (T, 1)), qdd)
        out["zero_acc"][ref] = acc_errors(np.zeros_like(qdd), qdd)
        out["nominal"][ref] = acc_errors(aba, qdd)
    if distance is not None and edges is not None:
        out["nominal"]["by_distance"] = {"torque": error_by_distance(rnea, test.tau, distance, edges),
                                         **{k: error_by_distance(aba, v, distance, edges) for k, v in references.items()}}
    return out


def _standardized(train: np.ndarray, test: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    both = np.vstack([train, test])
    mu, sd = both.mean(0), both.std(0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    return (train - mu) / sd, (test - mu) / sd


def nearest_training_sample(train: "Dataset", test: "Dataset") -> np.ndarray:
    """Index of the nearest training sample of each test sample in ``(q, q̇, q̈)``, standardized as in
    :func:`state_distance` (the 1-nearest-neighbour regressor: a model-free baseline), shape ``(T_test,)``."""
    from scipy.spatial import cKDTree

    x, y = _standardized(np.hstack([train.q, train.qd, train.qdd]), np.hstack([test.q, test.qd, test.qdd]))
    return cKDTree(x).query(y)[1]


def state_distance(train: "Dataset", test: "Dataset") -> np.ndarray:
    """Distance of each test state to the nearest training state, shape ``(T_test,)``.

    The state is ``(q, q̇)``, each column standardized by its mean and standard deviation over the
    training and test states together (so that a column that barely moves in a short training set
    does not blow the distances up); Euclidean distance.
    """
    from scipy.spatial import cKDTree

    x, y = _standardized(np.hstack([train.q, train.qd]), np.hstack([test.q, test.qd]))
    return cKDTree(x).query(y)[0]


def error_by_distance(pred: np.ndarray, target: np.ndarray, distance: np.ndarray, edges: Sequence[float]) -> list:
    """nMSE (pooled over joints: each joint's squared error over its variance, averaged) per distance bin.

    Args:
        pred, target: ``(T, n)``. distance: ``(T,)`` from :func:`state_distance`.
        edges: bin edges (``len(edges) - 1`` bins, the last closed).
    Returns:
        One float per bin (None for an empty bin).
    """
    var = np.var(target, axis=0)
    e = ((np.asarray(pred) - target) ** 2 / np.where(var > 0, var, 1.0)).mean(axis=1)
    which = np.clip(np.searchsorted(edges, distance, side="right") - 1, 0, len(edges) - 2)
    return [float(e[which == b].mean()) if np.any(which == b) else None for b in range(len(edges) - 1)]


def _failure(err: BaseException) -> dict:
    return {"status": "failed", "error": f"{type(err).__name__}: {err}"}


def fit_safely(name: str, robot: "Robot", train: "Dataset", cfg: "ExperimentConfig", *,
               nominal_robot: "Robot | None" = None, device: str = "cpu", progress: bool = False) -> tuple[Any, dict]:
    """Fit the registered estimator ``name`` with the configuration's knobs
    (:func:`~i2f_tutorial.experiments.scoring.fit_estimators`): ``(model, {"status": "ok", "fit_s"})``,
    or ``(None, {"status": "failed", "error": "<Type>: <message>", "fit_s"})`` for a fit that raises."""
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            fitted, _ = fit_estimators(robot, train, cfg, device=device, progress=progress, names=[name],
                                       nominal_robot=nominal_robot)
    except Exception as err:  # recorded, the other estimators go on
        return None, {**_failure(err), "fit_s": time.perf_counter() - t0}
    return fitted[name], {"status": "ok", "fit_s": time.perf_counter() - t0}


def score_model(name: str, model: Any, test: "Dataset", references: Mapping[str, np.ndarray], *,
                repair: bool | str = False, nominal: "Robot | None" = None, distance: np.ndarray | None = None,
                edges: Sequence[float] | None = None, fallback_config: Any = None) -> dict:
    """Torque and q̈ errors of one fitted estimator on ``test`` (a failure is recorded, not raised).

    Args:
        name: the registered estimator. model: fitted. test: the test data set.
        references: name -> the q̈ to score against. repair, nominal: Inverse2Forward's ``repair`` and
            its nominal-inertia fallback (:func:`~i2f_tutorial.inverse2forward.forward_dynamics`).
        distance, edges: per-sample distances to the training data and bin edges (:func:`error_by_distance`).
        fallback_config: the training knobs of the default call's learned fallback (``forward_model``'s
            ``fallback_config``; None: the model's own).
    An inverse model's q̈ is what a user's default call gives (:func:`~i2f_tutorial.inverse2forward.forward_model`
    with ``trust="auto"``: eq. 3 on the joints the model's own training rows say it predicts, held out for a GP, and
    on the others the kNN forward model fitted on those rows or q̈ = 0,
    :func:`~i2f_tutorial.inverse2forward.validated_identifiability`); ``<ref>_all`` scores the solve of eq. 3 on
    every joint with ``repair`` (the paper's Inverse2Forward, repaired), and ``identifiability`` records the measure.

    Returns:
        ``{"status": "ok", "torque" (inverse only), <ref>: acc_errors, <ref>_all (inverse only), "not_pd", "singular"
        (inverse only, else None), "identifiability": {"ratio", "determined", "source", "threshold", "fallback_learned",
        "fallback_served"} (inverse only; ``fallback_served``: per joint the fallback serving it, ``"se_fd"``, ``"knn"`` or
        ``"zero"``, None where trusted or where no fallback was fitted),
        "by_distance": {"torque", <ref>}, "joint_kernels", "predict_s"}`` or a failure (``joint_kernels``: per joint
        the kernel a GP model was fitted with, ``joint_kernels_``, where GIP's kernel guard served SE; else None).
    """
    from .. import inverse2forward

    t0 = time.perf_counter()
    out: dict = {"status": "ok", "not_pd": None, "singular": None}
    kernels = list(getattr(model, "joint_kernels_", None) or [])
    out["joint_kernels"] = kernels if any(k != getattr(model, "kernel_name", None) for k in kernels) else None
    preds: dict = {}
    try:
        if get_estimator(name).is_inverse:
            comps = inverse2forward.components(model, test.q, test.qd)
            try:
                qdd_all, rep = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau, repair=repair,
                                                                 nominal=nominal, return_report=True, precomputed=comps,
                                                                 warn=False)
                out.update(not_pd=rep.not_pd, singular=rep.singular)
            except Exception as err:  # the solve on every joint blew up (recorded); the default call may not
                qdd_all, out["acc_all_error"] = None, f"{type(err).__name__}: {err}"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # the fallback joints are recorded below
                fm = inverse2forward.forward_model(model, fallback_config=fallback_config)
                result = fm.accel(test.q, test.qd, test.tau)
            qdd_hat = result.qdd
            idn = fm.identifiability
            if idn is not None:
                out["identifiability"] = {"ratio": [float(r) for r in idn.ratio],
                                          "determined": [bool(d) for d in idn.determined],
                                          "source": idn.source, "threshold": float(idn.threshold),
                                          "fallback_learned": (None if idn.fallback_learned is None
                                                               else [bool(x) for x in idn.fallback_learned]),
                                          "fallback_served": getattr(getattr(fm, "fallback", None), "served", None)}
            for ref, qdd in references.items():
                if qdd_all is not None:
                    out[f"{ref}_all"] = acc_errors(qdd_all, qdd)
            tau_hat = (model.torques_from_components(comps, test.qdd)
                       if torques_follow_from_components(model) else model.predict(test.q, test.qd, test.qdd))
            out["torque"] = torque_errors(tau_hat, test.tau)
            preds["torque"] = (tau_hat, test.tau)
        else:
            qdd_hat = np.asarray(model.predict(test.q, test.qd, test.tau))
    except Exception as err:  # recorded, the other estimators go on
        return {**_failure(err), "predict_s": time.perf_counter() - t0}
    for ref, qdd in references.items():
        out[ref] = acc_errors(qdd_hat, qdd)
        preds[ref] = (qdd_hat, qdd)
    if distance is not None and edges is not None:
        out["by_distance"] = {k: error_by_distance(p, y, distance, edges) for k, (p, y) in preds.items()}
    out["predict_s"] = time.perf_counter() - t0
    return out


def k_step_block(models: Mapping[str, Any], test: "Dataset", horizons: Sequence[float], starts: int, *,
                 repair: bool | str = False, nominal: "Robot | None" = None, fallback_config: Any = None) -> dict:
    """k-step open-loop prediction of the logged trajectory under the logged torques, per model.

    Every model (a label -> a fitted estimator, a :class:`~i2f_tutorial.robots.Robot` or a callable
    ``(q, q̇, τ) -> q̈``) is integrated from ``starts`` states along ``test`` for each horizon
    (:func:`~i2f_tutorial.rollout.k_step_errors`, RK4, torques interpolated); an inverse model goes
    through Inverse2Forward with ``repair`` (and ``nominal``, ``fallback_config``) and its singular states stop their
    trajectory.

    Returns:
        ``{"horizons_s", "steps", "starts", <label>: {"median", "p90", "stopped"} or a failure}``; the
        median / p90 are of ``‖q̂ − q‖₂`` (rad) over the starts, None where more than half (a tenth) stopped.
    """
    from ..protocols import model_kind
    from ..rollout import as_accel, k_step_errors

    out: dict = {}
    extra = {**({"nominal": nominal} if nominal is not None else {}),
             **({"fallback_config": fallback_config} if fallback_config is not None else {})}
    for label, m in models.items():
        try:
            fn = as_accel(m, singular="nan", repair=repair, **extra) if model_kind(m) == "inverse" else m
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                ks = k_step_errors({label: fn}, test, horizons, starts=starts)
        except Exception as err:  # recorded, the other models go on
            out[label] = _failure(err)
            continue
        q = ks.quantiles(label, (0.5, 0.9))
        out.setdefault("horizons_s", ks.horizons.tolist())
        out.setdefault("steps", ks.steps.tolist())
        out.setdefault("starts", int(len(ks.starts)))
        out[label] = finite_or_none({"status": "ok", "median": q[0].tolist(), "p90": q[1].tolist(),
                                     "stopped": ks.stopped(label).tolist()})
    return out
