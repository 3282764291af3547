"""Inverse2Forward: forward dynamics from any inverse-dynamics model (paper section 3, Algorithm 1).

Given a batched inverse-dynamics callable ``f(q, q̇, q̈) -> τ`` (a GP model, the robot's
exact RNEA, a neural network), Assumption 1 lets us read the dynamics components off ``f``:

* eq. 7: ``ĝ(q) = f(q, 0, 0)``
* eq. 8: ``B̂_ij(q) = f_i(q, 0, 1_j) − ĝ_i(q)``
* eq. 9: ``n̂(q, q̇) = f(q, q̇, 0)``

and the forward dynamics is ``q̈ = B̂⁻¹(q) (τ − n̂(q, q̇))`` (eq. 3). All ``n + 2`` query sets of a
batch go through ``f`` in one call; a model's faster ``f.components(q, qd) -> (g, B, n)`` (e.g. from its
kernel's structure or energy) is used when present and must return the same numbers.

Nothing makes a learned ``B̂`` symmetric, PD or even invertible. Singular samples are solved by least
squares and counted; non-PD samples are counted; an optional repair makes ``B̂`` PD (:func:`repair_inertia`, :func:`repair_solve`): ``"bounded"`` never makes
``q̈`` larger than the unrepaired solve, ``"nominal"`` falls back on a nominal robot's inertia.

Compose once, then call: :func:`forward_model` turns any model (an inverse model through Algorithm 1, a robot
through Pinocchio's ABA, a learned forward model) into a :class:`ForwardModel` with ``accel(q, qd, tau)`` (a typed
:class:`ForwardResult`), ``jacobian(...)`` and ``covariance(...)``; the rollouts, the closed loops and the MPC take
their model through it, so one rule decides which states are singular (:func:`singular_rows`). Where a kernel
offers an exact compiled mean (GIP and SE; :meth:`~i2f_tutorial.kernels.FastPaths.compiled_mean`), the default
path uses it: :func:`compile_forward` gives a fitted GIP or SE model as a :class:`CompiledForward` (the same ``q̈``
to round-off by a few matrix products per batch, no per-call set-up, analytic Jacobians).
"""
from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .._checks import as_batch, as_batches, check_alloc, check_finite_output, check_number, check_seed
from ._compiled import CompiledForward, ExactForward, RobotForward, compile_forward, compile_reason
from ._compiled import analytic_model, euler_linearization  # noqa: F401  (read through this face by control)
from ._model import FD_STEP, CompileCache, ForwardModel, GenericForward, LearnedForward, PartialForward, check_rcond
from ._identify import (FORGIVEN_BLOCKS, HELDOUT_FOLDS, MEASURE_ROWS, REFIT_FOLDS, TRUST_THRESHOLD, VALIDATED_THRESHOLD,
                        Identifiability, check_threshold, identifiability, training_states, validated_identifiability,
                        warn_undetermined)
from ._factory import DEFAULT_FALLBACK, FALLBACKS, FallbackFactory, register_fallback
from ._identify import data_arrays
from ._fallback import SERVING_FALLBACKS, SERVING_MARGIN, fitted_fallback, served_fallback
from ._solve import DEFAULT_RCOND, ForwardResult, singular_rows, solve_components, solve_warnings
from ._repair import COND_WARN, REPAIR_METHODS, SolveReport, check_repair, needs_repair, repair_inertia, repair_solve
from ._repair import REPAIR_WARN_SHARE  # noqa: F401  (kept as an attribute of the package)
from ._covariance import COV_METHODS, acceleration_covariance
from ._queries import components, query_sets
from ..protocols import (InverseModel, PosteriorModel, StructuredInverseModel, check_inverse_model, check_posterior,
                        model_dof, model_kind)

if TYPE_CHECKING:
    from ..robots import Robot

__all__ = ["components", "query_sets", "forward_dynamics", "forward_model", "ForwardModel", "ForwardResult",
           "GenericForward", "LearnedForward", "RobotForward", "ExactForward", "singular_rows", "solve_components",
           "acceleration_covariance", "sample_forward_dynamics", "SolveReport", "repair_inertia", "repair_solve",
           "needs_repair", "REPAIR_METHODS", "COND_WARN", "compile_forward", "CompiledForward", "COMPILED_TOLERANCE",
           "FD_STEP", "DEFAULT_RCOND", "COV_METHODS", "COMPILE_BUDGET", "PartialForward", "Identifiability",
           "identifiability", "validated_identifiability", "training_states", "TRUST_THRESHOLD", "VALIDATED_THRESHOLD",
           "MEASURE_ROWS", "TRUST_MODES", "FallbackFactory", "FALLBACKS", "DEFAULT_FALLBACK", "HELDOUT_FOLDS",
           "FORGIVEN_BLOCKS", "REFIT_FOLDS", "register_fallback", "SERVING_FALLBACKS", "SERVING_MARGIN"]

