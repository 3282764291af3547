"""Named run profiles: every size and knob of the two experiments in one place.

A profile fixes the data (durations, seeds, noise), the settings swept (DoFs or seconds
of training data) and the training knobs passed to the GP models. ``paper`` has the
paper's sizes (section 4: 100 s at 100 Hz, 1 Hz cut-off, 0.01 N·m noise, PANDA 2-5 DoF,
UR10 10-100 s) with hyperparameter-optimization knobs budgeted so both experiments run
in well under an hour on 2 CPU cores; ``smoke`` is the same pipeline at toy sizes for CI.
:func:`get_profile` with no name picks ``smoke`` under ``I2F_SMOKE=1`` and ``paper``
otherwise (see :mod:`i2f_tutorial.runmode`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .. import runmode

__all__ = ["ExperimentConfig", "Profile", "PROFILES", "get_profile", "profile_names"]


@dataclass(frozen=True)
class ExperimentConfig:
    """Sizes and knobs of one experiment.

    Attributes:
        robot: ``"panda"`` (DoF sweep) or ``"ur10"`` (data efficiency).
        settings: the values swept: DoFs (``dof_sweep``) or seconds of training data
            (``data_efficiency``).
        train_duration, test_duration: lengths of the training and test trajectories, s.
        rate: sampling rate, Hz. cutoff: low-pass cut-off of the reference, Hz.
        noise_std: std of the torque noise, N·m. amplitude: reference excursion std, rad.
        train_seed, test_seed: seeds of :func:`~i2f_tutorial.data.simulate` (distinct, so the
            test trajectory is an independent realization).
        test_stride: evaluate on every ``test_stride``-th test sample (1: all, as the paper).
        inverse: keyword arguments of ``models.InverseDynamicsGP`` (training knobs).
        forward: keyword arguments of ``models.ForwardDynamicsGP`` (training knobs).
        clean_torques: also score every estimator fed with the noise-free test torques (the
            main scores use the measured ones), to separate model error from torque noise.
        rollout_seconds: horizon of the open-loop rollouts shown in the chapters, s.
    """

    robot: str
    settings: tuple
    train_duration: float
    test_duration: float
    rate: float = 100.0
    cutoff: float = 1.0
    noise_std: float = 0.01
    amplitude: float = 0.5
    train_seed: int = 1
    test_seed: int = 2
    test_stride: int = 1
    inverse: dict = field(default_factory=dict)
    forward: dict = field(default_factory=dict)
    clean_torques: bool = True
    rollout_seconds: float = 3.0

    def replace(self, **changes) -> "ExperimentConfig":
        """A copy with some fields changed (e.g. ``settings=(2, 3)``)."""
        if "settings" in changes:
            changes["settings"] = tuple(changes["settings"])
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """JSON-friendly dict of every field."""
        d = dataclasses.asdict(self)
        d["settings"] = list(self.settings)
        return d


@dataclass(frozen=True)
class Profile:
    """A named pair of experiment configurations."""

    name: str
    dof_sweep: ExperimentConfig
    data_efficiency: ExperimentConfig
    description: str = ""

    def experiment(self, name: str) -> ExperimentConfig:
        """The configuration of experiment ``"dof_sweep"`` or ``"data_efficiency"``."""
        key = name.replace("-", "_")
        if key not in ("dof_sweep", "data_efficiency"):
            raise ValueError(f"unknown experiment {name!r}; expected 'dof_sweep' or 'data_efficiency'")
        return getattr(self, key)


# Training knobs of the GP models (every knob is set here; the models' remaining defaults enter
# the cache key through experiments.estimators.effective_knobs). Hyperparameters maximize the
# marginal likelihood on a random subset of the training data (Adam, then L-BFGS): the full
# N = 10,000 autograd Cholesky would take hours on 2 cores. The posterior uses every sample.
# Budget (2 cores): the DoF sweep fits 3 x 14 joint GPs at N = 10,000, the data-efficiency
# experiment 3 x 6 x 10 joint GPs at N = 1,000..10,000, so the latter gets a smaller subset.
_PAPER_DOF = dict(n_subset=1000, iterations=100, lr=0.1, lbfgs_iterations=50, seed=0)
_PAPER_EFF = dict(n_subset=500, iterations=100, lr=0.1, lbfgs_iterations=20, seed=0)
_SMOKE = dict(n_subset=100, iterations=10, lr=0.1, lbfgs_iterations=0, seed=0)

PROFILES: dict[str, Profile] = {
    "paper": Profile(
        "paper",
        dof_sweep=ExperimentConfig(
            robot="panda", settings=(2, 3, 4, 5), train_duration=100.0, test_duration=100.0,
            inverse=_PAPER_DOF, forward=_PAPER_DOF, rollout_seconds=3.0,
        ),
        data_efficiency=ExperimentConfig(
            robot="ur10", settings=tuple(range(10, 101, 10)), train_duration=100.0, test_duration=100.0,
            inverse=_PAPER_EFF, forward=_PAPER_EFF, rollout_seconds=3.0,
        ),
        description="the paper's sizes (section 4): 100 s at 100 Hz per data set",
    ),
    "smoke": Profile(
        "smoke",
        dof_sweep=ExperimentConfig(
            robot="panda", settings=(2, 3), train_duration=3.0, test_duration=2.0,
            inverse=_SMOKE, forward=_SMOKE, rollout_seconds=1.0,
        ),
        data_efficiency=ExperimentConfig(
            robot="ur10", settings=(2, 3), train_duration=3.0, test_duration=2.0,
            inverse=_SMOKE, forward=_SMOKE, rollout_seconds=1.0,
        ),
        description="toy sizes for CI (a few seconds of data per setting)",
    ),
}


def profile_names() -> tuple[str, ...]:
    """Names accepted by :func:`get_profile`."""
    return tuple(PROFILES)


def get_profile(name: str | None = None) -> Profile:
    """The profile called ``name``; None: ``"smoke"`` in smoke mode, else ``"paper"``.

    Raises:
        ValueError: unknown name.
    """
    if name is None:
        name = "smoke" if runmode.smoke_mode() else "paper"
    if not isinstance(name, str) or name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; expected one of {profile_names()}")
    return PROFILES[name]
