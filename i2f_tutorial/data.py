"""Reference trajectories and data sets (paper section 4).

The paper's trajectories are "different realizations of Gaussian noise filtered with a
low-pass filter, with cut-off frequency 1 Hz", 100 s at 100 Hz, torques corrupted by
Gaussian noise with std 0.01 N·m. The recipe (from the authors' code, see the notes):
white noise through a 2nd-order Butterworth low-pass applied causally three times; here
the velocities and accelerations are the analytic-quality central differences of the
band-limited positions, so (q, q̇, q̈) are consistent to numerical precision, and the
torques come from Pinocchio's RNEA on exactly those samples.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy import signal

from ._checks import as_batches, as_real_array, check_alloc, check_number, check_range, check_seed
from .logs import DEFAULT_ORDER, prepare_log

if TYPE_CHECKING:
    from .robots import BlackBoxRobot, Robot

__all__ = ["Dataset", "blocked_folds", "novel_split", "reference_trajectory", "simulate"]

#: Seconds of filtered noise discarded at the start so the causal filter has settled.
_BURN_IN = 5.0


def reference_trajectory(
    robot: "Robot",
    duration: float = 100.0,
    rate: float = 100.0,
    cutoff: float = 1.0,
    amplitude: float | npt.ArrayLike = 0.5,
    seed: int = 0,
    margin: float = 0.1,
    velocity_fraction: float = 0.9,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Filtered-noise joint trajectory around ``robot.q_home`` inside the joint limits.

    Args:
        robot: a :class:`~i2f_tutorial.robots.Robot` (for its DoF, centre and limits).
        duration: length in s. rate: samples per s. cutoff: low-pass cut-off in Hz.
        amplitude: standard deviation of each joint's excursion in rad (scalar or ``(n,)``).
            It is reduced per joint, if needed, so the positions stay ``margin`` rad inside
            the position limits and the speeds below ``velocity_fraction`` of the limits.
        seed: seed of the white noise.
    Returns:
        ``(q, qd, qdd)``, each of shape ``(T, n)`` with ``T = round(duration * rate)``.
    """
    n = robot.dof
    seed = check_seed("seed", seed)
    for nm, v in (("duration", duration), ("rate", rate), ("cutoff", cutoff)):
        check_number(nm, v, low=0.0)
    if cutoff >= rate / 2:
        raise ValueError(f"cutoff ({cutoff} Hz) must be below the Nyquist frequency rate/2 = {rate / 2} Hz")
    T = int(round(duration * rate))
    if T < 3:
        raise ValueError(f"duration * rate must give at least 3 samples, got {T}")
    check_alloc(f"reference_trajectory(duration={duration!r}, rate={rate!r})", 4 * (T + int(round(_BURN_IN * rate))) * n)
    amp = as_real_array("amplitude", amplitude, f"() or ({n},)")
    if amp.shape not in ((), (n,)):
        raise ValueError(f"amplitude must be a scalar or shape ({n},), got shape {amp.shape}")
    amp = np.broadcast_to(amp, (n,))
    if not np.all(np.isfinite(amp)) or np.any(amp <= 0):
        raise ValueError(f"amplitude must be positive, a scalar or shape ({n},); got {amplitude!r}")
    dt = 1.0 / rate
    burn = int(round(_BURN_IN * rate))
    rng = np.random.default_rng(seed)
    white = rng.standard_normal((T + burn, n))
    b, a = signal.butter(2, cutoff, btype="low", fs=rate)
    x = white
    for _ in range(3):
        x = signal.lfilter(b, a, x, axis=0)
    x = x[burn:]
    x = x / x.std(axis=0)
    dx = np.gradient(x, dt, axis=0, edge_order=2)
    # shrink joints whose excursion or speed would leave the limits
    up = np.maximum(robot.q_upper - margin - robot.q_home, 1e-9)
    lo = np.maximum(robot.q_home - (robot.q_lower + margin), 1e-9)
    with np.errstate(divide="ignore"):
        s_pos = np.minimum(up / np.maximum(x.max(axis=0), 1e-12), lo / np.maximum(-x.min(axis=0), 1e-12))
        s_vel = velocity_fraction * robot.qd_limit / np.abs(dx).max(axis=0)
    scale = np.minimum(amp, np.minimum(s_pos, s_vel))
    q = robot.q_home + scale * x
    qd = np.gradient(q, dt, axis=0, edge_order=2)
    qdd = np.gradient(qd, dt, axis=0, edge_order=2)
    return q, qd, qdd


