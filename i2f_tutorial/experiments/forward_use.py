"""The learned forward models in use: k-step prediction, closed-loop simulation and MPC.

A forward model exists to be integrated ("needed for simulation and prediction purposes",
section 1 of the paper). This experiment takes the models the paper's two experiments fitted
(from their caches; they are run first if they are not cached) and uses each of them the way a
user of a forward model would, against the true robot:

* **k-step prediction** (:func:`~i2f_tutorial.rollout.k_step_errors`): from ``starts`` states
  along the test trajectory, integrate each model (and the true robot, the floor: torque noise
  and integration error only) under the recorded torques; the error against the recorded
  positions as a function of the horizon;
* **closed-loop simulation** (:func:`~i2f_tutorial.control.closed_loop`): one computed-torque
  controller with the nominal (true) parameters tracks the test trajectory, cut into
  consecutive segments, on the true robot and on each learned model used as the simulator; a
  learned simulator is good if it predicts what the controller does on the true robot;
* **model-predictive control** (:class:`~i2f_tutorial.control.MPCTracker`): DDP over a short
  horizon on a model chooses the torques applied to the **true** robot, tracking a segment of
  the test trajectory; with the exact model this is the reference.

A *setting* names the source of the models, ``"<experiment>:<setting>"``: ``"dof_sweep:3"``
(the PANDA with 3 joints, trained on the DoF sweep's data), ``"data_efficiency:100"`` (the
UR10 trained on 100 s). The configuration's ``options`` hold the sizes (see
:class:`ForwardUseOptions`); ``estimators`` the learned models used.

``results.json`` schema (``<setup>`` a setting, ``<model>`` ``"true"`` or an estimator name)::

    {
      "k_step": {"<setup>": {"horizons_s": [...], "starts": S,
                 "<model>": {"median": [per horizon, rad], "q25": [...], "q75": [...],
                             "stopped": [fraction of starts whose integration had stopped]}}},
      "closed_loop": {"<setup>": {"segments": S, "segment_s": s, "controller": "...",
                      "<model>": {"rms_tracking": rad (inf if a segment stopped), "stopped": segments,
                                  "rms_distance_to_true": rad, "final_distance_median": rad}}},
      "mpc": {"<setup>": {"seconds": s, "horizon": H, "preset": a control.MPC_PRESETS name (newer runs),
              "torque_limits": [N·m per joint] or None,
              "<model>": {"rms_tracking": rad, "max_tracking": rad, "stopped_at_s": s or None,
                          "median_step_s": s, "queries_per_s": ..., "queries_per_step": ...,
                          "fallbacks": count, "derivatives": "fd" | "analytic" (newer runs)}}},
      "sources": {"<setup>": {"experiment", "setting", "robot", "dof"}},
      "timing": {"<setup>": {"wall_s", "phases_s": {"k_step", "closed_loop", "mpc", "load"}}},
      "experiment", "profile", "key", "config", "version", "wall_s_this_call", "wall_s_total", "integrity"
    }

``errors.npz`` holds, per setup ``<s>``: ``kstep_<model>_<s>`` (the ``(S, H)`` k-step errors),
``cl_<model>_<s>`` (the ``(S, T)`` closed-loop tracking errors), ``mpc_q_<model>_<s>`` (the true
robot's ``(T, n)`` positions under each MPC) and ``mpc_ref_<s>`` (the reference).
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from .base import DerivedExperiment, DerivedOptions, parse_setup, register_experiment
from .options import check_positive_int, check_positive_number
from .profiles import ExperimentConfig
from .real_scoring import finite_or_none as _finite
from ..inverse2forward import forward_model
from ..protocols import model_kind

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .runner import ExperimentRun

__all__ = ["ForwardUse", "ForwardUseOptions", "FORWARD_USE", "DEFAULT_OPTIONS", "parse_setup"]

@dataclass(frozen=True)
class ForwardUseOptions(DerivedOptions):
    """The sizes of the experiment and their defaults (``ExperimentConfig.options`` overrides any of them).

    Raises:
        ValueError: non-positive horizons, counts or seconds, or an unknown integrator.
    """

    profile: str = "paper"          # profile of the source experiments (the smoke configuration names "smoke")
    horizons: tuple = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)  # k-step horizons, s
    starts: int = 60                # k-step start states along the test trajectory
    method: str = "rk4"             # integrator of the k-step predictions and closed loops
    closed_loop: tuple = ("dof_sweep:5", "data_efficiency:10", "data_efficiency:100")  # setups simulated in closed loop
    segment_s: float = 1.0          # closed loop: length of each segment, s
    segments: int = 100             # closed loop: consecutive segments of the test trajectory (paper: all of it)
    ct_bandwidth: float = 10.0      # computed torque: natural frequency of the error dynamics, rad/s (critically damped)
    mpc: tuple = ("dof_sweep:3", "dof_sweep:4", "dof_sweep:5", "data_efficiency:100")  # setups controlled by MPC
    mpc_estimators: tuple = ("gip", "se_fd")  # learned models MPC runs with (besides the exact one)
    mpc_seconds: float = 1.0        # MPC: length of the tracked segment, s
    mpc_start_s: float = 1.0        # MPC: where in the test trajectory the segment starts, s
    mpc_horizon: int = 5            # MPC: horizon, control steps
    mpc_warmup: int = 10            # MPC: DDP iterations at the first step (from zero torques)
    mpc_preset: str = "short"       # MPC: control.MPC_PRESETS entry (cost weights, derivatives, forward pass); mpc_horizon wins
    torque_limits: bool = True      # MPC: bound the torques by the robot's effort limits (model.effortLimit)

    key_if_changed = ("mpc_preset",)  # added later: at its default the cached runs' keys stay

    def __post_init__(self) -> None:
        super().__post_init__()
        hz = np.asarray(self.horizons, dtype=float)
        if hz.ndim != 1 or hz.size == 0 or not np.all(np.isfinite(hz)) or np.any(hz <= 0):
            raise ValueError(f"options['horizons'] must be positive seconds, got {self.horizons!r}")
        for key in ("starts", "segments", "mpc_horizon", "mpc_warmup"):
            check_positive_int(key, getattr(self, key))
        for key in ("segment_s", "mpc_seconds", "ct_bandwidth"):
            check_positive_number(key, getattr(self, key))
        if self.method not in ("rk4", "euler"):
            raise ValueError(f"options['method'] must be 'rk4' or 'euler', got {self.method!r}")
        from ..control import MPC_PRESETS

        if not isinstance(self.mpc_preset, str) or self.mpc_preset not in MPC_PRESETS:
            raise ValueError(f"options['mpc_preset'] must be one of {sorted(MPC_PRESETS)}, got {self.mpc_preset!r}")


#: The options and their defaults, read-only (:class:`ForwardUseOptions`).
DEFAULT_OPTIONS: Mapping[str, Any] = ForwardUseOptions.defaults()


class ForwardUse(DerivedExperiment):
    """k-step prediction, closed-loop simulation and MPC with the models of other experiments."""

    name = "forward_use"
    help = "the learned forward models in use: k-step prediction, closed-loop simulation, MPC"
    description = ("Integrates the models the dof-sweep and data-efficiency experiments fitted (run first if not "
                   "cached): k-step prediction errors against the horizon, a computed-torque closed loop on each "
                   "model as the simulator, and DDP model-predictive control of the true robot.")
    Options = ForwardUseOptions
    default_options = DEFAULT_OPTIONS

    def validate(self, cfg: ExperimentConfig) -> None:
        """Settings, estimators and options.

        Raises:
            ValueError: empty, repeated or malformed settings, an unknown estimator or option,
                non-positive sizes, or MPC estimators that the configuration does not name.
        """
        super().validate(cfg)
        o = self.options(cfg)
        missing = [e for e in o.mpc_estimators if e not in cfg.estimators]
        if missing:
            raise ValueError(f"options['mpc_estimators'] names {missing}, which the configuration's estimators "
                             f"{list(cfg.estimators)} do not")
        for key in ("closed_loop", "mpc"):
            for s in getattr(o, key):
                self.normalize(s)

    def cost(self, cfg: ExperimentConfig, setting: Any) -> float:
        """A closed loop costs about as much as the k-step predictions; MPC less."""
        o = self.options(cfg)
        s = self.normalize(setting)
        return 1.0 + (1.0 if s in {self.normalize(x) for x in o.closed_loop} else 0.0) + \
            (0.3 if s in {self.normalize(x) for x in o.mpc} else 0.0)

    def compute(self, cfg: ExperimentConfig, setting: Any, context: dict, *, device: str = "cpu",
                progress: bool = False, status: Callable[[str], Any] | None = None,
                model_dir: Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        """k-step errors, closed loops and MPC of one setup."""
        from .. import control, rollout

        report = status if status is not None else (lambda stage: None)
        o = self.options(cfg)
        setup = self.normalize(setting)
        src_name, src_setting = parse_setup(setup)
        t0 = time.perf_counter()
        robot, _, test, learned = self.source_models(context, setup, cfg.estimators)
        models = {"true": robot, **learned}
        # the paper's Inverse2Forward on every joint (trust="all"): these are simulated robots, and the experiment
        # shows the method itself, not the per-joint fallback forward_model's default would choose from the data
        fms = {k: (forward_model(m, trust="all") if model_kind(m) == "inverse" else m) for k, m in models.items()}
        phases = {"load": time.perf_counter() - t0}
        numbers: dict = {self.setting_name: setup, "robot": robot.name, "dof": robot.dof}
        arrays: dict[str, np.ndarray] = {}

        report("k-step prediction")
        t0 = time.perf_counter()
        ks = rollout.k_step_errors(fms, test, o.horizons, starts=o.starts, method=o.method)
        numbers["k_step"] = {"horizons_s": ks.horizons.tolist(), "starts": int(len(ks.starts))}
        for label in models:
            qs = ks.quantiles(label, (0.25, 0.5, 0.75))
            q25, median, q75 = (_finite([float(v) for v in x]) for x in qs[:3])
            numbers["k_step"][label] = {"q25": q25, "median": median, "q75": q75, "stopped": ks.stopped(label).tolist()}
            arrays[f"kstep_{label}"] = ks.errors[label].astype(np.float32)
        phases["k_step"] = time.perf_counter() - t0

        if setup in {self.normalize(s) for s in o.closed_loop}:
            report("closed loop")
            t0 = time.perf_counter()
            ref = control.Reference.from_dataset(test, o.segment_s, segments=o.segments)
            w = float(o.ct_bandwidth)
            ctrl = control.ComputedTorque(robot, w * w, 2.0 * w)
            loops = {label: control.closed_loop(m, ctrl, ref, method=o.method) for label, m in fms.items()}
            true = loops["true"]
            block: dict = {"segments": int(ref.shape[0]), "segment_s": float(o.segment_s),
                           "controller": f"computed torque with the true parameters, {w:g} rad/s, critically damped"}
            for label, cl in loops.items():
                d = cl.distance_to(true)
                block[label] = {"rms_tracking": _finite(cl.rms_tracking_error()),
                                "stopped": int(np.sum(cl.diverged_at >= 0)),
                                "rms_distance_to_true": _finite(float(np.sqrt(np.mean(d ** 2)))) if np.isfinite(d).all() else None,
                                "final_distance_median": _finite(float(np.median(d[:, -1])))}
                arrays[f"cl_{label}"] = cl.tracking_error().astype(np.float32)
            numbers["closed_loop"] = block
            phases["closed_loop"] = time.perf_counter() - t0

        if setup in {self.normalize(s) for s in o.mpc}:
            report("MPC")
            t0 = time.perf_counter()
            ref = control.Reference.from_dataset(test, o.mpc_seconds, start=o.mpc_start_s)
            block = {"seconds": float(o.mpc_seconds), "horizon": int(o.mpc_horizon), "preset": o.mpc_preset,
                     "torque_limits": robot.model.effortLimit.tolist() if o.torque_limits else None}
            for label in ("true", *o.mpc_estimators):
                mpc = control.MPCTracker.from_preset(o.mpc_preset, models[label], ref.rate, horizon=o.mpc_horizon,
                                                     warmup=o.mpc_warmup,
                                                     u_max=robot.model.effortLimit if o.torque_limits else None)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # the fallbacks are counted below
                    cl = control.closed_loop(robot, mpc, ref, method=o.method)
                e = cl.tracking_error()[0]
                stop = int(cl.diverged_at[0])
                st = mpc.stats
                block[label] = {"rms_tracking": _finite(cl.rms_tracking_error()),
                                "max_tracking": _finite(float(np.nanmax(e))),
                                "stopped_at_s": None if stop < 0 else float(cl.t[stop]),
                                "median_step_s": st.median_step_s, "queries_per_s": _finite(st.queries_per_s),
                                "queries_per_step": st.queries / max(st.steps, 1), "fallbacks": len(st.fallbacks),
                                "derivatives": mpc.derivatives_used}
                arrays[f"mpc_q_{label}"] = cl.q[0].astype(np.float32)
            arrays["mpc_ref"] = ref.q[0].astype(np.float32)
            numbers["mpc"] = block
            phases["mpc"] = time.perf_counter() - t0
        numbers["phases_s"] = phases
        numbers["source"] = {"experiment": src_name, "setting": src_setting, "robot": robot.name, "dof": robot.dof}
        return numbers, arrays

    def assemble(self, cfg: ExperimentConfig, per: dict) -> dict:
        """``results.json`` of the schema in this module's docstring (without the bookkeeping keys)."""
        return self.assemble_blocks(cfg, per, ("k_step", "closed_loop", "mpc"))

    def plot(self, results: dict, errors: dict[str, np.ndarray]) -> dict[str, "Figure"]:
        """``k_step``: the k-step prediction errors against the horizon, one panel per setup."""
        from ..plots.results import plot_k_step

        return self.draw_figure("k_step", plot_k_step, results, figsize=(11, 6.5))

    def summary(self, run: "ExperimentRun") -> str:
        """The base lines and the MPC tracking errors."""
        lines = [super().summary(run)]
        for setup, block in run.results["mpc"].items():
            lines.append(f"  MPC {setup}: " + ", ".join(
                f"{m} {v['rms_tracking']:.3g} rad" if v["rms_tracking"] is not None else f"{m} stopped"
                for m, v in block.items() if isinstance(v, dict)))
        return "\n".join(lines)


