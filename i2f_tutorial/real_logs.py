"""Public logs of real robots, by name, as data sets (fetched with pooch, hashes checked).

=====================  =========================================================================
``"ur10_picknplace"``  a real UR10 moving a 5 kg object (Polydoros, Nalpantidis and Krüger, IROS
                       2015): q, q̇, q̈, τ at 125 Hz, 12,349 samples (98.8 s), MIT licence.
``"panda_exciting"``   a real Franka Emika Panda on an identification trajectory (Gaz, Cognetti,
                       Oliva, Robuffo Giordano and De Luca, RA-L 2019): q, q̇, τ at about 1 kHz with
                       uneven time stamps, 21 s, GPL-3.0; resampled to 200 Hz, q̈ estimated.
=====================  =========================================================================

Where the files come from, in this order (:func:`fetch`):

1. ``data_dir=`` or the environment variable ``I2F_DATA_DIR`` (:data:`ENV_VAR`): a folder laid out
   as ``ur10-picknplace/URpickNplace.mat`` and ``panda-exciting/exciting_traj_*.txt`` (the layout
   of the project's ``../shared/data`` mirror). Nothing is downloaded for a file found there.
2. The cache, ``$I2F_CACHE_DIR/real-logs`` (default ``~/.cache/i2f-tutorial/real-logs``), filled by
   pooch from each log's origin URL pinned to a commit (never when ``I2F_OFFLINE=1``).

Every file's SHA-256 is checked wherever it comes from. The logs are never part of the repository.

What the UR10 log's torques are (checked against example-robot-data's UR10, :func:`nominal_robot`):
its RNEA on the test split gives a torque nMSE per joint of 1.50, 41.8, 21.4, 1.08, 1.38, 1.16 (q̈
estimated; 1.53, 42.0, 21.6, ... with the logged q̈), worse than predicting the mean. No joint
convention repairs it: over 384 sign and zero-offset conventions for joints 2-4 (signs ±1,
offsets 0, ±π/2, π), a per-joint least-squares fit ``τ ≈ a·RNEA + b·q̇ + c·sign q̇ + d`` on the
moving samples explains at best 14 % of the shoulder's torque variance (friction terms alone: 11 %;
the log's own convention: 11 %), and no time shift within ±8 s lifts the correlation above 0.28.
The log is two pick-and-place cycles (home, pick, place, home: 3.7-43.8 s and 50.8-92.6 s); the test
split is the second cycle's return home and its final stop. At rest the torques are no function of
the state: the three full stops (Σ|q̇| < 0.001 rad/s, at 0-3.7, 43.8-50.8 and 92.6-98.8 s) sit at the
same home configuration (within 0.03 rad) with mean torques of -9.2, +13.0 and -9.3 N·m on the base
and 1.5, -10.2 and 9.2 N·m on the shoulder (static friction holding whatever torque the motion
left, and perhaps the held 5 kg object). Treat the nominal UR10 as a weak prior for this log. The
Panda's nominal model fits its log (test nMSE 0.10, 0.035, 0.053, 0.34, 0.37, 0.20, 0.98; with the
identified friction :func:`panda_friction`: 0.095, 0.036, 0.046, 0.33, 0.21, 0.22, 0.038).

The Panda's published identified model (:func:`panda_identified`, Gaz et al. 2019, their supplementary
material's Tables VIII and IX: :data:`PANDA_INERTIA`) on example-robot-data's kinematics predicts the
same test segment, with :func:`panda_friction`, with a torque nMSE per joint of 0.017, 0.0021, 0.0020,
0.0066, 0.020, 0.0095 and 0.058. example-robot-data's Panda already carries the same identified links 1-7,
but adds the Franka Hand and its fingers (0.76 kg) to link 7; the log is fitted far better without them
(so the logged arm presumably carried no hand: an inference from the fit, not documented at the origin).

Signal processing (:func:`load`): every signal of a log passes through one zero-phase filter, the
one the q̈ estimate uses (:attr:`LogInfo.cutoff`: UR10 10 Hz, Panda 5 Hz, its motion lying below
0.5 Hz; the UR10's logged q̈, an unfiltered backward difference, is filtered alike), so a forward
model's input τ and its q̈ reference see the same processing (``smooth=False``: the raw signals).
Raw τ against the 10 Hz q̈ put a floor under any forward model's q̈ nMSE, per joint, of 0.37, 0.24,
0.40, 0.49, 1.8, 2.0, 1.3 (Panda) and 930, 540, 1.9e3, 1.4e4, 3.8e5, 3.9e8 (UR10), now 0
(``benchmarks/bench_real_scoring.py``). The torque and q̈ numbers quoted above were measured before
this change (raw signals, 10 Hz).

Splits (:func:`load_split`, ``split="replay"``, the default) are fixed: train on the first part of a log, test on its last part,
one second apart (so that the zero-phase filter, a few tenths of a second long, does not carry
test samples into the training set): UR10 train ``[0, 78) s`` (9,750 samples), test
``[79, 98.8) s`` (2,474 samples); Panda train ``[0, 14) s`` (2,800 at 200 Hz), test ``[15, 21) s``
(1,200). Its test states replay training states (the Panda's trajectory is periodic, 13.33 s; the
UR10's second cycle retraces its first): median nearest-training distance 0.011 (Panda) and 0.0023
(UR10; 0.021 and 0.0045 on the raw signals). ``split="novel"`` (:func:`i2f_tutorial.data.novel_split`)
does not replay: a contiguous fifth of the log as test, no training state within 0.5 (standardized)
of a test state nor within 1 s of the block: Panda test [9.0, 13.2) s, 2,960 training samples (70 %
of the log), median distance 4.4; UR10 test [36.9, 56.6) s, 6,468 (52 %), median 4.5.
"""
from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from .data import Dataset
from .logs import DEFAULT_ORDER

