"""The tables of the teaching-size fits (chapters 2 and 3): built from the models, robots and arrays of the chapter's
own cells, not from experiment results.

Chapter 2 (GP inverse dynamics), the inverse models named by their kernel ("SE", "GIP", "SP"):

* :func:`torque_rmse_per_joint`: the test torque RMSE of two kernels per joint and pooled, with their ratio;
* :func:`torque_rmse_per_kernel`: the test torque RMSE per joint of each kernel, with its seconds of training data.

Chapter 3 (from inverse to forward dynamics), the models named by their estimator label ("GIP (I2F)"...):

* :func:`component_errors`: the error of ĝ, B̂ and n̂ (eqs. 7-9) against the rigid-body truth;
* :func:`acceleration_error_modules`: the error modules ``|q̈̂ - q̈|`` per joint and pooled (median, 90th percentile);
* :func:`repair_effects`: the q̈ errors without and with each repair of a non-PD B̂;
* :func:`friction_models`: the models trained on the robot without and with friction, their torque, n̂, B̂ and q̈
  errors;
* :func:`learned_friction`: the viscous and Coulomb coefficients the models' n̂ holds beyond the rigid-body n;
* :func:`coupling_errors`: I2F on an inverse model with a synthetic q̇-q̈ coupling κ q̇ ⊙ q̈.

The cells keep the science (the fits, eqs. 7-9, the Inverse2Forward solves); these functions compute the errors the
tables show from those arrays and format the cells.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import numpy as np

from ..book import rmse as _rmse
from ._table import Table

if TYPE_CHECKING:
    from ..data import Dataset
    from ..robots import Robot

__all__ = ["torque_rmse_per_joint", "torque_rmse_per_kernel", "component_errors", "acceleration_error_modules",
           "repair_effects", "friction_models", "learned_friction", "coupling_errors"]

#: Row names of chapter 3 that are not estimators: the exact model's q̈ from the measured torques.
_NOT_ESTIMATORS = {"floor": "noise floor"}


def _num(value: Any, spec: str) -> str:
    """``format(float(value), spec)``: a NaN or infinite error shows as such ("nan", "inf": a solve that blew up)."""
    return format(float(value), spec)


def _array(value: Any, name: str, ndim: int, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a float array of ``ndim`` dimensions (and ``shape``, where given); ValueError otherwise."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim != ndim or (shape is not None and a.shape != shape):
        want = f"shape {shape}" if shape is not None else f"{ndim} dimensions"
        raise ValueError(f"{name} must be an array of {want}, got shape {a.shape}")
    return a


def _mapping(value: Any, name: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping) or not value:
        raise TypeError(f"{name} must be a non-empty mapping of estimator name -> value, got {type(value).__name__}")
    return value


def _kernel(name: str) -> str:
    """The estimator's kernel as chapter 2 names it ("SE", "GIP", "SP"); ValueError for an unregistered name."""
    from ..estimators import get_estimator

    return str(get_estimator(name).kernel).upper()


def _text(name: str) -> str:
    """The estimator's plain label (``estimators.labels()``), or "noise floor" for ``"floor"``; ValueError for an
    unregistered name."""
    from ..estimators import get_estimator

    return _NOT_ESTIMATORS[name] if name in _NOT_ESTIMATORS else get_estimator(name).label


def _joints(n: int) -> list[str]:
    return [f"joint {j + 1}" for j in range(n)]


