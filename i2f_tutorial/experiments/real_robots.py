"""Real robots: the estimators on the logs of a real UR10 and a real Panda (chapter 8; beyond the paper).

Data efficiency on hardware (the paper's experiment 2): every estimator is trained on the first
``s`` seconds of a log's fixed training split and tested on its final segment
(:func:`i2f_tutorial.real_logs.load_split`: UR10 train ``[0, 78)`` s, test ``[79, 98.8)`` s; Panda
train ``[0, 14)`` s, test ``[15, 21)`` s). A *setting* is ``"<log>:<seconds>"``, ``"ur10:20"`` or
``"panda:7"``. Those test segments **replay** training states (the Panda's trajectory is periodic, the UR10's
second cycle retraces its first), so ``"<log>:novel"`` adds the split whose test states the training data never
visit (:func:`i2f_tutorial.data.novel_split`: a test block and every training sample at least 0.5 standardized
units from all its states). Every signal of both logs passes through the same zero-phase filter (the Panda's
at 5 Hz, the UR10's at 10 Hz), so the forward models' torque inputs and their q̈ reference see the same band.
The robot of both is the example-robot-data model (:func:`~i2f_tutorial.real_logs.nominal_robot`:
the vendor's kinematics and inertia, no payload, no friction); ``prior`` is that model alone and, for
the Panda, ``prior_friction`` adds the friction its makers identified and ``panda_identified`` is their
identified model (Gaz et al. 2019).

Everything is scored against what was *measured* (a real log has no noise-free torques,
:mod:`~i2f_tutorial.experiments.real_scoring`): torque RMSE and nMSE per joint on the test segment;
the q̈ error of Inverse2Forward and of the forward models against the estimated q̈ (``acc``) and, for the UR10,
its logged q̈ (``acc_logged``). An inverse model's ``acc`` is the default call a user makes
(:func:`~i2f_tutorial.inverse2forward.forward_model`: eq. 3 on the joints its training rows say it predicts,
held out for a GP, the kNN fallback or q̈ = 0 on the others; the measure in ``identifiability``), ``acc_all`` the solve on every joint with the
``repair`` option; the inertia floor (:func:`inertia_floor`: each model's torque residual through the nominal
inertia); the non-PD and singular B̂ counts; k-step open-loop prediction of the logged trajectory under the
logged torques; the baselines (training-target mean, zero acceleration, the nominal RNEA/ABA, the nearest
training sample) besides the baseline estimators (``knn``, ``knn_fd``, ``pc_ls``, ``panda_identified``); the
distance of each test state to the nearest training state and each error per distance bin (quartiles of the
distances). An estimator that fails is recorded with its message (``status: "failed"``).

The log files come from ``$I2F_DATA_DIR``, else ``../shared/data`` beside the repository when it
exists (:func:`data_dir`), else the download cache; their hashes are checked, so where they come
from does not enter the cache key.

``results.json`` (``<l>`` a log key, ``<s>`` seconds, ``<e>`` an estimator or baseline)::

    {"settings": {"<l>:<s>": {per-setting record: "estimators", "baselines", "kstep", "distance", ...}},
     "torque_nmse": {"<l>": {"<e>": {"<s>": [per joint]}}}, "acc_nmse": {same}, "acc_all_nmse": {same},
     "acc_median": {"<l>": {"<e>": {"<s>": rad/s²}}}, "identifiability": {"<l>": {"<e>": {"<s>": measure}}},
     "not_pd": {"<l>": {"<e>": {"<s>": count}}}, "failed": {"<l>": {"<e>": {"<s>": message}}},
     "inertia_floor": {"<l>": {"<e>": {"<s>": [per joint]}}} (:func:`inertia_floor` of each inverse model's torques),
     "timing", ...bookkeeping}
"""
from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from ..estimators import get_estimator
from . import real_scoring as rs
from .base import Experiment, register_experiment
from .cache import save_model
from .options import ExperimentOptions, check_positive_int, check_positive_number
from .profiles import BOOK_KNOBS, ExperimentConfig

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..data import Dataset
    from ..robots import Robot

__all__ = ["RealRobots", "RealRobotsOptions", "REAL_ROBOTS", "REAL_ESTIMATORS", "REAL_LOGS", "DEFAULT_OPTIONS",
           "data_dir", "parse_setting", "setting_split", "real_datasets", "inertia_floor"]