if TYPE_CHECKING:
    from .robots import Robot

__all__ = ["LOGS", "SPLITS", "ENV_VAR", "OFFLINE_VAR", "LogInfo", "info", "cache_dir", "fetch", "load", "load_split", "read_ur10",
           "read_panda",
           "nominal_robot", "panda_friction", "PANDA_FRICTION", "PANDA_DH", "PANDA_INERTIA", "panda_identified",
           "check_panda"]

#: Environment variable naming a folder that holds the log files (offline use).
ENV_VAR = "I2F_DATA_DIR"
#: Set to ``1`` to never download (a missing file is then an error saying where to put it).
OFFLINE_VAR = "I2F_OFFLINE"


@dataclass(frozen=True)
class LogInfo:
    """A public log: where it comes from, its files and hashes, licence, citation and fixed split.

    Attributes:
        name: the log's name. robot: the example-robot-data model of the same robot (:func:`nominal_robot`).
        folder: its sub-folder in a data folder and in the cache. files: file name -> SHA-256.
        repository, commit: the origin (GitHub), pinned. base_url: the raw download prefix of ``files``.
        licence, citation: of the data. rate: the data set's rate (Hz).
        train, test: the fixed ("replay") split, ``(start, end)`` in seconds (``end`` None: the log's end).
        notes: what is known of the log (columns, conventions, numbers observed).
        cutoff: the cut-off (Hz) of the zero-phase filter every signal of the log passes through (q̈
            estimated from it, and q, q̇, τ filtered alike); None: :func:`~i2f_tutorial.logs.auto_cutoff`.
    """

    name: str
    robot: str
    folder: str
    files: dict
    repository: str
    commit: str
    base_url: str
    licence: str
    citation: str
    rate: float
    train: tuple
    test: tuple
    notes: str = ""
    cutoff: float | None = None


_UR10_COMMIT = "3e6d5f77a015ebdf0bafc4998b7d24f4413afabd"
_PANDA_COMMIT = "24d85ce4e648e2e894c832bfeee9b16711eb1a1a"
_GITHUB_RAW = "https://raw.githubusercontent.com"