#: The values of :func:`forward_model`'s ``trust`` besides an explicit mask: ``"auto"`` (decided from the data, the
#: default: :func:`validated_identifiability`), ``"all"`` (the plain solve of eq. 3 on every joint), ``"ratio"`` and
#: ``"posterior"`` (decided by :func:`identifiability`'s two measures).
TRUST_MODES = ("auto", "all", "ratio", "posterior")

#: How closely a compiled mean must reproduce a model's own components (relative to their largest magnitude,
#: at least 1) for :func:`forward_model` and :func:`forward_dynamics` to use it by default: the fast path is the
#: default only where it is exact.
COMPILED_TOLERANCE = 1e-12
#: Largest build cost (multiply-adds, the kernel's :meth:`~i2f_tutorial.kernels.FastPaths.compiled_mean_cost`) that
#: ``compiled="auto"`` pays to try a compiled mean, once per fitted model: a few seconds on 2 cores (GIP on the
#: 5-DoF PANDA at N = 10,000: 1.6e10, 2-5 s). Past it (GIP on the UR10 at N = 10,000: 1.6e11, about 20 s, and not
#: exact to 1e-12 there anyway: the sum over α cancels) the model's own path is used without trying.
COMPILE_BUDGET = 5e10

_COMPILED = CompileCache()  # compiled="auto": the exact compiled mean, or None
_COMPILED_ANY = CompileCache()  # compiled=True: compile_forward's tolerance


def _exact_mean(model: object, compiled: bool | str) -> object | None:
    """The compiled mean :func:`forward_model` uses for ``model`` (None: the model's own path)."""
    if compiled is False or compiled == "never":
        return None
    if compiled is True:
        return _COMPILED_ANY.get(model, lambda: compile_forward(model).mean)
    if compile_reason(model) is not None:
        return None
    gps = model.gps_
    cost = getattr(type(gps[0].kernel), "compiled_mean_cost", None)
    if cost is not None and cost(gps, tuple(model.robot.joint_types)) > COMPILE_BUDGET:
        return None

    def build():
        try:
            return compile_forward(model, tolerance=COMPILED_TOLERANCE).mean
        except ValueError:
            return None  # not exact to COMPILED_TOLERANCE (or not compilable): the model's own path

    return _COMPILED.get(model, build)


def _check_solve_options(repair: object, rcond: float, nominal: object, B_prior: object, where: str) -> float:
    check_repair(repair, where)
    given = (nominal is not None) + (B_prior is not None)
    if given > 1 or given < (repair == "nominal") or (given and repair not in ("bounded", "nominal")):
        raise ValueError("repair='nominal' takes exactly one of nominal= (a Robot) and B_prior= (T, n, n), 'bounded' "
                         f"at most one, and they apply to these only; got repair={repair!r}, nominal "
                         f"{'given' if nominal is not None else 'None'}, B_prior {'given' if B_prior is not None else 'None'}")
    if nominal is not None and not callable(getattr(nominal, "inertia", None)):
        raise TypeError(f"nominal must be a Robot with inertia(q), got {type(nominal).__name__}")
    return check_rcond(rcond)


