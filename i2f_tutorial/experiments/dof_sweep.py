"""Experiment 1 of the paper (section 4.1): accuracy as a function of the DoF, PANDA 2-5 DoF.

For each DoF k, independent training and test trajectories (:func:`~i2f_tutorial.data.simulate`
with the profile's seeds; the paper: 100 s at 100 Hz, 1 Hz cut-off, 0.01 N·m noise) of the
PANDA with its first k joints active; the three estimators SE_FD, SE and GIP
(:mod:`~i2f_tutorial.experiments.estimators`) are trained on the first and scored on the second.

``results.json`` schema (keys are strings; ``<k>`` is a DoF, ``<est>`` one of ``se_fd``, ``se``, ``gip``)::

    {
      "rmse":          {"se" | "gip": {"<k>": RMSE in N·m vs the noise-free test torques, pooled over joints}},
      "rmse_measured": {"se" | "gip": {"<k>": the same vs the measured (noisy) test torques}},
      "rmse_per_joint":{"se" | "gip": {"<k>": [one RMSE per joint]}},
      "paper_rmse":    PAPER_TABLE1 (the paper's Table 1, same layout as "rmse"),
      "acc_error": {"<est>": {"<k>": {"median", "p90": of |q̈̂ − q̈| pooled over samples and joints (rad/s²),
                                      "median_per_joint", "p90_per_joint": lists of k,
                                      "not_pd", "singular": test samples whose B̂ is not positive definite /
                                                numerically singular (None for se_fd: it has no B̂),
                                      "max_asymmetry"}}},
      "acc_error_clean": {"<est>": {"<k>": {"median", "p90", ...}}}: the same with the noise-free test
                     torques as input (if config.clean_torques), separating model error from torque noise,
      "noise_floor": {"<k>": {"median", "p90", ...}}: the same statistics for the exact model fed with the
                     measured torques (the error the torque noise alone causes),
      "timing": {"<k>": {"wall_s", "<est>": {"fit_s", "predict_s"}}},
      "experiment", "profile", "key", "config", "version", "wall_s_this_call", "wall_s_total"
    }

``errors.npz`` holds the ``(T, k)`` error modules as ``"<est>_<k>"`` and the noise floor's as
``"floor_<k>"``; ``figures/error_distribution.png`` is the paper's figure 2.
"""
from __future__ import annotations

import numpy as np

from .. import data, robots
from .estimators import ESTIMATORS, fit_estimators, noise_floor_errors, score_estimators
from .profiles import ExperimentConfig
from .runner import ExperimentRun, ExperimentSpec, run_experiment, save_model

__all__ = ["PAPER_TABLE1", "run", "SPEC", "rmse_table", "datasets"]

#: Table 1 of Dalla Libera et al., "Forward Dynamics Estimation from Data-Driven Inverse Dynamics
#: Learning", IFAC 2023: inverse-dynamics RMSE (N·m) of the SE and GIP models per DoF of the PANDA.
PAPER_TABLE1 = {
    "se": {2: 0.0101, 3: 0.0347, 4: 0.2282, 5: 0.2636},
    "gip": {2: 0.0016, 3: 0.0088, 4: 0.0465, 5: 0.0413},
}


def _validate(cfg: ExperimentConfig) -> None:
    if cfg.robot not in robots.ROBOTS:
        raise ValueError(f"unknown robot {cfg.robot!r}; expected one of {robots.ROBOTS}")
    if cfg.robot != "panda":
        raise ValueError(f"the DoF sweep needs a robot with a variable number of active joints ('panda'), got {cfg.robot!r}")
    if not cfg.settings:
        raise ValueError("settings (the DoFs) must not be empty")
    for k in cfg.settings:
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or not 1 <= k <= 7:
            raise ValueError(f"DoFs must be integers in 1..7, got {k!r}")
    if len(set(cfg.settings)) != len(cfg.settings):
        raise ValueError(f"DoFs must be distinct, got {cfg.settings}")
    _validate_data(cfg)


def _validate_data(cfg: ExperimentConfig) -> None:
    for name in ("train_duration", "test_duration", "rate", "cutoff"):
        v = getattr(cfg, name)
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    if cfg.train_seed == cfg.test_seed:
        raise ValueError(f"train_seed and test_seed must differ (independent test data), both are {cfg.train_seed}")
    if not isinstance(cfg.test_stride, (int, np.integer)) or cfg.test_stride < 1:
        raise ValueError(f"test_stride must be a positive integer, got {cfg.test_stride!r}")


def datasets(cfg: ExperimentConfig, robot):
    """The training and test data sets of an experiment (as the runner builds them).

    Args:
        cfg: an :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig` (e.g. ``run.config``).
        robot: the robot (e.g. ``robots.load("panda", dof=3)``).
    Returns:
        ``(train, test)`` :class:`~i2f_tutorial.data.Dataset` objects: ``cfg.train_duration`` and
        ``cfg.test_duration`` seconds from the seeds ``cfg.train_seed`` and ``cfg.test_seed``
        (the test set thinned by ``cfg.test_stride``).
    """
    kw = dict(rate=cfg.rate, cutoff=cfg.cutoff, noise_std=cfg.noise_std, amplitude=cfg.amplitude)
    train = data.simulate(robot, cfg.train_duration, seed=cfg.train_seed, **kw)
    test = data.simulate(robot, cfg.test_duration, seed=cfg.test_seed, **kw)
    if cfg.test_stride > 1:
        test = test.subset(slice(None, None, cfg.test_stride))
    return train, test


def _norm_dof(d):
    if isinstance(d, (bool, str)) or not float(d).is_integer():
        raise ValueError(f"DoFs must be integers, got {d!r}")
    return int(d)