_INFO = {
    "ur10_picknplace": LogInfo(
        name="ur10_picknplace", robot="ur10", folder="ur10-picknplace",
        files={"URpickNplace.mat": "47aa0fab415c8a7d835901efd3caeb8554e7a80e53a1609bf99fbacc52863c7a"},
        repository="woutervandijk0/Inverse_dynamics_learning", commit=_UR10_COMMIT,
        base_url=f"{_GITHUB_RAW}/woutervandijk0/Inverse_dynamics_learning/{_UR10_COMMIT}/Data/InverseDynamics/",
        licence="MIT",
        citation=("A. S. Polydoros, L. Nalpantidis and V. Krüger, \"Real-time deep learning of robotic manipulator "
                  "inverse dynamics\", IEEE/RSJ IROS 2015 (data mirrored by W. van Dijk, Inverse_dynamics_learning)"),
        rate=125.0, train=(0.0, 78.0), test=(79.0, None),
        notes=("urPicknPlace (12,349 x 24): q, qd, qdd, tau of joints 1-6 (rad, rad/s, rad/s^2, N m); "
               "urPicknPlaceHyper repeats its rows (unused). 125 Hz: differences of q match qd at 8 ms. "
               "The logged qdd is an unfiltered backward difference of qd (its PSD over the central difference's "
               "rises as 1/cos^2(pi f / rate)); auto_cutoff gives 10 Hz (the clip: joint band edges 1.5-3.4 Hz, "
               "the wrist's qd holds a 52 Hz tone)."),
        cutoff=10.0,
    ),
    "panda_exciting": LogInfo(
        name="panda_exciting", robot="panda", folder="panda-exciting",
        files={"exciting_traj_positions.txt": "50bf82a082c439aff8220e8142985c8dd783f7ddc1415987cd75c9efb88bcf69",
               "exciting_traj_velocity.txt": "3340f299e926c501b66d540fa461ea0a7184b8dda32e505ebed062db57860d49",
               "exciting_traj_torques.txt": "11fda32785bb29ce444e14e0f45f4893aab7142dc6ee29576d828ab154852f9c",
               "exciting_traj_time.txt": "031063612f297011dc005ab29830903e36f4bfeba77bce59c0fbde13620fb20d"},
        repository="marcocognetti/FrankaEmikaPandaDynModel", commit=_PANDA_COMMIT,
        base_url=(f"{_GITHUB_RAW}/marcocognetti/FrankaEmikaPandaDynModel/{_PANDA_COMMIT}"
                  "/matlab/data/Exciting_Traj/Trajectory_1/rbt_log/"),
        licence="GPL-3.0",
        citation=("C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano and A. De Luca, \"Dynamic identification of the "
                  "Franka Emika Panda robot with retrieval of feasible parameters using penalty-based optimization\", "
                  "IEEE Robotics and Automation Letters 4(4), 2019"),
        rate=200.0, train=(0.0, 14.0), test=(15.0, None),
        notes=("One number per line, 7 per sample for q, qd, tau (rad, rad/s, N m), one time stamp (s) per sample: "
               "20,544 samples over 0-21.0 s, steps of 0.7-8.8 ms, no qdd. Periodic: 13.33 s. Motion below "
               "0.5 Hz; auto_cutoff gives 4.9 Hz."),
        cutoff=5.0,
    ),
}

#: Names accepted by :func:`load`.
LOGS = tuple(_INFO)

#: The Panda's friction identified by Gaz et al. (2019), per joint 1-7: ``A``, ``s``, ``alpha`` of
#: ``tau_f(qd) = -A / (1 + exp(-alpha s)) + A / (1 + exp(-alpha (qd + s)))`` (N m; :func:`panda_friction`).
PANDA_FRICTION = {
    "A": (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489),
    "s": (0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526),
    "alpha": (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336),
}

# The two tables below are published data of Gaz, Cognetti, Oliva, Robuffo Giordano and De Luca, RA-L 4(4),
# 2019, re-entered here as numbers. Provenance: repository marcocognetti/FrankaEmikaPandaDynModel (GPL-3.0),
#   PANDA_DH:      matlab/utils/Load_Franka_DH.m                 (commit 04d453de704a14b47462dcb12f8573a0d0278876)
#   PANDA_INERTIA: matlab/ConvertDynPars2VREP/DynPars2VREP.m    (commits 04d453de... and ffe84e575db5e9463d9b06555e0653e5da33946e,
#                  identical numbers), whose header says they are "those reported in tables VIII and IX of the
#                  Supplementary material" of the paper (pdf/RA-L_2019_PandaDynIdent_SUPPLEMENTARY_MATERIAL.pdf).