# --------------------------------------------------------------------------- chapter 2
def torque_rmse_per_joint(predictions: Mapping[str, np.ndarray], tau_true: np.ndarray,
                          kernels: Sequence[str] = ("se", "gip")) -> Table:
    """The test torque RMSE of two kernels per joint and pooled over all joints, next to the spread of the true
    torques and the ratio of the two RMSEs (chapter 2, "Training SE and GIP").

    Args:
        predictions: estimator name -> predicted test torques (T, n) in N·m (``model.predict(q, q̇, q̈)``).
        tau_true: the noise-free test torques (T, n).
        kernels: the two estimators compared, in column order; the last column is the first's RMSE over the
            second's (``"SE / GIP"``).
    Returns:
        The table: one row per joint, then "all" (every entry pooled); the columns the std of τ, the RMSE of each
        kernel and their ratio.
    Raises:
        TypeError: ``predictions`` not a mapping, or ``kernels`` one string.
        ValueError: not exactly two kernels, a kernel without a prediction or not registered, or a prediction whose
            shape is not ``tau_true``'s (T, n).
    """
    _mapping(predictions, "predictions")
    if isinstance(kernels, str) or len(kernels) != 2:
        raise (TypeError if isinstance(kernels, str) else ValueError)(
            f"kernels must be two estimator names, e.g. ('se', 'gip'), got {kernels!r}")
    tau_true = _array(tau_true, "tau_true", 2)
    missing = [k for k in kernels if k not in predictions]
    if missing:
        raise ValueError(f"no prediction for {missing}; predictions has {list(predictions)}")
    labels = [_kernel(k) for k in kernels]
    pred = {k: _array(predictions[k], f"predictions[{k!r}]", 2, tau_true.shape) for k in kernels}
    a, b = kernels
    rm = {k: _rmse(p, tau_true) for k, p in pred.items()}
    pooled = {k: _rmse(p, tau_true, axis=None) for k, p in pred.items()}
    rows = [[joint, _num(tau_true[:, j].std(), ".3g"), *[_num(rm[k][j], ".4f") for k in kernels],
             _num(rm[a][j] / rm[b][j], ".1f")] for j, joint in enumerate(_joints(tau_true.shape[1]))]
    rows.append(["all", _num(tau_true.std(), ".3g"), *[_num(pooled[k], ".4f") for k in kernels],
                 _num(pooled[a] / pooled[b], ".1f")])
    return Table(["", "std of τ [N·m]", *[f"RMSE {lbl} [N·m]" for lbl in labels], f"{labels[0]} / {labels[1]}"],
                 rows)


def torque_rmse_per_kernel(predictions: Mapping[str, np.ndarray], tau_true: np.ndarray,
                           training: Mapping[str, "Dataset"]) -> Table:
    """The test torque RMSE per joint of each kernel, with the seconds of data it was trained on (chapter 2, the
    semiparametric model against SE and GIP).

    Args:
        predictions: estimator name -> predicted test torques (T, n) in N·m.
        tau_true: the noise-free test torques (T, n).
        training: estimator name -> its training data set (its ``duration`` is shown), in row order.
    Returns:
        The table, one row per entry of ``training``.
    Raises:
        TypeError: ``predictions`` or ``training`` not a mapping.
        ValueError: an estimator of ``training`` without a prediction or not registered, or a prediction whose
            shape is not ``tau_true``'s (T, n).
    """
    _mapping(predictions, "predictions")
    _mapping(training, "training")
    tau_true = _array(tau_true, "tau_true", 2)
    missing = [k for k in training if k not in predictions]
    if missing:
        raise ValueError(f"no prediction for {missing}; predictions has {list(predictions)}")
    rows = []
    for name, ds in training.items():
        p = _array(predictions[name], f"predictions[{name!r}]", 2, tau_true.shape)
        rows.append([_kernel(name), _num(ds.duration, "g"), *[_num(v, ".4f") for v in _rmse(p, tau_true)]])
    return Table(["kernel", "training data [s]", *[f"RMSE {j} [N·m]" for j in _joints(tau_true.shape[1])]], rows)