#: The estimators compared (``prior_friction`` and ``panda_identified`` run on the Panda only): the paper's
#: (SE, GIP and SE_FD), the rigid-body ones, and the baselines every real-log table carries: k nearest
#: neighbours of either map (``knn``, ``knn_fd``), physically consistent least squares (``pc_ls``), the Panda
#: identified by its makers (``panda_identified``), DeLaN (``delan``, B positive definite by construction) and GIP
#: under a stationary envelope (``gip_env``, bounded off the data).
REAL_ESTIMATORS = ("prior", "prior_friction", "panda_identified", "ls", "pc_ls", "se", "gip", "gip_env", "gip_friction",
                   "sp", "sp_prior", "delan", "knn", "se_fd", "knn_fd")
#: Setting key -> the log's name (:data:`i2f_tutorial.real_logs.LOGS`).
REAL_LOGS = {"ur10": "ur10_picknplace", "panda": "panda_exciting"}
_PANDA_ONLY = ("prior_friction", "panda_identified")
_SETTING = re.compile(r"^(ur10|panda):([0-9.]+|novel)$")


@dataclass(frozen=True)
class RealRobotsOptions(ExperimentOptions):
    """Options of :class:`RealRobots` (``ExperimentConfig.options`` overrides any of them).

    Attributes:
        repair: Inverse2Forward's ``repair`` (:func:`~i2f_tutorial.inverse2forward.forward_dynamics`).
            Default ``"bounded"``: on a real log the learned B̂ is indefinite on most states, and this
            repair changes only those states, never making ``‖q̈‖`` larger than the unrepaired solve
            (fail soft); PD states are solved as learned, and the report counts what was repaired.
            ``False`` is the paper's solve as learned.
        nominal_fallback: with ``repair="bounded"`` or ``"nominal"``, use the log's nominal model's
            inertia (example-robot-data's) where B̂ is not PD (default False: the learned model alone).
        horizons: k-step horizons in s (each rounded to whole samples, at least one: ``0.001`` is one step).
        kstep_starts: start states of the k-step rollouts along the test segment (0: no rollouts).
        train_stride: keep every ``train_stride``-th training sample (the logs are sampled far above
            their bandwidth; 1: all).
        distance_bins: bins of the error-by-distance curves (quantiles of the test distances).
        novel_radius: the novel split's exclusion radius (standardized state units, :func:`i2f_tutorial.data.novel_split`).
        scoring: the version of the per-setting scoring (part of the cache key: raised when a setting's record
            changes, so cached settings are recomputed).
    Raises:
        ValueError: a bad repair, non-positive horizons, a bad stride or bin count.
    """

    repair: Any = "bounded"
    nominal_fallback: bool = False
    horizons: tuple = (0.001, 0.04, 0.1, 0.25, 0.5)
    kstep_starts: int = 40
    train_stride: int = 1
    distance_bins: int = 4
    novel_radius: float = 0.5
    scoring: int = 9  # how a setting is scored: 3 = the default forward_model call (forward selection) beside the solve on every joint; 4 = its held-out check and kNN fallback, SE_FD's q̈-noise floor; 5 = SE_FD serving the joints handed over where it predicts them best; 6 = GIP's kernel guard (SE on the joints GIP predicts worse than the mean held out); 7 = every learned fallback is SE_FD with the experiment's forward knobs; 8 = the Lagrangian models' default call checked held out (LIP and LSE conditioned, DeLaN refitted on each half); 9 = DeLaN's refits skipped where its check in sample hands every joint over

    def __post_init__(self) -> None:
        from ..inverse2forward import REPAIR_METHODS

        if not (isinstance(self.repair, bool) or self.repair in REPAIR_METHODS):
            raise ValueError(f"options['repair'] must be False, True or one of {REPAIR_METHODS}, got {self.repair!r}")
        if not isinstance(self.nominal_fallback, bool) or (self.nominal_fallback and
                                                           self.repair not in ("bounded", "nominal")):
            raise ValueError("options['nominal_fallback'] must be a bool, True only with repair 'bounded' or 'nominal', "
                             f"got {self.nominal_fallback!r} with repair {self.repair!r}")
        if self.repair == "nominal" and not self.nominal_fallback:
            raise ValueError("options['repair'] = 'nominal' needs options['nominal_fallback'] = True (the nominal inertia)")
        if not self.horizons or any(isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h)
                                    or h <= 0 for h in self.horizons):
            raise ValueError(f"options['horizons'] must be positive seconds, got {self.horizons!r}")
        if isinstance(self.kstep_starts, bool) or not isinstance(self.kstep_starts, int) or self.kstep_starts < 0:
            raise ValueError(f"options['kstep_starts'] must be a non-negative integer, got {self.kstep_starts!r}")
        check_positive_int("train_stride", self.train_stride)
        check_positive_int("distance_bins", self.distance_bins)
        check_positive_number("novel_radius", self.novel_radius)


