"""The three estimators of the paper's section 4, trained and scored on one train/test pair.

* ``se_fd``: the baseline, forward dynamics learned directly with an SE kernel
  (:class:`~i2f_tutorial.models.ForwardDynamicsGP`, section 2.3);
* ``se`` and ``gip``: inverse dynamics learned with the SE or GIP kernel
  (:class:`~i2f_tutorial.models.InverseDynamicsGP`) turned into forward dynamics by
  Inverse2Forward (:func:`~i2f_tutorial.inverse2forward.forward_dynamics`, Algorithm 1).

Every estimator predicts the test accelerations from the test positions, velocities and
the *measured* (noisy) test torques; the error module of sample t, joint i, is
``|q̈̂_ti − q̈_ti|`` against the noise-free reference acceleration. The torque RMSEs of the
inverse models are against the noise-free test torques ``tau_true`` (and, for reference,
against the measured ones).
"""
from __future__ import annotations

import json
import time

import numpy as np

__all__ = ["ESTIMATORS", "LABELS", "TEXT_LABELS", "INVERSE_KERNELS", "effective_knobs", "fit_estimators", "score_estimators", "error_stats", "noise_floor_errors"]

#: Estimator names in the order the figures show them.
ESTIMATORS = ("se_fd", "se", "gip")
#: Display labels (the paper's names).
LABELS = {"se_fd": "SE$_{FD}$", "se": "SE (I2F)", "gip": "GIP (I2F)"}
#: Plain-text labels (for printed output).
TEXT_LABELS = {"se_fd": "SE_FD", "se": "SE (I2F)", "gip": "GIP (I2F)"}
#: Inverse-dynamics kernel behind each Inverse2Forward estimator.
INVERSE_KERNELS = {"se": "se", "gip": "gip"}


def _effective(robot_name: str, inverse: str, forward: str) -> str:
    from .. import models

    out = {"inverse": models.InverseDynamicsGP.default_config().replace(**json.loads(inverse)).as_dict(),
           "forward": models.ForwardDynamicsGP.default_config().replace(**json.loads(forward)).as_dict()}
    return json.dumps(out, sort_keys=True)


def effective_knobs(cfg) -> dict:
    """Every training knob the models will use: the profile's plus the models' defaults.

    The cache key includes these, so a change of a model default is a cache miss too.

    Args:
        cfg: an :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig`.
    Returns:
        ``{"inverse": {...}, "forward": {...}}`` as in the models' ``config`` attribute.
    Raises:
        ValueError: a knob the models do not accept.
    """
    try:
        return json.loads(_effective(cfg.robot, json.dumps(cfg.inverse, sort_keys=True),
                                     json.dumps(cfg.forward, sort_keys=True)))
    except (TypeError, ValueError) as err:
        raise ValueError(f"bad GP training knobs in the configuration ({err}); inverse={cfg.inverse}, "
                         f"forward={cfg.forward}") from err


def fit_estimators(robot, train, cfg, *, device: str = "cpu", progress: bool = True, names=ESTIMATORS, on_start=None):
    """Fit the estimators ``names`` on ``train``.

    Args:
        robot: the :class:`~i2f_tutorial.robots.Robot` the data come from.
        train: the training :class:`~i2f_tutorial.data.Dataset`.
        cfg: an :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig` (its ``inverse`` and
            ``forward`` keyword arguments go to the models).
        device: torch device of the models. progress: the models' tqdm bars.
        names: subset of :data:`ESTIMATORS`.
        on_start: optional callback ``on_start(name)`` before each fit (progress display).
    Returns:
        ``(models, fit_seconds)``: dicts name -> fitted model and name -> wall time in s.
    """
    from .. import models

    unknown = [n for n in names if n not in ESTIMATORS]
    if unknown:
        raise ValueError(f"unknown estimators {unknown}; expected names from {ESTIMATORS}")
    fitted, seconds = {}, {}
    for name in names:
        if on_start is not None:
            on_start(name)
        t0 = time.perf_counter()
        if name == "se_fd":
            m = models.ForwardDynamicsGP(robot, "se", device=device, progress=progress, **cfg.forward)
        else:
            m = models.InverseDynamicsGP(robot, INVERSE_KERNELS[name], device=device, progress=progress, **cfg.inverse)
        fitted[name] = m.fit(train)
        seconds[name] = time.perf_counter() - t0
    return fitted, seconds