@dataclass
class Dataset:
    """Samples ``{(q_t, q̇_t, q̈_t), τ_t}`` of one robot (the paper's 𝒟).

    Attributes:
        q, qd, qdd: positions, velocities, accelerations, shape ``(T, n)``.
        tau: measured torques (``tau_true`` plus Gaussian noise), shape ``(T, n)``, N·m.
        tau_true: noise-free torques, shape ``(T, n)``; None for a real robot's log (no noise-free
            torques exist: :meth:`true_torques` says so, metrics use ``tau``).
        robot_name, dof, seed, rate (Hz), noise_std (N·m; NaN: unknown, a real log): metadata.
        robot_id: the recording robot's :attr:`~i2f_tutorial.robots.Robot.fingerprint` ("" when
            unknown, e.g. data from hardware); models refuse data recorded on another robot.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    tau_true: np.ndarray | None = None
    robot_name: str = ""
    dof: int = 0
    seed: int = 0
    rate: float = 100.0
    noise_std: float = 0.0
    meta: dict = field(default_factory=dict)
    robot_id: str = ""

    _ARRAYS = ("q", "qd", "qdd", "tau", "tau_true")

    def __post_init__(self):
        n = int(np.shape(self.q)[1]) if np.ndim(self.q) == 2 else None
        names = self._present()
        arrays, _ = as_batches(n, **{k: getattr(self, k) for k in names})
        for k, arr in zip(names, arrays):
            setattr(self, k, arr)
        if self.dof and self.dof != arrays[0].shape[1]:
            raise ValueError(f"dof={self.dof} does not match arrays of shape {arrays[0].shape}")
        self.dof = arrays[0].shape[1]

    def _present(self) -> tuple[str, ...]:
        return self._ARRAYS if self.tau_true is not None else self._ARRAYS[:-1]

    @property
    def has_true_torques(self) -> bool:
        """Whether noise-free torques ``tau_true`` exist (simulated data; False for a real log)."""
        return self.tau_true is not None

    def true_torques(self) -> np.ndarray:
        """The noise-free torques ``tau_true``, shape ``(T, n)``.

        Raises:
            ValueError: not available (a real robot's log has only the measured ``tau``).
        """
        if self.tau_true is None:
            raise ValueError(f"noise-free torques (tau_true) are not available for {self.robot_name or 'this data set'!r}: "
                             "a real robot's log has only the measured torques (dataset.tau); score against those")
        return self.tau_true

    @classmethod
    def from_arrays(cls, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, *, rate: float | None = None,
                    t: npt.ArrayLike | None = None, qdd: npt.ArrayLike | None = None,
                    robot: "Robot | BlackBoxRobot | None" = None, name: str = "", cutoff: float | None = None,
                    order: int = DEFAULT_ORDER, smooth: bool | None = None, warn: bool = True) -> "Dataset":
        """A data set from a robot's log (no noise-free torques: ``tau_true`` is None).

        Uneven time stamps ``t`` are resampled to ``rate`` (linear interpolation, anti-aliased when
        downsampling: :func:`i2f_tutorial.logs.resample`); a missing q̈ is estimated from q̇ by a
        zero-phase Butterworth low-pass and central differences (:func:`i2f_tutorial.logs.estimate_acceleration`;
        check it with :func:`i2f_tutorial.logs.filter_check`), and then q, q̇ and τ pass through the same
        zero-phase filter (``smooth``), so that a forward model's input τ and its q̈ reference see the same
        signal processing (``smooth=False``: the raw q, q̇, τ). The cut-off is chosen from q̇'s spectrum
        (:func:`i2f_tutorial.logs.auto_cutoff`: 2-10 Hz) unless given; a joint whose q̈ estimate is mostly
        noise is warned about (:class:`i2f_tutorial.logs.NoisyAccelerationWarning`).

        Args:
            q, qd, tau: positions (rad; m for prismatic joints), velocities, measured torques (N·m),
                shape ``(T, n)``.
            rate: Hz: the rate of a uniform log (``t`` None), or the rate to resample ``t``'s samples
                to (default: their median rate, rounded to 4 significant digits).
            t: time stamps in s, shape ``(T,)``, strictly increasing; None: uniform at ``rate``.
            qdd: measured accelerations ``(T, n)``, or None to estimate them.
            robot: the robot that made the log (:func:`~i2f_tutorial.robots.black_box`, or a model from
                :func:`~i2f_tutorial.robots.from_urdf`): its DoF is checked and its fingerprint recorded.
                None: the data set belongs to no robot (any model of its DoF takes it).
            name: the log's name (``meta["name"]``; also ``robot_name`` when ``robot`` is None).
            cutoff: the filter's cut-off, Hz, or None (default): :func:`i2f_tutorial.logs.auto_cutoff`
                (ten times q̇'s motion band, clipped to 2-10 Hz; 10 Hz, or ``rate / 5`` below 50 Hz, for a
                log under 16 s). order: its Butterworth order (default 4, applied forward and backward).
            smooth: low-pass q, q̇, τ (and a given q̈) with the q̈ filter. None (default): True when q̈ is
                estimated, False when given. False: the raw signals.
            warn: warn about joints whose estimated q̈ has an in-band SNR below 1 (``meta["qdd_snr"]``).
        Returns:
            A :class:`Dataset` with ``tau_true=None``, ``noise_std`` NaN (unknown), ``meta`` saying how
            q̈ was obtained (``"qdd"``, ``"smooth"``, ``"cutoff_hz"``, ``"cutoff_rule"``, ``"qdd_snr"``).
        Warns:
            NoisyAccelerationWarning: an estimated q̈ with in-band SNR below 1 on some joint (named).
        Raises:
            ValueError: NaN or inf, arrays of different lengths or DoF, a robot of another DoF, time
                stamps that go backwards or repeat, a log too short for the filter, no rate and no ``t``.
        """
        dof = None if robot is None else int(robot.dof)
        log = prepare_log(q, qd, tau, rate=rate, t=t, qdd=qdd, dof=dof, cutoff=cutoff, order=order, smooth=smooth,
                          warn=warn)
        meta = dict(log.meta, name=str(name), source="log")
        return cls(log.q, log.qd, log.qdd, log.tau, None, robot_name=robot.name if robot is not None else str(name),
                   dof=log.q.shape[1], rate=log.rate, noise_std=float("nan"), meta=meta,
                   robot_id=getattr(robot, "fingerprint", "") if robot is not None else "")

    def __len__(self) -> int:
        return self.q.shape[0]

    def __repr__(self) -> str:
        return (
            f"Dataset({self.robot_name!r}, T={len(self)}, dof={self.dof}, {self.duration:g} s at {self.rate:g} Hz, "
            f"noise_std={self.noise_std:g}, seed={self.seed})"
        )

    @property
    def duration(self) -> float:
        """Length in seconds."""
        return len(self) / self.rate

    @property
    def x_inverse(self) -> np.ndarray:
        """Inverse-dynamics GP inputs ``x = (q, q̇, q̈)``, shape ``(T, 3n)``."""
        return np.hstack([self.q, self.qd, self.qdd])

    @property
    def x_forward(self) -> np.ndarray:
        """Forward-dynamics GP inputs ``(q, q̇, τ)`` (measured τ), shape ``(T, 3n)``."""
        return np.hstack([self.q, self.qd, self.tau])

    def subset(self, idx: slice | npt.ArrayLike) -> "Dataset":
        """The samples at ``idx`` (indices, slice or boolean mask) as a new data set."""
        if isinstance(idx, (str, bytes)) or not (isinstance(idx, slice) or np.asarray(idx).dtype.kind in "iub"
                                                    or np.size(idx) == 0):
            raise TypeError(f"idx must be indices, a slice or a boolean mask, got {idx!r}")
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        for k in self._present():
            kw[k] = getattr(self, k)[idx]
        kw["meta"] = dict(self.meta)
        if np.ndim(kw["q"]) == 2 and kw["q"].shape[0] == 0:
            raise ValueError(f"subset(idx) selects no sample of this data set of {len(self)} samples "
                             f"(idx: {type(idx).__name__} of shape {np.shape(idx)})")
        return Dataset(**kw)

    def first_seconds(self, seconds: float) -> "Dataset":
        """The first ``seconds`` of the data set (for the data-efficiency experiment)."""
        check_number("seconds", seconds, low=0.0)
        if seconds > self.duration + 1e-9:
            raise ValueError(f"seconds must be in (0, {self.duration:g}], got {seconds!r}")
        n = int(round(seconds * self.rate))
        if n < 1:
            raise ValueError(f"first_seconds({seconds!r}) selects no sample at {self.rate:g} Hz: ask for at least "
                             f"{0.5 / self.rate:g} s")
        return self.subset(slice(0, n))

    def split(self, test_fraction: float = 0.5, seed: int = 0) -> tuple["Dataset", "Dataset"]:
        """Random split into (train, test), reproducible from ``seed``."""
        check_range("test_fraction", test_fraction, 0.0, 1.0, high_open=True)
        perm = np.random.default_rng(check_seed("seed", seed)).permutation(len(self))
        n_test = int(round(test_fraction * len(self)))
        if n_test == 0 or n_test == len(self):
            raise ValueError(f"test_fraction={test_fraction} leaves an empty split of {len(self)} samples")
        return self.subset(np.sort(perm[n_test:])), self.subset(np.sort(perm[:n_test]))

    def save(self, path: str | Path) -> Path:
        """Save to ``.npz`` (exact round trip with :meth:`load`); written atomically."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp,
            **{k: getattr(self, k) for k in self._present()},
            robot_name=np.array(self.robot_name),
            dof=np.array(self.dof),
            seed=np.array(self.seed),
            rate=np.array(self.rate),
            noise_std=np.array(self.noise_std),
            robot_id=np.array(self.robot_id),
        )
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Dataset":
        """Load a data set written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no data set file at {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in cls._ARRAYS[:-1] + ("robot_name", "dof", "seed", "rate", "noise_std") if k not in z]
                if missing:
                    raise ValueError(f"missing arrays {missing}")
                return cls(
                    **{k: z[k] for k in cls._ARRAYS[:-1]},
                    tau_true=z["tau_true"] if "tau_true" in z else None,
                    robot_name=str(z["robot_name"]),
                    dof=int(z["dof"]),
                    seed=int(z["seed"]),
                    rate=float(z["rate"]),
                    noise_std=float(z["noise_std"]),
                    robot_id=str(z["robot_id"]) if "robot_id" in z else "",
                )
        except Exception as err:  # a truncated zip, a foreign .npz or .npy, pickled objects, bad shapes
            raise ValueError(f"{path} is not a valid i2f_tutorial data set (.npz written by Dataset.save): {err}") from err


def simulate(
    robot: "Robot",
    duration: float = 100.0,
    rate: float = 100.0,
    cutoff: float = 1.0,
    noise_std: float = 0.01,
    seed: int = 0,
    amplitude: float | npt.ArrayLike = 0.5,
) -> Dataset:
    """Simulate a data set: a reference trajectory and its torques (eq. 1) with noise.

    Args:
        robot: a :class:`~i2f_tutorial.robots.Robot`.
        duration, rate, cutoff, amplitude: see :func:`reference_trajectory`.
        noise_std: std of the Gaussian noise on the measured torques, N·m (0.01 in the paper).
        seed: one seed for both the trajectory and the noise (same seed, bit-identical data).
    Returns:
        A :class:`Dataset` with ``q, qd, qdd, tau, tau_true`` of shape ``(T, n)``.
    """
    if not (hasattr(robot, "dof") and callable(getattr(robot, "inverse_dynamics", None))):
        raise TypeError(f"robot must be an i2f_tutorial.robots.Robot (robots.load or robots.from_urdf), got {robot!r}")
    for nm, v in (("duration", duration), ("rate", rate), ("cutoff", cutoff)):
        check_number(nm, v, low=0.0)
    check_number("noise_std", noise_std, low=0.0, strict=False)
    check_seed("seed", seed)
    q, qd, qdd = reference_trajectory(robot, duration, rate, cutoff, amplitude, seed)
    tau_true = robot.inverse_dynamics(q, qd, qdd)
    noise_rng = np.random.default_rng([seed, 1])
    tau = tau_true + noise_std * noise_rng.standard_normal(tau_true.shape)
    return Dataset(q, qd, qdd, tau, tau_true, robot_name=robot.name, dof=robot.dof, seed=seed, rate=rate, noise_std=noise_std,
                   robot_id=getattr(robot, "fingerprint", ""))


def blocked_folds(n_samples: int, n_folds: int, gap: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Blocked (contiguous) K-fold splits of ``n_samples`` time-ordered samples, with a purge gap.

    The samples are cut into ``n_folds`` contiguous blocks of (nearly) equal length; fold ``f`` validates on
    block ``f`` and trains on every sample more than ``gap`` samples away from it (the ``gap`` samples before and
    after the block are left out of both: blocked cross-validation with purging, Bergmeir and Benitez 2012;
    Roberts et al. 2017). Samples close in time are close in state along a trajectory, so an ordinary shuffled
    K-fold would let a validation sample's time neighbours vouch for it.

    Args:
        n_samples: the number of samples (>= 2). n_folds: the number of blocks (2 <= n_folds <= n_samples).
        gap: samples purged on each side of a validation block (>= 0).
    Returns:
        ``[(train_idx, val_idx), ...]``, one pair of sorted index arrays per fold.
    Raises:
        TypeError: a non-integer argument. ValueError: too few samples, folds out of range, a negative gap, or a
            gap that leaves a fold without training samples.
    """
    n_samples = check_number("n_samples", n_samples, low=2, strict=False, integer=True)
    n_folds = check_number("n_folds", n_folds, low=2, strict=False, integer=True)
    gap = check_number("gap", gap, low=0, strict=False, integer=True)
    if n_folds > n_samples:
        raise ValueError(f"n_folds must be at most the number of samples ({n_samples}), got {n_folds}")
    edges = np.linspace(0, n_samples, n_folds + 1).round().astype(int)
    idx = np.arange(n_samples)
    out = []
    for f in range(n_folds):
        lo, hi = edges[f], edges[f + 1]
        train = idx[(idx < lo - gap) | (idx >= hi + gap)]
        if train.size == 0:
            raise ValueError(f"a purge gap of {gap} samples leaves fold {f} of {n_folds} ({hi - lo} samples of "
                             f"{n_samples}) without training samples: use a smaller gap or more samples")
        out.append((train, idx[lo:hi]))
    return out