# --------------------------------------------------------------------------- chapter 3
def _components(value: Any, name: str, shape: tuple[int, int] | None = None) -> tuple[np.ndarray, ...]:
    """``(g, B, n)`` of shapes (T, n), (T, n, n), (T, n); ValueError otherwise."""
    if not isinstance(value, (tuple, list)) or len(value) != 3:
        raise TypeError(f"{name} must be the components (g, B, n) (inverse2forward.components), got "
                        f"{type(value).__name__}")
    g = _array(value[0], f"{name} g", 2, shape)
    T, n = g.shape
    return g, _array(value[1], f"{name} B", 3, (T, n, n)), _array(value[2], f"{name} n", 2, (T, n))


def component_errors(components: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                     truth: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Table:
    """The RMSE of the components read off each learned inverse model (eqs. 7-9) against the rigid-body truth,
    relative to the RMS of the truth, and the RMS asymmetry of B̂ (chapter 3).

    Args:
        components: estimator name -> its ``(ĝ, B̂, n̂)`` along the test trajectory, shapes (T, n), (T, n, n),
            (T, n) (``inverse2forward.components(model, q, q̇)``), one column each.
        truth: the rigid-body ``(g, B, n)`` at the same states (``robot.gravity``, ``robot.inertia``,
            ``robot.nonlinear``).
    Returns:
        The table: one row per ĝ joint, the diagonal and the off-diagonal entries of B̂ (pooled), one row per n̂
        joint, and the asymmetry B̂ᵢⱼ - B̂ⱼᵢ; a truth with RMS below 1e-9 (g of a vertical joint axis) shows
        "(g ≡ 0: vertical axis)" in place of the relative error.
    Raises:
        TypeError: not mappings or triples.
        ValueError: an unregistered estimator, or components whose shapes differ from the truth's.
    """
    _mapping(components, "components")
    g_true, B_true, n_true = _components(truth, "truth")
    comp = {k: _components(c, f"components[{k!r}]", g_true.shape) for k, c in components.items()}
    labels = [_text(k) for k in comp]
    n = g_true.shape[1]
    diag, offd = np.arange(n), ~np.eye(n, dtype=bool)
    joints = _joints(n)
    picks = ([(f"ĝ {joints[j]} [N·m]", g_true[:, j], lambda c, j=j: c[0][:, j]) for j in range(n)]
             + [("B̂ diagonal [kg·m²]", B_true[:, diag, diag], lambda c: c[1][:, diag, diag]),
                ("B̂ off-diagonal [kg·m²]", B_true[:, offd], lambda c: c[1][:, offd])]
             + [(f"n̂ {joints[j]} [N·m]", n_true[:, j], lambda c, j=j: c[2][:, j]) for j in range(n)])
    rows = []
    for label, true, pick in picks:
        rms = np.sqrt(np.mean(true**2))
        errs = [_rmse(pick(c), true, axis=None) for c in comp.values()]
        rel = [f" ({_num(e / rms, '.1%')})" if rms > 1e-9 else " (g ≡ 0: vertical axis)" for e in errs]
        rows.append([label, _num(rms, ".3g"), *[f"{_num(e, '.2e')}{r}" for e, r in zip(errs, rel)]])
    asym = [np.sqrt(np.mean((c[1] - c[1].transpose(0, 2, 1))[:, offd] ** 2)) for c in comp.values()]
    rows.append(["asymmetry B̂ᵢⱼ - B̂ⱼᵢ [kg·m²]", "0 (B = Bᵀ)", *[_num(a, ".2e") for a in asym]])
    return Table(["component", "RMS of the truth", *[f"{lbl}: RMSE (relative)" for lbl in labels]], rows)


def acceleration_error_modules(qdd_hat: Mapping[str, np.ndarray], qdd: np.ndarray) -> Table:
    """The error modules ``|q̈̂ - q̈|`` (rad/s²) of each forward model on the test trajectory: the median per joint, the
    median and the 90th percentile of all (chapter 3).

    Args:
        qdd_hat: estimator name (or ``"floor"``: the exact model from the measured torques, "noise floor") ->
            its q̈ (T, n), one row each in this order.
        qdd: the true accelerations (T, n).
    Returns:
        The table.
    Raises:
        TypeError: ``qdd_hat`` not a mapping.
        ValueError: an unregistered estimator, or a q̈ whose shape is not ``qdd``'s (T, n).
    """
    _mapping(qdd_hat, "qdd_hat")
    qdd = _array(qdd, "qdd", 2)
    rows = []
    for k, v in qdd_hat.items():
        label = _text(k)
        e = np.abs(_array(v, f"qdd_hat[{k!r}]", 2, qdd.shape) - qdd)
        rows.append([label, *[_num(np.median(e[:, j]), ".4f") for j in range(qdd.shape[1])],
                     _num(np.median(e), ".4f"), _num(np.percentile(e, 90), ".4f")])
    return Table(["estimator", *[f"median {j}" for j in _joints(qdd.shape[1])], "median, all",
                  "90th percentile, all"], rows)


def repair_effects(effects: Iterable[tuple[str, float | None, tuple[np.ndarray, np.ndarray,
                                                                     Mapping[str, np.ndarray], float]]]) -> Table:
    """What each repair of B̂ (``inverse2forward.repair_inertia``: ``"reflect"``, ``"clip"``) does to the q̈ errors,
    on the samples where B̂ is PD and where it is not (chapter 3).

    Args:
        effects: one ``(estimator, seconds, effect)`` per row: ``seconds`` the training data of a model fitted on
            less than the chapter's data (the row reads "GIP (I2F), 1 s of data"), or None; ``effect`` is
            ``(not_pd, errors, repaired, change)``: ``not_pd`` (T,) True where B̂ is not PD, ``errors`` (T, n) the
            ``|q̈ - q̈_true|`` of the unrepaired solve, ``repaired`` ``{"reflect": errors, "clip": errors}`` of the
            repaired solves, ``change`` the largest change of q̈ by ``"reflect"``.
    Returns:
        The table; a median over no samples (no non-PD B̂) shows "–".
    Raises:
        TypeError: an entry that is not ``(estimator, seconds, effect)`` with a 4-tuple ``effect``.
        ValueError: an unregistered estimator, a repaired error without ``"reflect"`` and ``"clip"``, or arrays of
            mismatched shapes.
    """
    def med(e: np.ndarray, mask: np.ndarray) -> str:
        return _num(np.median(e[mask]), ".3g") if mask.any() else "–"

    rows = []
    for i, entry in enumerate(effects):
        if (not isinstance(entry, (tuple, list)) or len(entry) != 3 or not isinstance(entry[2], (tuple, list))
                or len(entry[2]) != 4):
            raise TypeError(f"effect {i} must be (estimator, seconds, (not_pd, errors, repaired, change)), "
                            f"got {entry!r:.80}")
        name, seconds, (not_pd, e0, e1, change) = entry
        label = _text(name) if seconds is None else f"{_text(name)}, {_num(seconds, 'g')} s of data"
        e0 = _array(e0, f"effect {i} errors", 2)
        not_pd = np.asarray(not_pd, dtype=bool)
        if not_pd.shape != e0.shape[:1]:
            raise ValueError(f"effect {i}: not_pd must have one entry per sample ({len(e0)}), got {not_pd.shape}")
        if not isinstance(e1, Mapping) or not {"reflect", "clip"} <= set(e1):
            raise ValueError(f"effect {i}: repaired must map 'reflect' and 'clip' to errors, got {e1!r:.80}")
        e1 = {m: _array(e1[m], f"effect {i} repaired[{m!r}]", 2, e0.shape) for m in ("reflect", "clip")}
        rows.append([label, f"{int(not_pd.sum())} / {len(e0)}", _num(change, ".2e"), med(e0, ~not_pd),
                     med(e1["reflect"], ~not_pd), med(e0, not_pd), med(e1["reflect"], not_pd),
                     med(e1["clip"], not_pd)])
    return Table(["model", "B̂ not PD", "max change of q̈ by reflect [rad/s²]", "median error, PD samples",
                  "same, repaired", "median error, non-PD samples", "same, reflect", "same, clip"], rows)


def friction_models(entries: Iterable[tuple[str, str, Any, "Robot", "Dataset", np.ndarray,
                                            tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, Any]]) -> Table:
    """Models trained on the robot without and with friction: the torque RMSE, the learned noise std, the RMSE of
    n̂ and B̂ against the true terms (with friction: n = c + g + F), the non-PD count and the median q̈ error
    (chapter 3, friction).

    Args:
        entries: one ``(estimator, data, model, robot, dataset, tau_hat, components, qdd_hat, report)`` per row:
            ``data`` the row's data label ("no friction", "friction"), ``model`` the fitted model (its
            ``noise_std_``), ``robot`` the robot the data came from (the truth of n̂ and B̂), ``dataset`` the test
            data, ``tau_hat`` (T, n) the predicted torques, ``components`` its ``(ĝ, B̂, n̂)``, ``qdd_hat`` (T, n)
            and ``report`` (its ``not_pd``) of ``inverse2forward.forward_dynamics(..., return_report=True)``.
    Returns:
        The table, one row per entry in the given order.
    Raises:
        TypeError: an entry that is not a 9-tuple.
        ValueError: an unregistered estimator, or arrays whose shapes are not the test data's.
    """
    rows = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, (tuple, list)) or len(entry) != 9:
            raise TypeError(f"entry {i} must be (estimator, data, model, robot, dataset, tau_hat, components, "
                            f"qdd_hat, report), got {entry!r:.80}")
        name, data, model, robot, ds, tau_hat, comp, qdd_hat, report = entry
        label = _text(name)
        shape = np.shape(ds.q)
        tau_hat = _array(tau_hat, f"entry {i} tau_hat", 2, shape)
        _, B_h, n_h = _components(comp, f"entry {i} components", shape)
        qdd_hat = _array(qdd_hat, f"entry {i} qdd_hat", 2, shape)
        rows.append([label, str(data), _num(_rmse(tau_hat, ds.tau_true, axis=None), ".4f"),
                     np.array2string(np.asarray(model.noise_std_), precision=3),
                     _num(_rmse(n_h, robot.nonlinear(ds.q, ds.qd), axis=None), ".4f"),
                     _num(_rmse(B_h, robot.inertia(ds.q), axis=None), ".4f"),
                     str(report.not_pd), _num(np.median(np.abs(qdd_hat - ds.qdd)), ".4f")])
    return Table(["model", "data", "torque RMSE [N·m]", "learned noise std [N·m]", "RMSE of n̂ [N·m]",
                  "RMSE of B̂ [kg·m²]", "B̂ not PD", "median q̈ error [rad/s²]"], rows)