#: The Panda's kinematics in the modified Denavit-Hartenberg convention (Craig's) that Gaz et al. (2019)
#: express their link parameters in, joints 1-7: frame ``i`` is frame ``i-1`` moved by ``Rot_x(alpha_i)``,
#: ``Trans_x(a_i)``, ``Rot_z(q_i)``, ``Trans_z(d_i)`` (m, rad; the flange is 0.107 m further along ``z_7``).
#: Franka's own URDF frames, and so example-robot-data's joint frames, are these frames (:func:`check_panda`).
PANDA_DH = {
    "a": (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088),
    "d": (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0),
    "alpha": (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2),
}

#: The Panda's link parameters identified by Gaz et al. (2019) (feasible parameters retrieved from the
#: identified dynamic coefficients; supplementary material, Tables VIII and IX), links 1-7: ``mass`` (kg);
#: ``com``, the centre of mass in link frame ``i`` (:data:`PANDA_DH`; m); ``inertia``, the inertia tensor
#: about the centre of mass in axes parallel to link frame ``i``, as ``(Ixx, Ixy, Ixz, Iyy, Iyz, Izz)``
#: (kg m², the matrix's entries). Link 1's ``com`` z is not identifiable (it moves no joint torque) and is
#: published as 0. The table lists no hand or tool (link 7 is 0.736 kg; a Franka Hand alone is about 0.73 kg).
#: Used by :func:`panda_identified`.
PANDA_INERTIA = {
    "mass": (4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522),
    "com": ((3.875e-03, 2.081e-03, 0.0),
            (-3.141e-03, -2.872e-02, 3.495e-03),
            (2.7518e-02, 3.9252e-02, -6.6502e-02),
            (-5.317e-02, 1.04419e-01, 2.7454e-02),
            (-1.1953e-02, 4.1065e-02, -3.8437e-02),
            (6.0149e-02, -1.4117e-02, -1.0517e-02),
            (1.0517e-02, -4.252e-03, 6.1597e-02)),
    "inertia": ((7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03),
                (7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02),
                (3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02),
                (2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02),
                (3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03),
                (1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03),
                (1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03)),
}


