"""The tables of the real logs (chapter 8): the ``real_robots`` experiment's ``run.results``.

* :func:`real_nmse`, :func:`real_nmse_tables`: nMSE per joint of one setting (torque, q̈ by the default call, q̈ by
  the solve on every joint), baselines first (:func:`i2f_tutorial.experiments.real_table`, with its caption);
* :func:`real_identifiability`: per joint, the excitation of the inertia, the inertia floor and each model's check
  of eq. 3 (the default ``forward_model`` call);
* :func:`real_repair_effects`: what each repair of B̂ does to the q̈ of a saved model (the chapter's solves);
* :func:`real_error_by_distance`: nMSE per quantile bin of the distance to the nearest training state;
* :func:`real_k_step`: the median k-step position error per horizon of one setting;
* :func:`real_kernel_guard`: per setting, the joints GIP's kernel guard fitted with SE;
* :func:`inertia_floor`, :func:`real_claims`: the best torque model's inertia floor per joint, and the chapter's
  claims on the paper's questions, each computed from the results.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ._table import Table

__all__ = ["REAL_NMSE_TITLES", "real_nmse", "real_nmse_tables", "real_identifiability", "real_repair_effects",
           "real_error_by_distance", "real_k_step", "real_kernel_guard", "inertia_floor", "real_claims"]

#: ``what`` of :func:`real_nmse` -> the caption's title (the chapter's words).
REAL_NMSE_TITLES = {
    "torque": "torque nMSE per joint",
    "acc": "q̈ nMSE per joint, the default call",
    "acc_all": "q̈ nMSE per joint, the solve on every joint (bounded repair)",
    "acc_logged": "q̈ nMSE per joint (logged q̈), the default call",
    "acc_logged_all": "q̈ nMSE per joint (logged q̈), the solve on every joint (bounded repair)",
}
#: How a joint handed over is marked, by the fallback serving it (``fallback_served``).
_SERVED = {"se_fd": "→ SE_FD", "knn": "→ kNN", "zero": "→ 0"}
#: The ``what`` :func:`real_nmse_tables` shows, in the chapter's order.
_CHAPTER_NMSE = ("torque", "acc", "acc_all", "acc_logged")


def _num(value: Any, spec: str = ".3g", missing: str = "—") -> str:
    """``value`` formatted with ``spec``, ``missing`` for None only: a NaN or infinite score shows as such
    ("nan", "inf": a solve that blew up), as the chapter's tables always showed it."""
    return missing if value is None else format(float(value), spec)


def _results(results: Any) -> Mapping[str, Any]:
    """``results`` itself; ValueError for results that are not ``real_robots``' (no ``settings``)."""
    if not isinstance(results, Mapping) or "settings" not in results:
        raise ValueError("expected the results of the real_robots experiment (run.results, with 'settings')")
    return results


def _setting(results: Mapping[str, Any], setting: str) -> Mapping[str, Any]:
    """The record of ``setting``; ValueError for results that are not ``real_robots``' or an unknown setting."""
    _results(results)
    if setting not in results["settings"]:
        raise ValueError(f"unknown setting {setting!r}; settings: {sorted(results['settings'])}")
    return results["settings"][setting]


def _label(name: str) -> str:
    """The estimator's plain label (``estimators.labels()``); ValueError for an unregistered name."""
    from ..estimators import ESTIMATORS

    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; registered: {sorted(ESTIMATORS)}")
    return ESTIMATORS[name].label