def learned_friction(learned: Mapping[str, tuple[np.ndarray, np.ndarray]], viscous: float,
                     coulomb: float) -> Table:
    """The friction a model's n̂ holds beyond the rigid-body n, per joint: the least-squares viscous and Coulomb
    coefficients of n̂ - n_rigid ≈ F_v q̇ + F_c sign(q̇) + c, and the R² of n̂ - n_rigid against the true
    friction F (chapter 3, friction).

    Args:
        learned: estimator name -> ``(coef, r2)``: ``coef`` (n, 2 or more) the viscous and Coulomb coefficients
            (columns 0 and 1) per joint, ``r2`` (n,).
        viscous, coulomb: the true coefficients, shown in the headers.
    Returns:
        The table, one row per model and joint.
    Raises:
        TypeError: ``learned`` not a mapping or an entry not a ``(coef, r2)`` pair.
        ValueError: an unregistered estimator, or ``coef`` and ``r2`` of mismatched shapes.
    """
    _mapping(learned, "learned")
    rows = []
    for name, entry in learned.items():
        if not isinstance(entry, (tuple, list)) or len(entry) != 2:
            raise TypeError(f"learned[{name!r}] must be (coef, r2), got {type(entry).__name__}")
        label = _text(name)
        coef = _array(entry[0], f"learned[{name!r}] coef", 2)
        r2 = _array(entry[1], f"learned[{name!r}] r2", 1, (len(coef),))
        if coef.shape[1] < 2:
            raise ValueError(f"learned[{name!r}] coef must have the viscous and Coulomb columns, got {coef.shape}")
        rows += [[label, joint, _num(coef[j, 0], ".3f"), _num(coef[j, 1], ".3f"), _num(r2[j], ".2f")]
                 for j, joint in enumerate(_joints(len(coef)))]
    return Table(["model", "joint", f"viscous in n̂ (true {viscous})", f"Coulomb in n̂ (true {coulomb})",
                  "R² of n̂ - n_rigid against F"], rows)


