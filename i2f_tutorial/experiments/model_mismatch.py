"""Model mismatch: friction, wrong inertial parameters and an unknown payload (beyond the paper).

The paper's simulator matches its rigid-body model exactly. A real robot has friction, its
nominal parameters are off, and it may carry a payload its model does not know. This experiment
records the data on such a robot and compares, on the same data:

* ``prior``: the nominal rigid-body model alone (each body's inertia scaled by a seeded factor
  in ``[0.8, 1.2]``, :meth:`~i2f_tutorial.robots.Robot.perturbed_parameters`; no payload, no friction);
* ``ls``: least-squares identification of the inertial parameters and friction from the data
  (the classic parametric baseline, :class:`~i2f_tutorial.models.RigidBodyLS`);
* ``se``, ``gip``, ``sp``: the GP estimators of the paper (zero mean);
* ``sp_prior``: SP around the nominal rigid-body model (the prior mean is the wrong model);
* ``gip_friction``: GIP with odd velocity terms (:class:`~i2f_tutorial.kernels.GIPFrictionKernel`).

A *setting* is ``"<robot>:<seconds>"``: ``"panda5:30"`` (the PANDA with 5 joints, trained on the
first 30 s) or ``"ur10:10"``. Every estimator is scored as in the paper's experiments
(:func:`~i2f_tutorial.experiments.scoring.score_estimators`): torque RMSE against the noise-free
torques, q̈ error median and 90th percentile from Inverse2Forward, non-PD and singular B̂ counts.

``results.json`` schema (``<e>`` an estimator, ``<r>`` a robot key, ``<s>`` seconds)::

    {"rmse": {"<r>": {"<e>": {"<s>": N·m}}}, "acc_error": {"<r>": {"<e>": {"<s>": {"median", "p90", "not_pd",
     "singular"}}}}, "acc_error_clean": {... "median", "p90"}, "noise_floor": {"<r>": {"<s>": {"median", "p90"}}},
     "friction": {"<r>": {"true": {"viscous", "coulomb"}, "ls": {"<s>": {"viscous", "coulomb"}}}},
     "mismatch": {"<r>": {"mass_factors": [...], "payload_kg", "viscous", "coulomb"}}, "timing", ...bookkeeping}
"""
from __future__ import annotations

import math
import re
import time
from pathlib import Path
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from . import scoring
from .base import Experiment, register_experiment
from .options import ExperimentOptions, check_nonnegative_number
from .profiles import BOOK_KNOBS, ExperimentConfig

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..robots import Robot

__all__ = ["ModelMismatch", "MismatchOptions", "MODEL_MISMATCH", "DEFAULT_OPTIONS", "MISMATCH_ESTIMATORS"]

#: The estimators compared (chapter 7's order).
MISMATCH_ESTIMATORS = ("prior", "ls", "se", "gip", "gip_friction", "sp", "sp_prior")

@dataclass(frozen=True)
class MismatchOptions(ExperimentOptions):
    """The mismatch and its defaults (``ExperimentConfig.options`` overrides any of them).

    Raises:
        ValueError: negative friction, a non-positive payload or a bad perturbation range.
    """

    viscous: float = 0.5              # true viscous friction of every joint, N·m·s/rad
    coulomb: float = 0.8              # true Coulomb friction of every joint, N·m
    payload_kg: float = 1.5           # the payload on the last body (unknown to the prior), kg
    payload_com: tuple = (0.0, 0.0, 0.05)  # its position in the last body's joint frame, m
    perturbation_seed: int = 0        # seed of the nominal model's inertia factors
    perturbation_range: tuple = (0.8, 1.2)  # range of those factors

    def __post_init__(self) -> None:
        for key in ("viscous", "coulomb"):
            check_nonnegative_number(key, getattr(self, key))
        p = self.payload_kg
        if not (isinstance(p, (int, float)) and math.isfinite(p) and p > 0):
            raise ValueError(f"options['payload_kg'] must be a positive mass, got {p!r}")
        lo, hi = self.perturbation_range
        if not 0 < lo <= hi:
            raise ValueError(f"options['perturbation_range'] must be (low, high) with 0 < low <= high, got {(lo, hi)}")