def _robot(cfg, dof):
    return robots.load(cfg.robot, dof=int(dof))


def _compute(cfg, dof, context, device, progress, model_dir):
    robot = _robot(cfg, dof)
    train, test = datasets(cfg, robot)
    fitted, fit_s = fit_estimators(robot, train, cfg, device=device, progress=progress["models"],
                                   on_start=lambda name: progress["status"](f"fitting {name}"))
    progress["status"]("scoring")
    numbers, errors = score_estimators(fitted, test, clean_torques=cfg.clean_torques)
    if model_dir is not None:
        for name, m in fitted.items():
            save_model(m, model_dir / f"{name}.pt")
    floor = noise_floor_errors(robot, test)
    from .estimators import error_stats

    out = {"dof": int(dof), "n_train": len(train), "n_test": len(test), "estimators": numbers,
           "noise_floor": error_stats(floor), "fit_s": fit_s}
    arrays = {name: err.astype(np.float32) for name, err in errors.items()}
    arrays["floor"] = floor.astype(np.float32)
    return out, arrays


def _assemble(cfg, per: dict) -> dict:
    res = {"rmse": {"se": {}, "gip": {}}, "rmse_measured": {"se": {}, "gip": {}}, "rmse_per_joint": {"se": {}, "gip": {}},
           "paper_rmse": {k: {str(d): v for d, v in t.items()} for k, t in PAPER_TABLE1.items()},
           "acc_error": {e: {} for e in ESTIMATORS}, "acc_error_clean": {e: {} for e in ESTIMATORS},
           "noise_floor": {}, "timing": {}}
    for dof in cfg.settings:
        p = per[dof]
        key = str(dof)
        est = p["estimators"]
        for name in ("se", "gip"):
            if name in est:
                res["rmse"][name][key] = est[name]["rmse"]
                res["rmse_measured"][name][key] = est[name]["rmse_measured"]
                res["rmse_per_joint"][name][key] = est[name]["rmse_per_joint"]
        for name in ESTIMATORS:
            if name in est:
                e = est[name]
                res["acc_error"][name][key] = {k: e[k] for k in ("median", "p90", "not_pd", "singular", "max_asymmetry",
                                                                 "median_per_joint", "p90_per_joint")}
                if "clean" in e:
                    res["acc_error_clean"][name][key] = e["clean"]
        res["noise_floor"][key] = p["noise_floor"]
        res["timing"][key] = {"wall_s": p["wall_s"], **{n: {"fit_s": p["fit_s"][n], "predict_s": est[n]["predict_s"]}
                                                        for n in est}}
    return res


def _plot(results, errors):
    from matplotlib.figure import Figure

    from .plots import plot_error_distributions

    fig = Figure(figsize=(10, 4), layout="constrained")
    plot_error_distributions(errors, results, fig=fig)
    return {"error_distribution": fig}


SPEC = ExperimentSpec(
    name="dof_sweep",
    label=lambda dof: f"dof{int(dof)}",
    validate=_validate,
    robot=_robot,
    prepare=lambda cfg: {},
    compute=_compute,
    assemble=_assemble,
    plot=_plot,
    model_settings=lambda cfg: tuple(cfg.settings),
    normalize=_norm_dof,
)


def run(profile=None, *, dofs=None, config=None, out=None, device="cpu", progress=True, force=False,
        figures=True) -> ExperimentRun:
    """Run (or load from the cache) the DoF sweep (paper section 4.1, figure 2, table 1).

    Args:
        profile: ``"paper"``, ``"smoke"``, a :class:`~i2f_tutorial.experiments.profiles.Profile`,
            or None (``smoke`` under ``I2F_SMOKE=1``, else ``paper``).
        dofs: DoFs to run (default: the profile's, ``(2, 3, 4, 5)`` for ``paper``).
        config: an :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig` replacing the profile's.
        out: result folder (default: a folder of the cache keyed by the configuration).
        device: ``"cpu"`` or ``"cuda"``. progress: False, True (a bar over the settings) or ``"all"``
            (plus the models' per-joint bars). force: recompute everything.
        figures: write ``figures/error_distribution.png``.
    Returns:
        An :class:`~i2f_tutorial.experiments.runner.ExperimentRun`; ``run.results`` follows the
        schema in this module's docstring.
    """
    return run_experiment(SPEC, profile, settings=dofs, config=config, out=out, device=device, progress=progress,
                          force=force, figures=figures)


def rmse_table(results: dict) -> str:
    """Markdown table of the torque RMSEs, ours beside the paper's Table 1 with the ratio ours/paper.

    Args:
        results: ``run.results`` of the DoF sweep.
    Returns:
        A Markdown table (N·m, vs the noise-free test torques).
    """
    dofs = sorted(int(k) for k in results["rmse"]["se"])
    head = "| kernel | | " + " | ".join(f"{d} DoF" for d in dofs) + " |"
    lines = [head, "|" + "---|" * (len(dofs) + 2)]
    for name, label in (("se", "SE"), ("gip", "GIP")):
        ours = [results["rmse"][name][str(d)] for d in dofs]
        paper = [PAPER_TABLE1[name].get(d) for d in dofs]
        lines.append(f"| {label} | ours | " + " | ".join(f"{v:.4f}" for v in ours) + " |")
        lines.append(f"| {label} | paper | " + " | ".join("–" if p is None else f"{p:.4f}" for p in paper) + " |")
        lines.append(f"| {label} | ours / paper | " + " | ".join("–" if p is None else f"{o / p:.2f}" for o, p in zip(ours, paper)) + " |")
    return "\n".join(lines)
