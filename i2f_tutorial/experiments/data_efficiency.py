"""Experiment 2 of the paper (section 4.2): data efficiency on the UR10.

One training and one independent test trajectory (paper: 100 s each at 100 Hz, 1 Hz
cut-off, 0.01 N·m noise). For each number of seconds s, the three estimators SE_FD, SE and
GIP are trained on the first s seconds of the training trajectory and scored on the whole
test trajectory (:mod:`~i2f_tutorial.experiments.estimators`).

On the UR10 the wrist torques of such trajectories are about as small as the noise, so the
learned wrist rows of B̂ can be tiny, indefinite or singular: Inverse2Forward then solves by
least squares and counts the samples (``singular``, ``not_pd`` below); nothing is dropped.

``results.json`` schema (``<s>`` a seconds value as a string, ``<est>`` one of ``se_fd``, ``se``, ``gip``)::

    {
      "median":   {"<est>": {"<s>": [median of |q̈̂_i − q̈_i| over the test set, one per joint i] (rad/s²)}},
      "p90":      {"<est>": {"<s>": [90th percentiles per joint]}},
      "median_all": {"<est>": {"<s>": median pooled over joints}},
      "median_clean": {"<est>": {"<s>": [per joint]}}: medians with the noise-free test torques as input
                  (if config.clean_torques): model error without the torque noise,
      "singular": {"se" | "gip": {"<s>": test samples with a numerically singular B̂ (least-squares solve)}},
      "not_pd":   {"se" | "gip": {"<s>": test samples whose B̂ is not positive definite}},
      "rmse":     {"se" | "gip": {"<s>": [torque RMSE per joint, N·m, vs the noise-free test torques]}},
      "noise_floor": {"median": [per joint], "p90": [per joint]}: the exact model fed with the measured torques,
      "match": {"estimator": "gip", "reference": "se_fd", "reference_seconds": max s,
                "per_joint": [fewest seconds whose GIP median is <= SE_FD's at max s, per joint (None: never)],
                "all_joints": the fewest seconds where that holds for every joint (None: never),
                "pooled": the same for the medians pooled over joints},
      "paper_seconds_to_match": PAPER_SECONDS_TO_MATCH,
      "timing": {"<s>": {"wall_s", "<est>": {"fit_s", "predict_s"}}},
      "experiment", "profile", "key", "config", "version", "wall_s_this_call", "wall_s_total"
    }

``errors.npz`` holds the ``(T, 6)`` error modules as ``"<est>_<s>"``; ``figures/data_efficiency.png``
is the paper's figure 1.
"""
from __future__ import annotations

import numpy as np

from .. import robots
from .dof_sweep import _validate_data, datasets
from .estimators import ESTIMATORS, error_stats, fit_estimators, noise_floor_errors, score_estimators
from .profiles import ExperimentConfig
from .runner import ExperimentRun, ExperimentSpec, run_experiment, save_model

__all__ = ["PAPER_SECONDS_TO_MATCH", "run", "SPEC", "seconds_to_match"]

#: Dalla Libera et al., IFAC 2023, section 4.2: "After around only 30s of data the GIP estimators
#: performs like the other estimators after 100s" (figure 1, UR10).
PAPER_SECONDS_TO_MATCH = 30


def _norm_seconds(s):
    if isinstance(s, (bool, str)):
        raise ValueError(f"seconds must be numbers, got {s!r}")
    s = float(s)
    return int(s) if s.is_integer() else s


def _validate(cfg: ExperimentConfig) -> None:
    if cfg.robot not in robots.ROBOTS:
        raise ValueError(f"unknown robot {cfg.robot!r}; expected one of {robots.ROBOTS}")
    if not cfg.settings:
        raise ValueError("settings (the seconds of training data) must not be empty")
    for s in cfg.settings:
        if isinstance(s, bool) or not isinstance(s, (int, float, np.integer, np.floating)) or not np.isfinite(s) or s <= 0:
            raise ValueError(f"seconds must be positive numbers, got {s!r}")
        if s > cfg.train_duration + 1e-9:
            raise ValueError(f"seconds {s!r} exceed the training trajectory's {cfg.train_duration:g} s")
    if len(set(cfg.settings)) != len(cfg.settings):
        raise ValueError(f"seconds must be distinct, got {cfg.settings}")
    _validate_data(cfg)


def _robot(cfg, seconds=None):
    return robots.load(cfg.robot)


def _prepare(cfg):
    robot = _robot(cfg)
    train, test = datasets(cfg, robot)
    return {"robot": robot, "train": train, "test": test, "floor": noise_floor_errors(robot, test)}


def _compute(cfg, seconds, ctx, device, progress, model_dir):
    robot, test = ctx["robot"], ctx["test"]
    train = ctx["train"].first_seconds(seconds)
    fitted, fit_s = fit_estimators(robot, train, cfg, device=device, progress=progress["models"],
                                   on_start=lambda name: progress["status"](f"fitting {name}"))
    progress["status"]("scoring")
    numbers, errors = score_estimators(fitted, test, clean_torques=cfg.clean_torques)
    if model_dir is not None:
        for name, m in fitted.items():
            save_model(m, model_dir / f"{name}.pt")
    out = {"seconds": seconds, "n_train": len(train), "n_test": len(test), "estimators": numbers,
           "noise_floor": error_stats(ctx["floor"]), "fit_s": fit_s}
    return out, {name: err.astype(np.float32) for name, err in errors.items()}