def info(name: str) -> LogInfo:
    """The :class:`LogInfo` of a log by name (one of :data:`LOGS`).

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    if not isinstance(name, str) or name not in _INFO:
        raise ValueError(f"unknown log {name!r}; the known logs are {list(LOGS)} (for your own log use "
                         "data.Dataset.from_arrays)")
    return _INFO[name]


def cache_dir() -> Path:
    """Where pooch keeps downloaded logs: ``$I2F_CACHE_DIR/real-logs``, else ``~/.cache/i2f-tutorial/real-logs``."""
    env = os.environ.get("I2F_CACHE_DIR")
    root = Path(env).expanduser() if env else Path.home() / ".cache" / "i2f-tutorial"
    return root / "real-logs"


def _checked(path: Path, expected: str) -> Path:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    got = h.hexdigest()
    if got != expected:
        raise ValueError(f"{path} has SHA-256 {got}, but {expected} was expected: the file is not the published "
                         "log (truncated, edited or another version); replace it or delete it to download it again")
    return path


def fetch(name: str, *, data_dir: str | Path | None = None) -> dict[str, Path]:
    """The local paths of a log's files, checked against their SHA-256 (downloaded if needed).

    Args:
        name: one of :data:`LOGS`.
        data_dir: a folder holding ``<folder>/<file>`` (see the module docstring); default
            ``$I2F_DATA_DIR``. A file not found there is looked up in (or downloaded into)
            :func:`cache_dir` with pooch, unless ``I2F_OFFLINE=1``.
    Returns:
        file name -> path.
    Raises:
        ValueError: an unknown name; a file whose hash differs (naming the file and both hashes); a
            file neither on disk nor downloadable (saying where to put it).
    """
    meta = info(name)
    root = data_dir if data_dir is not None else os.environ.get(ENV_VAR) or None
    local = None if root is None else Path(root).expanduser() / meta.folder
    offline = os.environ.get(OFFLINE_VAR, "") not in ("", "0")
    out = {}
    for fname, sha in meta.files.items():
        if local is not None and (local / fname).is_file():
            out[fname] = _checked(local / fname, sha)
            continue
        cached = cache_dir() / meta.folder / fname
        if cached.is_file():
            out[fname] = _checked(cached, sha)
            continue
        where = (f"put it at {local / fname}" if local is not None else
                 f"put it at {cached}, or set {ENV_VAR} to a folder holding {meta.folder}/{fname}")
        if offline:
            raise ValueError(f"{fname} of log {name!r} is not on disk and {OFFLINE_VAR} forbids downloading it from "
                             f"{meta.base_url + fname}: {where}")
        try:
            import pooch

            got = pooch.retrieve(meta.base_url + fname, known_hash=None, fname=fname, path=cached.parent,
                                 progressbar=False)
        except Exception as err:  # no network, a proxy, a 404: say where the file goes instead
            raise ValueError(f"{fname} of log {name!r} is not on disk and could not be downloaded from "
                             f"{meta.base_url + fname} ({type(err).__name__}: {err}): {where}") from err
        try:
            out[fname] = _checked(Path(got), sha)
        except ValueError:
            Path(got).unlink(missing_ok=True)  # never keep a bad download in the cache
            raise
    return out


def read_ur10(path: str | Path, *, cutoff: float | None = None, order: int = DEFAULT_ORDER,
              qdd: str = "estimated", name: str = "ur10_picknplace", smooth: bool | None = None) -> Dataset:
    """A log in the format of ``URpickNplace.mat`` as a data set (no hash check: :func:`load` checks).

    Args:
        path: a MATLAB file with a variable ``urPicknPlace`` of shape ``(T, 24)``: columns 0-5 q (rad),
            6-11 q̇ (rad/s), 12-17 q̈ (rad/s²), 18-23 τ (N·m), uniform at 125 Hz.
        cutoff, order: the filter (:meth:`Dataset.from_arrays`; None: auto). qdd: ``"estimated"`` (default:
            filtered q̇, central differences) or ``"logged"`` (the file's q̈ columns, an unfiltered backward
            difference: then passed through the same filter as q, q̇ and τ, so that the two variants differ
            only in the differentiator). name: the data set's name.
        smooth: filter q, q̇, τ (and the logged q̈) too; None (default): True. False: raw signals.
    Raises:
        ValueError: no such variable, another number of columns, or the bad inputs of ``from_arrays``.
    """
    from scipy.io import loadmat

    if qdd not in ("estimated", "logged"):
        raise ValueError(f"qdd must be 'estimated' or 'logged', got {qdd!r}")
    mat = loadmat(str(path))
    if "urPicknPlace" not in mat:
        raise ValueError(f"{path}: expected a variable urPicknPlace (T x 24), found {sorted(k for k in mat if k[0] != '_')}")
    x = np.asarray(mat["urPicknPlace"], dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 24:
        raise ValueError(f"{path}: urPicknPlace must have 24 columns (q, qd, qdd, tau of 6 joints), got shape {x.shape}")
    return Dataset.from_arrays(x[:, 0:6], x[:, 6:12], x[:, 18:24], rate=_INFO["ur10_picknplace"].rate,
                               qdd=x[:, 12:18] if qdd == "logged" else None, name=name, cutoff=cutoff, order=order,
                               smooth=True if smooth is None else smooth)


def read_panda(folder: str | Path, *, rate: float | None = None, cutoff: float | None = None,
               order: int = DEFAULT_ORDER, name: str = "panda_exciting", smooth: bool | None = None) -> Dataset:
    """Logs in the format of the Panda's ``exciting_traj_*.txt`` as a data set (no hash check).

    Args:
        folder: holds ``exciting_traj_{positions,velocity,torques}.txt`` (one number per line, 7 per
            sample: rad, rad/s, N·m) and ``exciting_traj_time.txt`` (one time stamp per sample, s).
        rate: the rate to resample to (default 200 Hz). cutoff, order: the filter (None: auto). name: the
        data set's name. smooth: as :meth:`Dataset.from_arrays` (default: q, q̇, τ filtered with q̈'s filter).
    Raises:
        ValueError: a missing file, a count of numbers that is not 7 per sample, or the bad inputs of
            :meth:`Dataset.from_arrays` (uneven lengths, time stamps going backwards, ...).
    """
    folder = Path(folder)
    cols = {}
    for key in ("positions", "velocity", "torques", "time"):
        p = folder / f"exciting_traj_{key}.txt"
        if not p.is_file():
            raise ValueError(f"{p} is missing: a Panda log needs exciting_traj_{{positions,velocity,torques,time}}.txt")
        v = np.loadtxt(p, dtype=np.float64, ndmin=1).reshape(-1)
        if key != "time" and v.size % 7:
            raise ValueError(f"{p}: {v.size} numbers, not 7 per sample (joints 1-7)")
        cols[key] = v if key == "time" else v.reshape(-1, 7)
    return Dataset.from_arrays(cols["positions"], cols["velocity"], cols["torques"], t=cols["time"],
                               rate=_INFO["panda_exciting"].rate if rate is None else rate, name=name, cutoff=cutoff,
                               order=order, smooth=smooth)


def load(name: str, *, data_dir: str | Path | None = None, rate: float | None = None, cutoff: float | None = None,
         order: int = DEFAULT_ORDER, qdd: str = "estimated", smooth: bool = True) -> Dataset:
    """A public log as a :class:`~i2f_tutorial.data.Dataset` (measured torques only: ``tau_true`` None).

    The data set's ``robot_id`` is empty (the real robot is not the nominal model, so any model of its
    DoF takes it) and ``robot_name`` names the robot; ``meta`` holds the log's name, licence, citation
    and how q̈ was obtained.

    Args:
        name: one of :data:`LOGS`. data_dir: see :func:`fetch`.
        rate: Panda only: the rate to resample to (default 200 Hz); the UR10 log is uniform at 125 Hz.
        cutoff, order: the zero-phase filter of every signal (default: the log's :attr:`LogInfo.cutoff`,
            UR10 10 Hz, Panda 5 Hz; order 4: :meth:`Dataset.from_arrays`).
        qdd: ``"estimated"`` (default, both logs: filtered q̇, central differences) or, UR10 only,
            ``"logged"`` (the log's own q̈ column, an unfiltered backward difference, passed through the
            same filter as the other signals).
        smooth: True (default): q, q̇, τ (and a logged q̈) pass through the filter the q̈ estimate uses, so
            forward models' input τ and their q̈ reference see the same processing. False: raw signals.
    Raises:
        ValueError: an unknown name, ``qdd`` or ``rate``; see :func:`fetch`.
    """
    meta = info(name)
    allowed = ("estimated", "logged") if name == "ur10_picknplace" else ("estimated",)
    if qdd not in allowed:
        raise ValueError(f"qdd must be one of {allowed} for log {name!r}, got {qdd!r}")
    if name == "ur10_picknplace" and rate not in (None, meta.rate):
        raise ValueError(f"the UR10 log is uniform at {meta.rate:g} Hz; rate must be None or {meta.rate:g}, got {rate!r}")
    paths = fetch(name, data_dir=data_dir)
    cutoff = meta.cutoff if cutoff is None else cutoff
    if name == "ur10_picknplace":
        ds = read_ur10(paths["URpickNplace.mat"], cutoff=cutoff, order=order, qdd=qdd, name=name, smooth=smooth)
    else:
        ds = read_panda(paths["exciting_traj_time.txt"].parent, rate=rate, cutoff=cutoff, order=order, name=name,
                        smooth=smooth)
    ds.robot_name = f"{meta.robot} (real)"
    ds.meta.update(log=name, licence=meta.licence, citation=meta.citation,
                   origin=f"https://github.com/{meta.repository}/tree/{meta.commit}")
    return ds


#: The splits :func:`load_split` makes.
SPLITS = ("replay", "novel")


def load_split(name: str, split: str = "replay", **kwargs: Any) -> tuple[Dataset, Dataset]:
    """A ``(train, test)`` split of a log.

    * ``"replay"`` (default): the fixed split, the log's first part and its last, 1 s apart (module
      docstring). Its test states replay training states (the Panda's trajectory is periodic, the UR10's
      second cycle retraces its first): a score on it measures interpolation along a repeated path.
    * ``"novel"``: :func:`i2f_tutorial.data.novel_split` with its defaults: a contiguous test block
      (a fifth of the log) and a training set without any state near a test state.

    Both data sets' ``meta["split"]`` names the split (``"novel"`` adds ``meta["novel_split"]``: the rule's numbers).

    Args:
        name: one of :data:`LOGS`. split: one of :data:`SPLITS`. ``**kwargs``: as :func:`load`.
    Returns:
        ``(train, test)`` data sets.
    Raises:
        ValueError: an unknown split; see :func:`load`.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    novel = {k: kwargs.pop(k) for k in ("radius",) if k in kwargs}
    if novel and split != "novel":
        raise ValueError("radius= applies to split='novel' only")
    meta, ds = info(name), load(name, **kwargs)
    if split == "novel":
        from .data import novel_split

        return novel_split(ds, **novel)
    (a, b), (c, d) = meta.train, meta.test
    cut = [len(ds) if x is None else int(round(x * ds.rate)) for x in (a, b, c, d)]
    train, test = ds.subset(slice(cut[0], cut[1])), ds.subset(slice(cut[2], cut[3]))
    for part in (train, test):
        part.meta["split"] = "replay"
    return train, test


