"""Named run profiles: every size and knob of the experiments in one place, and the data they share.

A profile fixes, per experiment, the data (durations, seeds, noise), the robot, the settings
swept (DoFs or seconds of training data), the estimators compared and the training knobs passed
to the GP models. Three profiles:

* ``paper``: the paper's sizes (section 4: 100 s at 100 Hz, 1 Hz cut-off, 0.01 N·m noise, PANDA
  2-5 DoF, UR10 10-100 s) for its two experiments, and the full size and statistics of every study
  beyond them (five seeds at N = 10,000, large data to 10^6, the real logs at every length);
  ``make reproduce`` computes it all.
* ``book``: what ``make book`` computes on a reader's 2-core machine. The paper's two experiments
  are the ``paper`` profile's, the same configurations and the same cache folders
  (:attr:`Profile.shares`); every other study runs at the smallest size at which its claim is
  resolved by its own statistics, and says so on its page.
* ``smoke``: the same pipeline at toy sizes for the tests.

:func:`get_profile` with no name picks ``smoke`` under ``I2F_SMOKE=1``, else ``$I2F_PROFILE``,
else ``book`` (see :func:`i2f_tutorial.runmode.profile`).

:class:`ExperimentConfig` also builds the training and test data of an experiment
(:meth:`ExperimentConfig.datasets`) and checks their sizes (:meth:`ExperimentConfig.validate_data`).
A new experiment adds its entry to :attr:`Profile.experiments` of each profile (or passes
``configs=`` to :func:`~i2f_tutorial.experiments.register_experiment`).

The checks of a run's arguments, done before anything is computed or written, live here too: the list
arguments (settings, estimators, seeds: a list, each value once, :func:`as_list`, :func:`check_distinct`), the
device (:func:`check_device`) and the result folder (:func:`check_folder`), each refused with a message that
names it, so the command line can print it as one line.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

from .. import runmode
from ..estimators import PAPER_ESTIMATORS
from .robot_spec import RobotSpec

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

__all__ = ["ExperimentConfig", "Profile", "PROFILES", "BOOK_KNOBS", "get_profile", "profile_names", "check_seeds",
           "PAPER_DOF_KNOBS", "DEVICES", "as_list", "check_distinct", "check_device", "check_folder"]


# -- checks of a run's arguments, done before anything is computed or written ------------------------------------
#: Devices accepted by the runner.
DEVICES = ("cpu", "cuda")


def as_list(name: str, value: Any, example: str = "[2, 3]") -> list | None:
    """``value`` as a list, for an argument that takes a list (None passes through).

    Raises:
        TypeError: ``value`` is a single value (a number, a string) or a mapping, not a list; the
            message names the argument ``name`` and shows the expected form ``example``.
    """
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise TypeError(f"{name} must be a list, e.g. {name}={example}, got the {type(value).__name__} {value!r}")
    return list(value)


def check_distinct(name: str, values: Sequence[Any], *, each: str = "value", given: Sequence[Any] | None = None) -> None:
    """Refuse repeated values in a list argument, naming the value(s) given more than once.

    Args:
        name: the argument as the caller wrote it, e.g. ``"settings (the dof values)"`` or ``"seeds"``.
        values: the values as compared (canonical, e.g. ``20.0`` read as ``20``).
        each: what one value is, for the expectation (``"dof"``, ``"seed"``).
        given: the values as passed, shown in the message (default: ``values``).
    Raises:
        ValueError: ``"repeated values in <name>: 2 is given 2 times in [2, 2]; expected distinct values, each <each> once"``.
    """
    counts: dict[Any, int] = {}
    for v in values:
        counts[v] = counts.get(v, 0) + 1
    repeated = [(v, k) for v, k in counts.items() if k > 1]
    if repeated:
        which = ", ".join(f"{v!r} is given {k} times" for v, k in repeated)
        shown = list(values if given is None else given)
        raise ValueError(f"repeated values in {name}: {which} in {shown}; expected distinct values, each {each} once "
                         f"(e.g. {list(counts)})")


def check_device(device: str) -> None:
    """Refuse a device the runner cannot use, before any work.

    Raises:
        ValueError: not one of :data:`DEVICES`, or ``"cuda"`` with a torch that sees no CUDA GPU
            (a CPU-only build, or no driver).
    """
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"device 'cuda' asked for, but this torch ({torch.__version__}) sees no CUDA GPU; "
                             "use device 'cpu'")


def check_folder(folder: str | Path, *, probe: bool = True) -> Path:
    """Check that results can be written into ``folder`` before any work is done.

    Args:
        folder: the experiment folder. probe: also create it and write and remove a probe file
            (without: only refuse an existing file, which writes nothing).
    Returns:
        The folder.
    Raises:
        NotADirectoryError: ``folder``, or the first of its parents that exists, is a file.
        OSError: it cannot be created or written into (e.g. PermissionError for a read-only folder).
    """
    folder = Path(folder)
    for p in (folder, *folder.parents):  # the folder, or the first of its parents that exists
        if p.exists():
            if not p.is_dir():
                where = "" if p == folder else f" inside {p}, which"
                raise NotADirectoryError(f"the result folder (out) {folder}{where} is an existing file, not a folder")
            break
    if probe:
        tmp = folder / f".write-probe.tmp-{os.getpid()}"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o644)
            try:
                os.write(fd, b"probe")
            finally:
                os.close(fd)
            tmp.unlink()
        except OSError as err:
            raise type(err)(f"cannot write into the result folder (out) {folder}: {err.strerror or err}") from err
    return folder


#: The largest seed of a seed study: seed ``s`` adds ``100 s`` to the trajectory seeds and ``s`` to the
#: subset seed, which must stay inside the 64-bit range of torch's and numpy's generators.
MAX_SEED = 2**32 - 1


def check_seeds(seeds: Any) -> tuple[int, ...]:
    """``seeds`` as a tuple of distinct integers in ``0..MAX_SEED``.

    Raises:
        TypeError: not a sequence of integers. ValueError: negative, too large or repeated seeds.
    """
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise TypeError(f"seeds must be a sequence of non-negative integers such as range(5), got {seeds!r}")
    out = []
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, numbers.Integral):
            raise TypeError(f"seeds must be non-negative integers, got {s!r} in {seeds!r}")
        if s < 0 or s > MAX_SEED:
            raise ValueError(f"seeds must be non-negative integers up to {MAX_SEED} (2**32 - 1), got {s!r}")
        out.append(int(s))
    check_distinct("seeds", out, each="seed")
    return tuple(out)


@dataclass(frozen=True)
class ExperimentConfig:
    """Sizes and knobs of one experiment.

    Attributes:
        robot: a robot name (``"panda"``, ``"ur10"``) or a :class:`~i2f_tutorial.experiments.RobotSpec`
            (a named robot or a URDF file).
        settings: the values swept: DoFs (``dof_sweep``) or seconds of training data
            (``data_efficiency``).
        train_duration, test_duration: lengths of the training and test trajectories, s.
        rate: sampling rate, Hz. cutoff: low-pass cut-off of the reference, Hz.
        noise_std: std of the torque noise, N·m. amplitude: reference excursion std, rad.
        train_seed, test_seed: seeds of :func:`~i2f_tutorial.data.simulate` (distinct, so the
            test trajectory is an independent realization).
        test_stride: evaluate on every ``test_stride``-th test sample (1: all, as the paper).
        inverse: training knobs of the inverse-dynamics estimators' models
            (:class:`~i2f_tutorial.models.TrainingConfig` fields).
        forward: training knobs of the forward-dynamics estimators' models.
        estimator_knobs: training knobs of single estimators, over ``inverse`` / ``forward``
            (estimator name -> knobs, e.g. ``{"gip": {"iterations": 100}}``); an estimator's own
            :attr:`~i2f_tutorial.estimators.Estimator.knobs` still win.
        estimators: names in the registry :data:`i2f_tutorial.estimators.ESTIMATORS`, in the
            order figures and tables show them (default: the paper's ``se_fd``, ``se``, ``gip``).
        clean_torques: also score every estimator fed with the noise-free test torques (the
            main scores use the measured ones), to separate model error from torque noise.
        rollout_seconds: horizon of the open-loop rollouts shown in the chapters, s.
        options: experiment-specific options (e.g. the horizons of ``forward_use``, see
            :data:`~i2f_tutorial.experiments.forward_use.DEFAULT_OPTIONS`).
        seeds: empty (one run, today's) or the seeds the experiment is repeated over, each on
            independent trajectories (:func:`~i2f_tutorial.experiments.seeds.seed_config`; seed 0 is
            the configuration itself); the results gather every seed and the statistics over them.
    """

    robot: str | RobotSpec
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
    estimator_knobs: dict = field(default_factory=dict)
    estimators: tuple[str, ...] = PAPER_ESTIMATORS
    clean_torques: bool = True
    rollout_seconds: float = 3.0
    options: dict = field(default_factory=dict)
    seeds: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "settings", tuple(self.settings))
        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        if isinstance(self.estimators, str):
            raise TypeError(f"estimators must be a sequence of names, got the string {self.estimators!r}")
        object.__setattr__(self, "estimators", tuple(self.estimators))
        for name in ("inverse", "forward", "estimator_knobs", "options"):
            if not isinstance(getattr(self, name), dict):
                raise TypeError(f"{name} must be a dict, got {type(getattr(self, name)).__name__}")
        for est, knobs in self.estimator_knobs.items():
            if not isinstance(est, str) or not isinstance(knobs, dict):
                raise TypeError("estimator_knobs maps estimator names to dicts of training knobs, "
                                f"got {est!r}: {knobs!r}")

    def replace(self, **changes: Any) -> "ExperimentConfig":
        """A copy with some fields changed (e.g. ``settings=(2, 3)``)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """JSON-friendly dict of every field (the robot as its name, or :meth:`RobotSpec.as_dict` for a URDF)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        robot = self.robot
        if isinstance(robot, RobotSpec):  # a named robot keys the cache as its name, however it was given
            robot = robot.name if robot.name is not None else robot.as_dict()
        d.update(robot=robot, settings=list(self.settings),
                 inverse=dict(self.inverse), forward=dict(self.forward), estimators=list(self.estimators),
                 estimator_knobs={k: dict(v) for k, v in self.estimator_knobs.items()})
        d["options"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.options.items()}
        d["seeds"] = list(self.seeds)
        for name in ("estimator_knobs", "options", "seeds"):  # absent when unused: the cache keys of configurations without them stay
            if not d[name]:
                del d[name]
        return d

    @property
    def robot_spec(self) -> RobotSpec:
        """``robot`` as a :class:`~i2f_tutorial.experiments.RobotSpec`.

        Raises:
            ValueError: an unknown robot name (the message lists the known ones).
        """
        return RobotSpec.of(self.robot)

    def validate_data(self) -> None:
        """Check the data fields (durations, rate, cut-off, seeds, stride).

        Raises:
            ValueError: a non-positive duration, rate or cut-off, equal seeds, or a bad stride.
        """
        for name in ("train_duration", "test_duration", "rate", "cutoff"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if self.train_seed == self.test_seed:
            raise ValueError(f"train_seed and test_seed must differ (independent test data), both are {self.train_seed}")
        if isinstance(self.test_stride, bool) or not isinstance(self.test_stride, numbers.Integral) or self.test_stride < 1:
            raise ValueError(f"test_stride must be a positive integer, got {self.test_stride!r}")

    def datasets(self, robot: "Robot") -> tuple["Dataset", "Dataset"]:
        """The training and test data sets of an experiment (as the runner builds them).

        Args:
            robot: the robot (e.g. ``run.robot(3)`` or ``robots.load("panda", dof=3)``).
        Returns:
            ``(train, test)`` :class:`~i2f_tutorial.data.Dataset` objects: ``train_duration`` and
            ``test_duration`` seconds from the seeds ``train_seed`` and ``test_seed`` (the test
            set thinned by ``test_stride``).
        """
        from .. import data

        kw = dict(rate=self.rate, cutoff=self.cutoff, noise_std=self.noise_std, amplitude=self.amplitude)
        train = data.simulate(robot, self.train_duration, seed=self.train_seed, **kw)
        test = data.simulate(robot, self.test_duration, seed=self.test_seed, **kw)
        if self.test_stride > 1:
            test = test.subset(slice(None, None, self.test_stride))
        return train, test


@dataclass(frozen=True)
class Profile:
    """A named set of experiment configurations.

    Attributes:
        name: the profile's name (``"paper"``, ``"smoke"``).
        experiments: experiment name (``"dof_sweep"``, ...) -> its :class:`ExperimentConfig`.
        description: one line for ``--help`` and the docs.
        workers: processes that compute settings side by side (an integer, or ``"auto"``: one
            per core as memory allows; see :mod:`~i2f_tutorial.experiments.executors`). With more
            than one, each uses one torch thread. ``paper``: ``"auto"``; ``smoke``: 1 (its
            settings take seconds, less than starting a process).
        seed_studies: experiment name -> the configuration changes of its study over seeds
            (:meth:`seed_study`).
        studies: other named studies, ``kind -> experiment name -> configuration changes``
            (:meth:`study`): ``"lagrangian"``, the data chapter 9 compares the Lagrangian models on
            (:func:`~i2f_tutorial.experiments.plan.lagrangian_configs`); ``"low_noise"``, chapter 5's
            retraining at a tenth of the torque noise.
        shares: the profile whose runs this one shares (None: none): a run of this profile whose
            configuration is that profile's, settings and seeds aside, is filed under that profile's
            name and cache folder (:meth:`label`). The ``book`` profile shares the ``paper``
            profile's: it runs the paper's two experiments with the paper's configurations, so a
            book build and ``make reproduce`` fill one cache.
    """

    name: str
    experiments: dict[str, ExperimentConfig] = field(default_factory=dict)
    description: str = ""
    workers: int | str = 1
    seed_studies: dict[str, dict] = field(default_factory=dict)
    studies: dict[str, dict[str, dict]] = field(default_factory=dict)
    shares: str | None = None

    def label(self, name: str, config: ExperimentConfig | None = None) -> str:
        """The profile name a run of experiment ``name`` with ``config`` is filed under.

        The profile this one :attr:`shares` runs with when ``config`` (None: this profile's own
        configuration of ``name``) is that profile's configuration, its settings and seeds aside:
        such a run says ``"profile": "paper"`` and lives in a ``paper-<key>`` folder, whichever
        profile ran it. Any other configuration (a seed study at book size, other estimators) is
        filed under this profile's name.
        """
        key = str(name).replace("-", "_")
        owner = PROFILES.get(self.shares) if self.shares else None
        if owner is None or key not in owner.experiments:
            return self.name
        mine = config if config is not None else self.experiments.get(key)
        if mine is None:
            return self.name
        theirs = owner.experiments[key]
        return owner.name if mine.replace(settings=(), seeds=()) == theirs.replace(settings=(), seeds=()) else self.name

    def study(self, kind: str, name: str) -> ExperimentConfig:
        """The configuration of experiment ``name`` in this profile's study ``kind``.

        ``kind="seeds"`` is :meth:`seed_study`; other kinds come from :attr:`studies` (an
        experiment a kind does not list runs its own configuration: the study is the experiment).

        Raises:
            ValueError: an unknown kind (the message lists the known ones), or no seed study for ``name``.
        """
        if kind == "seeds":
            return self.seed_study(name)
        if kind not in self.studies:
            raise ValueError(f"profile {self.name!r} has no study {kind!r}; it has {('seeds', *self.studies)}")
        key = str(name).replace("-", "_")
        return self.experiment(key).replace(**self.studies[kind].get(key, {}))

    def seed_study(self, name: str) -> ExperimentConfig:
        """The configuration of experiment ``name``'s study over seeds in this profile.

        :attr:`seed_studies` maps an experiment to the changes of its configuration (``settings``
        and ``seeds``): the fewest settings that test the paper's claims, repeated over the seeds.

        Raises:
            ValueError: this profile has no seed study for ``name`` (the message lists those it has).
        """
        key = str(name).replace("-", "_")
        if key not in self.seed_studies:
            raise ValueError(f"profile {self.name!r} has no seed study for {name!r}; it has {tuple(self.seed_studies)}")
        return self.experiment(key).replace(**self.seed_studies[key])

    def experiment(self, name: str) -> ExperimentConfig:
        """The configuration of experiment ``name`` (``-`` also accepted for ``_``).

        Raises:
            ValueError: this profile has no configuration for ``name`` (the message lists those it has).
        """
        key = str(name).replace("-", "_")
        if key not in self.experiments:
            raise ValueError(f"unknown experiment {name!r} for profile {self.name!r}; it configures "
                             f"{tuple(self.experiments)}")
        return self.experiments[key]


# Training knobs of the GP models (every knob is set here; the models' remaining defaults enter
# the cache key through TrainingConfig, see scoring.effective_knobs). Hyperparameters maximize the
# marginal likelihood on a random subset of the training data (Adam, then L-BFGS): the full
# N = 10,000 autograd Cholesky would take hours on 2 cores. The posterior uses every sample.
# Budget (2 cores): the DoF sweep fits 3 x 14 joint GPs at N = 10,000, the data-efficiency
# experiment 3 x 6 x 10 joint GPs at N = 1,000..10,000, so the latter gets a smaller subset.
# A few Adam steps move the hyperparameters out of the initial guess; L-BFGS then converges in far fewer
# evaluations than Adam would (measured on 5-DoF PANDA and UR10 joints: equal or lower losses than
# 100 Adam steps + 50 / 20 L-BFGS iterations with 35-50 % fewer evaluations) and stops once a step
# changes the loss by less than `tolerance` (nats per sample). GIP's seven UR10 factors need the longer
# Adam phase of the data-efficiency profile.
# keep_cholesky=False: the experiments compute no posterior variances, so no model keeps its N x N
# factor (the models' default keeps it up to N = 4,000: at 40 s of UR10 data, 18 factors, 2.2 GiB).
#: The DoF sweep's training knobs in the paper profile (the large-data experiment reuses them).
PAPER_DOF_KNOBS = dict(n_subset=1000, iterations=30, lr=0.1, lbfgs_iterations=50, tolerance=1e-6, seed=0, keep_cholesky=False)
_PAPER_DOF = PAPER_DOF_KNOBS
_PAPER_EFF = dict(n_subset=500, iterations=50, lr=0.1, lbfgs_iterations=40, tolerance=1e-6, seed=0, keep_cholesky=False)
#: The book profile's training knobs of the studies beyond the paper: a 300-row evidence subset, 30 Adam steps
#: then L-BFGS (the paper's rule at a third of the subset; the posterior still uses every sample).
BOOK_KNOBS = dict(n_subset=300, iterations=30, lr=0.1, lbfgs_iterations=30, tolerance=1e-6, seed=0, keep_cholesky=False)
_SMOKE = dict(n_subset=100, iterations=10, lr=0.1, lbfgs_iterations=0, seed=0, keep_cholesky=False)

PROFILES: dict[str, Profile] = {
    "paper": Profile("paper", {
        "dof_sweep": ExperimentConfig(
            robot="panda", settings=(2, 3, 4, 5), train_duration=100.0, test_duration=100.0,
            inverse=_PAPER_DOF, forward=_PAPER_DOF, rollout_seconds=1.0,
        ),
        "data_efficiency": ExperimentConfig(
            robot="ur10", settings=tuple(range(10, 101, 10)), train_duration=100.0, test_duration=100.0,
            inverse=_PAPER_EFF, forward=_PAPER_EFF, rollout_seconds=1.0,
        ),
    }, description="the paper's sizes (section 4): 100 s at 100 Hz per data set", workers="auto",
       # the fewest settings that test the paper's claims over 5 seeds: GIP < SE <= SE_FD (table 1, figure 2)
       # at 4 DoF; GIP at 30 s matches the others at 100 s (figure 1)
       seed_studies={"dof_sweep": {"settings": (4,), "seeds": (0, 1, 2, 3, 4)},
                     "data_efficiency": {"settings": (30, 100), "seeds": (0, 1, 2, 3, 4)}},
       # chapter 9 compares the Lagrangian models on each experiment's own data (the UR10 at the exact posterior's
       # reach, the forward-use checks on the 5-DoF sweep); chapter 5 retrains one setting at a tenth of the noise
       studies={"lagrangian": {"data_efficiency": {"settings": (10, 20, 30)},
                               "forward_use": {"settings": ("dof_sweep:5",)}},
                "low_noise": {"data_efficiency": {"settings": (30,), "noise_std": 0.001}}}),
    # the paper's two experiments exactly as the paper profile runs them (shared configurations and folders); the
    # studies beyond them at book sizes: their configurations come with each experiment's registration
    "book": Profile("book", {}, description="the book's sizes: the paper's two experiments at the paper's sizes, the "
                                            "studies beyond them at the smallest size that resolves their claims",
                    workers="auto", shares="paper",
                    # the seed studies at a fifth (DoF sweep) and a fifth to a tenth (UR10) of the data, book knobs
                    seed_studies={"dof_sweep": {"settings": (4,), "seeds": (0, 1, 2, 3, 4), "train_duration": 20.0,
                                                "test_duration": 20.0, "inverse": BOOK_KNOBS, "forward": BOOK_KNOBS},
                                  "data_efficiency": {"settings": (10, 20), "seeds": (0, 1, 2, 3, 4),
                                                      "inverse": BOOK_KNOBS, "forward": BOOK_KNOBS}},
                    # the Lagrangian models on 10 s of the DoF sweep's data at 2-4 DoF (the forward-use checks too, at
                    # 3 DoF), LIP alone on the UR10's first 10 s, the shortest replay length of each real log
                    # (the test trajectory stays the paper's 100 s: the closed-loop checks take 100 one-second segments);
                    # on the UR10 and the real logs (the function-space LIP and LSE, whose evidence costs grow with
                    # (subset x joints)^3) an evidence subset of 100 samples instead of 200: a third of the time
                    studies={"lagrangian": {"dof_sweep": {"settings": (2, 3, 4), "train_duration": 10.0,
                                                          "inverse": BOOK_KNOBS, "forward": BOOK_KNOBS},
                                            "data_efficiency": {"settings": (10,), "estimators": ("lip",),
                                                                "estimator_knobs": {"lip": {"n_subset": 100}}},
                                            "forward_use": {"settings": ("dof_sweep:3",)},
                                            "real_robots": {"settings": ("ur10:10", "panda:3.5"),
                                                            "estimator_knobs": {"delan": {"iterations": 500},
                                                                                "lip": {"n_subset": 100},
                                                                                "lse": {"n_subset": 100}}}},
                             "low_noise": {"data_efficiency": {"settings": (30,), "noise_std": 0.001}}}),
    "smoke": Profile("smoke", {
        "dof_sweep": ExperimentConfig(
            robot="panda", settings=(2, 3), train_duration=3.0, test_duration=2.0,
            inverse=_SMOKE, forward=_SMOKE, rollout_seconds=0.5,
        ),
        "data_efficiency": ExperimentConfig(
            robot="ur10", settings=(2, 3), train_duration=3.0, test_duration=2.0,
            inverse=_SMOKE, forward=_SMOKE, rollout_seconds=0.5,
        ),
    }, description="toy sizes for CI (a few seconds of data per setting)",
       seed_studies={"dof_sweep": {"settings": (3,), "seeds": (0, 1, 2)},
                     "data_efficiency": {"settings": (2, 3), "seeds": (0, 1, 2)}},
       studies={"lagrangian": {"data_efficiency": {"settings": (2,)}, "forward_use": {"settings": ("dof_sweep:3",)}},
                "low_noise": {"data_efficiency": {"settings": (3,), "noise_std": 0.001}}}),
}


def profile_names() -> tuple[str, ...]:
    """Names accepted by :func:`get_profile`."""
    return tuple(PROFILES)


def get_profile(name: str | None = None) -> Profile:
    """The profile called ``name``; None: :func:`i2f_tutorial.runmode.profile` (``smoke`` under ``I2F_SMOKE=1``,
    else ``$I2F_PROFILE``, else ``book``).

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if name is None:
        name = runmode.profile()
    if not isinstance(name, str) or name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; known profiles: {profile_names()}")
    return PROFILES[name]


for _name in ("dof_sweep", "data_efficiency"):  # the same objects: one configuration, one cache key, one folder
    PROFILES["book"].experiments[_name] = PROFILES["paper"].experiments[_name]

