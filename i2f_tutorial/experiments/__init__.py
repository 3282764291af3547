"""The paper's experiments (section 4), cached, for the notebooks and the shell; open to yours.

Registered experiments (:data:`EXPERIMENTS`, each an :class:`Experiment`):

* ``dof_sweep`` (:func:`run_dof_sweep`, module :mod:`~i2f_tutorial.experiments.dof_sweep`):
  PANDA with 2-5 active joints, figure 2 and table 1 of the paper;
* ``data_efficiency`` (:func:`run_data_efficiency`, module
  :mod:`~i2f_tutorial.experiments.data_efficiency`): UR10 trained on the first 10, 20, ..., 100 s,
  figure 1;
* ``forward_use`` (module :mod:`~i2f_tutorial.experiments.forward_use`): the models of the
  other two in use, k-step prediction, closed-loop simulation and model-predictive control;
* ``uncertainty`` (module :mod:`~i2f_tutorial.experiments.uncertainty`): calibration of the
  uncertainty on q̈ of the same models (Inverse2Forward's delta method, SE_FD's variance).

* ``model_mismatch`` (module :mod:`~i2f_tutorial.experiments.model_mismatch`): data of a robot
  with friction and a payload, priors with wrong inertial parameters; the GP estimators against
  the parametric baselines.
* ``large_data`` (module :mod:`~i2f_tutorial.experiments.large_data`): accuracy and fit time
  against the training-set size, 10^3 samples to 10^6, exact, weight-space and inducing-point
  posteriors.
* ``real_robots`` (module :mod:`~i2f_tutorial.experiments.real_robots`): the estimators on the logs
  of a real UR10 and a real Panda (data efficiency, measured torques and q̈, k-step rollouts).

Both paper experiments also run over seeds (``seeds=range(5)``, CLI ``--seeds``;
:mod:`~i2f_tutorial.experiments.seeds`), each seed on independent trajectories.

``forward_use`` and ``uncertainty`` are :class:`DerivedExperiment` subclasses: they fit nothing
and run on the models of the others (:mod:`~i2f_tutorial.experiments.base`).

Each runs under a named profile (:mod:`~i2f_tutorial.experiments.profiles`: ``paper`` or
``smoke``) on a robot given by name or URDF (:class:`RobotSpec`), compares the estimators of the
library's registry (:mod:`i2f_tutorial.estimators`) that its configuration names, and writes into
a cache folder keyed by the full configuration and ``i2f_tutorial.__version__``
(:mod:`~i2f_tutorial.experiments.cache`): ``results.json`` (the numbers; schemas in the two
experiment modules), ``errors.npz`` (per-sample error modules), ``figures/*.png``, one file per
finished setting (resumable) and the fitted models. A second call with the same configuration
loads instead of recomputing; a damaged cached file (checksums) is reported and recomputed, and
two runs into one folder compute each setting once (per-setting locks). The key includes torch's
thread count (``torch.get_num_threads()``, or 1 when settings are computed side by side in worker
processes: :mod:`~i2f_tutorial.experiments.executors`, the ``paper`` profile's default).
Settings can also be computed on a Dask cluster (``scheduler="local:K"`` or
``"dask://HOST:PORT"``, :func:`parse_scheduler`), every setting one task sealed in the same cache.
:func:`compare_with_reference` shows today's paper-profile numbers beside those the book
showed before the fits were made faster (:mod:`~i2f_tutorial.experiments.reference`).

A new experiment is a subclass of :class:`Experiment` plus :func:`register_experiment` (with its
configurations for the profiles); it then runs with :func:`run` and from the shell::

    python -m i2f_tutorial.experiments dof-sweep --dof 2 3 4 5 --profile paper --out DIR
    python -m i2f_tutorial.experiments data-efficiency --seconds 10 20 30 --profile smoke
    python -m i2f_tutorial.experiments dof-sweep --profile smoke --seeds 0 1 2 --scheduler local:2
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

# isort: off  (importing a module registers its experiment: the paper's order)
from .base import EXPERIMENTS, DerivedExperiment, Experiment, experiment_names, get_experiment, register_experiment
from .cache import cache_root
from .dof_sweep import PAPER_TABLE1, DofSweep, rmse_table
from .dof_sweep import run as run_dof_sweep
from .data_efficiency import PAPER_SECONDS_TO_MATCH, DataEfficiency, seconds_to_match
from .data_efficiency import run as run_data_efficiency
from .forward_use import DEFAULT_OPTIONS as FORWARD_USE_OPTIONS, ForwardUse
from .uncertainty import DEFAULT_OPTIONS as UNCERTAINTY_OPTIONS, Uncertainty
from .model_mismatch import MISMATCH_ESTIMATORS, ModelMismatch
from .large_data import LARGE_DATA_ESTIMATORS, PAPER_N, LargeData
from .real_robots import REAL_ESTIMATORS, RealRobots
# isort: on
from ..plots.real import plot_error_by_distance, plot_real_k_step, plot_real_robots, real_table
from ..plots.results import (plot_by_dof, plot_closed_loop, plot_data_efficiency, plot_error_distributions, plot_k_step, plot_large_data, plot_mismatch,
                    plot_reliability)
from .seeds import PairedComparison, combine_seeds, paired_comparison, plot_seeds, seed_config, seed_table, seed_values
from .profiles import PROFILES, ExperimentConfig, Profile, get_profile, profile_names
from .reference import compare_with_reference, reference_results
from .results import ClosedLoop, ForwardUseResults, KStep, MPC, fit_seconds, merge_results
from .plan import LAGRANGIAN, LAGRANGIAN_KNOBS, BookRun, book_runs, lagrangian_configs, prefetch, reproduce, with_lagrangian
from .robot_spec import RobotSpec
from .runner import ExperimentRun, RunRequest
from .executors import SCHEDULER_FORMS, Executor, parse_scheduler

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

__all__ = [
    "run",
    "merge_results",
    "ForwardUseResults",
    "KStep",
    "ClosedLoop",
    "MPC",
    "fit_seconds",
    "BookRun",
    "LAGRANGIAN",
    "LAGRANGIAN_KNOBS",
    "book_runs",
    "lagrangian_configs",
    "with_lagrangian",
    "prefetch",
    "reproduce",
    "parse_scheduler",
    "SCHEDULER_FORMS",
    "run_dof_sweep",
    "run_data_efficiency",
    "EXPERIMENTS",
    "Experiment",
    "register_experiment",
    "get_experiment",
    "experiment_names",
    "DofSweep",
    "DataEfficiency",
    "ForwardUse",
    "FORWARD_USE_OPTIONS",
    "Uncertainty",
    "UNCERTAINTY_OPTIONS",
    "ModelMismatch",
    "MISMATCH_ESTIMATORS",
    "LargeData",
    "LARGE_DATA_ESTIMATORS",
    "PAPER_N",
    "RealRobots",
    "REAL_ESTIMATORS",
    "plot_real_robots",
    "plot_real_k_step",
    "plot_error_by_distance",
    "real_table",
    "seed_config",
    "combine_seeds",
    "seed_values",
    "seed_table",
    "paired_comparison",
    "PairedComparison",
    "DerivedExperiment",
    "PAPER_TABLE1",
    "PAPER_SECONDS_TO_MATCH",
    "rmse_table",
    "datasets",
    "seconds_to_match",
    "plot_error_distributions",
    "plot_data_efficiency",
    "plot_k_step",
    "plot_closed_loop",
    "plot_by_dof",
    "plot_reliability",
    "plot_seeds",
    "plot_mismatch",
    "plot_large_data",
    "PROFILES",
    "Profile",
    "ExperimentConfig",
    "RobotSpec",
    "get_profile",
    "profile_names",
    "ExperimentRun",
    "RunRequest",
    "Executor",
    "cache_root",
    "compare_with_reference",
    "reference_results",
]


def run(experiment: str | Experiment, profile: str | Profile | None = None, **kwargs: Any) -> ExperimentRun:
    """Run (or load) a registered experiment by name (``-`` also accepted for ``_``).

    Args:
        experiment: a name of :data:`EXPERIMENTS` (``"dof_sweep"``, ``"data-efficiency"``, ...).
        profile: a profile name, a :class:`Profile` or None (see :func:`get_profile`).
        **kwargs: ``settings``, ``config``, ``estimators``, ``out``, ``device``, ``progress``,
            ``force``, ``figures``, ``workers``, ``seeds``, ``scheduler``, ``knobs`` of :meth:`Experiment.run`
            (the fields of :class:`RunRequest`).
    Raises:
        ValueError: an unknown experiment (the message lists the known ones), or a bad argument.
    """
    return get_experiment(experiment).run(profile, **kwargs)


def datasets(cfg: ExperimentConfig, robot: "Robot") -> tuple["Dataset", "Dataset"]:
    """The training and test data sets of an experiment: :meth:`ExperimentConfig.datasets` ``(robot)``."""
    return cfg.datasets(robot)
