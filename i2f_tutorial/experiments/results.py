"""Typed views of the experiments' results: what a chapter reads, without probing dictionaries.

``results.json`` stays plain JSON (the cache's format); these frozen dataclasses are the schema a
chapter reads it through. Blocks that hold one entry per model beside their own parameters (a
k-step block has ``horizons_s`` and ``starts`` beside ``true``, ``gip``, ...) come apart into the
parameters and ``models``, so no reader has to tell them apart by type.

* :class:`KStep`, :class:`ClosedLoop`, :class:`MPC`: the blocks of ``forward_use`` (and the
  k-step block of each ``real_robots`` setting, :meth:`KStep.of`);
* :class:`ForwardUseResults`: a ``forward_use`` run's results, per setup;
* :func:`fit_seconds`: an estimator's fit time in a setting's ``timing`` block;
* :func:`merge_results`: one ``results.json`` from runs of the same experiment and data with different
  estimators (below).

:data:`SCHEMA` is the version of these views; a field the results do not have reads as None, a
block the results do not have raises a ``ValueError`` that names it.

An estimator added after the fact (``lip``, ``lse``, yours) runs alone on a profile's data:
``experiments.run("dof_sweep", "paper", estimators=("lip",))`` trains and scores it on the same
trajectories as the profile's own run (the data depend on the configuration's data fields, not on the
estimators), under its own cache key, so the profile's models are not fitted again. :func:`merge_results`
then puts both runs' numbers side by side, as if one run had compared them all: the plots and tables of
the experiment modules take the merged dict as they take one run's.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, fields
from typing import Any, Mapping

__all__ = ["SCHEMA", "KStepModel", "KStep", "ClosedLoopModel", "ClosedLoop", "MPCModel", "MPC", "Source",
           "ForwardUseResults", "fit_seconds", "merge_results", "DATA_FIELDS"]

#: Version of the views (bumped with a change to a field's meaning).
SCHEMA = 1


def _split(block: Mapping[str, Any]) -> tuple[dict, dict]:
    """A block's own parameters and its per-model entries (the entries that are blocks themselves)."""
    if not isinstance(block, Mapping):
        raise ValueError(f"expected a results block (a mapping), got {type(block).__name__}")
    models = {k: v for k, v in block.items() if isinstance(v, Mapping)}
    return {k: v for k, v in block.items() if k not in models}, models


def _from(cls: type, d: Mapping[str, Any], **given: Any) -> Any:
    """``cls`` from the entries of ``d`` named by its fields (a missing one is None), ``given`` over them."""
    return cls(**{f.name: d.get(f.name) for f in fields(cls) if f.name not in given}, **given)


def _of(cls: type, block: Mapping[str, Any], model_cls: type) -> Any:
    meta, models = _split(block)
    return _from(cls, meta, models={name: _from(model_cls, m) for name, m in models.items()})


@dataclass(frozen=True)
class KStepModel:
    """One model's k-step position error (rad) per horizon: quartiles over the start states, and the
    fraction of starts whose integration stopped. ``status`` is ``"ok"`` unless the model failed
    (real-robot runs record it; None where not recorded)."""

    median: list | None = None
    q25: list | None = None
    q75: list | None = None
    stopped: list | None = None
    status: str | None = None

    @property
    def ok(self) -> bool:
        """True unless the run recorded a failure for this model."""
        return self.status in (None, "ok")


@dataclass(frozen=True)
class KStep:
    """A k-step prediction block: the horizons (s), the number of start states, each model's errors, and
    the horizons in integration steps where the run records them."""

    horizons_s: list
    starts: int | None
    models: dict[str, KStepModel]
    steps: list | None = None

    @classmethod
    def of(cls, block: Mapping[str, Any]) -> "KStep":
        """The view of a k-step block (``results["k_step"][setup]``, ``results["settings"][s]["kstep"]``).

        Raises:
            ValueError: not a mapping, or no ``horizons_s``.
        """
        k = _of(cls, block, KStepModel)
        if k.horizons_s is None:
            raise ValueError("a k-step block has 'horizons_s'; this one does not")
        return k