def error_stats(err: np.ndarray) -> dict:
    """Median and 90th percentile of error modules, pooled over joints and per joint.

    Args:
        err: ``|q̈̂ − q̈|``, shape ``(T, n)``.
    Returns:
        dict with ``median``, ``p90`` (floats) and ``median_per_joint``, ``p90_per_joint`` (lists of n).
    """
    err = np.asarray(err, dtype=np.float64)
    return {
        "median": float(np.median(err)),
        "p90": float(np.percentile(err, 90)),
        "median_per_joint": np.median(err, axis=0).tolist(),
        "p90_per_joint": np.percentile(err, 90, axis=0).tolist(),
    }


def noise_floor_errors(robot, test) -> np.ndarray:
    """Error modules of the exact model fed with the measured torques, shape ``(T, n)``.

    ``|ABA(q, q̇, τ_measured) − q̈| = |B⁻¹ ε|``: what the torque noise alone costs, a floor
    no estimator driven by the measured torques can beat on average.
    """
    return np.abs(robot.forward_dynamics(test.q, test.qd, test.tau) - test.qdd)


def score_estimators(fitted: dict, test, *, repair: bool | str = False, clean_torques: bool = True) -> tuple[dict, dict]:
    """Acceleration errors, torque RMSEs and the Inverse2Forward solve report on ``test``.

    Args:
        fitted: name -> fitted model (from :func:`fit_estimators`).
        test: the test :class:`~i2f_tutorial.data.Dataset`.
        repair: passed to :func:`~i2f_tutorial.inverse2forward.forward_dynamics`.
        clean_torques: also score the estimators fed with the noise-free test torques (``clean``
            entry); cheap for Inverse2Forward (the components are reused), one more prediction for SE_FD.
    Returns:
        ``(numbers, errors)``: ``numbers[name]`` holds the :func:`error_stats` plus ``not_pd``,
        ``singular``, ``max_asymmetry`` (None for ``se_fd``, which has no B̂), ``rmse``,
        ``rmse_per_joint``, ``rmse_measured`` (inverse models only, N·m), ``clean`` (the
        :func:`error_stats` with noise-free torques) and ``predict_s``; ``errors[name]`` is the
        ``(T, n)`` array of error modules with the measured torques.
    """
    from .. import inverse2forward

    numbers, errors = {}, {}
    for name, model in fitted.items():
        t0 = time.perf_counter()
        entry: dict = {"not_pd": None, "singular": None, "max_asymmetry": None}
        qdd_clean = None
        if name == "se_fd":
            qdd_hat = model.predict(test.q, test.qd, test.tau)
            if clean_torques:
                qdd_clean = model.predict(test.q, test.qd, test.tau_true)
        else:
            comps = inverse2forward.components(model, test.q, test.qd)
            qdd_hat, rep = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau, repair=repair,
                                                             return_report=True, precomputed=comps)
            if clean_torques:
                qdd_clean = inverse2forward.forward_dynamics(model, test.q, test.qd, test.tau_true, repair=repair,
                                                             precomputed=comps)
            entry.update(not_pd=rep.not_pd, singular=rep.singular, max_asymmetry=rep.max_asymmetry)
            tau_hat = model.predict(test.q, test.qd, test.qdd)
            d = tau_hat - test.tau_true
            entry.update(
                rmse=float(np.sqrt(np.mean(d**2))),
                rmse_per_joint=np.sqrt(np.mean(d**2, axis=0)).tolist(),
                rmse_measured=float(np.sqrt(np.mean((tau_hat - test.tau) ** 2))),
            )
        err = np.abs(np.asarray(qdd_hat) - test.qdd)
        entry.update(error_stats(err))
        if qdd_clean is not None:
            entry["clean"] = error_stats(np.abs(np.asarray(qdd_clean) - test.qdd))
        entry["predict_s"] = time.perf_counter() - t0
        numbers[name], errors[name] = entry, err
    return numbers, errors
