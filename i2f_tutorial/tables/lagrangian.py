"""The tables of chapter 9: the Lagrangian kernels (LIP, LSE) and DeLaN beside GIP, SE and SE$_{FD}$.

* :func:`learned_energies`: the energies and components learned from torques only, against Pinocchio's (section 2);
* :func:`sweep_torque_rmse`, :func:`sweep_acc_error`: the DoF sweep (section 3);
* :func:`efficiency_torque_rmse`, :func:`efficiency_acc_error`: the data-efficiency runs (section 4);
* :func:`forward_kstep_errors`, :func:`forward_mpc_tracking`, :func:`forward_closed_loop`: forward use (section 6);
* :func:`real_logs_nmse`: the real robots' logs (section 7);
* :func:`sweep_fit_seconds`, :func:`lip_posterior_memory`: what it costs (section 8).

Each takes a run's results (or the chapter's own arrays) and returns a :class:`~i2f_tutorial.tables.Table`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ._table import Table, fmt

if TYPE_CHECKING:
    from ..experiments.results import ForwardUseResults
    from ..robots import Robot

__all__ = ["learned_energies", "sweep_torque_rmse", "sweep_acc_error", "efficiency_torque_rmse",
           "efficiency_acc_error", "forward_kstep_errors", "forward_mpc_tracking", "forward_closed_loop",
           "real_logs_nmse", "sweep_fit_seconds", "lip_posterior_memory"]


def _labels() -> dict[str, str]:
    from .. import estimators

    return estimators.labels()


def _label(name: str) -> str:
    """The estimator's label (``"true"``: the true robot)."""
    labels = {**_labels(), "true": "true robot"}
    if name not in labels:
        raise ValueError(f"unknown estimator {name!r}; known estimators: {sorted(labels)}")
    return labels[name]


def _block(results: Mapping[str, Any], key: str, experiment: str) -> Mapping[str, Any]:
    """``results[key]``, with an error that says what was expected."""
    if not isinstance(results, Mapping):
        raise TypeError(f"expected a {experiment} run's results (a mapping), got {type(results).__name__}")
    if key not in results or "config" not in results:
        raise ValueError(f"expected a {experiment} run's results with 'config' and {key!r}; "
                         f"these have {sorted(results)}")
    return results[key]


def _entry(block: Mapping[str, Any], estimator: str, setting: str, key: str) -> Any:
    try:
        return block[estimator][setting]
    except KeyError:
        raise ValueError(f"no {key!r} for estimator {estimator!r} at setting {setting!r}") from None


def _inverse(names: Sequence[str]) -> list[str]:
    from .. import estimators

    return [e for e in names if estimators.get_estimator(e).is_inverse]


# ---- section 2: the energies, learned with no energy labels -------------------------------------------------


