"""Robot logs to data-set arrays: validation, resampling and the estimate of q̈.

A real robot's log holds positions, velocities and torques, often with uneven time stamps and
without accelerations. Identification practice (e.g. Gaz et al., RA-L 2019, for the Panda)
resamples the log to a uniform rate, low-pass filters it with a zero-phase Butterworth filter and
differentiates q̇ by central differences; this module does the same, with the cut-off and the
order as documented arguments, and lets the filter be checked (:func:`filter_check`).
:meth:`i2f_tutorial.data.Dataset.from_arrays` is the entry point; the functions here return arrays.

The filter: ``scipy.signal.butter(order, cutoff, fs=rate)`` applied forward and backward
(``sosfiltfilt``): no phase lag, a gain of ``1 / (1 + (f / cutoff)^(2 order))`` (the square of
the Butterworth magnitude), so -6 dB at the cut-off.

One band for every signal (the default). When q̈ is estimated, q, q̇ and τ pass through the same
zero-phase filter as the q̈ estimate (``smooth=None`` -> True): a forward model then gets the τ
that the reference q̈ can contain. Raw τ against a filtered q̈ puts a floor under any forward
model's q̈ error (τ's content above the cut-off mapped through B⁻¹: on the Panda's log an nMSE of
0.24-2.0 per joint at 10 Hz, on the UR10's 540-3.9e8, whatever the model). ``smooth=False`` keeps
the raw signals (the old behaviour); a *given* q̈ is left alone unless ``smooth=True`` (then it is
filtered with the others: all four signals in one band).

The cut-off. ``cutoff=None`` (the default) is :func:`auto_cutoff`: from the log's own spectrum,
:data:`AUTO_MARGIN` (10) times the frequency below which 99.9 % of q̇'s power above its noise floor
lies (the median over joints), clipped to ``[AUTO_MIN_CUTOFF, default_cutoff(rate)]`` = 2-10 Hz (a
slow log: ``rate / 5``); a log too short for the spectrum gets :func:`default_cutoff`, 10 Hz. A
number is used as given. The chosen cut-off and its rule are in ``meta["cutoff_hz"]``,
``meta["cutoff_rule"]``.

Noisy q̈. When q̈ is estimated, :func:`acceleration_snr` estimates each joint's in-band SNR (the
estimate's power over the power of q̇'s noise passed through the same filter and differentiator);
a joint below 1 raises a :class:`NoisyAccelerationWarning` naming it, and ``meta["qdd_snr"]`` holds
the values.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import signal

from ._checks import as_real_array

__all__ = ["DEFAULT_CUTOFF", "DEFAULT_ORDER", "AUTO_MARGIN", "AUTO_MIN_CUTOFF", "LogArrays", "FilterCheck",
           "NoisyAccelerationWarning", "default_cutoff", "auto_cutoff", "acceleration_snr", "check_log", "check_times",
           "min_samples", "lowpass", "estimate_acceleration", "resample", "prepare_log", "filter_check"]

#: Default low-pass cut-off of the q̈ estimate, Hz (capped at ``rate / 5``: :func:`default_cutoff`).
DEFAULT_CUTOFF = 10.0
#: Default Butterworth order (applied twice, forward and backward: an effective order of 8).
DEFAULT_ORDER = 4
#: :func:`auto_cutoff`: the cut-off is this many times the frequency that holds q̇'s motion.
AUTO_MARGIN = 10.0
#: :func:`auto_cutoff`'s lowest cut-off, Hz.
AUTO_MIN_CUTOFF = 2.0


class NoisyAccelerationWarning(UserWarning):
    """An estimated q̈ dominated by noise on some joint (in-band SNR below 1: :func:`acceleration_snr`)."""


@dataclass
class LogArrays:
    """A validated log on a uniform time grid: what :meth:`~i2f_tutorial.data.Dataset.from_arrays` wraps.

    Attributes:
        q, qd, qdd, tau: shape ``(T, n)``. rate: samples per second (Hz).
        meta: how the arrays were made (``"qdd"``: ``"given"`` or ``"estimated"``, ``"cutoff_hz"``,
            ``"filter_order"``, ``"cutoff_rule"`` (``"auto"``, ``"default"`` or ``"given"``),
            ``"resampled_from_hz"``, ``"t0"``, ``"smooth"``, ``"qdd_snr"`` and ``"qdd_noise_std"`` (per joint, q̈
            estimated: the in-band SNR and the noise std of the estimate, rad/s², :func:`acceleration_snr`)).
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    rate: float
    meta: dict = field(default_factory=dict)