def forward_model(model: object, *, repair: bool | str | None = None, rcond: float = DEFAULT_RCOND,
                  nominal: "Robot | None" = None, B_prior: npt.ArrayLike | None = None,
                  compiled: bool | str = "auto", dof: int | None = None, trust: object = "auto",
                  data: object = None, threshold: float | None = None, fallback: object = "auto",
                  fallback_config: object = None) -> ForwardModel:
    """Compose ``model`` once into a :class:`ForwardModel` ``q̈ = f(q, q̇, τ)``, then call it.

    * an inverse-dynamics model (an :class:`~i2f_tutorial.models.InverseDynamicsGP`, LIP, a callable
      ``f(q, q̇, q̈) -> τ``): Algorithm 1 (eqs. 7-9, then eq. 3), a :class:`GenericForward`;
    * a :class:`~i2f_tutorial.robots.Robot`: its ABA and analytic derivatives, a :class:`RobotForward`;
    * a learned forward model (``predict(q, qd, tau)``, e.g. SE_FD): a :class:`LearnedForward`;
    * a :class:`ForwardModel`: itself.

    Identifiability (inverse models): Inverse2Forward divides by the learned ``B̂`` (eq. 3), and the data may not
    determine it on every joint (a real robot's wrist: its inertial torque is far below the torque noise). With
    ``trust="auto"`` (the default) the composition checks eq. 3 on rows the model was fitted on
    (:func:`validated_identifiability`: every inverse model of the library keeps up to 2,000 of its training rows,
    ``fit_sample_``; or ``data=``): the ``q̈`` it solves from the measured torques against the measured ``q̈``, per
    joint, and

    * every joint predicted (``r_j = 1 / sqrt(nMSE_j) >= threshold``; the simulated robots of the paper): exactly
      the plain Algorithm 1 of before, the same object and the same numbers, with the measure in
      ``fm.identifiability``;
    * some joints not: a :class:`PartialForward`: their ``q̈`` is the ``fallback``'s and the other joints solve
      their rows of eq. 3 given it (``B̂_DD q̈_D = (τ − n̂)_D − B̂_DU q̈_U``, ``repair="bounded"``), one
      ``RuntimeWarning`` names the joints and their ratio, and each :class:`ForwardResult` says which fell back.

    The check is held out for a per-joint GP, LIP and LSE (each block in time of the rows solved by the model
    conditioned on the other blocks, its hyperparameters kept: :func:`validated_identifiability`) and for DeLaN
    (refitted on each half of the rows, :data:`REFIT_FOLDS`, the model itself untouched), and by default (``fallback="auto"``)
    the joints handed over get the ``q̈`` of a k-nearest-neighbour forward model fitted on the same rows
    (:func:`~i2f_tutorial.models.knn_fallback`: standardized ``(q, q̇, τ)``, ``k`` by blocked cross-validation, q̈ = 0
    beyond the distance that cross-validation tested it at), not zero, on each joint where it beats zero held out: a
    joint is then trusted only where its solve beats that regressor held out too. A joint handed over is then
    served by the best, held out on the same blocks, of that regressor (or zero) and each of
    :data:`SERVING_FALLBACKS` fitted on the same rows (by a margin, :data:`SERVING_MARGIN`): SE_FD (:func:`~i2f_tutorial.models.se_fd_fallback`, its
    posterior conditioned on the other blocks, its noise held at the q̈ estimate's own where the rows come from a
    log, fitted with the model's own training knobs where it has a :class:`~i2f_tutorial.models.TrainingConfig`:
    its hyperparameter subset and optimizer steps), fitted once per rows and knobs and only where some joint is
    handed over; ``fm.fallback.served`` names each joint's
    (None: trusted). On the real UR10 and Panda logs through ``black_box`` (``benchmarks/bench_real_targets.py
    --unseen``) the default call of a GIP model trusts no joint, and SE_FD serves all but one (the kNN: q̈ nMSE of
    the one-step velocity change 0.63 / 0.35, served: 0.36 / 0.17, as SE_FD itself); DeLaN's and LIP's, checked in
    sample before, trusted all seven Panda joints and scored 2.9 and 1.3, and held out they match GIP's.

    A model that keeps no fit sample, without ``data``, is composed as before (``fm.identifiability`` None).

    Args:
        model: what to compose.
        repair, rcond, nominal, B_prior: the solve of eq. 3, as in :func:`forward_dynamics` (inverse models only).
            ``repair=None`` (default): False (the paper's solve) where every joint is trusted, ``"bounded"`` in the
            per-joint fallback mode (a real robot's learned ``B̂`` is often not PD where the data are thin).
        trust: ``"auto"`` (default: decided from the data, above), ``"all"`` (the plain solve on every joint; with
            ``data`` the measure is still reported), ``"ratio"`` or ``"posterior"`` (decided by
            :func:`identifiability`: the learned inertial torque over the noise, or the one-step nMSE a GP's
            posterior predicts) or the joints to trust: an ``(n,)`` bool mask or 0-based indices.
        data: the rows to check on, a Dataset or ``(q, qd, qdd, tau)`` (default: the model's ``fit_sample_``);
            held-out rows make the check stricter.
        threshold: the ``r_j`` a joint needs: None (default) is the mode's own, :data:`VALIDATED_THRESHOLD` (1,
            an in-sample nMSE of at most 1) for ``"auto"``, :data:`TRUST_THRESHOLD` (1) for the others.
        fallback: the undetermined joints' ``q̈``: ``"auto"`` (default: the registered builder
            :data:`DEFAULT_FALLBACK`, a kNN forward model, fitted on the checked rows, and the
            :data:`SERVING_FALLBACKS`, each joint served by the best held out; ``q̈ = 0`` where there are no rows or
            no builder), a name (that builder alone) of :data:`FALLBACKS` or a :class:`FallbackFactory`, None or ``"zero"``
            (``q̈ = 0``), a :class:`~i2f_tutorial.robots.Robot` (its ABA: a nominal model), or any forward model (a
            learned one such as SE_FD, a :class:`ForwardModel`) or inverse model (composed with ``trust="all"``).
        fallback_config: the training knobs of a learned fallback (a :class:`~i2f_tutorial.models.TrainingConfig`:
            SE_FD's hyperparameter subset, optimizer steps, seed): None (default) is the model's own where it has
            one (a per-joint GP), else the builder's defaults. An experiment gives its own knobs here, so a
            rigid-body prior's fallback is fitted as its learned models are.
        compiled: ``"auto"`` (default): where the model's kernel offers a compiled mean
            (:meth:`~i2f_tutorial.kernels.FastPaths.compiled_mean`: GIP, SE) that reproduces the model's own
            components to :data:`COMPILED_TOLERANCE` on its training states and costs at most
            :data:`COMPILE_BUDGET` to build, the components come from it (compiled once per fitted model, then reused): the same numbers to round-off at a fraction of the cost. True:
            compile (a ValueError if the model cannot be; :func:`compile_forward`'s tolerance). False: the model's
            own path always.
        dof: the DoF of a plain callable (a model or robot says its own).
    Returns:
        A :class:`ForwardModel`: ``accel``, ``predict``, ``jacobian`` (analytic for a robot and a compiled model),
        ``covariance`` (GP models). An inverse model whose compiled mean is used and that is not repaired comes
        back as a :class:`CompiledForward` (analytic Jacobians; :class:`~i2f_tutorial.control.MPCTracker` and the
        rollouts use its lean path).
    Raises:
        ValueError: options that apply to inverse models given for another kind, a misused ``nominal``/``B_prior``,
            ``rcond`` outside (0, 1), a ``dof`` that disagrees with the model's, ``compiled=True`` for a model that
            cannot be compiled, a ``threshold`` that is not positive and finite, ``data`` of another DoF or with
            NaN, a ``trust`` mask of another length or joints out of range.
        TypeError: a model that is none of these, a bad ``nominal``, ``compiled``, ``trust``, ``threshold`` or
            ``fallback``.
    """
    from ..robots import Robot

    if not (isinstance(compiled, bool) or compiled == "auto"):
        raise TypeError(f"compiled must be 'auto', True or False, got {compiled!r}")
    if repair is not None:
        check_repair(repair, "forward_model")
    threshold = None if threshold is None else check_threshold(threshold)
    if fallback_config is not None:  # the knobs' types the registered builders take (SE_FD's: TrainingConfig)
        types = tuple({f.config_type for f in FALLBACKS.values() if f.config_type is not None})
        if not isinstance(fallback_config, types):
            raise TypeError(f"fallback_config must be None or the knobs a registered fallback takes "
                            f"({', '.join(sorted(t.__name__ for t in types)) or 'none registered'}), "
                            f"got {type(fallback_config).__name__}")
    options = (repair not in (None, False) or nominal is not None or B_prior is not None or rcond != DEFAULT_RCOND
               or data is not None or fallback_config is not None or not (fallback is None or isinstance(fallback, str) and fallback == "auto") or not (isinstance(trust, str) and trust in ("auto", "all")))  # "posterior": inverse models only
    own = model_dof(model)
    if dof is not None:
        dof = int(check_number("dof", dof, low=0, integer=True))
        if own is not None and own != dof:
            raise ValueError(f"dof={dof} disagrees with the model's {own} joints")
    if isinstance(model, ForwardModel):
        if options:
            raise ValueError("the model is a composed ForwardModel already: give repair/rcond/nominal/B_prior/trust/"
                             "data/fallback/fallback_config to the forward_model call that built it")
        return model
    if isinstance(model, Robot):
        if options:
            raise ValueError("repair, rcond, nominal, B_prior, trust, data and fallback apply to inverse-dynamics "
                             "models; a Robot's forward dynamics is its ABA")
        return RobotForward(model)
    kind = model_kind(model)
    if kind == "forward":
        if options:
            raise ValueError(f"repair, rcond, nominal, B_prior, trust, data and fallback apply to inverse-dynamics "
                             f"models; {type(model).__name__} learns q̈ directly")
        fn = getattr(model, "predict", None)
        if not callable(fn):
            raise TypeError(f"forward model {type(model).__name__} must have predict(q, qd, tau)")
        if own is None:
            raise ValueError(f"forward model {type(model).__name__} does not say its DoF (dof or robot.dof)")
        return LearnedForward(fn, own, model)
    if not callable(model) and not isinstance(model, StructuredInverseModel):
        raise TypeError(f"forward_model needs a Robot, an inverse or forward dynamics model or a callable "
                        f"f(q, qd, qdd) -> tau; got {type(model).__name__}")
    n = own if own is not None else dof
    if n is None:
        raise ValueError(f"{type(model).__name__} does not say its DoF: pass dof=n")
    check_rcond(rcond)
    fb = _fallback_model(fallback, n)
    mean = _exact_mean(model, compiled)
    if fallback_config is None:  # by default a learned fallback is fitted with the model's own knobs
        fallback_config = getattr(model, "config", None)
    measure, trusted = _trusted_joints(model, n, trust, data, threshold, mean, fb, rcond, fallback_config)
    if trusted is not None and not trusted.all():
        if isinstance(fallback, str) and fallback == "auto" and measure is not None and measure.fallback_nmse is not None:
            fb = served_fallback(fb, model, data, n, measure, _MEASURED, SERVING_FALLBACKS, fallback_config)
        else:
            fb = fitted_fallback(fb, model, data, n, None if measure is None else measure.fallback_learned, _MEASURED,
                                 fallback_config)
        repair = "bounded" if repair is None else repair
        rcond = _check_solve_options(repair, rcond, nominal, B_prior, "forward_model")
        if measure is not None and isinstance(trust, str):
            _warn_once(model, measure, data is None and trust == "auto")
        return PartialForward(model, n, trusted, fallback=fb, repair=repair, rcond=rcond, nominal=nominal,
                              B_prior=B_prior, mean=mean, identifiability=measure)
    # every joint trusted: exactly the plain Algorithm 1 (the paper's numbers), the measure attached
    repair = False if repair is None else repair
    rcond = _check_solve_options(repair, rcond, nominal, B_prior, "forward_model")
    if mean is not None and repair is False:
        fm: ForwardModel = CompiledForward(mean, model.robot, getattr(model, "kernel_name", ""), rcond)  # analytic Jacobians
    else:
        fm = GenericForward(model, n, repair=repair, rcond=rcond, nominal=nominal, B_prior=B_prior, mean=mean)
    fm.identifiability = measure
    return fm


