"""When data is plentiful: accuracy and cost against the number of training samples (beyond the paper).

The paper stops at N = 10,000 samples (100 s at 100 Hz), the size an exact GP's O(N^3) Cholesky
allows. A robot logging at 100 Hz for an hour has 360,000. This experiment trains the
inverse-dynamics estimators on the first N samples of one long trajectory of the 3-DoF PANDA,
N from 10^3 upward, and scores them on the usual independent test trajectory
(:func:`~i2f_tutorial.experiments.scoring.score_estimators`: torque RMSE against the noise-free
torques, Inverse2Forward's q̈ error). Each estimator's ``method``
(:attr:`~i2f_tutorial.models.TrainingConfig.method`) decides which N it is fitted at:

* ``"exact"`` (``gip``, ``se``: one N x N Cholesky per joint, eq. 4) up to ``exact_max`` samples;
* ``"weight_space"`` (``gip_ws``: the same posterior in GIP's explicit feature space, memory
  independent of N) at every N;
* ``"inducing"`` / ``"svgp"`` (``se_sgpr``: SGPR's posterior on inducing inputs) from
  ``sparse_min`` samples on (below, the exact posterior is cheap).

Hyperparameters come from the same ``n_subset`` rows at every N (the models' rule), so what
grows is the posterior. A *setting* is N, an integer; the training trajectory is
``train_duration`` long, so N <= ``train_duration * rate``. Models are not saved (at 10^6
samples a GIP model in weight space keeps its 10^6 training rows).

``results.json`` schema (``<e>`` an estimator, ``<N>`` a setting)::

    {"rmse": {"<e>": {"<N>": N·m}}, "acc_error": {"<e>": {"<N>": {"median", "p90", "not_pd", "singular"}}},
     "acc_error_clean": {"<e>": {"<N>": {"median", "p90"}}}, "fit_s": {"<e>": {"<N>": s}},
     "methods": {"<e>": method}, "paper_n": 10000, "noise_floor": {"<N>": {"median", "p90"}},
     "timing", ...bookkeeping}

Run it with ``python -m i2f_tutorial.experiments large-data --profile paper`` (N = 10^3, 10^4, 10^5
and 10^6; see the README for its time on 2 cores) or choose N with ``--samples 1000 30000``. ``benchmarks/bench_large_data.py`` measures the same fits' peak memory,
each in its own process.
"""
from __future__ import annotations

import numbers
from pathlib import Path
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from . import scoring
from .base import Experiment, register_experiment
from .options import ExperimentOptions, check_positive_int
from .profiles import PAPER_DOF_KNOBS, ExperimentConfig

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..data import Dataset
    from ..robots import Robot

__all__ = ["LargeData", "LargeDataOptions", "LARGE_DATA", "DEFAULT_OPTIONS", "LARGE_DATA_ESTIMATORS", "PAPER_N", "fitted_at"]

#: The estimators compared: GIP exact and in weight space, SE exact and with inducing points.
LARGE_DATA_ESTIMATORS = ("gip", "gip_ws", "se", "se_sgpr")

#: The paper's training-set size (100 s at 100 Hz), marked in the figures.
PAPER_N = 10_000

@dataclass(frozen=True)
class LargeDataOptions(ExperimentOptions):
    """The options and their defaults (``ExperimentConfig.options`` overrides any of them).

    Raises:
        ValueError: a bound that is not a positive integer (the DoF is checked against the robot by
            :meth:`LargeData.validate`).
    """

    dof: int = 3               # active joints of the robot
    exact_max: int = 10_000    # largest N an exact ("exact" method) estimator is fitted at
    sparse_min: int = 10_000   # smallest N a sparse ("inducing" / "svgp" method) estimator is fitted at

    def __post_init__(self) -> None:
        for key in ("exact_max", "sparse_min"):
            check_positive_int(key, getattr(self, key))