def default_cutoff(rate: float) -> float:
    """The default cut-off at a sampling rate: :data:`DEFAULT_CUTOFF` (10 Hz), or ``rate / 5`` if lower (Hz)."""
    return float(min(DEFAULT_CUTOFF, rate / 5.0))


def _check_rate(rate) -> float:
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)) or not np.isfinite(rate) \
            or rate <= 0:
        raise ValueError(f"rate must be a positive number of samples per second (Hz), got {rate!r}")
    return float(rate)


def _check_filter(rate: float, cutoff, order) -> tuple[float, int]:
    cutoff = default_cutoff(rate) if cutoff is None else cutoff
    if isinstance(cutoff, bool) or not isinstance(cutoff, (int, float, np.integer, np.floating)) \
            or not np.isfinite(cutoff) or not 0 < cutoff < rate / 2:
        raise ValueError(f"cutoff must be a frequency in Hz between 0 and the Nyquist frequency rate/2 = {rate / 2:g} Hz, "
                         f"got {cutoff!r}")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= 12:
        raise ValueError(f"order must be an integer Butterworth order in 1..12, got {order!r}")
    return float(cutoff), int(order)


def check_log(q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, qdd: npt.ArrayLike | None = None, *,
              dof: int | None = None) -> dict[str, np.ndarray]:
    """Validate a log's arrays: each ``(T, n)`` of finite numbers, one length T, one DoF n.

    Args:
        q, qd, tau: positions (rad or m), velocities, torques (N·m or N), shape ``(T, n)``.
        qdd: accelerations, shape ``(T, n)``, or None.
        dof: the robot's DoF n, if known (a log of another DoF is an error).
    Returns:
        ``{"q": ..., "qd": ..., "tau": ...[, "qdd": ...]}`` as float64 arrays.
    Raises:
        ValueError: another shape or DoF, different lengths, NaN or inf (with the first sample holding one).
        TypeError: non-numeric input.
    """
    given = {"q": q, "qd": qd, "tau": tau} if qdd is None else {"q": q, "qd": qd, "qdd": qdd, "tau": tau}
    out = {}
    for name, x in given.items():
        arr = as_real_array(name, x, "(T, n)")
        if arr.ndim == 1:
            arr = arr[:, None]  # a 1-DoF log given as (T,)
        if arr.ndim != 2 or arr.shape[0] == 0:
            raise ValueError(f"{name} must have shape (T, n) (one row per sample, one column per joint), "
                             f"got shape {np.shape(x)}")
        bad = ~np.isfinite(arr)
        if bad.any():
            t, j = np.argwhere(bad)[0]
            raise ValueError(f"{name} holds {int(bad.sum())} NaN or inf value(s) (the first at sample {t}, joint {j + 1}); "
                             "expected finite numbers: drop or repair those samples before making a data set")
        out[name] = arr
    n = out["q"].shape[1] if dof is None else dof
    wrong = {k: a.shape for k, a in out.items() if a.shape[1] != n}
    if wrong:
        who = f"the robot has {dof} DoF" if dof is not None else f"q has {n} columns"
        raise ValueError(f"every array must have {n} columns (one per joint; {who}); got shapes "
                         + ", ".join(f"{k}: {a.shape}" for k, a in out.items()))
    lengths = {a.shape[0] for a in out.values()}
    if len(lengths) > 1:
        raise ValueError("the log's arrays must have the same number of samples T; got "
                         + ", ".join(f"{k}: {a.shape[0]}" for k, a in out.items()))
    return out


