"""Experiment 1 of the paper (section 4.1): accuracy as a function of the DoF, PANDA 2-5 DoF.

For each DoF k, independent training and test trajectories (:meth:`ExperimentConfig.datasets
<i2f_tutorial.experiments.profiles.ExperimentConfig.datasets>` with the profile's seeds; the
paper: 100 s at 100 Hz, 1 Hz cut-off, 0.01 N·m noise) of the robot with its first k joints
active (the PANDA by name, or any URDF robot, see :class:`~i2f_tutorial.experiments.RobotSpec`);
the configured estimators (the paper's SE_FD, SE and GIP by default) are trained on the first
and scored on the second (:meth:`Experiment.score_setting <i2f_tutorial.experiments.base.Experiment.score_setting>`).

``results.json`` schema (keys are strings; ``<k>`` is a DoF, ``<est>`` a configured estimator,
``<inv>`` one of them that learns the inverse dynamics: ``se``, ``gip`` by default)::

    {
      "rmse":          {"<inv>": {"<k>": RMSE in N·m vs the noise-free test torques, pooled over joints}},
      "rmse_measured": {"<inv>": {"<k>": the same vs the measured (noisy) test torques}},
      "rmse_per_joint":{"<inv>": {"<k>": [one RMSE per joint]}},
      "paper_rmse":    PAPER_TABLE1 (the paper's Table 1, same layout as "rmse"),
      "acc_error": {"<est>": {"<k>": {"median", "p90": of |q̈̂ − q̈| pooled over samples and joints (rad/s²),
                                      "median_per_joint", "p90_per_joint": lists of k,
                                      "not_pd", "singular": test samples whose B̂ is not positive definite /
                                                numerically singular (None for a forward estimator such as
                                                se_fd: it has no B̂),
                                      "max_asymmetry"}}},
      "acc_error_clean": {"<est>": {"<k>": {"median", "p90", ...}}}: the same with the noise-free test
                     torques as input (if config.clean_torques), separating model error from torque noise,
      "noise_floor": {"<k>": {"median", "p90", ...}}: the same statistics for the exact model fed with the
                     measured torques (the error the torque noise alone causes),
      "timing": {"<k>": {"wall_s", "phases_s": {"data", "save", "floor"},
                          "<est>": {"fit_s", "predict_s", "hyperparameters_s", "posterior_s" (per joint),
                                   "predict_phases_s"}}}  (seconds; see Experiment.timing),
      "experiment", "profile", "key", "config", "version", "wall_s_this_call", "wall_s_total",
      "integrity": {"files": {"errors.npz": its SHA-256}, "sha256": of this file (see experiments.cache)}
    }

``errors.npz`` holds the ``(T, k)`` error modules as ``"<est>_<k>"`` and the noise floor's as
``"floor_<k>"``; ``figures/error_distribution.png`` is the paper's figure 2.
"""
from __future__ import annotations

import numbers
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..book import md_table
from ..estimators import labels
from .base import Experiment, register_experiment
from .profiles import ExperimentConfig, Profile, as_list
from .runner import ExperimentRun

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..robots import Robot

__all__ = ["PAPER_TABLE1", "DofSweep", "DOF_SWEEP", "run", "rmse_table", "rmse_rows"]

#: Table 1 of Dalla Libera et al., "Forward Dynamics Estimation from Data-Driven Inverse Dynamics
#: Learning", IFAC 2023: inverse-dynamics RMSE (N·m) of the SE and GIP models per DoF of the PANDA.
PAPER_TABLE1 = {
    "se": {2: 0.0101, 3: 0.0347, 4: 0.2282, 5: 0.2636},
    "gip": {2: 0.0016, 3: 0.0088, 4: 0.0465, 5: 0.0413},
}


