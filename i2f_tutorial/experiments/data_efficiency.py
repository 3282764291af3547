"""Experiment 2 of the paper (section 4.2): data efficiency on the UR10.

One training and one independent test trajectory (paper: 100 s each at 100 Hz, 1 Hz
cut-off, 0.01 N·m noise). For each number of seconds s, the configured estimators (the
paper's SE_FD, SE and GIP by default) are trained on the first s seconds of the training
trajectory and scored on the whole test trajectory
(:meth:`Experiment.score_setting <i2f_tutorial.experiments.base.Experiment.score_setting>`).

On the UR10 the wrist torques of such trajectories are about as small as the noise, so the
learned wrist rows of B̂ can be tiny, indefinite or singular: Inverse2Forward then solves by
least squares and counts the samples (``singular``, ``not_pd`` below); nothing is dropped.

``results.json`` schema (``<s>`` a seconds value as a string, ``<est>`` a configured estimator,
``<inv>`` one of them that learns the inverse dynamics: ``se``, ``gip`` by default)::

    {
      "median":   {"<est>": {"<s>": [median of |q̈̂_i − q̈_i| over the test set, one per joint i] (rad/s²)}},
      "p90":      {"<est>": {"<s>": [90th percentiles per joint]}},
      "median_all": {"<est>": {"<s>": median pooled over joints}},
      "median_clean": {"<est>": {"<s>": [per joint]}}: medians with the noise-free test torques as input
                  (if config.clean_torques): model error without the torque noise,
      "median_all_clean": {"<est>": {"<s>": the same pooled over joints}},
      "singular": {"<inv>": {"<s>": test samples with a numerically singular B̂ (least-squares solve)}},
      "not_pd":   {"<inv>": {"<s>": test samples whose B̂ is not positive definite}},
      "rmse":     {"<inv>": {"<s>": [torque RMSE per joint, N·m, vs the noise-free test torques]}},
      "noise_floor": {"median": [per joint], "p90": [per joint]}: the exact model fed with the measured torques,
      "match": {"estimator": "gip", "reference": "se_fd", "reference_seconds": max s,
                "per_joint": [fewest seconds whose GIP median is <= SE_FD's at max s, per joint (None: never)],
                "all_joints": the fewest seconds where that holds for every joint (None: never),
                "pooled": the same for the medians pooled over joints}  (if both estimators ran),
      "paper_seconds_to_match": PAPER_SECONDS_TO_MATCH,
      "timing": {"<s>": {"wall_s", "phases_s": {"data", "save", "floor"},
                          "<est>": {"fit_s", "predict_s", "hyperparameters_s", "posterior_s" (per joint),
                                   "predict_phases_s"}}}  (seconds; see Experiment.timing),
      "experiment", "profile", "key", "config", "version", "wall_s_this_call", "wall_s_total",
      "integrity": {"files": {"errors.npz": its SHA-256}, "sha256": of this file (see experiments.cache)}
    }

``errors.npz`` holds the ``(T, 6)`` error modules as ``"<est>_<s>"``; ``figures/data_efficiency.png``
is the paper's figure 1.
"""
from __future__ import annotations

import math
import numbers
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, NamedTuple, Sequence

import numpy as np

from . import scoring
from .base import Experiment, register_experiment
from .profiles import ExperimentConfig, Profile, as_list
from .runner import ExperimentRun

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..data import Dataset
    from ..robots import Robot

__all__ = ["PAPER_SECONDS_TO_MATCH", "DataEfficiency", "DATA_EFFICIENCY", "run", "seconds_to_match"]

#: Dalla Libera et al., IFAC 2023, section 4.2: "After around only 30s of data the GIP estimators
#: performs like the other estimators after 100s" (figure 1, UR10).
PAPER_SECONDS_TO_MATCH = 30


def _norm_seconds(s: Any) -> int | float:
    if isinstance(s, (bool, str)):
        raise ValueError(f"seconds must be numbers, got {s!r}")
    s = float(s)
    return int(s) if s.is_integer() else s