def check_times(t: npt.ArrayLike, T: int) -> np.ndarray:
    """Validate time stamps: ``T`` finite numbers (s), strictly increasing.

    Raises:
        ValueError: another length, NaN or inf, or a stamp that goes backwards or repeats (its index is named).
    """
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] != T:
        raise ValueError(f"t must hold one time stamp (s) per sample, shape ({T},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"t holds {int(np.sum(~np.isfinite(arr)))} NaN or inf time stamp(s); expected finite seconds")
    step = np.diff(arr)
    if np.any(step <= 0):
        k = int(np.argmax(step <= 0))
        how = "repeats" if step[k] == 0 else "goes backwards"
        raise ValueError(f"time stamps must be strictly increasing; t {how} at sample {k + 1} "
                         f"(t[{k}] = {arr[k]!r}, t[{k + 1}] = {arr[k + 1]!r}): sort the log and drop duplicate samples")
    return arr


def min_samples(rate: float, cutoff: float | None = None, order: int = DEFAULT_ORDER) -> int:
    """The fewest samples the zero-phase filter accepts: three periods of the cut-off (and ``sosfiltfilt``'s padding).

    The filter pads each end with an odd extension of ``3 · ceil(rate / cutoff)`` samples (about three
    periods of the cut-off, so the ends err by a few percent rather than tens); a log must be longer.
    """
    rate = _check_rate(rate)
    cutoff, order = _check_filter(rate, cutoff, order)
    sos = signal.butter(order, 0.1, output="sos")
    scipy_pad = 3 * (2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))
    return max(scipy_pad, 3 * int(np.ceil(rate / cutoff))) + 1


def lowpass(x: npt.ArrayLike, rate: float, cutoff: float | None = None, order: int = DEFAULT_ORDER) -> np.ndarray:
    """Zero-phase Butterworth low-pass along time (``butter`` + ``sosfiltfilt``), shape of ``x``.

    Args:
        x: ``(T, n)`` (or ``(T,)``) samples at ``rate`` Hz.
        cutoff: Hz, below ``rate / 2`` (default :func:`default_cutoff`). order: Butterworth order.
    Raises:
        ValueError: a cut-off outside ``(0, rate/2)``, a bad order, or fewer samples than
            :func:`min_samples` (the log is too short for the filter: three periods of the cut-off).
    """
    rate = _check_rate(rate)
    cutoff, order = _check_filter(rate, cutoff, order)
    x = np.asarray(x, dtype=np.float64)
    need = min_samples(rate, cutoff, order)
    if x.shape[0] < need:
        raise ValueError(f"the log is too short for the filter: {x.shape[0]} samples, but the zero-phase filter "
                         f"(order {order}, cut-off {cutoff:g} Hz) needs at least {need} ({need / rate:g} s at {rate:g} Hz, "
                         "three periods of the cut-off); give a longer log or a higher cut-off")
    sos = signal.butter(order, cutoff, btype="low", fs=rate, output="sos")
    # pad (odd extension) over about three periods of the cut-off, not scipy's few samples: the ends
    # then err by a few percent instead of tens (a 1 Hz sine at 200 Hz, 10 Hz cut-off: 2 % against 11 %)
    # sosfiltfilt returns a reversed view (negative strides): copy, so torch.from_numpy and friends take it
    return np.ascontiguousarray(signal.sosfiltfilt(sos, x, axis=0, padlen=need - 1))


def estimate_acceleration(qd: npt.ArrayLike, rate: float, cutoff: float | None = None,
                          order: int = DEFAULT_ORDER) -> np.ndarray:
    """q̈ from q̇ as identification practice does: zero-phase low-pass, then central differences.

    ``q̈_t = (q̇f_{t+1} - q̇f_{t-1}) · rate / 2`` with ``q̇f = lowpass(q̇)`` (second-order one-sided
    differences at the two ends, ``numpy.gradient``). For a component of frequency f the
    estimate's gain is ``|H(f)|² · sin(2πf/rate) / (2πf/rate)``: within ``(f/cutoff)^(2 order)
    + (2πf/rate)²/6`` of 1 well inside the pass band, 1/2 at the cut-off.

    Args:
        qd: velocities ``(T, n)`` at ``rate`` Hz (uniform). cutoff: Hz (default :func:`default_cutoff`).
        order: Butterworth order (default 4).
    Returns:
        q̈, shape ``(T, n)``.
    Raises:
        ValueError: see :func:`lowpass`.
    """
    rate = _check_rate(rate)
    return np.gradient(lowpass(qd, rate, cutoff, order), 1.0 / rate, axis=0, edge_order=2)