def nominal_robot(name: str) -> "Robot":
    """The example-robot-data model of the log's robot (vendor kinematics and inertia; no payload, no friction)."""
    from . import robots

    return robots.load(info(name).robot)


def panda_friction(qd: npt.ArrayLike) -> np.ndarray:
    """The Panda's identified friction torques (Gaz et al. 2019), shape ``(T, 7)``, N m.

    ``tau_f,i = -A_i / (1 + exp(-alpha_i s_i)) + A_i / (1 + exp(-alpha_i (qd_i + s_i)))``, coefficients
    :data:`PANDA_FRICTION`; it enters the measured torque as ``tau = RNEA(q, qd, qdd) + tau_f(qd)``.

    Args:
        qd: joint velocities, shape ``(T, 7)`` (or ``(7,)``), rad/s.
    """
    v = np.asarray(qd, dtype=np.float64)
    if v.shape[-1:] != (7,) or v.ndim > 2 or not np.all(np.isfinite(v)):
        raise ValueError(f"qd must be finite velocities of the Panda's 7 joints, shape (T, 7), got shape {v.shape}")
    A, s, a = (np.asarray(PANDA_FRICTION[k]) for k in ("A", "s", "alpha"))
    return -A / (1 + np.exp(-a * s)) + A / (1 + np.exp(-a * (v + s)))


