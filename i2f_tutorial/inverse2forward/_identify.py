"""How well the data determine the learned inertia ``B̂`` of eq. 8, per joint (private).

Public through :mod:`i2f_tutorial.inverse2forward`. Inverse2Forward divides by ``B̂`` (eq. 3): joint ``j``'s
``q̈`` is read off the part of ``τ_j`` that the inertia explains, ``(B̂ q̈)_j``. Where that inertial torque is far
below the torque noise (the UR10's wrist joints: 0.008 / 0.0008 / 0.0001 N·m against 0.19-2.1 N·m of noise; the
PANDA's joints 5-7) the data cannot determine row ``j`` of ``B̂``, and no model can predict ``q̈_j`` through
``B̂⁻¹``: the solve amplifies the noise by ``1 / B̂_jj``.

:func:`identifiability` measures it from the model's training states (or ``data``): per joint,

    ``r_j = s_j / σ_j``,  ``s_j = std_t[(B̂(q_t) q̈_t)_j]``  (the learned inertial torque's spread),

with ``σ_j`` the torque noise: a GP's learned noise (``model.noise_std_``, torque units), else the residual
std of ``model(q, q̇, q̈) − τ`` on ``data``. Joint ``j`` is *determined* when ``r_j >= threshold``
(:data:`TRUST_THRESHOLD`, 1). Why 1: to first order the solve's error on joint ``j`` is the noise over the inertia,
``δq̈_j ≈ σ_j / B̂_jj``, while ``q̈_j`` spreads by about ``s_j / B̂_jj``; its one-step nMSE is then ``≈ 1 / r_j²``,
and the fallback ``q̈_j = 0`` has nMSE 1. ``r_j = 1`` is the break-even point; the joints met in practice lie
far on either side of it (the simulated PANDA: r ≥ 30; the UR10's wrist and the PANDA's joints 5-7: r ≪ 1).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from .._checks import as_batches, check_number
from ._factory import FallbackFactory

__all__ = ["Identifiability", "identifiability", "validated_identifiability", "VALIDATED_THRESHOLD", "training_states", "TRUST_THRESHOLD", "MEASURE_ROWS",
           "check_threshold", "HELDOUT_FOLDS", "FORGIVEN_BLOCKS", "REFIT_FOLDS"]

#: Default ``r_j`` a joint needs to count as determined by the data (see the module's docstring: the break-even
#: point of the solve of eq. 3 against ``q̈_j = 0``).
TRUST_THRESHOLD = 1.0
#: At most this many states (a fixed-seed random subset) enter :func:`identifiability`: cheap and deterministic.
MEASURE_ROWS = 2000
#: Of those, at most this many enter the posterior's predicted nMSE (its covariance costs a triangular solve of
#: size N per state and joint).
COV_ROWS = 200


@dataclass(frozen=True)
class Identifiability:
    """Per joint, how well the data determine ``B̂`` (eq. 8): the inertial torque's spread over the noise.

    Attributes:
        ratio: ``(n,)`` the measure judged: for a model with a posterior ``1 / sqrt(predicted_nmse_j)``, else
            ``inertial_std_j / noise_std_j`` (inf where the noise is 0).
        inertial_std: ``(n,)`` ``s_j = std_t[(B̂(q_t) q̈_t)_j]`` over the measured states, N·m.
        noise_std: ``(n,)`` the torque noise ``σ_j``, N·m.
        determined: ``(n,)`` ``ratio >= threshold``: the joints whose ``q̈`` the solve of eq. 3 may give.
        threshold: the threshold applied.
        n_rows: how many states were measured.
        source: where the states came from (``"training states"`` or ``"data"``) and where ``σ`` came from
            (``"posterior"``, ``"noise_std_"`` or ``"residual"``), e.g. ``"training states, posterior"``.
        predicted_nmse: ``(n,)`` for a model with a posterior: the one-step nMSE of eq. 3 its posterior predicts
            on these states (``mean_t Var(q̈_tj) / var_t(q̈_tj)``, first order); else None.
        fallback_nmse: ``(n,)`` the held-out nMSE of the fallback a :class:`FallbackFactory` fits (the better of
            it and ``q̈ = 0`` per joint), which a trusted joint's solve had to beat; None without one.
        fallback_learned: ``(n,)`` bool, the joints where that fitted fallback beat ``q̈ = 0`` held out (its ``q̈``
            serves them when they are handed over; ``q̈ = 0`` serves the others); None without one.
    """

    ratio: np.ndarray
    inertial_std: np.ndarray
    noise_std: np.ndarray
    determined: np.ndarray
    threshold: float
    n_rows: int
    source: str
    predicted_nmse: np.ndarray | None = None
    fallback_nmse: np.ndarray | None = None
    fallback_learned: np.ndarray | None = None

    @property
    def undetermined(self) -> list[int]:
        """The 0-based joints the data do not determine."""
        return [int(j) for j in np.flatnonzero(~self.determined)]

    @property
    def all_determined(self) -> bool:
        """Whether every joint is determined (then Inverse2Forward is exactly the paper's)."""
        return bool(self.determined.all())

    def summary(self) -> str:
        """One line per joint: ratio, ``s_j``, ``σ_j`` and the verdict."""
        nmse = self.predicted_nmse if self.predicted_nmse is not None else [None] * len(self.ratio)
        rows = [f"joint {j + 1}: r = {r:.3g} (inertial torque std {s:.3g} N·m, noise {e:.3g} N·m"
                + ("" if p is None else f", eq. 3's q̈ nMSE {p:.3g}") + f") {'determined' if d else 'NOT determined'}"
                for j, (r, s, e, p, d) in enumerate(zip(self.ratio, self.inertial_std, self.noise_std, nmse,
                                                        self.determined))]
        return f"identifiability of B̂ (threshold {self.threshold:g}, {self.n_rows} {self.source}):\n  " + "\n  ".join(rows)

    def with_threshold(self, threshold: float) -> "Identifiability":
        """The same ratios judged at another ``threshold`` (for the validated measure, whose hand-over is greedy,
        :func:`validated_identifiability` with that threshold is the exact answer)."""
        t = check_threshold(threshold)
        return Identifiability(self.ratio, self.inertial_std, self.noise_std, self.ratio >= t, t, self.n_rows,
                               self.source, self.predicted_nmse, self.fallback_nmse, self.fallback_learned)


def check_threshold(threshold: Any) -> float:
    """``threshold`` as a positive finite float, else a TypeError (not a number) or ValueError."""
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(threshold, (int, float, np.integer, np.floating)):
        raise TypeError(f"threshold must be a positive number (the ratio r_j a joint needs), got "
                        f"{type(threshold).__name__} {threshold!r}")
    t = float(threshold)
    if not np.isfinite(t) or t <= 0:
        raise ValueError(f"threshold must be a positive finite number (the ratio r_j = inertial torque std / noise "
                         f"std a joint needs to count as determined), got {threshold!r}")
    return t


def training_states(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(q, q̇, q̈)`` of the states a fitted GP inverse model keeps (its posterior's training inputs: the first
    ``3n`` columns of every kernel's rows; an inducing posterior keeps its inducing inputs), else None."""
    gps = getattr(model, "gps_", None)
    n = getattr(getattr(model, "robot", None), "dof", None)
    if not gps or n is None or getattr(model, "_inputs", None) != ("q", "qd", "qdd"):
        return None
    x = getattr(getattr(gps[0], "posterior", None), "x_train", None)
    if x is None or x.ndim != 2 or x.shape[1] < 3 * n:
        return None
    x = x[:, : 3 * n].detach().cpu().numpy().astype(np.float64)
    return x[:, :n], x[:, n:2 * n], x[:, 2 * n:3 * n]


def data_arrays(data: Any, n: int) -> tuple[list[np.ndarray], np.ndarray | None]:
    """``[q, q̇, q̈]`` and ``τ`` (None if absent) of ``data``: a Dataset-like object or a tuple ``(q, q̇, q̈[, τ])``."""
    if isinstance(data, (tuple, list)):
        if len(data) not in (3, 4):
            raise TypeError(f"data as a tuple must be (q, qd, qdd) or (q, qd, qdd, tau), got {len(data)} arrays")
        fields = dict(zip(("q", "qd", "qdd", "tau"), data))
    else:
        missing = [k for k in ("q", "qd", "qdd") if not hasattr(data, k)]
        if missing:
            raise TypeError(f"data must be a Dataset (q, qd, qdd, tau) or a tuple (q, qd, qdd[, tau]); "
                            f"{type(data).__name__} lacks {missing}")
        fields = {k: getattr(data, k) for k in ("q", "qd", "qdd", "tau") if getattr(data, k, None) is not None}
    for k, v in fields.items():
        if np.ndim(v) != 2 or np.shape(v)[1] != n:
            raise ValueError(f"data.{k} must have shape (T, {n}) (the model's {n} joints), got {np.shape(v)}")
    arrays, _ = as_batches(n, **{f"data.{k}": v for k, v in fields.items()})
    return arrays[:3], (arrays[3] if len(arrays) == 4 else None)


def identifiability(model: Any, data: Any = None, *, threshold: float = TRUST_THRESHOLD,
                    max_rows: int = MEASURE_ROWS, seed: int = 0, dof: int | None = None,
                    inertia: Callable[[np.ndarray], np.ndarray] | None = None,
                    posterior: bool = False) -> Identifiability:
    """Per joint, how well the data determine the learned inertia ``B̂`` of eq. 8 (Inverse2Forward's eq. 3 divides by it).

    ``r_j = std_t[(B̂(q_t) q̈_t)_j] / σ_j`` over the states of ``data`` (default: the model's training states,
    :func:`training_states`), at most ``max_rows`` of them (a random subset with ``seed``), ``B̂`` from eqs. 7-8;
    ``σ_j`` the model's learned noise (``noise_std_``) where it has one, else the residual std of
    ``model(q, q̇, q̈) − τ`` on ``data``. See the module's docstring for the threshold's reason.

    Args:
        model: a fitted inverse-dynamics model (a GP: its training states and noise are used; another model:
            give ``data``).
        data: ``None`` (the model's training states), a Dataset (``q, qd, qdd, tau``) or a tuple
            ``(q, qd, qdd[, tau])`` of ``(T, n)`` arrays; ``tau`` is needed where the model has no ``noise_std_``.
            For a model that interpolates its training data (KNN, an unregularized fit) give held-out data: its
            training residual is 0 and every joint would look determined.
        threshold: the ``r_j`` a joint needs to be determined (:data:`TRUST_THRESHOLD`).
        max_rows: at most this many states are measured. seed: of their subset.
        dof: the DoF of a plain callable. inertia: ``q -> B̂(q)`` (T, n, n) (default: :func:`components` at
            ``q̇ = 0``); :func:`forward_model` passes its compiled mean's.
        posterior: for a GP model, judge by the one-step nMSE of eq. 3 its posterior predicts instead
            (``ratio = 1 / sqrt(predicted_nmse)``, same threshold: nMSE 1 is the break-even against ``q̈ = 0``).
            Off by default: it sees through a learned ``B̂`` whose inertial torque is large only because it cancels
            against ``n̂`` (a real log: the UR10's GIP, every joint predicted nMSE > 1), but an unstructured kernel's
            posterior (SE) is wide at the ``q̇ = 0`` queries even where its mean is good (the simulated 3-DoF
            PANDA: joints 1-2 flagged), so it would move the simulated numbers.
    Returns:
        An :class:`Identifiability`.
    Raises:
        ValueError: a threshold that is not positive and finite, ``data`` of another DoF or with NaN/inf, no
            ``data`` for a model that keeps no training states, no ``tau`` where it is needed, fewer than 2 states.
        TypeError: a threshold that is not a number, ``data`` of the wrong kind.
    """
    from ..protocols import model_dof
    from ._queries import components

    threshold = check_threshold(threshold)
    max_rows = int(check_number("max_rows", max_rows, low=2, strict=False, integer=True))
    n = model_dof(model)
    n = n if n is not None else dof
    if n is None:
        raise ValueError(f"{type(model).__name__} does not say its DoF: pass dof=n")
    tau = None
    if data is None:
        states = training_states(model)
        if states is None:
            raise ValueError(f"{type(model).__name__} keeps no training states: pass data= (q, qd, qdd, tau) to "
                             "measure how well they determine B̂")
        q, qd, qdd = states
        where = "training states"
    else:
        (q, qd, qdd), tau = data_arrays(data, n)
        where = "data"
    T = len(q)
    if T < 2:
        raise ValueError(f"identifiability needs at least 2 states, got {T}")
    if T > max_rows:
        idx = np.sort(np.random.default_rng(seed).choice(T, max_rows, replace=False))
        q, qd, qdd = q[idx], qd[idx], qdd[idx]
        tau = None if tau is None else tau[idx]
    noise = getattr(model, "noise_std_", None)
    if noise is not None:
        sigma = np.asarray(noise, dtype=np.float64).reshape(-1)
        if sigma.shape != (n,) or not np.isfinite(sigma).all():
            raise ValueError(f"{type(model).__name__}.noise_std_ must be {n} finite numbers, got {sigma!r}")
        noise_source = "noise_std_"
    else:
        if tau is None:
            raise ValueError(f"{type(model).__name__} has no noise_std_: pass data= with tau (the residual of "
                             "model(q, qd, qdd) - tau is the noise)")
        res = np.asarray(model(q, qd, qdd), dtype=np.float64).reshape(q.shape) - tau
        sigma = res.std(axis=0)
        noise_source = "residual"
    B = (inertia(q) if inertia is not None else components(model, q, np.zeros_like(q))[1])
    B = np.asarray(B, dtype=np.float64)
    if not np.isfinite(B).all():
        raise ValueError("the model's B̂ is not finite at the measured states")
    s = np.einsum("tij,tj->ti", B, qdd).std(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(sigma > 0, s / np.where(sigma > 0, sigma, 1.0), np.inf)
    predicted = None
    if posterior and callable(getattr(model, "query_functional_variance", None)):
        predicted = _posterior_nmse(model, n, q, qd, qdd, tau, seed)
        with np.errstate(divide="ignore"):
            ratio = 1.0 / np.sqrt(predicted)
        noise_source = "posterior"
    return Identifiability(ratio, s, sigma, ratio >= threshold, threshold, len(q), f"{where}, {noise_source}",
                           predicted)


def _posterior_nmse(model: Any, n: int, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray | None,
                    seed: int) -> np.ndarray:
    """``(n,)`` the one-step nMSE of eq. 3 that the model's posterior predicts at these states:
    ``mean_t Var(q̈_tj) / var_t(q̈_tj)`` with ``Var(q̈)`` the first-order covariance of
    :func:`~i2f_tutorial.inverse2forward.acceleration_covariance` (posterior of ``ĝ, B̂, n̂`` and the torque noise),
    on at most :data:`COV_ROWS` of the states; a state whose ``B̂`` is singular counts as an infinite variance."""
    from ._model import GenericForward

    if len(q) > COV_ROWS:
        idx = np.sort(np.random.default_rng(seed).choice(len(q), COV_ROWS, replace=False))
        q, qd, qdd = q[idx], qd[idx], qdd[idx]
        tau = None if tau is None else tau[idx]
    if tau is None:
        tau = np.asarray(model(q, qd, qdd), dtype=np.float64).reshape(q.shape)  # the model's torque there
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, cov = GenericForward(model, n).covariance(q, qd, tau)
    var = np.diagonal(cov, axis1=1, axis2=2)
    var = np.where(np.isfinite(var), var, np.inf)
    spread = qdd.var(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(spread > 0, var.mean(axis=0) / np.where(spread > 0, spread, 1.0), np.inf)


def warn_undetermined(measure: Identifiability, where: str = "forward_model") -> None:
    """The one warning of the per-joint fallback: which joints, their ratio and the threshold."""
    joints = ", ".join(f"{j + 1} (r = {measure.ratio[j]:.3g})" for j in measure.undetermined)
    warnings.warn(f"{where}: the data do not determine B̂ on joint(s) {joints} (r "
                  f"< {measure.threshold:g}, from {measure.n_rows} {measure.source}): their q̈ comes from the fallback "
                  "and the other joints are solved given it; see fm.identifiability, trust='all' for the plain solve",
                  RuntimeWarning, stacklevel=3)


#: Default ``r_j`` of the validated measure (:func:`validated_identifiability`): 1, the break-even of eq. 3 against
#: ``q̈_j = 0`` (an in-sample one-step nMSE of at most 1). Chosen on the real logs (the saved models of
#: ``real_robots``' paper profile): at 1, PC-LS and the identified Panda trust joints 1, 2 and 4 of the Panda and
#: beat q̈ = 0 on each of them on the test segments (nMSE 0.07-0.74); at 2 they trust none.
VALIDATED_THRESHOLD = 1.0


#: The held-out check forgives this many blocks of time (:func:`validated_identifiability`): a joint's score is the
#: nMSE of its worst block but one, so one block where the model conditioned on the others extrapolates (the start
#: of a simulated trajectory: nMSE 500 there, 0.01 in the four others) does not decide, and two do.
FORGIVEN_BLOCKS = 1


def block_nmse(pred: np.ndarray, ref: np.ndarray, blocks: list[np.ndarray] | None = None) -> np.ndarray:
    """``(n,)`` mean squared error over the reference's variance per joint (inf where a prediction is not finite;
    ``blocks``: per joint the nMSE of the worst of these row blocks but :data:`FORGIVEN_BLOCKS`, each block's mean
    squared error over the same variance)."""
    var = ref.var(axis=0)
    safe = np.where(var > 0, var, 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        err = (pred - ref) ** 2
        if blocks is not None:
            per = np.stack([np.mean(err[b], axis=0) for b in blocks]) / safe
            per = np.sort(np.where(np.isfinite(per), per, np.inf), axis=0)
            return np.where(var > 0, per[max(0, len(blocks) - 1 - FORGIVEN_BLOCKS)], 0.0)
        mse = np.mean(err, axis=0)
    mse = np.where(np.isfinite(mse), mse, np.inf)
    return np.where(var > 0, mse / safe, np.where(mse > 0, np.inf, 0.0))


#: Blocks in time of the held-out check of :func:`validated_identifiability` (and of the fallback it fits).
HELDOUT_FOLDS = 5
#: Blocks of the held-out check of a model that is refitted per block (``model.refitted_on``: DeLaN), not conditioned.
REFIT_FOLDS = 2


def heldout_blocks(m: int, folds: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Blocked folds of ``m`` time-ordered rows with a purge gap of 1 % of the rows (:func:`~i2f_tutorial.data.blocked_folds`)."""
    from ..data import blocked_folds

    return blocked_folds(m, folds, gap=max(1, m // 100))


def _heldout_components(own: Callable[..., Any], q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray,
                        split: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ĝ, B̂, n̂`` at every row, each block's from ``own(q, qd, qdd, tau)`` of the other blocks' rows only (the
    model's ``conditioned_on`` or ``refitted_on``)."""
    from ._queries import components

    m, n = q.shape
    g, B, nh = np.empty((m, n)), np.empty((m, n, n)), np.empty((m, n))
    for tr, va in split:
        sub = own(q[tr], qd[tr], qdd[tr], tau[tr])
        g[va], B[va], nh[va] = (np.asarray(c, dtype=np.float64) for c in components(sub, q[va], qd[va]))
    return g, B, nh


def validated_identifiability(model: Any, sample: Any = None, *, threshold: float = VALIDATED_THRESHOLD,
                              dof: int | None = None, mean: Any = None, rcond: float | None = None,
                              fallback: Any = None, posterior: bool = False, heldout: bool = True,
                              folds: int = HELDOUT_FOLDS, fallback_config: Any = None) -> Identifiability:
    """Which joints Inverse2Forward (eq. 3) predicts on the model's own data: the default of :func:`forward_model`.

    The check the other measures stand in for, made directly: on rows the model was fitted on (``sample``: default
    ``model.fit_sample_``, at most 2,000 training rows evenly spaced in time that every inverse model of the library
    keeps, :func:`~i2f_tutorial.protocols.keep_fit_sample`), solve eq. 3 for ``q̈`` from the *measured* torques and
    compare with the measured ``q̈``: per joint the one-step ``nMSE_j`` (mean squared error over the variance of
    ``q̈_j``; ``q̈_j = 0`` scores about 1) and ``r_j = 1 / sqrt(nMSE_j)``.

    1. The plain solve (the paper's, no repair) on every joint: if every ``r_j >= threshold``, every joint is
       determined and :func:`forward_model` is exactly Algorithm 1 (the simulated robots of the paper: their
       in-sample ``r_j`` are in the tens to thousands).
    2. Otherwise the per-joint fallback (:class:`PartialForward`, ``repair="bounded"``), by forward selection:
       starting from no joint (all at the fallback, ``q̈ = 0`` or ``fallback``'s), add the joint whose solve of its
       row of eq. 3 (the others given) predicts best, as long as every joint added keeps ``r_j >= threshold``.
       ``ratio`` holds each joint's ``r_j`` in the plain solve (step 1) or in the last selection that had it.

    It asks nothing of how ``B̂`` was learned: a ``B̂`` whose inertial torque is large only because ``n̂``
    cancels it (a GP on a real log whose torques hardly see the inertia) fails here as it fails on new data.

    On its own training rows a flexible model's torques are better than anywhere else (a GP interpolates them), so
    an in-sample check is necessary, not sufficient: measured on the real Panda after 14 s (GIP, every 5th sample) it
    trusts all seven joints and the test q̈ nMSE is 26-1e5 (DeLaN's and LIP's in-sample checks likewise trust joints
    whose test nMSE is 2-40). So, with ``heldout`` (the default), a model that can be conditioned on other rows with
    its learned hyperparameters (``model.conditioned_on``: a per-joint GP, LIP, LSE) is checked **held out**: the rows
    are cut into ``folds`` contiguous blocks in time (:func:`~i2f_tutorial.data.blocked_folds`, a purge gap of 1 % of
    the rows on each side), and each block's components ``ĝ, B̂, n̂`` come from the model conditioned on the other
    blocks only; a model with no posterior but ``model.refitted_on`` (DeLaN) is refitted, with its own knobs, on
    each of :data:`REFIT_FOLDS` halves and predicts the other (two fits, not ``folds``; none where its check in sample
    already hands every joint over, as a log that hardly sees the inertia does). A joint's score is the nMSE
    of its worst block but :data:`FORGIVEN_BLOCKS`; the fallback's ``q̈`` is held out the same way where it is
    fitted here (a :class:`FallbackFactory`), scored over all the held-out rows, and a joint is trusted only where
    its solve also beats it. The model itself is left as it is; one with neither method is checked on the rows as
    they are (fair to least squares, PC-LS, an identified model: their training residual is about their test
    residual). ``posterior=True`` adds the posterior's own verdict (a model
    with a posterior): a joint must first have a one-step nMSE of eq. 3 its posterior predicts on up to 200 of the
    rows (the covariance of ``ĝ, B̂, n̂`` and the noise through eq. 3,
    :func:`~i2f_tutorial.inverse2forward.acceleration_covariance`) of at most 1; it hands every joint of that GIP
    over, but it is conservative where the mean is good (a small GIP fit of the simulated 3-DoF PANDA: predicted
    2.6 / 0.01 / 0.7 on joints 1-3, in-sample 0.005 / 0.00003 / 0.002), so it is not the default.

    Args:
        model: a fitted inverse model. sample: ``None`` (``model.fit_sample_``), a Dataset or ``(q, qd, qdd, tau)``.
        threshold: the ``r_j`` a joint needs (:data:`VALIDATED_THRESHOLD`). dof: of a plain callable.
        mean: a compiled mean (its components are used, as :func:`forward_model` would). rcond: of the solve.
        fallback: a :class:`ForwardModel` for the joints handed over (None: ``q̈ = 0``), or a
            :class:`FallbackFactory` (fitted here on the rows, per fold for the held-out check).
        heldout: the held-out check (default True) of a model with ``conditioned_on`` or ``refitted_on``.
        folds: its blocks (>= 2).
        fallback_config: the knobs a :class:`FallbackFactory` that takes them is fitted with (None: the model's
            own ``config``).
    Returns:
        An :class:`Identifiability` (``source`` ``"fit sample, validated"`` or ``"data, validated"``, with
        ``", held out"`` after the rows' name where the check was held out; ``predicted_nmse`` the nMSE of eq. 3 per
        joint, held out or in sample; ``inertial_std`` the learned inertial torque's spread ``std_t[(B̂ q̈)_j]``;
        ``noise_std`` the torque residual's std, held out or in sample; ``fallback_nmse`` and ``fallback_learned``
        for a :class:`FallbackFactory`).
    Raises:
        ValueError: no sample (the model keeps none and none is given), a sample without ``tau``, of another DoF,
            with NaN or inf, or of fewer than 2 rows; a threshold that is not positive and finite.
        TypeError: a threshold that is not a number, a sample of the wrong kind.
    """
    from ..protocols import model_dof
    from ._model import PartialForward
    from ._queries import components
    from ._solve import DEFAULT_RCOND, solve_components

    threshold = check_threshold(threshold)
    n = model_dof(model)
    n = n if n is not None else dof
    if n is None:
        raise ValueError(f"{type(model).__name__} does not say its DoF: pass dof=n")
    where = "data"
    if sample is None:
        sample = getattr(model, "fit_sample_", None)
        where = "fit sample"
        if sample is None:
            raise ValueError(f"{type(model).__name__} keeps no fit sample (fit_sample_): pass data= (q, qd, qdd, tau)")
        sample = tuple(sample[k] for k in ("q", "qd", "qdd", "tau"))
    (q, qd, qdd), tau = data_arrays(sample, n)
    if tau is None:
        raise ValueError("the validated measure needs the measured torques: data must carry tau")
    if len(q) < 2:
        raise ValueError(f"identifiability needs at least 2 states, got {len(q)}")
    rcond = DEFAULT_RCOND if rcond is None else rcond
    folds = int(check_number("folds", folds, low=2, strict=False, integer=True))
    split = heldout_blocks(len(q), folds) if len(q) >= 2 * folds else None
    own = next((k for k in ("conditioned_on", "refitted_on") if callable(getattr(model, k, None))), None)
    conditioned = bool(heldout) and own is not None and split is not None
    if conditioned and own == "refitted_on" and not posterior:
        # the refits are a model's own fits: checked in sample first, and where no joint passes there (a joint the
        # model cannot solve on its own rows is handed over held out too), that verdict stands without them
        inside = validated_identifiability(model, (q, qd, qdd, tau), threshold=threshold, dof=n, mean=mean,
                                           rcond=rcond, fallback=fallback, heldout=False, folds=folds,
                                           fallback_config=fallback_config)
        if not inside.determined.any():
            return replace(inside, source=f"{where}, validated")
    fb_qdd = None
    if isinstance(fallback, FallbackFactory):
        try:
            cfg = getattr(model, "config", None) if fallback_config is None else fallback_config
            fb_qdd = fallback.heldout(q, qd, qdd, tau, split, config=cfg) if split is not None else None
        except (TypeError, ValueError):  # too few rows for its own fit: q̈ = 0 serves
            fb_qdd = None
        fallback = None
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        held = None
        if conditioned:
            try:
                held = _heldout_components(getattr(model, own), q, qd, qdd, tau, split if own == "conditioned_on"
                                           else heldout_blocks(len(q), min(folds, REFIT_FOLDS)))
            except (RuntimeError, ValueError, TypeError):  # a posterior the rows cannot condition: checked in sample
                conditioned = False
        if held is not None:
            g, B, nh = held
            where = f"{where}, held out"
        else:
            g, B, nh = (np.asarray(c, dtype=np.float64) for c in (mean.components(q, qd) if mean is not None
                                                                   else components(model, q, qd)))
        blocks = [va for _, va in split] if (conditioned or fb_qdd is not None) else None  # held out: by block
        # the fitted fallback against q̈ = 0: the held-out nMSE over every row (a regressor's q̈ is bounded by the
        # training q̈, so no block blows it up; the worst-block rule is for eq. 3's solve, which can)
        fb_err = np.full(n, np.inf) if fb_qdd is None else block_nmse(fb_qdd, qdd)
        learned = None
        if fb_qdd is not None:  # per joint, the better of the fitted fallback and q̈ = 0 serves
            zero = block_nmse(np.zeros_like(qdd), qdd)
            learned = fb_err < zero
            fb_qdd = np.where(learned, fb_qdd, 0.0)
            fb_err = np.where(learned, fb_err, zero)
        inertial = np.einsum("tij,tj->ti", B, qdd)
        resid = (tau - (nh + inertial)).std(axis=0)
        inertial_std = inertial.std(axis=0)
        nmse = block_nmse(solve_components(q, B, nh, tau, repair=False, rcond=rcond).qdd, qdd, blocks)
        ratio = np.where(nmse > 0, 1.0 / np.sqrt(np.where(nmse > 0, nmse, 1.0)), np.inf)
        trusted = np.ones(n, dtype=bool)
        predicted = None
        if posterior and callable(getattr(model, "query_functional_variance", None)):
            predicted = _posterior_nmse(model, n, q, qd, qdd, tau, 0)
            trusted = predicted <= 1.0
            where = f"{where}, posterior"
        if not (trusted.all() and (ratio >= threshold).all() and (nmse <= fb_err).all()):
            # forward selection: add, one at a time, the joint whose solve (the others at the fallback) predicts
            # best, while every joint added keeps r >= threshold
            allowed, trusted = trusted.copy(), np.zeros(n, dtype=bool)
            while True:
                best = None
                for j in np.flatnonzero(allowed & ~trusted):
                    t = trusted.copy()
                    t[j] = True
                    pf = PartialForward(model, n, t, fallback=fallback, repair="bounded", rcond=rcond)
                    err = block_nmse(pf.solve(q, (g, B, nh), tau, qd=qd, fallback_qdd=fb_qdd).qdd, qdd, blocks)
                    if (np.all(err[t] <= np.minimum(1.0 / threshold ** 2, fb_err[t]))
                            and (best is None or err[j] < best[1][j])):
                        best = (j, err)
                if best is None:
                    break
                trusted[best[0]] = True
                nmse[trusted] = best[1][trusted]
            with np.errstate(divide="ignore"):
                ratio = np.where(nmse > 0, 1.0 / np.sqrt(np.where(nmse > 0, nmse, 1.0)), np.inf)
    if predicted is not None:  # a joint the posterior handed over reports the posterior's ratio
        with np.errstate(divide="ignore"):
            post = 1.0 / np.sqrt(predicted)
        ratio = np.where(predicted <= 1.0, ratio, np.minimum(ratio, post))
    return Identifiability(ratio, inertial_std, resid, trusted, threshold, len(q), f"{where}, validated", nmse,
                           None if learned is None else fb_err, learned)