def seconds_to_match(results: dict, estimator: str = "gip", reference: str = "se_fd", at=None) -> dict:
    """Fewest seconds of data with which ``estimator`` matches ``reference`` trained on ``at`` seconds.

    "Matches" means a median error module no larger than the reference's, per joint, for all
    joints at once, and for the medians pooled over joints.

    Args:
        results: ``run.results`` of the data-efficiency experiment.
        estimator, reference: estimator names. at: the reference's seconds (default: the largest).
    Returns:
        dict with ``per_joint`` (list, None where never matched), ``all_joints``, ``pooled``,
        ``reference_seconds``, ``estimator``, ``reference``.
    """
    med = results["median"]
    if estimator not in med or reference not in med:
        raise ValueError(f"estimator and reference must be among {sorted(med)}, got {estimator!r}, {reference!r}")
    secs = sorted(med[estimator], key=float)
    at = secs[-1] if at is None else f"{_norm_seconds(at):g}"
    if at not in med[reference]:
        raise ValueError(f"no {reference} result at {at} s; available: {sorted(med[reference], key=float)}")
    ref = np.asarray(med[reference][at])
    ref_all = results["median_all"][reference][at]
    n = len(ref)

    def first(pred):
        for s in secs:
            if pred(s):
                return _norm_seconds(float(s))
        return None

    per_joint = [first(lambda s, i=i: med[estimator][s][i] <= ref[i]) for i in range(n)]
    return {
        "estimator": estimator, "reference": reference, "reference_seconds": _norm_seconds(float(at)),
        "per_joint": per_joint,
        "all_joints": first(lambda s: bool(np.all(np.asarray(med[estimator][s]) <= ref))),
        "pooled": first(lambda s: results["median_all"][estimator][s] <= ref_all),
    }


def _assemble(cfg, per: dict) -> dict:
    res = {"median": {e: {} for e in ESTIMATORS}, "p90": {e: {} for e in ESTIMATORS},
           "median_all": {e: {} for e in ESTIMATORS}, "median_clean": {e: {} for e in ESTIMATORS}, "singular": {"se": {}, "gip": {}},
           "not_pd": {"se": {}, "gip": {}}, "rmse": {"se": {}, "gip": {}}, "timing": {}}
    for s in cfg.settings:
        p = per[s]
        key = f"{s:g}" if isinstance(s, float) else str(s)
        est = p["estimators"]
        for name, e in est.items():
            res["median"][name][key] = e["median_per_joint"]
            res["p90"][name][key] = e["p90_per_joint"]
            res["median_all"][name][key] = e["median"]
            if "clean" in e:
                res["median_clean"][name][key] = e["clean"]["median_per_joint"]
            if name in ("se", "gip"):
                res["singular"][name][key] = e["singular"]
                res["not_pd"][name][key] = e["not_pd"]
                res["rmse"][name][key] = e["rmse_per_joint"]
        res["noise_floor"] = {"median": p["noise_floor"]["median_per_joint"], "p90": p["noise_floor"]["p90_per_joint"]}
        res["timing"][key] = {"wall_s": p["wall_s"], **{n: {"fit_s": p["fit_s"][n], "predict_s": est[n]["predict_s"]}
                                                        for n in est}}
    if all(res["median"][e] for e in ("gip", "se_fd")):
        res["match"] = seconds_to_match(res)
    res["paper_seconds_to_match"] = PAPER_SECONDS_TO_MATCH
    return res


def _plot(results, errors):
    from matplotlib.figure import Figure

    from .plots import plot_data_efficiency

    fig = Figure(figsize=(10, 5.5), layout="constrained")
    plot_data_efficiency(results, fig=fig)
    return {"data_efficiency": fig}


SPEC = ExperimentSpec(
    name="data_efficiency",
    label=lambda s: f"s{_norm_seconds(s):g}",
    validate=_validate,
    robot=_robot,
    prepare=_prepare,
    compute=_compute,
    assemble=_assemble,
    plot=_plot,
    model_settings=lambda cfg: (max(cfg.settings),),
    normalize=_norm_seconds,
)


def run(profile=None, *, seconds=None, config=None, out=None, device="cpu", progress=True, force=False,
        figures=True) -> ExperimentRun:
    """Run (or load from the cache) the data-efficiency experiment (paper section 4.2, figure 1).

    Args:
        profile: ``"paper"``, ``"smoke"``, a :class:`~i2f_tutorial.experiments.profiles.Profile`,
            or None (``smoke`` under ``I2F_SMOKE=1``, else ``paper``).
        seconds: seconds of training data to sweep (default: the profile's, 10, 20, ..., 100 for ``paper``).
        config: an :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig` replacing the profile's.
        out: result folder (default: a folder of the cache keyed by the configuration).
        device: ``"cpu"`` or ``"cuda"``. progress: False, True (a bar over the settings) or ``"all"``
            (plus the models' per-joint bars). force: recompute everything.
        figures: write ``figures/data_efficiency.png``.
    Returns:
        An :class:`~i2f_tutorial.experiments.runner.ExperimentRun`; the fitted models of the
        largest seconds value are saved (``run.load_model``).
    """
    return run_experiment(SPEC, profile, settings=seconds, config=config, out=out, device=device, progress=progress,
                          force=force, figures=figures)