class DofSweep(Experiment):
    """The DoF sweep: one setting per number of active joints (paper figure 2, table 1)."""

    name = "dof_sweep"
    setting_name = "dof"
    setting_flag = "--dof"
    setting_type = int
    help = "PANDA, accuracy vs DoF (paper figure 2, table 1)"
    description = ("PANDA (or the configured robot) with 2..5 active joints: acceleration errors of the configured "
                   "estimators (SE_FD, SE and GIP by default) and the inverse-dynamics torque RMSEs.")

    def normalize(self, setting: Any) -> int:
        """A DoF as an int (``3.0 -> 3``).

        Raises:
            ValueError: not an integral number.
        """
        if isinstance(setting, (bool, str)) or not float(setting).is_integer():
            raise ValueError(f"DoFs must be integers, got {setting!r}")
        return int(setting)

    def validate(self, cfg: ExperimentConfig) -> None:
        """The base checks, and every DoF one the robot can have active (PANDA: 1..7).

        Raises:
            ValueError: a DoF the robot cannot have, or a base check.
        """
        super().validate(cfg)
        choices = cfg.robot_spec.dof_choices()
        for k in cfg.settings:
            if not isinstance(k, numbers.Integral) or isinstance(k, bool) or k not in choices:
                raise ValueError(f"DoFs of {cfg.robot_spec.label} must be integers in {min(choices)}..{max(choices)}, "
                                 f"got {k!r}")

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """More DoF, more and larger fits: the DoF itself."""
        return float(setting)

    def robot(self, cfg: ExperimentConfig, setting: Any = None) -> "Robot":
        """The robot with its first ``setting`` joints active (``robots.load("panda", dof=k)`` for the PANDA)."""
        return cfg.robot_spec.load(dof=None if setting is None else int(setting))

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        inverse = self.inverse_estimators(cfg)
        res = {"rmse": {e: {} for e in inverse}, "rmse_measured": {e: {} for e in inverse},
               "rmse_per_joint": {e: {} for e in inverse},
               "paper_rmse": {k: {str(d): v for d, v in t.items()} for k, t in PAPER_TABLE1.items()},
               "acc_error": {e: {} for e in cfg.estimators}, "acc_error_clean": {e: {} for e in cfg.estimators},
               "noise_floor": {}}
        for dof in cfg.settings:
            key, est = str(dof), per[dof]["estimators"]
            for name in inverse:
                if name in est:
                    for block in ("rmse", "rmse_measured", "rmse_per_joint"):
                        res[block][name][key] = est[name][block]
            for name in cfg.estimators:
                if name in est:
                    e = est[name]
                    res["acc_error"][name][key] = {k: e[k] for k in ("median", "p90", "not_pd", "singular",
                                                                     "max_asymmetry", "median_per_joint", "p90_per_joint")}
                    if "clean" in e:
                        res["acc_error_clean"][name][key] = e["clean"]
            res["noise_floor"][key] = per[dof]["noise_floor"]
        res["timing"] = self.timing(cfg, per)
        return res

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``error_distribution``: the paper's figure 2."""
        from ..plots.results import plot_error_distributions

        return self.draw_figure("error_distribution", plot_error_distributions, errors, results, figsize=(10, 4))

    def plot_seeds(self, results: dict) -> dict[str, "Figure"]:
        """``over_seeds``: every seed's torque RMSE and q̈ error median (noise-free torques)."""
        from .seeds import plot_seeds

        return {"over_seeds": plot_seeds(results, {"rmse": "torque RMSE (N·m)",
                                                   ("acc_error_clean", "median"): "q̈ error median, noise-free τ (rad/s²)",
                                                   ("acc_error", "median"): "q̈ error median, measured τ (rad/s²)"},
                                         setting_label="{} DoF")}

    def summary(self, run: ExperimentRun) -> str:
        """The base lines, the RMSE table and the acceleration-error statistics per estimator and DoF."""
        if run.seed_runs:
            from .seeds import seed_table

            return "\n".join([super().summary(run), seed_table(run.results, "rmse"),
                              seed_table(run.results, ("acc_error_clean", "median"), fmt="{:.3g}")])
        r = run.results
        lines = [super().summary(run), rmse_table(r)]
        for est, per in r["acc_error"].items():
            lines.append(f"  {est:6s} " + "  ".join(f"{k} DoF: median {v['median']:.3g}, p90 {v['p90']:.3g}, "
                                                   f"not PD {v['not_pd']}" for k, v in per.items()))
        return "\n".join(lines)


#: The registered instance (``experiments.EXPERIMENTS["dof_sweep"]``).
DOF_SWEEP = register_experiment(DofSweep())


def run(profile: str | Profile | None = None, *, dofs: Sequence[int] | None = None, **kwargs: Any) -> ExperimentRun:
    """Run (or load from the cache) the DoF sweep (paper section 4.1, figure 2, table 1).

    Args:
        profile: ``"paper"``, ``"smoke"``, a :class:`~i2f_tutorial.experiments.profiles.Profile`,
            or None (``smoke`` under ``I2F_SMOKE=1``, else ``paper``).
        dofs: DoFs to run (default: the profile's, ``(2, 3, 4, 5)`` for ``paper``).
        **kwargs: the other keywords of a run (:class:`~i2f_tutorial.experiments.runner.RunRequest`):
            ``config``, ``estimators``, ``out``, ``device``, ``progress``, ``force``, ``figures``,
            ``workers``, ``seeds``, ``scheduler``, ``knobs``.
    Returns:
        An :class:`~i2f_tutorial.experiments.runner.ExperimentRun`; ``run.results`` follows the
        schema in this module's docstring.
    Raises:
        TypeError: ``dofs`` or ``estimators`` not a list (``dofs=3``: write ``dofs=[3]``).
        ValueError, OSError: see :func:`~i2f_tutorial.experiments.runner.run_experiment`.
    """
    dofs = as_list("dofs", dofs, "[2, 3]")
    return DOF_SWEEP.run(profile, settings=dofs, **kwargs)


def rmse_rows(results: dict) -> tuple[list[str], list[list[str]]]:
    """Markdown table of the torque RMSEs, ours beside the paper's Table 1 with the ratio ours/paper.

    Args:
        results: ``run.results`` of the DoF sweep (one row group per estimator in ``results["rmse"]``;
            the paper's rows where Table 1 has the estimator).
    Returns:
        ``(header, rows)`` of the table (N·m, vs the noise-free test torques).
    """
    names = list(results["rmse"])
    dofs = sorted({int(k) for name in names for k in results["rmse"][name]})
    text = labels()
    rows = []
    for name in names:
        label = text.get(name, name)
        ours = [results["rmse"][name].get(str(d)) for d in dofs]
        rows.append([label, "ours"] + ["–" if o is None else f"{o:.4f}" for o in ours])
        if name in PAPER_TABLE1:
            paper = [PAPER_TABLE1[name].get(d) for d in dofs]
            rows.append([label, "paper"] + ["–" if p is None else f"{p:.4f}" for p in paper])
            rows.append([label, "ours / paper"] + ["–" if p is None or o is None else f"{o / p:.2f}"
                                                   for o, p in zip(ours, paper)])
    return ["estimator", ""] + [f"{d} DoF" for d in dofs], rows


def rmse_table(results: dict) -> str:
    """:func:`rmse_rows` as a Markdown table (``tables.torque_rmse`` is the same as a :class:`~i2f_tutorial.tables.Table`)."""
    return md_table(*rmse_rows(results))
