"""The cached runner shared by both experiments (see :mod:`i2f_tutorial.experiments.cache`)."""
from __future__ import annotations

import io
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .cache import SettingStore, cache_root, config_key, read_json, read_npz, write_json, write_npz, atomic_write_bytes
from .profiles import ExperimentConfig, Profile, get_profile

__all__ = ["ExperimentRun", "ExperimentSpec", "run_experiment", "DEVICES"]

#: Devices accepted by the runner.
DEVICES = ("cpu", "cuda")


@dataclass
class ExperimentRun:
    """The outcome of one runner call.

    Attributes:
        experiment: ``"dof_sweep"`` or ``"data_efficiency"``.
        profile: the profile's name.
        folder: where everything was written (``results.json``, ``errors.npz``, ``figures/``,
            ``settings/``, ``models/``).
        results: the content of ``results.json`` (see the experiment module for its schema).
        errors: ``"<estimator>_<setting>" -> (T, n)`` acceleration-error modules (rad/s²).
        computed: settings computed by this call; loaded: settings read from their files.
        from_cache: True if ``results.json`` matched the configuration and nothing was recomputed.
        figures: name -> PNG path.
        config: the :class:`~i2f_tutorial.experiments.profiles.ExperimentConfig` used.
    """

    experiment: str
    profile: str
    folder: Path
    results: dict
    errors: dict
    computed: list
    loaded: list
    from_cache: bool
    figures: dict
    config: ExperimentConfig
    _spec: "ExperimentSpec" = field(repr=False, default=None)

    def error(self, estimator: str, setting) -> np.ndarray:
        """The ``(T, n)`` error modules of one estimator and setting."""
        key = f"{estimator}_{_label_value(setting)}"
        if key not in self.errors:
            raise KeyError(f"no errors for {key!r}; available: {sorted(self.errors)}")
        return self.errors[key]

    def model_path(self, estimator: str, setting) -> Path:
        """File of a fitted model saved by the run (see :meth:`load_model`)."""
        from .estimators import ESTIMATORS

        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {estimator!r}; expected one of {ESTIMATORS}")
        return _model_dir(self.folder, self._spec, self._store(), setting) / f"{estimator}.pt"

    def load_model(self, estimator: str, setting, robot=None):
        """Load a fitted model of this run (``ForwardDynamicsGP`` for ``se_fd``, else ``InverseDynamicsGP``).

        Args:
            estimator: ``"se_fd"``, ``"se"`` or ``"gip"``.
            setting: a DoF (DoF sweep) or a seconds value (data efficiency) whose models were saved.
            robot: the robot (default: the one of that setting).
        Raises:
            FileNotFoundError: the run did not save models for this setting.
        """
        from .. import models

        path = self.model_path(estimator, setting)
        if not path.is_file():
            raise FileNotFoundError(f"no saved {estimator} model for setting {setting!r} at {path}; the run saves "
                                    f"models for the settings {self._spec.model_settings(self.config)}")
        robot = robot if robot is not None else self._spec.robot(self.config, setting)
        cls = models.ForwardDynamicsGP if estimator == "se_fd" else models.InverseDynamicsGP
        return cls.load(path, robot, device=self.results.get("config", {}).get("device", "cpu"))

    def _store(self) -> SettingStore:
        return SettingStore(self.folder, self._spec.base_config(self.config, self.results["config"]["device"]))


@dataclass(frozen=True)
class ExperimentSpec:
    """What distinguishes the two experiments (the runner does the rest).

    Attributes:
        name: ``"dof_sweep"`` or ``"data_efficiency"``.
        label: setting -> file label, e.g. ``"dof3"``.
        validate: raises ValueError on a bad configuration.
        robot: (cfg, setting) -> Robot.
        prepare: cfg -> shared context for compute (called once, only if something is computed).
        compute: (cfg, setting, context, device, progress, model_dir) -> (numbers, arrays); ``progress``
            is a dict: ``models`` (show the models' bars), ``status`` (callback taking a stage name).
        assemble: (cfg, {setting: numbers}) -> results dict.
        plot: (results, errors) -> {name: matplotlib Figure}.
        model_settings: cfg -> settings whose fitted models are saved.
        normalize: setting -> canonical value (e.g. 20.0 -> 20), so equal settings share files.
    """

    name: str
    label: Callable
    validate: Callable
    robot: Callable
    prepare: Callable
    compute: Callable
    assemble: Callable
    plot: Callable
    model_settings: Callable
    normalize: Callable = lambda s: s

    def base_config(self, cfg: ExperimentConfig, device: str) -> dict:
        """The configuration every setting shares, with the library version: the cache key."""
        from .. import __version__
        from .estimators import effective_knobs

        d = cfg.as_dict()
        d.pop("settings")
        d.pop("rollout_seconds")  # only the chapters use it
        return {"experiment": self.name, "version": __version__, "device": device, **d, "knobs": effective_knobs(cfg)}


def _label_value(setting) -> str:
    return f"{setting:g}" if isinstance(setting, float) else str(setting)


def _model_dir(folder: Path, spec: ExperimentSpec, store: SettingStore, setting) -> Path:
    return folder / "models" / f"{spec.label(setting)}-{store.key(setting)}"