def learned_energies(energies: Mapping[str, tuple[np.ndarray, np.ndarray]],
                     components: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                     generic: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                     true_energy: tuple[np.ndarray, np.ndarray], true_inertia: np.ndarray,
                     true_gravity: np.ndarray, n_train: int) -> Table:
    """The energies and components each Lagrangian model learned from torques only, against the true robot's.

    Args:
        energies: estimator -> ``(T̂, V̂)`` on the test states, each ``(N,)`` (J; V̂ with its mean offset to the
            true potential removed, since no torque sees a constant).
        components: estimator -> ``(ĝ, B̂, n̂)`` read off the energy (``model.components``): ``(N, n)``,
            ``(N, n, n)``, ``(N, n)``.
        generic: estimator -> ``(ĝ, B̂, n̂)`` of the paper's generic path (``inverse2forward.components``, eqs. 7-9).
        true_energy: ``(T, V)`` of the true robot (Pinocchio), each ``(N,)``.
        true_inertia: the true ``B(q)``, ``(N, n, n)``. true_gravity: the true ``g(q)``, ``(N, n)`` (N·m).
        n_train: the number of training samples (the column ``N``).
    Returns:
        One row per estimator: RMSE of T̂ and V̂ (and as a share of the true energy's std), the largest errors of
        B̂ and ĝ, B̂'s largest asymmetry, and the largest gap between the energy's and the generic components.
    Raises:
        ValueError: the three mappings name other estimators, or an array of the wrong shape.
    """
    if set(components) != set(energies) or set(generic) != set(energies):
        raise ValueError(f"energies, components and generic must name the same estimators; got {list(energies)}, "
                         f"{list(components)} and {list(generic)}")
    T_true, V_true = (np.asarray(a, dtype=float) for a in true_energy)
    B_true, g_true = np.asarray(true_inertia, dtype=float), np.asarray(true_gravity, dtype=float)
    if T_true.ndim != 1 or V_true.shape != T_true.shape:
        raise ValueError(f"true_energy must be two (N,) arrays, got shapes {T_true.shape} and {V_true.shape}")
    N = T_true.shape[0]
    if g_true.ndim != 2 or g_true.shape[0] != N or B_true.shape != (N, g_true.shape[1], g_true.shape[1]):
        raise ValueError(f"true_gravity must be (N, n) and true_inertia (N, n, n) with N = {N}, got "
                         f"{g_true.shape} and {B_true.shape}")
    rows = []
    for name, (T, V) in energies.items():
        T, V = np.asarray(T, dtype=float), np.asarray(V, dtype=float)
        g, B, nh = (np.asarray(a, dtype=float) for a in components[name])
        g_gen, B_gen, n_gen = (np.asarray(a, dtype=float) for a in generic[name])
        if T.shape != T_true.shape or V.shape != T_true.shape:
            raise ValueError(f"{name}: T̂ and V̂ must have shape {T_true.shape}, got {T.shape} and {V.shape}")
        if B.shape != B_true.shape or g.shape != g_true.shape or B_gen.shape != B.shape or g_gen.shape != g.shape \
                or nh.shape != g.shape or n_gen.shape != g.shape:
            raise ValueError(f"{name}: components must be (ĝ {g_true.shape}, B̂ {B_true.shape}, n̂ {g_true.shape}); "
                             f"got {g.shape}, {B.shape}, {nh.shape} (generic {g_gen.shape}, {B_gen.shape}, "
                             f"{n_gen.shape})")
        rmse_T, rmse_V = np.sqrt(np.mean((T - T_true) ** 2)), np.sqrt(np.mean((V - V_true) ** 2))
        gap = max(np.max(np.abs(g - g_gen)), np.max(np.abs(B - B_gen)), np.max(np.abs(nh - n_gen)))
        rows.append([_label(name), f"{n_train}",
                     f"{fmt(rmse_T)} ({fmt(rmse_T / np.std(T_true), '.1%')})",
                     f"{fmt(rmse_V)} ({fmt(rmse_V / np.std(V_true), '.1%')})",
                     fmt(np.max(np.abs(B - B_true)), ".2g"), fmt(np.max(np.abs(g - g_true)), ".2g"),
                     fmt(np.max(np.abs(B - np.swapaxes(B, 1, 2))), ".1g"), fmt(gap, ".1g")])
    return Table(["estimator", "N", "RMSE of T̂, J (of std T)", "RMSE of V̂, J (of std V)", "max |B̂ − B|",
                  "max |ĝ − g|, N·m", "max |B̂ − B̂ᵀ|", "energy vs generic components"], rows)


# ---- section 3: the DoF sweep ---------------------------------------------------------------------------------


def sweep_torque_rmse(results: Mapping[str, Any], paper_gip: Mapping[int, float] | None = None) -> Table:
    """Torque RMSE (N·m) of each inverse-dynamics estimator of a DoF sweep, one column per DoF.

    Args:
        results: a ``dof_sweep`` run's results (``merge_results`` of the paper's and the Lagrangian runs).
        paper_gip: DoF -> GIP's RMSE in the paper's table 1 (``experiments.PAPER_TABLE1["gip"]``), added as a
            last row; None (the default) leaves it out (only the paper's data are comparable with it).
    Returns:
        The table, captioned.
    Raises:
        TypeError: results that are not a mapping. ValueError: no ``rmse`` block, or an estimator or DoF missing
            from it.
    """
    rmse = _block(results, "rmse", "dof_sweep")
    dofs = [str(d) for d in results["config"]["settings"]]
    rows = [[_label(e)] + [fmt(_entry(rmse, e, d, "rmse"), ".4f") for d in dofs]
            for e in _inverse(results["config"]["estimators"])]
    if paper_gip is not None:
        rows.append(["GIP, the paper's table 1"] + [fmt(paper_gip.get(int(d), float("nan")), ".4f", missing="nan")
                                                    for d in dofs])
    return Table(["estimator"] + [f"{d} DoF" for d in dofs], rows,
                 caption="**Torque RMSE (N·m) against the noise-free test torques**")