def _dh_step(i: int, qi: float) -> np.ndarray:
    """The modified-DH transform from Panda frame ``i`` (0-based joint index) to frame ``i + 1``, 4 x 4."""
    a, d, al = PANDA_DH["a"][i], PANDA_DH["d"][i], PANDA_DH["alpha"][i]
    ca, sa, ct, st = math.cos(al), math.sin(al), math.cos(qi), math.sin(qi)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


#: Configurations :func:`check_panda` compares the joint frames at (rad; inside the Panda's limits).
_CHECK_Q = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                     [0.3, -0.7, 0.5, -1.9, -0.4, 1.6, 0.9],
                     [-1.1, 0.9, -0.6, -0.8, 1.3, 0.4, -2.1]])


def check_panda(robot: "Robot", what: str = "the robot") -> "Robot":
    """Check that ``robot`` is a 7-DoF Franka Emika Panda: its joint frames are :data:`PANDA_DH`'s.

    The identified parameters (:data:`PANDA_INERTIA`) are expressed in those frames, so they fit a model
    only where each joint frame sits relative to the previous one as the modified DH table says and joint 1
    turns about its own z axis (where the base is mounted does not matter). Checked by forward kinematics
    at three configurations, to 1e-6 m and 1e-6 rad.

    Args:
        robot: a :class:`~i2f_tutorial.robots.Robot`. what: how error messages name it.
    Returns:
        ``robot``.
    Raises:
        TypeError: not a robot. ValueError: a robot without a rigid-body model (a black box), another
            number of joints, or other kinematics (the message gives the largest difference).
    """
    if not hasattr(robot, "dof") or not hasattr(robot, "has_rigid_body"):
        raise TypeError(f"{what} must be a robots.Robot (a 7-DoF Franka Emika Panda), got {type(robot).__name__}")
    name = getattr(robot, "name", "?")
    if not robot.has_rigid_body:
        raise ValueError(f"{what} ({name!r}) has no rigid-body model, so it cannot be checked to be a Franka Emika "
                         "Panda; expected a Panda Robot, e.g. robots.load('panda') or real_logs.nominal_robot('panda_exciting')")
    if int(robot.dof) != 7 or any(t != "revolute" for t in robot.joint_types):
        raise ValueError(f"{what} must be a 7-DoF Franka Emika Panda (7 revolute joints), got {name!r} with "
                         f"{robot.dof} joints {tuple(robot.joint_types)}")
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    worst = 0.0
    for q in _CHECK_Q:
        pin.forwardKinematics(model, data, q)
        frames = [data.oMi[j].homogeneous for j in range(1, 8)]
        pin.forwardKinematics(model, data, np.zeros(7))
        first = np.linalg.solve(data.oMi[1].homogeneous, frames[0])  # joint 1 turns about its own z axis
        worst = max(worst, float(np.abs(first - _dh_step(0, q[0]) @ np.linalg.inv(_dh_step(0, 0.0))).max()))
        for i in range(1, 7):
            rel = np.linalg.solve(frames[i - 1], frames[i])
            worst = max(worst, float(np.abs(rel - _dh_step(i, q[i])).max()))
    if worst > 1e-6:
        raise ValueError(f"{what} ({name!r}) is not a Franka Emika Panda: its joint frames differ from the Panda's "
                         f"modified DH frames (real_logs.PANDA_DH) by up to {worst:.3g} (m or rad)")
    return robot