def _resolve(profile, config) -> tuple[Profile, ExperimentConfig | None]:
    if isinstance(profile, Profile):
        return profile, config
    return get_profile(profile), config


def _save_figures(folder: Path, figs: dict) -> dict:
    out = {}
    for name, fig in figs.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        out[name] = atomic_write_bytes(folder / "figures" / f"{name}.png", buf.getvalue())
    return out


def run_experiment(
    spec: ExperimentSpec,
    profile=None,
    *,
    settings=None,
    config: ExperimentConfig | None = None,
    out=None,
    device: str = "cpu",
    progress: bool = True,
    force: bool = False,
    figures: bool = True,
) -> ExperimentRun:
    """Run (or load) one experiment under a profile; the engine behind both experiments.

    Args:
        spec: the experiment's :class:`ExperimentSpec`.
        profile: a profile name (``"paper"``, ``"smoke"``), a :class:`Profile`, or None (the
            smoke switch decides, see :func:`~i2f_tutorial.experiments.profiles.get_profile`).
        settings: override the profile's settings (DoFs or seconds).
        config: override the whole :class:`ExperimentConfig` (the profile then only names it).
        out: result folder (default: ``<cache root>/<experiment>/<profile>-<key>``).
        device: ``"cpu"`` or ``"cuda"`` (torch device of the GP models).
        progress: False (silent), True (one tqdm bar over the settings; its label says which
            setting and estimator is being fitted) or ``"all"`` (plus the models' per-joint bars).
        force: recompute even what is cached.
        figures: also write the PNG figures.
    Returns:
        An :class:`ExperimentRun`.
    """
    from tqdm import tqdm

    if progress not in (False, True, "all"):
        raise ValueError(f"progress must be False, True or 'all', got {progress!r}")
    prof, cfg = _resolve(profile, config)
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    cfg = cfg if cfg is not None else prof.experiment(spec.name)
    if not isinstance(cfg, ExperimentConfig):
        raise TypeError(f"config must be an ExperimentConfig, got {type(cfg).__name__}")
    if settings is not None:
        cfg = cfg.replace(settings=tuple(settings))
    try:
        cfg = cfg.replace(settings=tuple(spec.normalize(s) for s in cfg.settings))
    except (TypeError, ValueError) as err:
        raise ValueError(f"bad settings {cfg.settings!r} for {spec.name}: {err}") from err
    spec.validate(cfg)
    base = spec.base_config(cfg, device)
    folder = Path(out) if out is not None else cache_root() / spec.name / f"{prof.name}-{config_key(base)}"
    run_key = config_key({**base, "settings": list(cfg.settings)})
    store = SettingStore(folder, base)
    kw = dict(experiment=spec.name, profile=prof.name, folder=folder, config=cfg, _spec=spec)

    if not force:
        cached = read_json(folder / "results.json")
        if cached is not None and cached.get("key") == run_key:
            figs = {p.stem: p for p in sorted((folder / "figures").glob("*.png"))}
            return ExperimentRun(results=cached, errors=read_npz(folder / "errors.npz"), computed=[],
                                 loaded=list(cfg.settings), from_cache=True, figures=figs, **kw)

    t_start = time.perf_counter()
    per, arrays, computed, loaded = {}, {}, [], []
    context = None
    save_models = set(spec.model_settings(cfg))
    bar = tqdm(cfg.settings, desc=f"{spec.name} [{prof.name}]", unit="setting", disable=not progress)
    for s in bar:
        label = spec.label(s)
        bar.set_postfix_str(label)
        hit = None if force else store.load(label, s)
        if hit is not None:
            per[s], arr = hit
            loaded.append(s)
        else:
            if context is None:
                context = spec.prepare(cfg)
            mdir = _model_dir(folder, spec, store, s) if s in save_models else None
            t0 = time.perf_counter()
            def status(stage, label=label):
                bar.set_postfix_str(f"{label}: {stage}")

            numbers, arr = spec.compute(cfg, s, context, device, {"models": progress == "all", "status": status}, mdir)
            numbers["wall_s"] = time.perf_counter() - t0
            store.save(label, s, numbers, arr)
            per[s] = numbers
            computed.append(s)
        for k, v in arr.items():
            arrays[f"{k}_{_label_value(s)}"] = v
    bar.close()
    results = spec.assemble(cfg, per)
    results.update(
        experiment=spec.name, profile=prof.name, key=run_key,
        config={**cfg.as_dict(), "device": device, "knobs": base["knobs"]},
        version=base["version"],
        wall_s_this_call=time.perf_counter() - t_start,
        wall_s_total=float(sum(per[s]["wall_s"] for s in cfg.settings)),
    )
    write_npz(folder / "errors.npz", arrays)
    figs = {}
    if figures:
        import matplotlib

        with matplotlib.rc_context():
            figs = _save_figures(folder, spec.plot(results, arrays))
    write_json(folder / "results.json", results)  # last: its presence means the run completed
    return ExperimentRun(results=read_json(folder / "results.json"), errors=arrays, computed=computed, loaded=loaded,
                         from_cache=False, figures=figs, **kw)


def save_model(model, path: Path) -> Path:
    """Save a fitted model atomically (temporary file, then :func:`os.replace`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        model.save(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