class _Context(NamedTuple):
    robot: "Robot"
    train: "Dataset"
    test: "Dataset"
    floor: np.ndarray


class DataEfficiency(Experiment):
    """The data-efficiency experiment: one setting per number of seconds of training data (figure 1)."""

    name = "data_efficiency"
    setting_name = "seconds"
    setting_flag = "--seconds"
    setting_type = float
    help = "UR10, accuracy vs seconds of training data (paper figure 1)"
    description = "UR10 trained on the first S seconds of one trajectory, tested on another."
    # the test set, hence the noise floor, is the same for every setting: its statistics suffice
    keep_floor_errors = False
    #: The paper's claim compared by ``results["match"]``: (estimator, reference).
    match = ("gip", "se_fd")

    results_version = 1  # 1: median_all_clean

    def normalize(self, setting: Any) -> int | float:
        """Seconds as a number, integral ones as int (``20.0 -> 20``), so equal settings share files."""
        return _norm_seconds(setting)

    def label(self, setting: Any) -> str:
        """``"s20"``, ``"s2.5"``."""
        return f"s{_norm_seconds(setting):g}"

    def validate(self, cfg: ExperimentConfig) -> None:
        """The base checks, and every seconds value positive and within the training trajectory.

        Raises:
            ValueError: a bad seconds value, or a base check.
        """
        super().validate(cfg)
        for s in cfg.settings:
            if isinstance(s, bool) or not isinstance(s, numbers.Real) or not math.isfinite(s) or s <= 0:
                raise ValueError(f"seconds must be positive numbers, got {s!r}")
            if s > cfg.train_duration + 1e-9:
                raise ValueError(f"seconds {s!r} exceed the training trajectory's {cfg.train_duration:g} s")

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """The smallest and the largest seconds values keep their fitted models (the chapters and
        the ``forward_use`` experiment use both)."""
        return tuple(sorted({min(cfg.settings), max(cfg.settings)}))

    def prepare(self, cfg: ExperimentConfig) -> _Context:
        """The robot, the full training and test sets, and the noise floor on the test set (once)."""
        robot = self.robot(cfg)
        train, test = self.datasets(cfg, robot)
        return _Context(robot, train, test, scoring.noise_floor_errors(robot, test))

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """The posterior's Cholesky grows with the cube of the samples: ``seconds**3`` plus the fits' share."""
        return float(setting) ** 3 + 3e5

    def compute(self, cfg: ExperimentConfig, setting: Any, context: _Context, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Train on the first ``setting`` seconds, score on the whole test set."""
        train = context.train.first_seconds(setting)
        numbers_, arrays = self.score_setting(context.robot, train, context.test, cfg, device=device, progress=progress,
                                              status=status, model_dir=model_dir, floor=context.floor)
        return {self.setting_name: setting, **numbers_}, arrays

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        inverse = self.inverse_estimators(cfg)
        res: dict = {block: {e: {} for e in cfg.estimators}
                     for block in ("median", "p90", "median_all", "median_clean", "median_all_clean")}
        res.update({block: {e: {} for e in inverse} for block in ("singular", "not_pd", "rmse")})
        for s in cfg.settings:
            p = per[s]
            key = f"{s:g}" if isinstance(s, float) else str(s)
            for name, e in p["estimators"].items():
                res["median"][name][key] = e["median_per_joint"]
                res["p90"][name][key] = e["p90_per_joint"]
                res["median_all"][name][key] = e["median"]
                if "clean" in e:
                    res["median_clean"][name][key] = e["clean"]["median_per_joint"]
                    res["median_all_clean"][name][key] = e["clean"]["median"]
                if name in inverse:
                    res["singular"][name][key] = e["singular"]
                    res["not_pd"][name][key] = e["not_pd"]
                    res["rmse"][name][key] = e["rmse_per_joint"]
            res["noise_floor"] = {"median": p["noise_floor"]["median_per_joint"], "p90": p["noise_floor"]["p90_per_joint"]}
        res["timing"] = self.timing(cfg, per)
        estimator, reference = self.match
        if all(res["median"].get(e) for e in (estimator, reference)):
            res["match"] = seconds_to_match(res, estimator, reference)
        res["paper_seconds_to_match"] = PAPER_SECONDS_TO_MATCH
        return res

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``data_efficiency``: the paper's figure 1."""
        from ..plots.results import plot_data_efficiency

        return self.draw_figure("data_efficiency", plot_data_efficiency, results, figsize=(10, 5.5))

    def plot_seeds(self, results: dict) -> dict[str, "Figure"]:
        """``over_seeds``: the q̈ error medians of every seed, with measured and with noise-free torques."""
        from .seeds import plot_seeds

        return {"over_seeds": plot_seeds(results, {"median_all": "q̈ error median, measured τ (rad/s²)",
                                                   "median_all_clean": "q̈ error median, noise-free τ (rad/s²)"},
                                         setting_label="{} s of data")}

    def summary(self, run: ExperimentRun) -> str:
        """The base lines, the medians per joint, the singular counts and the match."""
        if run.seed_runs:
            from .seeds import seed_table

            return "\n".join([super().summary(run), seed_table(run.results, "median_all_clean", fmt="{:.3g}")])
        import json

        r = run.results
        lines = [super().summary(run)]
        for est, per in r["median"].items():
            lines.append(f"  {est:6s} median per joint: " + "; ".join(
                f"{k} s: " + ", ".join(f"{x:.3g}" for x in v) for k, v in per.items()))
        lines.append(f"  singular B̂: {json.dumps(r['singular'])}")
        if "match" in r:
            m = r["match"]
            lines.append(f"  {m['estimator']} matches {m['reference']}@{m['reference_seconds']} s with: {m}")
        return "\n".join(lines)


#: The registered instance (``experiments.EXPERIMENTS["data_efficiency"]``).
DATA_EFFICIENCY = register_experiment(DataEfficiency())


def run(profile: str | Profile | None = None, *, seconds: Sequence[float] | None = None, **kwargs: Any) -> ExperimentRun:
    """Run (or load from the cache) the data-efficiency experiment (paper section 4.2, figure 1).

    Args:
        profile: ``"paper"``, ``"smoke"``, a :class:`~i2f_tutorial.experiments.profiles.Profile`,
            or None (``smoke`` under ``I2F_SMOKE=1``, else ``paper``).
        seconds: seconds of training data to sweep (default: the profile's, 10, 20, ..., 100 for ``paper``).
        **kwargs: the other keywords of a run (:class:`~i2f_tutorial.experiments.runner.RunRequest`):
            ``config``, ``estimators``, ``out``, ``device``, ``progress``, ``force``, ``figures``,
            ``workers``, ``seeds``, ``scheduler``, ``knobs``.
    Returns:
        An :class:`~i2f_tutorial.experiments.runner.ExperimentRun`; the fitted models of the
        largest seconds value are saved (``run.load_model``).
    Raises:
        TypeError: ``seconds`` or ``estimators`` not a list (``seconds=30``: write ``seconds=[30]``).
        ValueError, OSError: see :func:`~i2f_tutorial.experiments.runner.run_experiment`.
    """
    seconds = as_list("seconds", seconds, "[10, 20]")
    return DATA_EFFICIENCY.run(profile, settings=seconds, **kwargs)


def seconds_to_match(results: dict, estimator: str = "gip", reference: str = "se_fd",
                     at: float | None = None) -> dict:
    """Fewest seconds of data with which ``estimator`` matches ``reference`` trained on ``at`` seconds.

    "Matches" means a median error module no larger than the reference's, per joint, for all
    joints at once, and for the medians pooled over joints.

    Args:
        results: ``run.results`` of the data-efficiency experiment.
        estimator, reference: estimator names. at: the reference's seconds (default: the largest).
    Returns:
        dict with ``per_joint`` (list, None where never matched), ``all_joints``, ``pooled``,
        ``reference_seconds``, ``estimator``, ``reference``.
    Raises:
        ValueError: ``estimator`` or ``reference`` not in the results, or no reference result at ``at``.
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

    def first(pred: Callable[[str], bool]) -> int | float | None:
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