#: The options and their defaults, read-only (:class:`RealRobotsOptions`).
DEFAULT_OPTIONS: Mapping[str, Any] = RealRobotsOptions.defaults()


def data_dir() -> Path | None:
    """Where the logs are read from: ``$I2F_DATA_DIR``, else ``../shared/data`` beside the repository
    (when it holds the logs), else None (the download cache, :func:`i2f_tutorial.real_logs.fetch`)."""
    env = os.environ.get("I2F_DATA_DIR")
    if env:
        return Path(env).expanduser()
    cand = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    return cand if (cand / "ur10-picknplace").is_dir() or (cand / "panda-exciting").is_dir() else None


def parse_setting(setting: Any) -> tuple[str, float]:
    """``"ur10:20"`` -> ``("ur10", 20.0)``; ``"ur10:novel"`` -> ``("ur10", inf)`` (all of the novel split's training data).

    Raises:
        ValueError: not ``"<log>:<seconds>"`` or ``"<log>:novel"`` with a log of :data:`REAL_LOGS` and positive seconds.
    """
    m = _SETTING.match(str(setting).strip().lower())
    if not m:
        raise ValueError(f"a real_robots setting is '<log>:<seconds>' or '<log>:novel' with log one of "
                         f"{sorted(REAL_LOGS)}, e.g. 'ur10:20', got {setting!r}")
    if m.group(2) == "novel":
        return m.group(1), math.inf
    seconds = float(m.group(2))
    if not math.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"seconds must be positive, got {setting!r}")
    return m.group(1), seconds


def setting_split(setting: Any) -> str:
    """The split of a setting (:data:`i2f_tutorial.real_logs.SPLITS`): ``"novel"`` for ``"<log>:novel"`` (test
    states the training data never visit, :func:`i2f_tutorial.data.novel_split`), else ``"replay"`` (the log's
    fixed segments, whose test states retrace training states)."""
    return "novel" if math.isinf(parse_setting(setting)[1]) else "replay"


def real_datasets(setting: Any, *, train_stride: int = 1, novel_radius: float = 0.5) -> tuple["Dataset", "Dataset", dict]:
    """``(train, test, references)`` of a setting: the first seconds of the log's training split (every
    ``train_stride``-th sample; ``"<log>:novel"``: the novel split's whole training set), its test segment, and
    the q̈ to score against (``acc``: estimated; ``acc_logged``: the UR10's logged q̈). q, q̇, τ and q̈ all pass
    through the same zero-phase filter (:func:`i2f_tutorial.real_logs.load`), so a forward model's inputs and its
    reference see the same signal processing.

    Raises:
        ValueError: a bad setting, or more seconds than the training split holds.
    """
    from .. import real_logs

    key, seconds = parse_setting(setting)
    split = setting_split(setting)
    extra = {"radius": novel_radius} if split == "novel" else {}
    train, test = real_logs.load_split(REAL_LOGS[key], data_dir=data_dir(), split=split, **extra)
    if split == "replay":
        if seconds > train.duration + 1e-9:
            raise ValueError(f"setting {setting!r}: the {key} training split holds {train.duration:g} s")
        train = train.first_seconds(seconds)
    train = train.subset(slice(None, None, int(train_stride)))
    refs = {"acc": test.qdd}
    if key == "ur10":
        refs["acc_logged"] = real_logs.load_split(REAL_LOGS[key], data_dir=data_dir(), qdd="logged", split=split,
                                             **extra)[1].qdd
    return train, test, refs