@dataclass(frozen=True)
class ClosedLoopModel:
    """The computed-torque loop with one model as the simulator: RMS tracking error and distance to the
    true robot's loop (rad), the share of segments that stopped, the median final distance."""

    rms_tracking: float | None = None
    stopped: float | None = None
    rms_distance_to_true: float | None = None
    final_distance_median: float | None = None


@dataclass(frozen=True)
class ClosedLoop:
    """A closed-loop block: its segments and controller, and each simulator model's numbers."""

    segments: int | None
    segment_s: float | None
    controller: str | None
    models: dict[str, ClosedLoopModel]


@dataclass(frozen=True)
class MPCModel:
    """MPC of the true robot with one model inside: tracking (rad), where it stopped (s, None: it did not),
    compute per control step (s), model queries, fallbacks, and the derivatives it used."""

    rms_tracking: float | None = None
    max_tracking: float | None = None
    stopped_at_s: float | None = None
    median_step_s: float | None = None
    queries_per_s: float | None = None
    queries_per_step: float | None = None
    fallbacks: int | None = None
    derivatives: str | None = None


@dataclass(frozen=True)
class MPC:
    """An MPC block: tracked seconds, horizon (steps), solver preset, torque limits, and each model's numbers."""

    seconds: float | None
    horizon: int | None
    preset: str | None
    torque_limits: list | None
    models: dict[str, MPCModel]

    @property
    def controllers(self) -> list[str]:
        """The models inside the MPC other than the exact one (``"true"``)."""
        return [m for m in self.models if m != "true"]


@dataclass(frozen=True)
class Source:
    """Where a forward_use setup's models come from: the experiment, its setting, the robot and its DoF."""

    experiment: str
    setting: Any
    robot: str | None = None
    dof: int | None = None


class ForwardUseResults:
    """A ``forward_use`` run's results, read per setup.

    Args:
        results: ``run.results`` of a ``forward_use`` run (or of a configuration of it).
    Raises:
        ValueError: results of another experiment, or without a ``k_step`` block.
    """

    def __init__(self, results: Mapping[str, Any]) -> None:
        if results.get("experiment", "forward_use") != "forward_use" or "k_step" not in results:
            raise ValueError(f"ForwardUseResults reads forward_use results; these are "
                             f"{results.get('experiment', 'of no experiment')!r} without a 'k_step' block")
        self.raw = results

    @property
    def setups(self) -> list[str]:
        """The setups with k-step results, in order."""
        return list(self.raw["k_step"])

    @property
    def closed_loop_setups(self) -> list[str]:
        """The setups with closed-loop results."""
        return list(self.raw.get("closed_loop", {}))

    @property
    def mpc_setups(self) -> list[str]:
        """The setups with MPC results."""
        return list(self.raw.get("mpc", {}))

    def _block(self, what: str, setup: str) -> Mapping[str, Any]:
        blocks = self.raw.get(what, {})
        if setup not in blocks:
            raise ValueError(f"no {what} results for setup {setup!r}; there are {list(blocks)}")
        return blocks[setup]

    def k_step(self, setup: str) -> KStep:
        """The k-step block of ``setup``."""
        return KStep.of(self._block("k_step", setup))

    def closed_loop(self, setup: str) -> ClosedLoop:
        """The closed-loop block of ``setup``."""
        return _of(ClosedLoop, self._block("closed_loop", setup), ClosedLoopModel)

    def mpc(self, setup: str) -> MPC:
        """The MPC block of ``setup``."""
        return _of(MPC, self._block("mpc", setup), MPCModel)

    def source(self, setup: str) -> Source:
        """Where ``setup``'s models come from."""
        return _from(Source, self._block("sources", setup))