_MEASURED = CompileCache()  # the measure on a GP's training states, per fitted model: [Identifiability, warned thresholds]


def _fallback_model(fallback: object, n: int) -> ForwardModel | FallbackFactory | None:
    """``fallback`` as a :class:`ForwardModel` of ``n`` joints, or a :class:`FallbackFactory` to fit on the checked
    rows (``"auto"``, a registered name); None: q̈ = 0."""
    if fallback is None:
        return None
    if isinstance(fallback, FallbackFactory):
        return fallback
    if isinstance(fallback, str) and fallback in ("zero", "zeros"):
        return None
    if isinstance(fallback, str) and fallback == "auto":
        return FALLBACKS.get(DEFAULT_FALLBACK)
    if isinstance(fallback, str) and fallback in FALLBACKS:
        return FALLBACKS[fallback]
    if isinstance(fallback, str):
        raise TypeError(f"fallback must be 'auto', None ('zero'), a registered name {tuple(FALLBACKS)}, a Robot, a "
                        f"forward model or an inverse model; got {fallback!r}")
    try:
        fm = forward_model(fallback, trust="all") if model_kind(fallback) == "inverse" else forward_model(fallback)
    except (TypeError, ValueError) as e:
        raise TypeError(f"fallback must be None (q̈ = 0), a Robot, a forward model or an inverse model; "
                        f"{type(fallback).__name__} is not usable: {e}") from e
    if fm.dof != n:
        raise ValueError(f"the fallback has {fm.dof} joints, the model {n}")
    return fm