def _excitation(nominal: "Robot", train: "Dataset") -> dict:
    """Per joint, the std over the training data of the nominal inertial torque ``B(q) q̈`` and of the
    measured torque (N·m): how much of the torque the inertia explains, i.e. how well the data can
    determine a learned B̂ (eqs. 7-9 read it off the model's response to q̈)."""
    inertial = np.einsum("tij,tj->ti", nominal.inertia(train.q), train.qdd)
    return {"inertial_std": inertial.std(0).tolist(), "torque_std": train.tau.std(0).tolist()}


def inertia_floor(nominal: "Robot", test: "Dataset", tau_hat: np.ndarray, qdd_ref: np.ndarray) -> list:
    """Per joint, the q̈ nMSE that a torque model's residual alone costs through the nominal inertia:
    ``nMSE(B(q)⁻¹ (τ − τ̂), q̈_ref)``. Inverse2Forward with the *exact* inertia and the model's n̂ would err by
    exactly this much, so a value above 1 says that no Inverse2Forward on torques this good beats q̈ = 0 on that
    joint: the floor is set by the torques the data let a model reach, not by how B̂ was learned."""
    B = nominal.inertia(test.q)
    err = np.linalg.solve(B, (np.asarray(test.tau) - np.asarray(tau_hat))[..., None])[..., 0]
    return rs.nmse_per_joint(err + qdd_ref, qdd_ref)


