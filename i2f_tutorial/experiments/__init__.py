"""The paper's two experiments (section 4), cached, for the notebooks and the shell.

* :func:`run_dof_sweep` (module :mod:`~i2f_tutorial.experiments.dof_sweep`): PANDA with 2-5
  active joints, figure 2 and table 1 of the paper;
* :func:`run_data_efficiency` (module :mod:`~i2f_tutorial.experiments.data_efficiency`): UR10
  trained on the first 10, 20, ..., 100 s, figure 1.

Both run under a named profile (:mod:`~i2f_tutorial.experiments.profiles`: ``paper`` or
``smoke``) and write into a cache folder keyed by the full configuration and
``i2f_tutorial.__version__`` (:mod:`~i2f_tutorial.experiments.cache`): ``results.json`` (the
numbers; schemas in the two experiment modules), ``errors.npz`` (per-sample error modules),
``figures/*.png``, one file per finished setting (resumable) and the fitted models. A second
call with the same configuration loads instead of recomputing.

From the shell::

    python -m i2f_tutorial.experiments dof-sweep --dof 2 3 4 5 --profile paper --out DIR
    python -m i2f_tutorial.experiments data-efficiency --seconds 10 20 30 --profile smoke
"""
from __future__ import annotations

from .cache import cache_root
from .data_efficiency import PAPER_SECONDS_TO_MATCH, seconds_to_match
from .data_efficiency import run as run_data_efficiency
from .dof_sweep import PAPER_TABLE1, datasets, rmse_table
from .dof_sweep import run as run_dof_sweep
from .estimators import ESTIMATORS, LABELS, TEXT_LABELS
from .plots import ESTIMATOR_COLORS, plot_data_efficiency, plot_error_distributions, plot_rollouts
from .profiles import PROFILES, ExperimentConfig, Profile, get_profile, profile_names
from .runner import ExperimentRun

__all__ = [
    "run_dof_sweep",
    "run_data_efficiency",
    "run",
    "EXPERIMENTS",
    "PAPER_TABLE1",
    "PAPER_SECONDS_TO_MATCH",
    "rmse_table",
    "datasets",
    "seconds_to_match",
    "ESTIMATORS",
    "LABELS",
    "TEXT_LABELS",
    "ESTIMATOR_COLORS",
    "plot_error_distributions",
    "plot_data_efficiency",
    "plot_rollouts",
    "PROFILES",
    "Profile",
    "ExperimentConfig",
    "get_profile",
    "profile_names",
    "ExperimentRun",
    "cache_root",
]

#: Experiment names accepted by :func:`run` (and the CLI, with ``-`` for ``_``).
EXPERIMENTS = ("dof_sweep", "data_efficiency")


def run(experiment: str, profile=None, **kwargs) -> ExperimentRun:
    """Run experiment ``"dof_sweep"`` or ``"data_efficiency"`` (``-`` also accepted); see the two runners."""
    key = str(experiment).replace("-", "_")
    if key == "dof_sweep":
        return run_dof_sweep(profile, **kwargs)
    if key == "data_efficiency":
        return run_data_efficiency(profile, **kwargs)
    raise ValueError(f"unknown experiment {experiment!r}; expected one of {EXPERIMENTS}")