def real_nmse(results: Mapping[str, Any], setting: str, what: str = "torque") -> Table:
    """nMSE per joint of one setting, the median over joints and (q̈) the not-PD and singular B̂ counts; baselines
    first. The cells are :func:`i2f_tutorial.experiments.real_table`'s.

    Args:
        results: ``run.results`` of ``real_robots``. setting: e.g. ``"ur10:78"``, ``"panda:novel"``.
        what: a key of :data:`REAL_NMSE_TITLES` (``"torque"``; ``"acc"``: q̈ of the default call against the
            estimated q̈; ``"acc_all"``: the solve on every joint; ``"acc_logged"``, ``"acc_logged_all"``: against
            the UR10's logged q̈).
    Returns:
        The table; its caption names the setting, its split, the training and test sizes and ``what``.
    Raises:
        ValueError: not ``real_robots``' results, an unknown setting or ``what``.
    """
    from ..plots.real import real_table

    p = _setting(results, setting)
    if what not in REAL_NMSE_TITLES:
        raise ValueError(f"what must be one of {tuple(REAL_NMSE_TITLES)}, got {what!r}")
    header, rows = real_table(dict(results), setting, what)
    split = "novel split: no test state replays a training state" if p["split"] == "novel" else "replay split"
    caption = (f"**{setting}** ({split}; {p['n_train']} training samples, {p['n_test']} test samples): "
               f"{REAL_NMSE_TITLES[what]}")
    return Table(header, rows, caption=caption)


def real_nmse_tables(results: Mapping[str, Any], setting: str) -> list[Table]:
    """The chapter's nMSE tables of one setting: torque, q̈ by the default call, q̈ by the solve on every joint, and
    (where the setting has the logged q̈ as a reference) q̈ against the logged q̈; each by :func:`real_nmse`.

    Args:
        results: ``run.results`` of ``real_robots``. setting: e.g. ``"ur10:78"``.
    Returns:
        The tables, in that order, the q̈ ones only for a reference of the setting (``references``).
    Raises:
        ValueError: not ``real_robots``' results, or an unknown setting.
    """
    p = _setting(results, setting)
    refs = p.get("references", [])
    return [real_nmse(results, setting, w) for w in _CHAPTER_NMSE
            if w == "torque" or w.removesuffix("_all") in refs]


def real_identifiability(results: Mapping[str, Any], setting: str, estimators: Sequence[str],
                         floor: Sequence[float | None] | None = None) -> Table:
    """What is predictable through the inertia, per joint: the nominal inertial torque's spread on the training
    data, the measured torque's, the inertia floor, and per model its check of eq. 3 (``r_j``, ✓ trusted;
    → SE_FD, → kNN or → 0: the fallback serving a joint handed over, ``fallback_served``, else by
    ``fallback_learned``) with the default call's q̈ nMSE on the test segment.

    Args:
        results: ``run.results`` of ``real_robots``. setting: e.g. ``"ur10:78"``.
        estimators: the inverse models shown, one column each (e.g. ``["gip", "sp_prior", "delan", "pc_ls"]``); a
            model without a check in this setting shows "—".
        floor: the inertia floor per joint (the best torque model's, from ``results["inertia_floor"]``), or None
            ("—" in that column).
    Returns:
        The table, its caption saying what the columns are.
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``real_robots``' results, an unknown setting or estimator, or a floor whose length is not
            the setting's number of joints.
    """
    p = _setting(results, setting)
    if isinstance(estimators, str):
        raise TypeError(f"estimators must be a sequence of estimator names, got the string {estimators!r}")
    labels = [_label(e) for e in estimators]
    n, ex = p["dof"], p["excitation"]
    if floor is not None and len(floor) != n:
        raise ValueError(f"floor must have one value per joint ({n}), got {len(floor)}")
    rows = []
    for j in range(n):
        row = [str(j + 1), _num(ex["inertial_std"][j]), _num(ex["torque_std"][j]),
               "—" if floor is None else _num(floor[j])]
        for e in estimators:
            entry = p["estimators"].get(e, {})
            idn, acc = entry.get("identifiability"), entry.get("acc")
            if idn is None:
                row.append("—")
                continue
            served, knn = idn.get("fallback_served"), idn.get("fallback_learned")
            if served is not None and served[j] is not None:
                to = _SERVED[served[j]] if served[j] in _SERVED else f"→ {served[j]}"
            else:
                to = "→ kNN" if knn is not None and knn[j] else "→ 0"
            nmse = (acc or {}).get("nmse_per_joint")
            row.append(f"{_num(idn['ratio'][j], '.2g')} {'✓' if idn['determined'][j] else to}; "
                       f"{_num(None if nmse is None else nmse[j])}")
        rows.append(row)
    caption = (f"**{setting}**: per joint, the nominal inertial torque's spread on the training data, the measured "
               "torque's, the inertia floor (best torque model), and for each model its check $r_j$ "
               "(✓ trusted; → SE_FD, → kNN or → 0: handed to the SE_FD or kNN fallback fitted on the same rows, or to "
               "q̈ = 0, whichever predicted the joint's held-out q̈ best) and the default call's q̈ nMSE on "
               "the test segment")
    return Table(["joint", "std of B(q) q̈ (N·m)", "std of τ (N·m)", "inertia floor", *labels], rows, caption=caption)