class RealRobots(Experiment):
    """The estimators on the logs of a real UR10 and a real Panda, against the training seconds."""

    name = "real_robots"
    setting_name = "setup"
    setting_flag = "--setups"
    setting_type = str
    help = "real robots: the estimators on logs of a real UR10 and a real Panda (data efficiency, k-step)"
    description = ("Trains every estimator on the first seconds of a real robot's log and tests it on the log's "
                   "final segment against the measured torques and q̈, with baselines, k-step rollouts and the "
                   "distance of the test states to the training data.")
    keep_floor_errors = False
    Options = RealRobotsOptions
    results_version = 1  # 1: the novel split, acc_all, identifiability, inertia_floor

    def normalize(self, setting: Any) -> str:
        """``"UR10:20.0"`` -> ``"ur10:20"``."""
        key, seconds = parse_setting(setting)
        return f"{key}:novel" if math.isinf(seconds) else f"{key}:{seconds:g}"

    def label(self, setting: Any) -> str:
        """``"ur10-20"``."""
        return self.normalize(setting).replace(":", "-")

    def validate(self, cfg: ExperimentConfig) -> None:
        """The base checks, the settings' form and the options.

        Raises:
            ValueError: a bad setting, an unknown estimator or option.
        """
        super().validate(cfg)
        for s in cfg.settings:
            parse_setting(s)

    def estimators_for(self, cfg: ExperimentConfig, setting: Any) -> tuple[str, ...]:
        """The configured estimators that apply to a setting's log (``prior_friction``: the Panda only)."""
        key, _ = parse_setting(setting)
        return tuple(e for e in cfg.estimators if key == "panda" or e not in _PANDA_ONLY)

    def model_settings(self, cfg: ExperimentConfig) -> tuple:
        """The longest replay setting of each log and every novel one: their models are saved (the chapter loads them)."""
        best: dict = {}
        for s in cfg.settings:
            key, sec = parse_setting(s)
            if math.isinf(sec):
                best[s] = s
            elif key not in best or sec > parse_setting(best[key])[1]:
                best[key] = s
        return tuple(best.values())

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """Joints times the training samples' cube, plus the rollouts' share."""
        key, seconds = parse_setting(setting)
        rate = 125.0 if key == "ur10" else 200.0
        seconds = min(seconds, 59.0 if key == "ur10" else 15.0)  # the novel split's training sets: 58.6 s and 14.8 s
        n = seconds * rate / self.options(cfg).train_stride
        return (6 if key == "ur10" else 7) * (n ** 3 / 1e6 + 3e3)

    def robot(self, cfg: ExperimentConfig, setting: Any = None) -> "Robot":
        """The nominal model of the setting's robot (default: the UR10's)."""
        from .. import real_logs

        key = "ur10" if setting is None else parse_setting(setting)[0]
        return real_logs.nominal_robot(REAL_LOGS[key])

    def compute(self, cfg: ExperimentConfig, setting: Any, context: Any, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """Fit every estimator on the setting's training seconds and score it on the test segment."""
        t0 = time.perf_counter()
        o, setup = self.options(cfg), self.normalize(setting)
        report = status or (lambda stage: None)
        nominal = self.robot(cfg, setup)
        train, test, refs = real_datasets(setup, train_stride=o.train_stride, novel_radius=o.novel_radius)
        scored = test.subset(slice(None, None, cfg.test_stride)) if cfg.test_stride > 1 else test
        refs_scored = {k: v[::cfg.test_stride] for k, v in refs.items()}
        dist = rs.state_distance(train, scored)
        edges = np.unique(np.quantile(dist, np.linspace(0, 1, o.distance_bins + 1)))
        edges = edges if len(edges) > 1 else np.array([edges[0], edges[0] + 1.0])
        phases: dict = {"data": time.perf_counter() - t0}
        base = rs.baselines(nominal, train, scored, refs_scored, distance=dist, edges=edges)
        fitted, numbers = {}, {}
        fallback = nominal if o.nominal_fallback else None
        # every learned fallback of the default call is SE_FD with the experiment's forward knobs: the `se_fd`
        # estimator's own fit where the fit sample is the training set (at most 2,000 rows: the same rows and knobs,
        # so its hyperparameters are fitted once, models._guard)
        from ..models import TrainingConfig

        fb_cfg = TrainingConfig(**cfg.forward)
        for name in self.estimators_for(cfg, setup):
            report(f"fitting {name}")
            model, entry = rs.fit_safely(name, nominal, train, cfg, nominal_robot=nominal, device=device,
                                         progress=progress)
            if model is not None:
                report(f"scoring {name}")
                entry.update(rs.score_model(name, model, scored, refs_scored, repair=o.repair, nominal=fallback, distance=dist,
                                            edges=edges, fallback_config=fb_cfg))
                if entry["status"] == "ok":
                    fitted[name] = model
            if entry.get("status") == "ok" and get_estimator(name).is_inverse:
                try:
                    tau_hat = np.asarray(model.predict(scored.q, scored.qd, scored.qdd))
                    entry["inertia_floor"] = inertia_floor(nominal, scored, tau_hat, refs_scored["acc"])
                except Exception as err:  # a model that cannot predict was recorded as failed above
                    entry["inertia_floor_error"] = f"{type(err).__name__}: {err}"
            numbers[name] = rs.finite_or_none(entry)
        t1 = time.perf_counter()
        phases["fit_and_score"] = t1 - t0 - phases["data"]
        kstep: dict = {}
        if o.kstep_starts:
            report("k-step rollouts")
            models = {"nominal": nominal, "zero_acc": rs.zero_acceleration, **fitted}
            kstep = rs.k_step_block(models, test, o.horizons, o.kstep_starts, repair=o.repair, nominal=fallback,
                                    fallback_config=fb_cfg)
        t2 = time.perf_counter()
        phases["kstep"] = t2 - t1
        if model_dir is not None:
            for name, m in fitted.items():
                if get_estimator(name).saves_models:
                    save_model(m, Path(model_dir) / f"{name}.pt")
        phases["save"] = time.perf_counter() - t2
        out = {self.setting_name: setup, "log": REAL_LOGS[parse_setting(setup)[0]], "robot": nominal.name,
               "dof": nominal.dof, "split": setting_split(setup),
               "seconds": len(train) * o.train_stride / float(train.rate) if setting_split(setup) == "novel"
               else parse_setting(setup)[1], "n_train": len(train), "n_test": len(scored),
               "signals": {"cutoff_hz": train.meta.get("cutoff_hz"), "smooth": train.meta.get("smooth"),
                           "qdd_snr": train.meta.get("qdd_snr")},
               "novel_split": train.meta.get("novel_split"),
               "rate": float(train.rate), "train_rate": float(train.rate) / o.train_stride,
               "estimators": numbers, "baselines": rs.finite_or_none(base), "kstep": kstep,
               "distance": {"quantiles": {str(p): float(np.quantile(dist, p)) for p in (0.5, 0.9, 1.0)},
                            "edges": edges.tolist(),
                            "counts": np.histogram(dist, bins=edges)[0].tolist()},
               "excitation": _excitation(nominal, train), "references": sorted(refs), "phases_s": phases}
        return out, {}

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        res: dict = {k: {} for k in ("settings", "torque_nmse", "acc_nmse", "acc_all_nmse", "acc_median", "not_pd",
                                     "failed", "inertia_floor", "identifiability", "timing")}
        for s in cfg.settings:
            key = self.normalize(s)
            p = per[s]
            log, sec = key.split(":")
            res["settings"][key] = {k: v for k, v in p.items() if k not in ("wall_s",)}
            rows = {**{f"baseline:{b}": v for b, v in p["baselines"].items()}, **p["estimators"]}
            for name, e in rows.items():
                if e.get("status") == "failed":
                    res["failed"].setdefault(log, {}).setdefault(name, {})[sec] = e["error"]
                    continue
                if "torque" in e:
                    res["torque_nmse"].setdefault(log, {}).setdefault(name, {})[sec] = e["torque"]["nmse_per_joint"]
                if "acc" in e:
                    res["acc_nmse"].setdefault(log, {}).setdefault(name, {})[sec] = e["acc"]["nmse_per_joint"]
                    res["acc_median"].setdefault(log, {}).setdefault(name, {})[sec] = e["acc"]["median"]
                if "acc_all" in e:
                    res["acc_all_nmse"].setdefault(log, {}).setdefault(name, {})[sec] = e["acc_all"]["nmse_per_joint"]
                if e.get("identifiability") is not None:
                    res["identifiability"].setdefault(log, {}).setdefault(name, {})[sec] = e["identifiability"]
                if e.get("inertia_floor") is not None:
                    res["inertia_floor"].setdefault(log, {}).setdefault(name, {})[sec] = e["inertia_floor"]
                if e.get("not_pd") is not None:
                    res["not_pd"].setdefault(log, {}).setdefault(name, {})[sec] = [e["not_pd"], e["singular"],
                                                                                    p["n_test"]]
            res["timing"][key] = {"wall_s": p["wall_s"], "phases_s": p["phases_s"],
                                  **{n: {"fit_s": e.get("fit_s"), "predict_s": e.get("predict_s")}
                                     for n, e in p["estimators"].items()}}
        return res

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``real_robots``: torque and q̈ nMSE (median over joints) against the training seconds, per log."""
        from ..plots.real import plot_real_robots

        return self.draw_figure("real_robots", plot_real_robots, results, figsize=(11, 6.5))


_KNOBS = dict(n_subset=500, iterations=50, lr=0.1, lbfgs_iterations=40, tolerance=1e-6, seed=0, keep_cholesky=False)

#: The registered instance (``experiments.EXPERIMENTS["real_robots"]``).
REAL_ROBOTS = register_experiment(RealRobots(), configs={
    "paper": ExperimentConfig(
        robot="ur10", settings=("ur10:10", "ur10:20", "ur10:40", "ur10:78", "panda:3.5", "panda:7", "panda:14", "ur10:novel",
                  "panda:novel"),
        train_duration=78.0, test_duration=19.8, rate=125.0, estimators=REAL_ESTIMATORS, inverse=dict(_KNOBS),
        forward=dict(_KNOBS), options={"train_stride": 5}),
    # the book: the shortest replay setting of each log and both novel splits, the book's knobs, DeLaN at 500 steps,
    # the k-step rollouts from 20 start states (the paper profile: 40)
    "book": ExperimentConfig(
        robot="ur10", settings=("ur10:10", "panda:3.5", "ur10:novel", "panda:novel"),
        train_duration=78.0, test_duration=19.8, rate=125.0, estimators=REAL_ESTIMATORS, inverse=dict(BOOK_KNOBS),
        forward=dict(BOOK_KNOBS), estimator_knobs={"delan": {"iterations": 500}},
        options={"train_stride": 5, "kstep_starts": 20}),
    "smoke": ExperimentConfig(
        robot="ur10", settings=("ur10:8", "panda:2", "panda:novel"), train_duration=78.0, test_duration=19.8, rate=125.0,
        test_stride=10, estimators=REAL_ESTIMATORS,
        inverse=dict(n_subset=100, iterations=5, lr=0.1, lbfgs_iterations=0, seed=0, keep_cholesky=False),
        forward=dict(n_subset=100, iterations=5, lr=0.1, lbfgs_iterations=0, seed=0, keep_cholesky=False),
        estimator_knobs={"delan": {"iterations": 40, "hidden": [16, 16], "batch_size": 128}},
        options={"kstep_starts": 4, "horizons": (0.001, 0.1), "train_stride": 5}),
})