def sweep_acc_error(results: Mapping[str, Any]) -> Table:
    """Median q̈ error (rad/s²) of every estimator of a DoF sweep, measured / noise-free test torques, per DoF.

    Args:
        results: a ``dof_sweep`` run's results (with ``acc_error`` and ``acc_error_clean``).
    Returns:
        The table, captioned.
    Raises:
        TypeError: results that are not a mapping. ValueError: a block, estimator or DoF missing.
    """
    measured, clean = _block(results, "acc_error", "dof_sweep"), _block(results, "acc_error_clean", "dof_sweep")
    dofs = [str(d) for d in results["config"]["settings"]]
    rows = [[_label(e)] + [f"{fmt(_entry(measured, e, d, 'acc_error')['median'])} / "
                           f"{fmt(_entry(clean, e, d, 'acc_error_clean')['median'])}" for d in dofs]
            for e in results["config"]["estimators"]]
    return Table(["estimator"] + [f"{d} DoF" for d in dofs], rows,
                 caption="**q̈ error median (rad/s²)**, measured / noise-free test torques")


# ---- section 4: data efficiency ---------------------------------------------------------------------------------


def _robot_name(results: Mapping[str, Any]) -> str:
    return str(results["config"].get("robot", "")).upper()


def efficiency_torque_rmse(results: Mapping[str, Any]) -> Table:
    """Torque RMSE over all joints (N·m, the root mean square of the per-joint RMSEs) per training length.

    Args:
        results: a ``data_efficiency`` run's results (``rmse``: estimator -> seconds -> per-joint RMSE).
    Returns:
        One row per inverse-dynamics estimator, one column per training length, captioned with the robot.
    Raises:
        TypeError: results that are not a mapping. ValueError: no ``rmse`` block, or an entry missing.
    """
    rmse = _block(results, "rmse", "data_efficiency")
    ss = [str(s) for s in results["config"]["settings"]]
    rows = [[_label(e)] + [fmt(np.sqrt(np.mean(np.square(_entry(rmse, e, s, "rmse")))), ".4f") for s in ss]
            for e in _inverse(results["config"]["estimators"])]
    return Table(["estimator"] + [f"{s} s" for s in ss], rows,
                 caption=f"**{_robot_name(results)}, torque RMSE over all joints (N·m)**")


def efficiency_acc_error(results: Mapping[str, Any]) -> Table:
    """Median q̈ error over all joints (rad/s²), measured / noise-free torques, per training length.

    Args:
        results: a ``data_efficiency`` run's results (with ``median_all`` and ``median_all_clean``).
    Returns:
        One row per estimator, one column per training length, captioned with the robot.
    Raises:
        TypeError: results that are not a mapping. ValueError: a block or an entry missing.
    """
    measured = _block(results, "median_all", "data_efficiency")
    clean = _block(results, "median_all_clean", "data_efficiency")
    ss = [str(s) for s in results["config"]["settings"]]
    rows = [[_label(e)] + [f"{fmt(_entry(measured, e, s, 'median_all'))} / "
                           f"{fmt(_entry(clean, e, s, 'median_all_clean'))}" for s in ss]
            for e in results["config"]["estimators"]]
    return Table(["estimator"] + [f"{s} s" for s in ss], rows,
                 caption=f"**{_robot_name(results)}, q̈ error median over all joints (rad/s²)**, "
                         "measured / noise-free torques")


# ---- section 6: forward use -------------------------------------------------------------------------------------


def _forward(results: ForwardUseResults | Mapping[str, Any]) -> ForwardUseResults:
    from ..experiments.results import ForwardUseResults

    if isinstance(results, ForwardUseResults):
        return results
    if not isinstance(results, Mapping):
        raise TypeError(f"expected ForwardUseResults or a forward_use run's results, got {type(results).__name__}")
    return ForwardUseResults(results)


def _models(models: Sequence[str]) -> list[str]:
    if isinstance(models, str) or not all(isinstance(m, str) for m in models):
        raise TypeError(f"models must be a sequence of model names (\"true\" and estimators), got {models!r}")
    for m in models:
        _label(m)
    return list(models)