#: The options and their defaults, read-only (:class:`LargeDataOptions`).
DEFAULT_OPTIONS: Mapping[str, Any] = LargeDataOptions.defaults()

_SPARSE = ("inducing", "svgp")


def _method(cfg: ExperimentConfig, name: str) -> str:
    """The posterior method estimator ``name`` trains with under ``cfg`` ("exact" for a parametric one)."""
    return scoring.effective_knobs(cfg.replace(estimators=(name,)))[name].get("method", "exact")


def fitted_at(cfg: ExperimentConfig, name: str, n: int) -> bool:
    """Whether estimator ``name`` is fitted at N = ``n`` samples under ``cfg`` (its method's range,
    :data:`DEFAULT_OPTIONS`)."""
    o = LargeDataOptions.of("large_data", cfg.options)
    method = _method(cfg, name)
    if method == "exact":
        return n <= o.exact_max
    if method in _SPARSE:
        return n >= o.sparse_min
    return True


class LargeData(Experiment):
    """Accuracy and fit time against the training-set size N, past the paper's 10,000 samples."""

    name = "large_data"
    setting_name = "n"
    setting_flag = "--samples"
    setting_type = int
    help = "accuracy and fit time against the number of training samples, 10^3 to 10^6 (beyond the paper)"
    description = ("Trains GIP (exact and in weight space) and SE (exact and with inducing points) on the first N "
                   "samples of one long trajectory of the 3-DoF PANDA and scores them on an independent test "
                   "trajectory: torque RMSE, q̈ error and fit time against N.")
    keep_floor_errors = False
    Options = LargeDataOptions

    def normalize(self, setting: Any) -> int:
        """N as an int (``1e4 -> 10000``).

        Raises:
            ValueError: not an integral number.
        """
        if isinstance(setting, (bool, str)) or not float(setting).is_integer():
            raise ValueError(f"a large_data setting is a number of training samples (an integer), got {setting!r}")
        return int(setting)

    def validate(self, cfg: ExperimentConfig) -> None:
        """The base checks, the options, and every N within the training trajectory.

        Raises:
            ValueError: an unknown option, a bad DoF or bound, an N below ``min_samples`` or past
                ``train_duration * rate``, or an N at which no configured estimator is fitted.
        """
        super().validate(cfg)
        o = self.options(cfg)
        choices = cfg.robot_spec.dof_choices()
        if not isinstance(o.dof, numbers.Integral) or isinstance(o.dof, bool) or o.dof not in choices:
            raise ValueError(f"options['dof'] must be an integer in {min(choices)}..{max(choices)}, got {o.dof!r}")
        n_max = int(round(cfg.train_duration * cfg.rate))
        for n in cfg.settings:
            if not isinstance(n, numbers.Integral) or isinstance(n, bool) or not 10 <= n <= n_max:
                raise ValueError(f"large_data settings are sample counts in 10..{n_max:,} (train_duration "
                                 f"{cfg.train_duration:g} s at {cfg.rate:g} Hz), got {n!r}")
            if not any(fitted_at(cfg, e, n) for e in cfg.estimators):
                raise ValueError(f"no configured estimator is fitted at N = {n:,}: exact ones up to exact_max = "
                                 f"{o.exact_max:,}, sparse ones from sparse_min = {o.sparse_min:,}; "
                                 f"estimators {cfg.estimators}")

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """No models are saved (a large-N model keeps its training rows)."""
        return ()

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """The samples: every posterior here costs at least O(N)."""
        return float(setting)

    def robot(self, cfg: ExperimentConfig, setting: Any = None) -> "Robot":
        """The robot with its first ``options['dof']`` joints active."""
        return cfg.robot_spec.load(dof=int(self.options(cfg).dof))

    def datasets(self, cfg: ExperimentConfig, robot: "Robot", setting: Any = None,
                 context: Any = None) -> tuple["Dataset", "Dataset"]:
        """The first N = ``setting`` samples of the training trajectory, and the test trajectory."""
        train, test = cfg.datasets(robot)
        return train.subset(slice(0, self.normalize(setting))), test

    def compute(self, cfg: ExperimentConfig, setting: Any, context: Any, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """:meth:`Experiment.compute <i2f_tutorial.experiments.Experiment.compute>` with the estimators whose
        method suits N = ``setting`` (:func:`fitted_at`); no error arrays are kept."""
        n = self.normalize(setting)
        sub = cfg.replace(estimators=tuple(e for e in cfg.estimators if fitted_at(cfg, e, n)))
        numbers_, _ = super().compute(sub, n, context, device=device, progress=progress, status=status, model_dir=None)
        return numbers_, {}

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        res: dict = {"rmse": {}, "acc_error": {}, "acc_error_clean": {}, "fit_s": {}, "noise_floor": {},
                     "methods": {e: _method(cfg, e) for e in cfg.estimators}, "paper_n": PAPER_N,
                     "dof": int(self.options(cfg).dof)}
        for n in sorted(cfg.settings):
            key, p = str(n), per[n]
            for name, e in p["estimators"].items():
                if "rmse" in e:
                    res["rmse"].setdefault(name, {})[key] = e["rmse"]
                res["acc_error"].setdefault(name, {})[key] = {k: e[k] for k in ("median", "p90", "not_pd", "singular")}
                if "clean" in e:
                    res["acc_error_clean"].setdefault(name, {})[key] = {k: e["clean"][k] for k in ("median", "p90")}
                res["fit_s"].setdefault(name, {})[key] = p["fit_s"][name]
            res["noise_floor"][key] = {k: p["noise_floor"][k] for k in ("median", "p90")}
        res["timing"] = self.timing(cfg, per)
        return res

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``large_data``: torque RMSE, q̈ error median and fit time against N."""
        from ..plots.results import plot_large_data

        return self.draw_figure("large_data", plot_large_data, results, figsize=(12, 3.8))

    def summary(self, run: Any) -> str:
        """The base lines and one line per estimator: torque RMSE and fit time at each N."""
        r = run.results
        lines = [super().summary(run)]
        for e, per in r["rmse"].items():
            lines.append(f"  {e:8s} " + "  ".join(f"N={int(k):,}: {v:.4f} N·m in {r['fit_s'][e][k]:.0f} s"
                                                  for k, v in sorted(per.items(), key=lambda kv: int(kv[0]))))
        return "\n".join(lines)


#: The registered instance (``experiments.EXPERIMENTS["large_data"]``).
LARGE_DATA = register_experiment(LargeData(), configs={
    # the DoF sweep's knobs (hyperparameters on 1,000 rows); one decade per setting, 10 s to 10,000 s of data
    "paper": ExperimentConfig(robot="panda", settings=(1_000, 10_000, 100_000, 1_000_000),
                              train_duration=10_000.0, test_duration=30.0, estimators=LARGE_DATA_ESTIMATORS,
                              inverse=PAPER_DOF_KNOBS, test_stride=3),
    # the book: to 10^5 samples (1,000 s of data), the exact GPs to 3,000, the same knobs
    "book": ExperimentConfig(robot="panda", settings=(1_000, 3_000, 100_000),
                             train_duration=1_000.0, test_duration=30.0, estimators=LARGE_DATA_ESTIMATORS,
                             inverse=PAPER_DOF_KNOBS, test_stride=3, options={"exact_max": 3_000}),
    "smoke": ExperimentConfig(robot="panda", settings=(300, 1_000, 3_000), train_duration=30.0, test_duration=3.0,
                              estimators=LARGE_DATA_ESTIMATORS, options={"exact_max": 1_000, "sparse_min": 1_000},
                              inverse=dict(n_subset=100, iterations=10, lbfgs_iterations=0, seed=0,
                                           keep_cholesky=False)),
})