#: The mismatch and its defaults, read-only (:class:`MismatchOptions`).
DEFAULT_OPTIONS: Mapping[str, Any] = MismatchOptions.defaults()

_SETTING = re.compile(r"^(panda([1-7])|ur10):([0-9.]+)$")


def _parse(setting: Any) -> tuple[str, int | None, float]:
    m = _SETTING.match(str(setting).strip().lower())
    if not m:
        raise ValueError(f"a model_mismatch setting is '<robot>:<seconds>' with robot 'panda<dof>' or 'ur10', "
                         f"e.g. 'panda5:30', got {setting!r}")
    seconds = float(m.group(3))
    if not math.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"seconds must be positive, got {setting!r}")
    return ("panda" if m.group(2) else "ur10"), (int(m.group(2)) if m.group(2) else None), seconds


class ModelMismatch(Experiment):
    """The estimators on data of a robot that its rigid-body model does not match."""

    name = "model_mismatch"
    setting_name = "setup"
    setting_flag = "--setups"
    setting_type = str
    help = "model mismatch: friction, wrong inertial parameters and a payload; GPs against the parametric baselines"
    description = ("Records data on a robot with friction and a payload, gives the priors wrong inertial parameters, "
                   "and compares the rigid-body prior, least squares, SE, GIP, GIP with friction, SP and SP with the "
                   "prior as mean against the training seconds.")
    keep_floor_errors = False
    Options = MismatchOptions

    def normalize(self, setting: Any) -> str:
        """``"PANDA5:30.0"`` -> ``"panda5:30"``."""
        robot, dof, seconds = _parse(setting)
        return f"{robot}{dof or ''}:{seconds:g}"

    def label(self, setting: Any) -> str:
        """``"panda5-30"``."""
        return self.normalize(setting).replace(":", "-")

    def validate(self, cfg: ExperimentConfig) -> None:
        """The base checks, the settings' form and seconds, and the options.

        Raises:
            ValueError: a bad setting (seconds beyond the training trajectory), an unknown option,
                negative friction, a non-positive payload or a bad perturbation range.
        """
        super().validate(cfg)
        for s in cfg.settings:
            if _parse(s)[2] > cfg.train_duration + 1e-9:
                raise ValueError(f"setting {s!r}: more seconds than the {cfg.train_duration:g} s training trajectory")

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """No models are saved (the parametric baselines have no file format)."""
        return ()

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """Joints times the cube of the samples, plus the fits' share."""
        robot, dof, seconds = _parse(setting)
        return (dof or 6) * (seconds ** 3 + 3e4)

    def robots(self, cfg: ExperimentConfig, setting: Any) -> tuple["Robot", "Robot", np.ndarray]:
        """``(true robot, nominal robot, inertia factors)`` of a setting.

        The true robot has the options' friction and payload; the nominal one each body's inertia
        scaled by a seeded factor (no friction, no payload).
        """
        from .. import robots

        name, dof, _ = _parse(setting)
        o = self.options(cfg)
        base = robots.load(name, dof=dof)
        true = base.with_friction(viscous=o.viscous, coulomb=o.coulomb).with_payload(o.payload_kg, o.payload_com)
        lo, hi = o.perturbation_range
        w = base.perturbed_parameters(o.perturbation_seed, lo, hi)
        w0 = base.parameters()
        factors = (w.reshape(-1, 10)[:, 0] / w0.reshape(-1, 10)[:, 0])
        return true, base.with_parameters(w), factors

    def compute(self, cfg: ExperimentConfig, setting: Any, context: Any, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Fit every estimator on the first seconds of the mismatched robot's data and score it."""
        report = status if status is not None else (lambda stage: None)
        setup = self.normalize(setting)
        _, _, seconds = _parse(setup)
        t0 = time.perf_counter()
        true, nominal, factors = self.robots(cfg, setup)
        train, test = cfg.datasets(true)
        train = train.first_seconds(seconds)
        phases: dict = {"data": time.perf_counter() - t0}
        fitted, fit_s = scoring.fit_estimators(true, train, cfg, device=device, progress=progress,
                                               on_start=lambda name: report(f"fitting {name}"), nominal_robot=nominal)
        report("scoring")
        numbers, _ = scoring.score_estimators(fitted, test, clean_torques=cfg.clean_torques)
        floor = scoring.error_stats(scoring.noise_floor_errors(true, test))
        o = self.options(cfg)
        out = {self.setting_name: setup, "robot": true.name, "dof": true.dof, "n_train": len(train),
               "estimators": numbers, "fit_s": fit_s, "noise_floor": floor,
               "mismatch": {"mass_factors": factors.tolist(), "payload_kg": float(o.payload_kg),
                            "viscous": float(o.viscous), "coulomb": float(o.coulomb)},
               "phases_s": phases}
        if "ls" in fitted:
            out["ls_friction"] = {"viscous": fitted["ls"].viscous_.tolist(), "coulomb": fitted["ls"].coulomb_.tolist()}
        return out, {}

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        res: dict = {k: {} for k in ("rmse", "acc_error", "acc_error_clean", "noise_floor", "friction", "mismatch",
                                     "timing")}
        for s in cfg.settings:
            key = self.normalize(s)
            p = per[s]
            robot, sec = key.split(":")
            for name, e in p["estimators"].items():
                if "rmse" in e:
                    res["rmse"].setdefault(robot, {}).setdefault(name, {})[sec] = e["rmse"]
                res["acc_error"].setdefault(robot, {}).setdefault(name, {})[sec] = {
                    k: e[k] for k in ("median", "p90", "not_pd", "singular")}
                if "clean" in e:
                    res["acc_error_clean"].setdefault(robot, {}).setdefault(name, {})[sec] = {
                        k: e["clean"][k] for k in ("median", "p90")}
            res["noise_floor"].setdefault(robot, {})[sec] = {k: p["noise_floor"][k] for k in ("median", "p90")}
            res["mismatch"][robot] = p["mismatch"]
            fr = res["friction"].setdefault(robot, {"true": {"viscous": p["mismatch"]["viscous"],
                                                             "coulomb": p["mismatch"]["coulomb"]}, "ls": {}})
            if "ls_friction" in p:
                fr["ls"][sec] = p["ls_friction"]
            res["timing"][key] = {"wall_s": p["wall_s"], "fit_s": p["fit_s"], "phases_s": p["phases_s"]}
        return res

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``model_mismatch``: torque RMSE and q̈ error median against the training seconds, per robot."""
        from ..plots.results import plot_mismatch

        return self.draw_figure("model_mismatch", plot_mismatch, results, figsize=(11, 6.5))


#: The registered instance (``experiments.EXPERIMENTS["model_mismatch"]``).
MODEL_MISMATCH = register_experiment(ModelMismatch(), configs={
    "paper": ExperimentConfig(
        robot="panda", settings=("panda5:10", "panda5:30", "panda5:60", "ur10:10", "ur10:30", "ur10:60"),
        train_duration=60.0, test_duration=50.0, estimators=MISMATCH_ESTIMATORS,
        inverse=dict(n_subset=500, iterations=50, lr=0.1, lbfgs_iterations=40, tolerance=1e-6, seed=0,
                     keep_cholesky=False)),
    # the book: 10 and 30 s of each robot's data, the book's training knobs
    "book": ExperimentConfig(
        robot="panda", settings=("panda5:10", "panda5:30", "ur10:10", "ur10:30"),
        train_duration=30.0, test_duration=30.0, estimators=MISMATCH_ESTIMATORS, inverse=dict(BOOK_KNOBS)),
    "smoke": ExperimentConfig(
        robot="panda", settings=("panda3:2", "panda3:3"), train_duration=3.0, test_duration=2.0,
        estimators=MISMATCH_ESTIMATORS,
        inverse=dict(n_subset=100, iterations=10, lr=0.1, lbfgs_iterations=0, seed=0, keep_cholesky=False)),
})