def _identified_parameters() -> np.ndarray:
    """:data:`PANDA_INERTIA` as Pinocchio's dynamic parameters about each joint frame, shape ``(70,)``."""
    import pinocchio as pin

    w = []
    for m, c, (xx, xy, xz, yy, yz, zz) in zip(PANDA_INERTIA["mass"], PANDA_INERTIA["com"], PANDA_INERTIA["inertia"]):
        inertia_c = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        # about the centre of mass, axes of the link frame = the joint frame (check_panda): no rotation needed
        w.append(pin.Inertia(float(m), np.asarray(c, dtype=np.float64), inertia_c).toDynamicParameters())
    return np.concatenate(w)


def panda_identified(base: "Robot | None" = None) -> "Robot":
    """The Panda with the link parameters identified on the real robot by Gaz et al. (2019).

    example-robot-data's Panda kinematics (:func:`~i2f_tutorial.robots.load`, all 7 joints) with every
    link's mass, centre of mass and inertia replaced by :data:`PANDA_INERTIA` (their supplementary
    material, Tables VIII and IX: links 1-7, no hand). What leaves the vendor model: the Franka Hand and its
    fingers, which example-robot-data merges into link 7 (0.76 kg; its meshes still show them); links 1-6
    of example-robot-data already are the same identified parameters. The rigid-body model has no friction:
    add :func:`panda_friction` (``τ = RNEA(q, q̇, q̈) + τ_f(q̇)``, the estimator ``"panda_identified"``).

    Checked against the repository's own gravity vector (``get_GravityVector.m``, from the identified
    coefficients): within 0.1 N·m on every joint (tests). Gravity is Pinocchio's, 9.81 m/s².

    Args:
        base: the Panda whose kinematics to keep (default ``robots.load("panda")``); it must pass
            :func:`check_panda`. Its friction coefficients are kept.
    Returns:
        A new 7-DoF :class:`~i2f_tutorial.robots.Robot` named ``"<base name>-gaz2019"``.
    Raises:
        TypeError, ValueError: ``base`` is not a 7-DoF Panda (:func:`check_panda`).
    """
    from .robots import Robot, load

    base = load("panda") if base is None else base
    check_panda(base, "base")
    ident = base.with_parameters(_identified_parameters())
    return Robot(f"{base.name}-gaz2019", ident.model, ident.visual_model, ident.collision_model, ident.q_home,
                 viscous=base.viscous, coulomb=base.coulomb)