def real_repair_effects(outcomes: Iterable[tuple[str, str, str, Any, Any, Any]]) -> Table:
    """What a repair of B̂ does: per solve, the q̈ nMSE (median over joints) against the reference q̈ and the size
    of the repaired q̈ against the unrepaired one (per state ``‖q̈_repaired‖ / ‖q̈_as learned‖``: median, largest).

    Args:
        outcomes: one ``(setting, estimator label, repair name, qdd, plain, reference)`` per solve: ``qdd`` the
            repaired solve (T, n), or the exception it raised (a "failed" row); ``plain`` the unrepaired solve and
            ``reference`` the q̈ to score against, both (T, n).
    Returns:
        The table, one row per outcome in the given order.
    Raises:
        TypeError: an outcome that is not a 6-tuple.
        ValueError: ``qdd``, ``plain`` and ``reference`` of an outcome not all of one shape (T, n).
    """
    from ..experiments.real_scoring import nmse_per_joint
    from ..plots.real import median_over_joints

    rows = []
    for i, o in enumerate(outcomes):
        if not isinstance(o, (tuple, list)) or len(o) != 6:
            raise TypeError(f"outcome {i} must be (setting, estimator, repair, qdd, plain, reference), got {o!r:.80}")
        setting, est, name, qdd, plain, ref = o
        if isinstance(qdd, BaseException):
            rows.append([str(setting), str(est), str(name), f"failed: {qdd}"[:60], "", ""])
            continue
        qdd, plain, ref = (np.asarray(a, dtype=np.float64) for a in (qdd, plain, ref))
        if qdd.ndim != 2 or qdd.shape != plain.shape or qdd.shape != ref.shape:
            raise ValueError(f"outcome {i}: qdd, plain and reference must all be (T, n), got {qdd.shape}, "
                             f"{plain.shape} and {ref.shape}")
        ratio = np.linalg.norm(qdd, axis=1) / np.maximum(np.linalg.norm(plain, axis=1), 1e-300)
        rows.append([str(setting), str(est), str(name), _num(median_over_joints(nmse_per_joint(qdd, ref))),
                     _num(np.median(ratio)), _num(ratio.max())])
    return Table(["setting", "estimator", "repair", "q̈ nMSE (median over joints)", "median size ratio",
                  "largest size ratio"], rows)


def real_error_by_distance(results: Mapping[str, Any],
                           estimators: Sequence[str] = ("gip", "se", "sp_prior", "ls", "knn"),
                           what: str = "torque") -> Table:
    """nMSE per quantile bin of the test states' distance to the nearest training state, per setting (UR10 first,
    by training length, the novel split last) and estimator.

    Args:
        results: ``run.results`` of ``real_robots``.
        estimators: the estimators shown (a setting without that estimator's curve has no row).
        what: ``"torque"``, or a q̈ reference (``"acc"``, ``"acc_logged"``).
    Returns:
        The table; a bin without a score shows "–".
    Raises:
        TypeError: ``estimators`` given as one string.
        ValueError: not ``real_robots``' results, an unknown estimator or ``what``.
    """
    from ..experiments.real_robots import parse_setting

    _results(results)
    if what not in ("torque", "acc", "acc_logged"):
        raise ValueError(f"what must be 'torque', 'acc' or 'acc_logged', got {what!r}")
    if isinstance(estimators, str):
        raise TypeError(f"estimators must be a sequence of estimator names, got the string {estimators!r}")
    labels = {e: _label(e) for e in estimators}
    rows = []
    for s in sorted(results["settings"], key=lambda s: (s.split(":")[0] != "ur10", parse_setting(s)[1])):
        p = results["settings"][s]
        for e in estimators:
            curve = (p["estimators"].get(e, {}).get("by_distance") or {}).get(what)
            if curve:
                rows.append([s, labels[e], *[_num(v, missing="–") for v in curve]])
    nb = max(len(r) for r in rows) - 2 if rows else 0
    return Table(["setting", "estimator", *[f"distance quantile bin {b + 1}" for b in range(nb)]], rows)