def novel_split(ds: Dataset, *, test_fraction: float = 0.2, radius: float = 0.5, guard: float = 1.0,
                min_train_fraction: float = 0.4, candidates: int = 16, choose: str = "most_training"
                ) -> tuple[Dataset, Dataset]:
    """A ``(train, test)`` split of any log whose test states the training set does not replay.

    The rule (every number an argument):

    1. States are ``(q, q̇)``, each column standardized by its mean and standard deviation over the
       whole log (a column that does not move: scale 1).
    2. The test set is a contiguous block of ``round(test_fraction · T)`` samples; ``candidates`` blocks
       are tried, their starts evenly spaced from the log's start to its end.
    3. For a block, the training pool is every sample more than ``guard`` seconds away from it (so that
       the zero-phase filter, a few tenths of a second long, carries no test sample into training); of
       the pool, every sample within ``radius`` (standardized units) of some test state is removed. If that
       leaves fewer than ``min_train_fraction · T`` samples, the radius shrinks until it leaves exactly
       that many (the block is skipped if even the whole pool is too small).
    4. The block kept (``choose``): ``"most_training"`` (default) the one that keeps the most training samples
       among those whose full ``radius`` was kept (every test state at least ``radius`` from every training
       state: no replay, yet the test states as near the training data as that allows); if none keeps it, the
       farthest; ``"farthest"``: the one whose test states lie farthest from their nearest training state (the
       largest median nearest-training distance: hard extrapolation).

    A periodic or retraced log thus loses the repetitions of the test block from its training set: on the
    Panda's log (period 13.33 s) and the UR10's (two cycles) the median distance grows from 0.021 and 0.0045
    (the replay split, :func:`i2f_tutorial.real_logs.load_split`) to above ``radius``.

    Args:
        ds: a data set (a log in time order). test_fraction: the block's share of the log, in (0, 0.5].
        radius: the exclusion radius, standardized units (0.5: half a standard deviation in one coordinate).
        guard: seconds between the block and any training sample. min_train_fraction: the least share of
            the log the training set keeps, in (0, 1). candidates: blocks tried (at least 1).
    Returns:
        ``(train, test)``; ``train`` is not contiguous (samples in time order). Both carry
        ``meta["split"] = "novel"`` and ``meta["novel_split"]``: ``test_start``, ``test_stop`` (sample
        indices), ``radius`` (the one used), ``guard_s``, ``train_fraction``, ``median_distance``.
    Raises:
        ValueError: bad arguments, or no block leaves ``min_train_fraction`` of the log for training.
    """
    from scipy.spatial import cKDTree

    check_range("test_fraction", test_fraction, 0.0, 0.5, low_open=True)
    check_range("min_train_fraction", min_train_fraction, 0.0, 1.0, low_open=True, high_open=True)
    check_number("radius", radius, low=0.0)
    check_number("guard", guard, low=0.0)
    if isinstance(candidates, bool) or not isinstance(candidates, (int, np.integer)) or candidates < 1:
        raise ValueError(f"candidates must be a positive integer, got {candidates!r}")
    if choose not in ("most_training", "farthest"):
        raise ValueError(f"choose must be 'most_training' or 'farthest', got {choose!r}")
    T = len(ds)
    L = int(round(test_fraction * T))
    need = int(np.ceil(min_train_fraction * T))
    g = int(round(guard * ds.rate))
    if L < 1:
        raise ValueError(f"test_fraction={test_fraction} gives an empty test block of a log of {T} samples")
    x = np.hstack([ds.q, ds.qd])
    sd = x.std(0)
    x = (x - x.mean(0)) / np.where(sd > 1e-12, sd, 1.0)
    best = None
    found = []
    for s in np.unique(np.linspace(0, T - L, int(candidates)).round().astype(int)):
        pool = np.r_[0:max(s - g, 0), min(s + L + g, T):T]
        if len(pool) < need:
            continue
        d_pool = cKDTree(x[s:s + L]).query(x[pool])[0]
        r = float(radius)
        if np.sum(d_pool >= r) < need:
            r = float(np.sort(d_pool)[::-1][need - 1])
        keep = pool[d_pool >= r]
        med = float(np.median(cKDTree(x[keep]).query(x[s:s + L])[0]))
        found.append((med, int(s), keep, r))
    if found:
        full = [f for f in found if f[3] >= float(radius)]
        if choose == "most_training" and full:
            best = max(full, key=lambda f: (len(f[2]), f[0]))
        else:
            best = max(found, key=lambda f: f[0])
    if best is None:
        raise ValueError(f"no test block of {L} samples leaves {need} training samples ({min_train_fraction:g} of the "
                         f"log) {guard:g} s away from it: lower test_fraction, guard or min_train_fraction")
    med, s, keep, r = best
    info = {"test_start": s, "test_stop": s + L, "radius": r, "guard_s": float(guard), "choose": choose,
            "train_fraction": len(keep) / T, "median_distance": med}
    train, test = ds.subset(keep), ds.subset(slice(s, s + L))
    for part in (train, test):
        part.meta.update(split="novel", novel_split=dict(info))
    return train, test