def _trusted_joints(model: object, n: int, trust: object, data: object, threshold: float | None, mean: object,
                    fallback: object = None, rcond: float = DEFAULT_RCOND, fallback_config: object = None
                    ) -> tuple[Identifiability | None, np.ndarray | None]:
    """The measure (None where none can be taken or none is asked) and the trusted mask (None: every joint)."""
    inertia = None if mean is None else (lambda q: mean.components(q, np.zeros_like(q))[1])
    if isinstance(trust, str):
        if trust not in TRUST_MODES:
            raise ValueError(f"trust must be one of {TRUST_MODES} or the joints to trust (a bool mask or "
                             f"indices), got {trust!r}")
        if trust in ("posterior", "ratio"):
            measure = identifiability(model, data, threshold=TRUST_THRESHOLD if threshold is None else threshold,
                                      dof=n, inertia=inertia, posterior=trust == "posterior")
            return measure, measure.determined
        t = VALIDATED_THRESHOLD if threshold is None else threshold
        if data is not None:
            measure = validated_identifiability(model, data, threshold=t, dof=n, mean=mean, rcond=rcond,
                                                fallback=fallback, fallback_config=fallback_config)
        elif getattr(model, "fit_sample_", None) is not None and trust == "auto":
            key = (t, id(fallback), rcond, repr(fallback_config))
            entry = _MEASURED.get(model, lambda: [{}, set()])
            if key not in entry[0]:
                entry[0][key] = validated_identifiability(model, threshold=t, dof=n, mean=mean, rcond=rcond,
                                                          fallback=fallback, fallback_config=fallback_config)
            measure = entry[0][key]
        else:
            return None, None
        return measure, (measure.determined if trust == "auto" else None)
    mask = np.asarray(trust)
    if mask.dtype == bool:
        if mask.shape != (n,):
            raise ValueError(f"trust as a mask must have shape ({n},) (one per joint), got {mask.shape}")
    elif mask.ndim == 1 and (mask.size == 0 or np.issubdtype(mask.dtype, np.integer)):
        if mask.size and (mask.min() < 0 or mask.max() >= n):
            raise ValueError(f"trust's joint indices must be in 0..{n - 1}, got {mask.tolist()}")
        idx, mask = mask, np.zeros(n, dtype=bool)
        mask[idx] = True
    else:
        raise TypeError(f"trust must be 'auto', 'all', an ({n},) bool mask or 0-based joint indices, got {trust!r}")
    measure = identifiability(model, data, threshold=threshold, dof=n, inertia=inertia) if data is not None else None
    return measure, mask