def real_k_step(results: Mapping[str, Any], setting: str) -> Table:
    """The median k-step position error (rad) of each model per horizon on one setting's test segment, and the share
    of start states whose rollout stopped at the longest horizon; models that failed are left out.

    Args:
        results: ``run.results`` of ``real_robots``. setting: e.g. ``"ur10:78"``.
    Returns:
        The table; a rollout that stopped at a horizon shows "stopped".
    Raises:
        ValueError: not ``real_robots``' results, an unknown setting, or a setting without k-step rollouts.
    """
    from ..estimators import ESTIMATORS
    from ..experiments.results import KStep
    from ..plots.real import BASELINE_LABELS

    p = _setting(results, setting)
    if "horizons_s" not in (p.get("kstep") or {}):
        raise ValueError(f"no k-step rollouts for setting {setting!r}")
    ks = KStep.of(p["kstep"])
    rows = []
    for m, e in ks.models.items():
        if not e.ok:
            continue
        name = BASELINE_LABELS.get(f"baseline:{m}", ESTIMATORS[m].label if m in ESTIMATORS else m)
        rows.append([name, *[_num(v, missing="stopped") for v in e.median], f"{_num(100 * e.stopped[-1], '.0f')} %"])
    return Table(["model", *[f"{x:g} s" for x in ks.horizons_s], "stopped at the longest"], rows)


def real_kernel_guard(results: Mapping[str, Any], estimators: Sequence[str] = ("gip", "gip_friction")) -> Table:
    """Per setting, the joints whose GIP posterior predicted held-out time blocks of its training rows worse than
    their mean, and which the kernel guard therefore fitted with SE (``TrainingConfig.kernel_guard``; the record's
    ``joint_kernels``).

    Args:
        results: ``run.results`` of ``real_robots``. estimators: the guarded estimators shown, one column each.
    Returns:
        One row per setting: for each estimator the joints served by SE ("none": every joint kept its kernel;
        "—": not run or failed).
    Raises:
        TypeError: ``estimators`` given as one string. ValueError: not ``real_robots``' results or an unknown
            estimator.
    """
    if isinstance(estimators, str):
        raise TypeError(f"estimators must be a sequence of estimator names, got the string {estimators!r}")
    labels = [_label(e) for e in estimators]
    _results(results)
    rows = []
    for setting, p in results["settings"].items():
        row = [setting]
        for e in estimators:
            entry = p.get("estimators", {}).get(e)
            if not entry or entry.get("status") != "ok":
                row.append("—")
                continue
            kernels = entry.get("joint_kernels")
            served = [str(j + 1) for j, k in enumerate(kernels or []) if k == "se"]
            row.append(", ".join(served) if served else "none")
        rows.append(row)
    caption = ("Joints fitted with SE by GIP's kernel guard: where GIP's posterior, held out in five time blocks of "
               "its training rows, predicted them worse than their training mean and SE predicted them better")
    return Table(["setting", *labels], rows, caption=caption)