#: The paper's configuration: MPC over 0.2 s (20 steps) with the real-time iteration and GIP's analytic derivatives.
_PAPER = ExperimentConfig(
    robot="panda", settings=("dof_sweep:2", "dof_sweep:3", "dof_sweep:4", "dof_sweep:5", "data_efficiency:10",
                             "data_efficiency:100"),
    train_duration=100.0, test_duration=100.0, options={"profile": "paper", "mpc_preset": "long", "mpc_horizon": 20})

#: The registered instance (``experiments.EXPERIMENTS["forward_use"]``).
FORWARD_USE = register_experiment(ForwardUse(), configs={
    "paper": _PAPER,
    # the book: the paper's models, setups and MPC; half the k-step starts and closed-loop segments (30 and 50)
    "book": replace(_PAPER, options={**_PAPER.options, "starts": 30, "segments": 50}),
    "smoke": ExperimentConfig(
        robot="panda", settings=("dof_sweep:3", "data_efficiency:3"), train_duration=3.0, test_duration=2.0,
        options={"profile": "smoke", "horizons": (0.01, 0.05, 0.2), "starts": 10, "closed_loop": ("dof_sweep:3",),
                 "segment_s": 0.5, "segments": 2, "mpc": ("dof_sweep:3",), "mpc_seconds": 0.2, "mpc_start_s": 0.5,
                 "mpc_preset": "long", "mpc_horizon": 3}),
})