def fit_seconds(results: Mapping[str, Any], setting: Any, estimator: str) -> float | None:
    """``estimator``'s fit time (s) in ``setting`` of a run's ``timing`` block; None where it was not timed.

    Raises:
        ValueError: results without a ``timing`` block, or without ``setting`` in it.
    """
    timing = results.get("timing")
    if timing is None:
        raise ValueError("these results have no 'timing' block")
    key = str(setting)
    if key not in timing:
        raise ValueError(f"no timing for setting {setting!r}; there are {list(timing)}")
    entry = timing[key].get(estimator)
    return float(entry["fit_s"]) if isinstance(entry, Mapping) and entry.get("fit_s") is not None else None


# -- runs of added estimators beside a profile's run ------------------------------------------------------------------
#: The configuration fields that fix the data and the settings: runs merged must agree on all of them.
DATA_FIELDS = ("robot", "train_duration", "test_duration", "rate", "noise_std", "cutoff", "train_seed", "test_seed",
               "test_stride", "clean_torques", "options")
# fields every run carries about itself, not about an estimator: the first run's are kept
_OWN = ("experiment", "profile", "key", "version", "wall_s_this_call", "wall_s_total", "integrity")


def _merge(a: Any, b: Any) -> Any:
    if isinstance(a, dict) and isinstance(b, dict):
        out = dict(a)
        for k, v in b.items():
            out[k] = _merge(a[k], v) if k in a else copy.deepcopy(v)
        return out
    return a  # a number both runs computed (a baseline, the noise floor): the same data give the same value


def merge_results(base: Mapping[str, Any], *others: Mapping[str, Any]) -> dict:
    """``base``'s results with the estimators of ``others`` added (runs of one experiment on the same data).

    Every block keyed by estimator (``rmse``, ``acc_error``, per-setting ``estimators``, ...) gets the other runs'
    entries; numbers both runs have (baselines, noise floors) are ``base``'s; ``config["estimators"]`` lists them
    all, ``base``'s first; the settings are those the runs share (``config["settings"]``: ``base``'s order).

    Args:
        base: a run's ``results`` (:attr:`~i2f_tutorial.experiments.ExperimentRun.results`).
        others: results of the same experiment whose configurations agree on :data:`DATA_FIELDS`.
    Returns:
        A new dict (the inputs are not changed).
    Raises:
        TypeError: a result that is not a mapping. ValueError: another experiment, other data, an estimator in
            two runs, or no setting in common.
    """
    for r in (base, *others):
        if not isinstance(r, Mapping) or "config" not in r or "experiment" not in r:
            raise TypeError(f"merge_results takes runs' results dicts (ExperimentRun.results), got {type(r).__name__}")
    out = copy.deepcopy(dict(base))
    names = list(out["config"]["estimators"])
    settings = [str(s) for s in out["config"]["settings"]]
    for r in others:
        if r["experiment"] != base["experiment"]:
            raise ValueError(f"cannot merge a {r['experiment']!r} run into a {base['experiment']!r} run")
        diff = [f for f in DATA_FIELDS if base["config"].get(f) != r["config"].get(f)]
        if diff:
            raise ValueError(f"the runs have other data: they differ in {diff} "
                             f"({[(base['config'].get(f), r['config'].get(f)) for f in diff]})")
        twice = [e for e in r["config"]["estimators"] if e in names]
        if twice:
            raise ValueError(f"estimators {twice} are in both runs; merge runs of different estimators")
        names += list(r["config"]["estimators"])
        theirs = {str(s) for s in r["config"]["settings"]}
        settings = [s for s in settings if s in theirs]
        mine = {k: v for k, v in r.items() if k not in _OWN}
        out = _merge(out, mine)
    if not settings:
        raise ValueError("the runs have no setting in common")
    by_str = {str(s): s for s in base["config"]["settings"]}
    out["config"] = {**out["config"], "estimators": names, "settings": [by_str[s] for s in settings]}
    return out