def inertia_floor(results: Mapping[str, Any], setting: str) -> list[float | None] | None:
    """Per joint, the lowest inertia floor over the torque models of ``setting``'s log and training length (the q̈
    nMSE no Inverse2Forward can beat with those models' torques, ``results["inertia_floor"]``), or None where the
    results hold none for it.

    Raises:
        ValueError: not ``real_robots``' results, or a setting not of the form ``"<log>:<seconds>"``.
    """
    _results(results)
    if not isinstance(setting, str) or setting.count(":") != 1:
        raise ValueError(f"setting must be '<log>:<seconds>' (e.g. 'ur10:78'), got {setting!r}")
    log, seconds = setting.split(":")
    fl = results.get("inertia_floor", {}).get(log, {})
    per = [fl[e][seconds] for e in fl if seconds in fl[e]]
    return [min(v[j] for v in per if v[j] is not None) for j in range(len(per[0]))] if per else None


def real_claims(results: Mapping[str, Any], shown: Sequence[str]) -> str:
    """The chapter's claims on the paper's questions, as Markdown bullets, each computed from ``results``: I2F with
    GIP against SE_FD on q̈ and GIP's data efficiency per log (over the replay settings' training lengths), the best
    GP against least squares, q̈ = 0 as a forward model, GIP's worst training length; and per setting of ``shown``
    SE_FD against kNN_FD, the best learned torque model against kNN, the joints no Inverse2Forward can predict
    (:func:`inertia_floor` above 1) and the default call's worst q̈ against the solve on every joint.

    Args:
        results: ``run.results`` of ``real_robots``. shown: the settings of the per-setting claims.
    Raises:
        TypeError: ``shown`` given as one string. ValueError: not ``real_robots``' results, or an unknown setting.
    """
    from ..estimators import get_estimator, labels
    from ..experiments.real_robots import setting_split
    from ..plots.real import median_over_joints as med

    if isinstance(shown, str):
        raise TypeError(f"shown must be a sequence of settings, got the string {shown!r}")
    for s in shown:
        _setting(results, s)
    label = labels()
    settings = list(results["settings"])

    def secs(log: str) -> list[str]:
        return sorted((s.split(":")[1] for s in settings if s.startswith(log + ":") and setting_split(s) == "replay"),
                      key=float)

    lines = []
    acc, tq = results["acc_nmse"], results["torque_nmse"]
    logs = [log for log in ("ur10", "panda") if secs(log)]
    for log in logs:
        ss = secs(log)
        if "gip" in acc.get(log, {}) and "se_fd" in acc.get(log, {}):
            wins = [x for x in ss if med(acc[log]["gip"].get(x)) < med(acc[log]["se_fd"].get(x))]
            zero = med(acc[log]["baseline:zero_acc"][ss[-1]])
            lines.append(f"* **I2F with GIP against SE_FD on q̈ ({log})**: GIP better on {len(wins)} of {len(ss)} "
                         f"training lengths; at {ss[-1]} s GIP's q̈ nMSE {med(acc[log]['gip'][ss[-1]]):.3g}, SE_FD's "
                         f"{med(acc[log]['se_fd'][ss[-1]]):.3g}, zero acceleration {zero:.3g}.")
        if "gip" in tq.get(log, {}):
            g = [med(tq[log]["gip"].get(x)) for x in ss]
            se = [med(tq[log]["se"].get(x)) for x in ss] if "se" in tq[log] else None
            lines.append(f"* **GIP's data efficiency ({log}, torques)**: GIP's nMSE {g[0]:.3g} at {ss[0]} s and "
                         f"{g[-1]:.3g} at {ss[-1]} s" + ("" if se is None else f"; SE's {se[0]:.3g} and {se[-1]:.3g}")
                         + f"; the training mean {med(tq[log]['baseline:mean'][ss[-1]]):.3g}.")
        gps = [e for e in ("se", "gip", "gip_friction", "sp", "sp_prior") if ss[-1] in tq.get(log, {}).get(e, {})]
        if gps and "ls" in tq.get(log, {}):
            bestgp = min(gps, key=lambda e: med(tq[log][e][ss[-1]]))
            lines.append(f"* **The nonparametric part against least squares ({log}, {ss[-1]} s)**: best GP "
                         f"{label[bestgp]} nMSE {med(tq[log][bestgp][ss[-1]]):.3g}, LS {med(tq[log]['ls'][ss[-1]]):.3g}, "
                         f"nominal model {med(tq[log]['baseline:nominal'][ss[-1]]):.3g}.")
    for log in logs:
        ss = secs(log)
        if "baseline:zero_acc" not in acc.get(log, {}):
            continue
        z = med(acc[log]["baseline:zero_acc"][ss[-1]])
        i2f = [e for e in acc.get(log, {}) if not e.startswith("baseline:") and get_estimator(e).is_inverse]
        i2f = [e for e in i2f if ss[-1] in acc[log][e]]
        beat = [e for e in i2f if med(acc[log][e][ss[-1]]) < z]
        fd = "does" if "se_fd" in acc[log] and med(acc[log]["se_fd"][ss[-1]]) < z else "does not"
        lines.append(f"* **Zero acceleration as a forward model ({log}, {ss[-1]} s)**: {len(beat)} of {len(i2f)} "
                     "Inverse2Forward estimators beat q̈ = 0 on q̈"
                     + (f" ({', '.join(label[e] for e in beat)})" if beat else "") + f"; SE_FD {fd}.")
        if "gip" in tq.get(log, {}):
            worst = max(ss, key=lambda x: med(tq[log]["gip"][x]))
            lines.append(f"* **GIP's worst training length ({log})**: {worst} s, torque nMSE "
                         f"{med(tq[log]['gip'][worst]):.3g} (nearest training sample "
                         f"{med(tq[log]['baseline:nearest'][worst]):.3g}, LS {med(tq[log]['ls'][worst]):.3g}).")
    for s in shown:
        est = results["settings"][s]["estimators"]

        def ok(e: str) -> bool:
            return est.get(e, {}).get("status") == "ok"

        if ok("se_fd") and ok("knn_fd"):
            a = np.array(est["se_fd"]["acc"]["nmse_per_joint"], float)
            b = np.array(est["knn_fd"]["acc"]["nmse_per_joint"], float)
            lines.append(f"* **SE_FD against kNN_FD on q̈ ({s})**: SE_FD at most kNN_FD's nMSE on {int(np.sum(a <= b))} "
                         f"of {len(a)} joints (medians {np.median(a):.3g} and {np.median(b):.3g}).")
        gps = [e for e in ("se", "gip", "sp_prior", "delan") if ok(e)]
        if gps and ok("knn"):
            best = min(gps, key=lambda e: med(est[e]["torque"]["nmse_per_joint"]))
            mean = results["settings"][s]["baselines"]["mean"]["torque"]["nmse_per_joint"]
            lines.append(f"* **The best learned torque model against kNN ({s})**: {label[best]} "
                         f"{med(est[best]['torque']['nmse_per_joint']):.3g}, kNN "
                         f"{med(est['knn']['torque']['nmse_per_joint']):.3g}, the training mean {med(mean):.3g}.")
        fl = inertia_floor(results, s)
        if fl is not None:
            hard = [j + 1 for j, v in enumerate(fl) if v is not None and v > 1]
            lines.append(f"* **Joints no Inverse2Forward can predict with these torques ({s})**: "
                         + (", ".join(map(str, hard)) if hard else "none") + " (inertia floor above 1; floors "
                         f"{', '.join(f'{v:.2g}' for v in fl)}).")
        inv = [e for e in est if ok(e) and get_estimator(e).is_inverse and "acc" in est[e]]
        if inv:
            worst_default = max(max(est[e]["acc"]["nmse_per_joint"]) for e in inv)
            worst_all = max((max(v for v in est[e]["acc_all"]["nmse_per_joint"] if v is not None)
                             if "acc_all" in est[e] else np.inf) for e in inv)
            lines.append(f"* **The default call fails soft ({s})**: the worst q̈ nMSE of any joint of any inverse "
                         f"model {worst_default:.3g} by the default call, {worst_all:.3g} solving every joint.")
    return "\n".join(lines)