def forward_kstep_errors(results: ForwardUseResults | Mapping[str, Any], setup: str,
                         models: Sequence[str]) -> Table:
    """Median k-step open-loop position error (rad) of each model of a forward-use setup, one column per horizon.

    Args:
        results: :class:`~i2f_tutorial.experiments.ForwardUseResults` (or a ``forward_use`` run's results).
        setup: the setup (``fres.setups``). models: the models to show, in order (``"true"`` and estimator
            names); those the setup does not have are left out.
    Returns:
        The table, captioned with the setup and the number of start states.
    Raises:
        TypeError: not forward-use results, or models not a sequence of names. ValueError: an unknown setup or
            model name.
    """
    fres, models = _forward(results), _models(models)
    ks = fres.k_step(setup)
    rows = [[_label(m)] + [fmt(v, ".2g") for v in ks.models[m].median] for m in models if m in ks.models]
    return Table(["model"] + [f"{h:g} s" for h in ks.horizons_s], rows,
                 caption=f"**{setup}: k-step position error, median over {ks.starts} starts (rad)**")


def forward_mpc_tracking(results: ForwardUseResults | Mapping[str, Any], setup: str,
                         models: Sequence[str]) -> Table:
    """MPC of the true robot with each model inside: tracking, compute per step and where it stopped.

    Args:
        results: :class:`~i2f_tutorial.experiments.ForwardUseResults` (or a ``forward_use`` run's results).
        setup: the setup (``fres.mpc_setups``). models: the models to show (``"true"`` and estimator names);
            rows follow the run's order, and models the run does not have are left out.
    Returns:
        The table, captioned with the setup and the MPC horizon (steps).
    Raises:
        TypeError: not forward-use results, or models not a sequence of names. ValueError: an unknown setup or
            model name.
    """
    fres, models = _forward(results), _models(models)
    mp = fres.mpc(setup)
    rows = [[_label(m), fmt(e.rms_tracking), fmt(e.max_tracking),
             fmt(None if e.median_step_s is None else 1e3 * e.median_step_s, ".1f"), fmt(e.stopped_at_s, ".2f")]
            for m, e in mp.models.items() if m in models]
    return Table(["model in the MPC", "RMS tracking (rad)", "max tracking (rad)", "median step (ms)",
                  "stopped at (s)"], rows, caption=f"**{setup}: MPC of the true robot, horizon {mp.horizon} steps**")


def forward_closed_loop(results: ForwardUseResults | Mapping[str, Any], setup: str,
                        models: Sequence[str]) -> Table:
    """The computed-torque closed loop simulated on each model: tracking, and distance to the true robot's loop.

    Args:
        results: :class:`~i2f_tutorial.experiments.ForwardUseResults` (or a ``forward_use`` run's results).
        setup: the setup (``fres.closed_loop_setups``). models: the models to show, in order (``"true"`` and
            estimator names); those the setup does not have are left out.
    Returns:
        The table, captioned with the setup.
    Raises:
        TypeError: not forward-use results, or models not a sequence of names. ValueError: an unknown setup or
            model name.
    """
    fres, models = _forward(results), _models(models)
    cl = fres.closed_loop(setup)
    rows = [[_label(m), fmt(cl.models[m].rms_tracking), fmt(cl.models[m].rms_distance_to_true)]
            for m in models if m in cl.models]
    return Table(["simulator", "RMS tracking (rad)", "RMS distance to the true robot's loop (rad)"], rows,
                 caption=f"**{setup}: computed-torque closed loop simulated on each model**")


# ---- section 7: the real robots ---------------------------------------------------------------------------------