def _welch(x: np.ndarray, rate: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    nper = int(min(x.shape[0], 2 ** int(np.ceil(np.log2(seconds * rate)))))
    return signal.welch(x, fs=rate, nperseg=nper, axis=0)


def auto_cutoff(qd: npt.ArrayLike, rate: float, *, margin: float = AUTO_MARGIN) -> tuple[float, str]:
    """A cut-off for the log's q̈ filter from q̇'s own spectrum: ``(cutoff_hz, rule)``.

    Welch PSD of each joint's q̇ (segments of about 8 s, at least 4 of them); the noise floor is the
    median PSD over ``[rate/4, 0.45 rate]``; the joint's motion band edge is the frequency below which
    99.9 % of its power above three times that floor lies (a joint with none: skipped). The cut-off is
    ``margin`` times the median band edge over joints (the median: one joint's resonance or noise tone
    does not move it), clipped to ``[AUTO_MIN_CUTOFF, default_cutoff(rate)]`` and to what the log's
    length allows (:func:`min_samples`). Rule ``"auto"``; ``"default"`` (:func:`default_cutoff`) for a
    log shorter than 16 s (too coarse a spectrum) or without any joint moving
    above its noise floor. The two public logs: the Panda's (motion below 0.5 Hz) gives 4.9 Hz, the UR10's
    10 Hz (the clip; its joints' edges are 1.5-3.4 Hz, but the wrist's 52 Hz tone is skipped by the median).

    Args:
        qd: velocities ``(T, n)`` at ``rate`` Hz. margin: the factor over the band edge (default 10:
            the filter's gain error at the edge is then ``1e-8``).
    """
    rate = _check_rate(rate)
    v = np.asarray(qd, dtype=np.float64)
    v = v[:, None] if v.ndim == 1 else v
    top = default_cutoff(rate)
    if v.shape[0] < 16.0 * rate:
        return top, "default"
    f, P = _welch(v - v.mean(0), rate, min(8.0, v.shape[0] / rate / 4.0))
    hi = (f >= rate / 4) & (f <= 0.45 * rate)
    edges = []
    for j in range(v.shape[1]):
        excess = np.maximum(P[:, j] - 3.0 * np.median(P[hi, j]), 0.0)
        if excess.sum() <= 0:
            continue
        edges.append(f[min(int(np.searchsorted(np.cumsum(excess) / excess.sum(), 0.999)), len(f) - 1)])
    if not edges:
        return top, "default"
    low = max(min(AUTO_MIN_CUTOFF, top), 3.0 * rate / max(v.shape[0] - 1, 1))
    return float(np.clip(margin * float(np.median(edges)), low, top)), "auto"


def acceleration_snr(qd: npt.ArrayLike, rate: float, cutoff: float | None = None, order: int = DEFAULT_ORDER, *,
                     qdd: npt.ArrayLike | None = None) -> np.ndarray:
    """The in-band signal-to-noise ratio of each joint's q̈ estimate, shape ``(n,)``.

    The noise: q̇'s PSD measured just above the filter's stop band (the median over ``[2 cutoff,
    4 cutoff]``, capped at ``0.45 rate``; Welch, segments of about 4 s), taken as white, and carried into
    the pass band through the estimate's own shape: ``N(f) = N0 |H(f)|⁴ (rate · sin(2πf / rate))²``
    (``|H|⁴``: the zero-phase filter's power gain, ``|H|`` the Butterworth magnitude; times the central difference's). The SNR is
    ``(P_est - P_noise) / P_noise``, clipped at 0: ``P_est`` the estimated q̈'s variance, ``P_noise``
    the integral of ``N(f)``. Motion above ``2 cutoff`` counts as noise (the estimate erases it anyway),
    so the value errs low. A joint with SNR below 1 has a q̈ estimate that is mostly noise.

    Args:
        qd: velocities ``(T, n)`` at ``rate`` Hz. cutoff, order: the filter (default :func:`default_cutoff`).
        qdd: the q̈ estimate, if already computed (default: :func:`estimate_acceleration`).
    Returns:
        SNR per joint (``inf`` where the noise floor is 0).
    """
    rate = _check_rate(rate)
    cutoff, order = _check_filter(rate, cutoff, order)
    v = np.asarray(qd, dtype=np.float64)
    v = v[:, None] if v.ndim == 1 else v
    est = estimate_acceleration(v, rate, cutoff, order) if qdd is None else np.asarray(qdd, dtype=np.float64)
    f, P = _welch(v - v.mean(0), rate, min(4.0, v.shape[0] / rate))
    lo, hi = 2.0 * cutoff, min(4.0 * cutoff, 0.45 * rate)
    band = (f >= min(lo, 0.9 * hi)) & (f <= hi)
    if not band.any():
        band = f >= 0.4 * rate
    n0 = np.median(P[band], axis=0)
    sos = signal.butter(order, cutoff, btype="low", fs=rate, output="sos")
    fine = np.linspace(0.0, rate / 2, 4097)
    _, h = signal.sosfreqz(sos, worN=fine, fs=rate)
    shape = np.abs(h) ** 4 * (rate * np.sin(2 * np.pi * fine / rate)) ** 2  # |H|^2 of filtfilt, twice: |h|^4
    p_noise = n0 * float(np.trapezoid(shape, fine)) if hasattr(np, "trapezoid") else n0 * float(np.trapz(shape, fine))
    p_est = est.var(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(p_noise > 0, np.maximum(p_est - p_noise, 0.0) / np.where(p_noise > 0, p_noise, 1.0), np.inf)
    return snr


def resample(t: npt.ArrayLike, arrays: dict[str, np.ndarray], rate: float | None = None, *,
             order: int = DEFAULT_ORDER) -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    """Arrays at uneven time stamps onto the uniform grid ``t[0] + k / rate`` (linear interpolation).

    Downsampling (``rate`` below the log's median rate) first interpolates onto a uniform grid at
    the median rate and low-passes every signal at ``0.4 · rate`` (zero phase, ``order``), so that
    content above the new Nyquist frequency does not alias into the band.

    Args:
        t: time stamps (s), strictly increasing, shape ``(T,)``.
        arrays: name -> ``(T, n)`` array. rate: the new rate, Hz (default: the median rate
            ``1 / median(diff t)``, rounded to 4 significant digits).
    Returns:
        ``(t_new, arrays_new, rate)``.
    Raises:
        ValueError: bad time stamps (:func:`check_times`), or too few samples for the filter.
    """
    T = len(next(iter(arrays.values())))
    t = check_times(t, T)
    native = 1.0 / float(np.median(np.diff(t)))
    rate = float(f"{native:.4g}") if rate is None else _check_rate(rate)
    m = int(np.floor((t[-1] - t[0]) * rate + 1e-9)) + 1
    if m > 10 * T + 100:
        raise ValueError(f"resampling {T} samples spanning {t[-1] - t[0]:g} s to {rate:g} Hz would make {m} samples: "
                         "t must be in seconds (not ms or ns), and rate near the log's own")
    if m < 3:
        raise ValueError(f"the log spans {t[-1] - t[0]:g} s: too short for even 3 samples at {rate:g} Hz")
    t_new = t[0] + np.arange(m) / rate
    out = {}
    if rate < native / 1.01:
        k = int(np.ceil((t[-1] - t[0]) * native)) + 1
        t_fine = np.linspace(t[0], t[-1], k)  # uniform, about the median rate, spanning the whole log
        fine_rate = (k - 1) / (t[-1] - t[0])
        for name, x in arrays.items():
            fine = np.stack([np.interp(t_fine, t, x[:, j]) for j in range(x.shape[1])], axis=1)
            fine = lowpass(fine, fine_rate, 0.4 * rate, order)
            out[name] = np.stack([np.interp(t_new, t_fine, fine[:, j]) for j in range(x.shape[1])], axis=1)
    else:
        for name, x in arrays.items():
            out[name] = np.stack([np.interp(t_new, t, x[:, j]) for j in range(x.shape[1])], axis=1)
    return t_new, out, rate


def prepare_log(q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, *, rate: float | None = None,
                t: npt.ArrayLike | None = None, qdd: npt.ArrayLike | None = None, dof: int | None = None,
                cutoff: float | None = None, order: int = DEFAULT_ORDER, smooth: bool | None = None,
                warn: bool = True) -> LogArrays:
    """Validate, resample and complete a log (the work of :meth:`~i2f_tutorial.data.Dataset.from_arrays`).

    Args:
        q, qd, tau: ``(T, n)`` arrays. rate: Hz of the (uniform) log, or the rate to resample
            time-stamped samples to. t: time stamps, s, ``(T,)``, or None (uniform at ``rate``).
        qdd: measured accelerations, or None: estimated by :func:`estimate_acceleration`.
        dof: the robot's DoF, if known. cutoff: the filter's cut-off, Hz, or None (default):
            :func:`auto_cutoff` when q̈ is estimated or ``smooth``. order: its Butterworth order.
        smooth: low-pass q, q̇ and τ (and a given q̈) with the same zero-phase filter as the q̈ estimate,
            so that every signal is in one band. None (default): True when q̈ is estimated, False when
            it is given. False: the raw signals (a given q̈ as given, an estimated one still filtered).
        warn: warn (:class:`NoisyAccelerationWarning`) naming each joint whose estimated q̈ has an
            in-band SNR below 1 (:func:`acceleration_snr`; the values are in ``meta["qdd_snr"]`` either way).
    Returns:
        A :class:`LogArrays`.
    Raises:
        ValueError: any of the bad inputs of :func:`check_log`, :func:`check_times`, :func:`lowpass`;
            neither ``rate`` nor ``t`` given.
    """
    arrays = check_log(q, qd, tau, qdd, dof=dof)
    T = arrays["q"].shape[0]
    if smooth is not None and not isinstance(smooth, (bool, np.bool_)):
        raise ValueError(f"smooth must be True, False or None (True when q̈ is estimated), got {smooth!r}")
    smooth = (qdd is None) if smooth is None else bool(smooth)
    meta: dict = {"qdd": "given" if qdd is not None else "estimated", "smooth": smooth, "t0": 0.0}
    if t is None:
        if rate is None:
            raise ValueError("give the log's sampling rate (rate=, Hz) or its time stamps (t=, s)")
        rate = _check_rate(rate)
    else:
        t_arr = check_times(t, T)
        _, arrays, rate = resample(t_arr, arrays, rate, order=order)
        meta["resampled_from_hz"] = float(f"{1.0 / float(np.median(np.diff(t_arr))):.6g}")
        meta["t0"] = float(t_arr[0])
    if T < 3 or arrays["q"].shape[0] < 3:
        raise ValueError(f"the log has {arrays['q'].shape[0]} samples; at least 3 are needed")
    if qdd is None or smooth:
        if cutoff is None:
            cutoff, rule = auto_cutoff(arrays["qd"], rate)
        else:
            rule = "given"
        cutoff, order = _check_filter(rate, cutoff, order)
        meta.update(cutoff_hz=cutoff, filter_order=order, cutoff_rule=rule)
    raw_qd = arrays["qd"]
    if qdd is None:
        qdd_arr = estimate_acceleration(raw_qd, rate, cutoff, order)
        snr = acceleration_snr(raw_qd, rate, cutoff, order, qdd=qdd_arr)
        meta["qdd_snr"] = [float(x) for x in snr]
        # the estimate's in-band noise std, sqrt(P_noise) = std(q̈ est) / sqrt(1 + SNR) (acceleration_snr's terms)
        meta["qdd_noise_std"] = [float(x) for x in qdd_arr.std(axis=0) / np.sqrt(1.0 + np.asarray(snr))]
        noisy = [j for j in range(len(snr)) if snr[j] < 1.0]
        if noisy and warn:
            warnings.warn("the estimated q̈ is dominated by noise (in-band SNR below 1) on "
                          + ", ".join(f"joint {j + 1} (SNR {snr[j]:.2g})" for j in noisy)
                          + f" (cut-off {cutoff:g} Hz): a model scored against it there measures the noise; "
                            "check the joint's q̇ (logs.filter_check) or lower the cut-off",
                          NoisyAccelerationWarning, stacklevel=3)
    if smooth:
        for k in ("q", "qd", "tau") + (("qdd",) if qdd is not None else ()):
            arrays[k] = lowpass(arrays[k], rate, cutoff, order)
    if qdd is not None:
        qdd_arr = arrays["qdd"]
    return LogArrays(arrays["q"], arrays["qd"], qdd_arr, arrays["tau"], float(rate), meta)


@dataclass
class FilterCheck:
    """What the q̈ filter does to a log (for a chapter figure): spectra and time series of one joint.

    Attributes:
        freqs: Hz, shape ``(F,)``. gain: the zero-phase filter's power gain ``|H(f)|²`` per frequency.
        psd_raw: Welch PSD of the unfiltered central difference of q̇, ``(rad/s²)²/Hz``, shape ``(F,)``.
        psd_estimated: PSD of the estimated q̈. psd_given: PSD of a measured q̈ (or None).
        qdd_raw, qdd_estimated, qdd_given: the time series, shape ``(T,)`` (``qdd_given`` may be None).
        rate, cutoff, order, joint: the settings.
    """

    freqs: np.ndarray
    gain: np.ndarray
    psd_raw: np.ndarray
    psd_estimated: np.ndarray
    psd_given: np.ndarray | None
    qdd_raw: np.ndarray
    qdd_estimated: np.ndarray
    qdd_given: np.ndarray | None
    rate: float
    cutoff: float
    order: int
    joint: int


def filter_check(qd: npt.ArrayLike, rate: float, cutoff: float | None = None, order: int = DEFAULT_ORDER, *,
                 joint: int = 0, qdd: npt.ArrayLike | None = None) -> FilterCheck:
    """The q̈ estimate of one joint against the unfiltered central difference of q̇ (and a measured q̈).

    Args:
        qd: velocities ``(T, n)`` at ``rate`` Hz. cutoff, order: as :func:`estimate_acceleration`.
        joint: the joint (0-based). qdd: a measured q̈ ``(T, n)`` to compare with, or None.
    Returns:
        A :class:`FilterCheck`: Welch spectra (segments of about 4 s) and the three time series.
    """
    rate = _check_rate(rate)
    cutoff, order = _check_filter(rate, cutoff, order)
    arrays = check_log(qd, qd, qd, qdd)
    v = arrays["qd"]
    if not (isinstance(joint, (int, np.integer)) and 0 <= joint < v.shape[1]):
        raise ValueError(f"joint must be an index in 0..{v.shape[1] - 1}, got {joint!r}")
    raw = np.gradient(v[:, joint], 1.0 / rate, edge_order=2)
    est = estimate_acceleration(v[:, [joint]], rate, cutoff, order)[:, 0]
    nper = int(min(len(raw), 2 ** int(np.ceil(np.log2(4.0 * rate)))))
    f, p_raw = signal.welch(raw, fs=rate, nperseg=nper)
    _, p_est = signal.welch(est, fs=rate, nperseg=nper)
    given = None if qdd is None else arrays["qdd"][:, joint]
    p_given = None if given is None else signal.welch(given, fs=rate, nperseg=nper)[1]
    sos = signal.butter(order, cutoff, btype="low", fs=rate, output="sos")
    _, h = signal.sosfreqz(sos, worN=f, fs=rate)
    return FilterCheck(f, np.abs(h) ** 2, p_raw, p_est, p_given, raw, est, given, rate, cutoff, order, int(joint))