def _warn_once(model: object, measure: Identifiability, cached: bool) -> None:
    """Warn about the fallback joints once per fitted model and threshold (every call for ``data=``)."""
    if cached:
        try:
            entry = _MEASURED._store.get(model)
        except TypeError:
            entry = None
        if entry is not None:
            warned = entry[1][1]
            if measure.threshold in warned:
                return
            warned.add(measure.threshold)
    warn_undetermined(measure, "forward_model")


def forward_dynamics(f: InverseModel | StructuredInverseModel | None, q: npt.ArrayLike, qd: npt.ArrayLike,
                     tau: npt.ArrayLike, *, repair: bool | str = False, rcond: float = 1e-12, return_report: bool = False,
                     precomputed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None, warn: bool = True,
                     return_cov: bool = False, include_noise: bool = True, cov_method: str = "auto",
                     cov_rank: int | None = None, cov_tol: float | None = None,
                     nominal: "Robot | None" = None, B_prior: npt.ArrayLike | None = None,
                     compiled: bool | str = "auto") -> np.ndarray | tuple:
    """Joint accelerations ``q̈ = B̂⁻¹(τ − n̂)`` from an inverse-dynamics model (Algorithm 1).

    This is the raw solve of eq. 3 on every joint (``forward_model(..., trust="all")``): it does not ask whether the
    data determine ``B̂`` (:func:`identifiability`). For a model of a real robot use :func:`forward_model`, whose
    default (``trust="auto"``) falls back per joint where they do not.

    Args:
        f: inverse-dynamics callable or model (see :func:`components`).
        q, qd: positions and velocities, shape ``(T, n)``.
        tau: applied (measured) torques, shape ``(T, n)``.
        repair: make ``B̂`` PD before solving: False (the default: eq. 3 as in the paper, with
            the failures counted in the report and warned about), True (``"reflect"``) or a method
            of :data:`REPAIR_METHODS`: ``"reflect"``, ``"clip"`` (:func:`repair_inertia`; every sample
            is symmetrized), ``"bounded"`` or ``"nominal"`` (:func:`repair_solve`; only samples whose
            ``B̂`` is not PD or singular change, every other one is bit-identical to ``repair=False``).
            ``"bounded"`` never makes a sample's ``‖q̈‖`` larger than the unrepaired solve; it is the
            choice for a learned model of a real robot without a trusted nominal model, and
            ``"nominal"`` (with ``nominal=``) the one with it. The default stays False: the paper's,
            the chapters' and the rollouts' numbers stay, and a non-PD ``B̂`` is warned about, not patched.
        rcond: ``B̂`` with ``σ_min < rcond · σ_max`` counts as singular and is solved by least squares.
        return_report: also return a :class:`SolveReport`.
        precomputed: ``(g, B, n_hat)`` already extracted by :func:`components` for these ``q, qd``
            (e.g. to solve for several torque sequences); ``f`` is then not evaluated and may be None.
        warn: emit one ``RuntimeWarning`` per call when any sample's ``B̂`` is singular, ill-conditioned
            (condition number above :data:`COND_WARN`, 1e8: see there why), or not positive definite
            and not repaired (their ``q̈`` is not trustworthy); ``False`` silences it
            (the counts stay in the report).
        return_cov: also return the covariance of ``q̈`` propagated from the model's posterior to
            first order (:func:`acceleration_covariance`); ``f`` must have a posterior
            (``query_covariance``, e.g. :class:`~i2f_tutorial.models.InverseDynamicsGP`).
        include_noise: with ``return_cov``: ``tau`` is a measurement with the model's learned noise
            (``f.noise_std_``), which enters the covariance as well.
        cov_method, cov_rank, cov_tol: with ``return_cov``: one of :data:`COV_METHODS`, see :func:`acceleration_covariance`.
        nominal: ``repair="nominal"`` or ``"bounded"``: a :class:`~i2f_tutorial.robots.Robot` whose
            ``inertia(q)`` (CRBA) replaces ``B̂`` where it is not PD or singular (``"bounded"``: then capped).
        B_prior: instead of ``nominal``: the nominal inertia, ``(T, n, n)``, PD.
        compiled: ``"auto"`` (default): the components from the kernel's compiled mean where it is exact (see
            :func:`forward_model`; with ``return_cov`` the model's own path, since the posterior queries dominate),
            True (compile, :func:`compile_forward`'s tolerance) or False (the model's own path).
    Returns:
        ``q̈`` of shape ``(T, n)``; with ``return_cov``, ``(q̈, cov)`` with ``cov`` of shape
        ``(T, n, n)``; with ``return_report`` the :class:`SolveReport` comes last:
        ``(q̈, report)`` or ``(q̈, cov, report)``. A singular sample's covariance is NaN.
    Raises:
        ValueError: bad shapes or values, ``rcond`` outside (0, 1), a non-finite result, a misused ``nominal``/``B_prior``.
        TypeError: ``return_cov`` for a model without a posterior; a forward model as ``f`` (an inverse one is needed).
    """
    if f is not None or precomputed is None:
        check_inverse_model("f", f, "inverse2forward.forward_dynamics")
    if return_cov:
        check_posterior(f)
    rcond = _check_solve_options(repair, rcond, nominal, B_prior, "forward_dynamics")
    q, _ = as_batch("q", q)
    n = q.shape[1]
    (q, qd, tau), _ = as_batches(n, q=q, qd=qd, tau=tau)
    if precomputed is None:
        if not callable(f) and not isinstance(f, StructuredInverseModel) and not callable(getattr(f, "inverse_dynamics", None)):
            raise TypeError(f"f must be a callable f(q, qd, qdd) -> tau, got {type(f).__name__}")
        own = model_dof(f)
        if own is not None and own != n and not callable(getattr(f, "inverse_dynamics", None)):
            raise ValueError(f"q has {n} columns but the model has {own} joints")
        # with return_cov the posterior's O(N²) queries dominate: keep q̈ on the model's own path (unless asked),
        # so the covariance is linearized exactly where it always was
        mean = _exact_mean(f, compiled if not (return_cov and compiled == "auto") else False)
        fm = GenericForward(f, n, repair=repair, rcond=rcond, nominal=nominal, B_prior=B_prior, mean=mean)
        comps = fm.components(q, qd) if mean is not None else components(f, q, qd)
    else:
        comps = tuple(np.asarray(a, dtype=np.float64) for a in precomputed)
        T = len(q)
        if comps[1].shape != (T, n, n) or comps[2].shape != (T, n):
            raise ValueError(f"precomputed components must have shapes (T, n), (T, n, n), (T, n) for T, n = {T}, {n}; "
                             f"got B {comps[1].shape}, n_hat {comps[2].shape}")
        fm = GenericForward(f, n, repair=repair, rcond=rcond, nominal=nominal, B_prior=B_prior)
    result = fm.solve(q, comps, tau)
    check_finite_output("forward_dynamics", result.qdd, "B̂, n̂ or the nominal inertia hold huge values")
    msg = solve_warnings(result)
    if warn and msg:
        warnings.warn(f"forward_dynamics: of {len(q)} samples, " + "; ".join(msg) + "; pass warn=False to silence",
                      RuntimeWarning, stacklevel=2)
    out: tuple = (result.qdd,)
    if return_cov:
        out += (acceleration_covariance(f, q, qd, result.qdd, result.B, include_noise=include_noise,
                                        method=cov_method, singular=result.singular, rank=cov_rank, tol=cov_tol),)
    if return_report:
        out += (result.report,)
    return out if len(out) > 1 else result.qdd