def coupling_errors(entries: Iterable[tuple[float, float, np.ndarray, np.ndarray, np.ndarray, int]],
                    B: np.ndarray, qdd: np.ndarray) -> Table:
    """I2F on an inverse model with a synthetic q̇-q̈ coupling κ q̇ ⊙ q̈, per κ: the extracted B̂ against the
    rigid-body B, the errors of Algorithm 1 (slope at q̇ = 0) and of the slope taken at the actual q̇ (chapter 3).

    Args:
        entries: one ``(kappa, fraction, B_hat, qdd_i2f, qdd_at_velocity, not_pd)`` per row: ``kappa`` in
            kg·m²·s/rad, ``fraction`` κ max ``|q̇|`` / min Bᵢᵢ, ``B_hat`` (T, n, n) eq. 8 on the coupled model,
            ``qdd_i2f`` and ``qdd_at_velocity`` (T, n) the two solves, ``not_pd`` the samples whose true slope
            B + κ diag(q̇) is not PD.
        B: the rigid-body inertia (T, n, n). qdd: the true accelerations (T, n); the median error is also shown
            relative to median ``|q̈|``.
    Returns:
        The table, one row per entry.
    Raises:
        TypeError: an entry that is not a 6-tuple.
        ValueError: arrays whose shapes are not ``qdd``'s (T, n) and ``B``'s (T, n, n).
    """
    qdd = _array(qdd, "qdd", 2)
    T, n = qdd.shape
    B = _array(B, "B", 3, (T, n, n))
    scale = np.median(np.abs(qdd))
    rows = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, (tuple, list)) or len(entry) != 6:
            raise TypeError(f"entry {i} must be (kappa, fraction, B_hat, qdd_i2f, qdd_at_velocity, not_pd), "
                            f"got {entry!r:.80}")
        kappa, frac, B_hat, q_alg, q_vel, not_pd = entry
        B_hat = _array(B_hat, f"entry {i} B_hat", 3, B.shape)
        e_alg = np.abs(_array(q_alg, f"entry {i} qdd_i2f", 2, qdd.shape) - qdd)
        e_vel = np.abs(_array(q_vel, f"entry {i} qdd_at_velocity", 2, qdd.shape) - qdd)
        rows.append([_num(kappa, ".3g"), _num(frac, ".0%"), _num(np.abs(B_hat - B).max(), ".1e"),
                     f"{_num(np.median(e_alg), '.4f')} ({_num(np.median(e_alg) / scale, '.1%')})",
                     _num(e_alg.max(), ".3f"), _num(np.median(e_vel), ".1e"), str(int(not_pd))])
    return Table(["κ [kg·m²·s/rad]", "κ max|q̇| / min Bᵢᵢ", "max |B̂ - B|",
                  "I2F median error [rad/s²] (of median |q̈|)", "I2F max error", "slope at q̇: median error",
                  "true slope not PD"], rows)