def real_logs_nmse(results: Mapping[str, Any], estimators: Sequence[str]) -> Table:
    """Median nMSE over joints of the torque and of q̈ per real log and estimator (``"torque / q̈"`` cells).

    A failed fit shows its status instead of a number; a quantity an estimator has no model of (SE$_{FD}$'s
    torque) shows "—".

    Args:
        results: a ``real_robots`` run's results (``settings``: setting -> ``estimators`` -> estimator ->
            ``status``, ``torque`` and ``acc`` with ``nmse_per_joint``).
        estimators: the estimators to show, in order.
    Returns:
        One row per setting (``log:seconds``), captioned.
    Raises:
        TypeError: results that are not a mapping, or estimators not a sequence of names. ValueError: no
            ``settings`` block, a setting missing from it, or an unknown estimator name.
    """
    settings = _block(results, "settings", "real_robots")
    if isinstance(estimators, str) or not all(isinstance(e, str) for e in estimators):
        raise TypeError(f"estimators must be a sequence of estimator names, got {estimators!r}")
    names = list(estimators)
    for e in names:
        if e not in _labels():
            raise ValueError(f"unknown estimator {e!r}; known estimators: {sorted(_labels())}")

    def cell(est: Mapping[str, Any], e: str, what: str) -> str:
        r = est.get(e, {})
        if r.get("status") != "ok":
            return r.get("status", "—")
        return fmt(None if r.get(what) is None else np.median(r[what]["nmse_per_joint"]))

    rows = []
    for s in results["config"]["settings"]:
        if str(s) not in settings:
            raise ValueError(f"no results for setting {s!r}; there are {list(settings)}")
        est = settings[str(s)]["estimators"]
        rows.append([str(s)] + [f"{cell(est, e, 'torque')} / {cell(est, e, 'acc')}" for e in names])
    return Table(["log:seconds"] + [_label(e) for e in names], rows,
                 caption="**Real logs: median nMSE over joints, torque / q̈** (SE$_{FD}$ has no torque model)")


# ---- section 8: what it costs -----------------------------------------------------------------------------------


def sweep_fit_seconds(results: Mapping[str, Mapping[str, Any]], settings: Sequence[Any]) -> Table:
    """Fit time (s) of each estimator at each DoF of a sweep, from the runs that fitted them.

    Args:
        results: estimator -> the results of the run that fitted it (``{"gip": base.results, "lip": lag.results,
            ...}``), in column order.
        settings: the DoFs (rows).
    Returns:
        One row per DoF, one column per estimator ("—" where a fit was not timed), captioned.
    Raises:
        TypeError: results that are not a mapping. ValueError: an unknown estimator name, or results without a
            ``timing`` block or the setting in it.
    """
    from ..experiments.results import fit_seconds

    if not isinstance(results, Mapping):
        raise TypeError(f"results must map estimator -> run results, got {type(results).__name__}")
    rows = [[f"{d} DoF"] + [fmt(fit_seconds(r, d, e), ".2f") for e, r in results.items()] for d in settings]
    return Table(["setting"] + [_label(e) for e in results], rows,
                 caption="**Fit time (s), DoF sweep** (this build's machine; LIP and LSE fit all joints at once)")


def lip_posterior_memory(chains: Sequence[Robot], n_samples: Sequence[int]) -> Table:
    """The form of LIP's exact posterior chosen per robot (``lagrangian.lip_model``) and the memory it takes.

    The weight space holds a ``P × P`` matrix (16 bytes per entry: the precision and its factor), chosen while
    ``P <= lagrangian.MAX_FEATURES``; the function space an ``Nn × Nn`` Gram matrix (8 bytes per entry).

    Args:
        chains: the robots (anything with ``name``, ``dof`` and ``joint_types``).
        n_samples: the number of training samples ``N`` for each robot.
    Returns:
        One row per robot: the weights ``P``, the form, ``N``, the memory of the form, and that of the function
        space at that ``N`` (GiB), captioned.
    Raises:
        ValueError: ``n_samples`` not one positive count per robot.
    """
    from ..lagrangian import MAX_FEATURES, LagrangianFeatures

    chains, n_samples = list(chains), list(n_samples)
    if len(n_samples) != len(chains) or any(int(N) != N or N <= 0 for N in n_samples):
        raise ValueError(f"n_samples must be one positive count per robot ({len(chains)}), got {n_samples}")
    rows = []
    for r, N in zip(chains, n_samples):
        N = int(N)
        P = LagrangianFeatures(r.joint_types).n_features
        form = "weight space" if P <= MAX_FEATURES else "function space"
        mem = 16 * P ** 2 if P <= MAX_FEATURES else 8 * (N * r.dof) ** 2
        rows.append([r.name, f"{P:,}", form, f"{N:,}", f"{fmt(mem / 2 ** 30, '.2f')} GiB",
                     f"{fmt(8 * (N * r.dof) ** 2 / 2 ** 30, '.1f')} GiB"])
    return Table(["robot", "weights P", "form", "N", "memory of the form", "function space at that N"], rows,
                 caption="**LIP's exact posterior: the form chosen and its memory** (`lagrangian.lip_model`)")