def sample_forward_dynamics(f: PosteriorModel, q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, n_samples: int = 1000, *,
                            seed: int = 0, include_noise: bool = True, repair: bool | str = False) -> np.ndarray:
    """Monte Carlo ``q̈`` from the joint posterior of ``(ĝ, B̂, n̂)``: the check of the first-order covariance.

    Per state and joint, ``F_i = [ĝ_i, f_i(q,0,1_1), …, f_i(q,0,1_n), n̂_i]`` is drawn from its
    posterior (mean from :func:`components`, covariance from ``f.query_covariance``); each draw
    gives ``B̂`` (eq. 8), ``n̂`` and, with ``include_noise``, a torque ``τ + ε``, ``ε ~ N(0, σ²)``;
    then ``q̈ = B̂⁻¹(τ − n̂)`` is solved exactly (no linearization). Draws whose ``B̂`` is singular
    give NaN.

    Args:
        f: a model with a posterior (as :func:`acceleration_covariance`).
        q, qd, tau: (T, n). n_samples: draws per state. seed: of the draws.
        include_noise: draw the torque noise as well. repair: as in :func:`forward_dynamics`, but
            ``"bounded"`` without its cap on ‖q̈‖ (the matrices of :func:`repair_inertia`) and no ``"nominal"``.
    Returns:
        (n_samples, T, n) accelerations.
    Raises:
        ValueError: ``n_samples`` or ``seed`` not a positive/non-negative integer, draws that would need
        more than 16 GiB (checked before allocating). TypeError: a forward model, or one without a posterior.
    """
    check_inverse_model("f", f, "inverse2forward.sample_forward_dynamics")
    check_posterior(f)
    check_repair(repair, "sample_forward_dynamics", ("reflect", "clip", "bounded"))
    check_number("n_samples", n_samples, low=1, strict=False, integer=True)
    seed = check_seed("seed", seed)
    q, _ = as_batch("q", q)
    n = q.shape[1]
    (q, qd, tau), _ = as_batches(n, q=q, qd=qd, tau=tau)
    T = len(q)
    check_alloc(f"sample_forward_dynamics(n_samples={n_samples}) for T={T}, n={n}", 3 * n_samples * T * n * (n + 2))
    g, B, nh = components(f, q, qd)
    mu = np.concatenate([g[:, :, None], g[:, :, None] + B, nh[:, :, None]], axis=2)  # (T, n, n + 2)
    S = np.asarray(f.query_covariance(q, qd), dtype=np.float64)  # (T, n, n + 2, n + 2)
    lam, V = np.linalg.eigh(S)
    root = V * np.sqrt(np.maximum(lam, 0.0))[..., None, :]  # S = root rootᵀ (PSD, also when singular)
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n_samples, T, n, n + 2))
    F = mu + np.einsum("tiab,stib->stia", root, z)
    Bs = F[..., 1 : n + 1] - F[..., :1]  # (S, T, n, n): B[i, j] = f_i(q, 0, 1_j) - g_i
    if repair:
        Bs = repair_inertia(Bs.reshape(-1, n, n), method=repair if isinstance(repair, str) else "reflect").reshape(Bs.shape)
    rhs = tau - F[..., n + 1]
    if include_noise:
        rhs = rhs + rng.standard_normal(rhs.shape) * np.asarray(f.noise_std_, dtype=np.float64)
    out = np.full((n_samples, T, n), np.nan)
    s = np.linalg.svd(Bs, compute_uv=False)
    ok = s[..., -1] > 1e-12 * s[..., 0]
    out[ok] = np.linalg.solve(Bs[ok], rhs[ok][..., None])[..., 0]
    return out
