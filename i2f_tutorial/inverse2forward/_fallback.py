"""The fallback of a composition's joints handed over (private; :func:`~i2f_tutorial.inverse2forward.forward_model`).

:func:`fitted_fallback` fits a :class:`~i2f_tutorial.inverse2forward.FallbackFactory` on the checked rows (the data
given, else the model's ``fit_sample_``) as a :class:`ForwardModel`, q̈ = 0 on the joints where it lost to zero held
out; :func:`served_fallback` (``fallback="auto"``) serves each joint handed over by the best, held out on the same
time blocks, of that fallback and each of :data:`~i2f_tutorial.inverse2forward.SERVING_FALLBACKS` (SE_FD). Both keep
their fits per fitted model in the composition's cache (a :class:`CompileCache`).
"""
from __future__ import annotations

import warnings
from typing import Any, Callable

import numpy as np

from ._factory import FALLBACKS, FallbackFactory
from ._identify import HELDOUT_FOLDS, Identifiability, block_nmse, data_arrays, heldout_blocks
from ._model import CompileCache, ForwardModel, LearnedForward

#: The stronger builders ``fallback="auto"`` also tries on the joints handed over, held out the same way; a joint
#: gets whichever predicts its held-out q̈ best (the models package registers ``"se_fd"``).
SERVING_FALLBACKS: tuple[str, ...] = ("se_fd",)
#: A serving fallback takes a joint over only where its held-out nMSE is below this share of the yardstick's (the
#: kNN's, or zero's): a held-out gain of a few per cent is within the blocks' own spread, while the gains that held
#: on a test segment were large (the real UR10 and Panda logs through ``black_box``: SE_FD 0.16-0.63 held out
#: against the kNN's 0.71-0.96).
SERVING_MARGIN = 0.9

__all__ = ["fitted_fallback", "served_fallback", "checked_rows", "SERVING_FALLBACKS", "SERVING_MARGIN"]


def _cached(cache: CompileCache, model: object, data: object, key: tuple, build: Callable[[], Any]) -> Any:
    """``build()`` once per fitted model and ``key`` (kept in ``cache``); every call where ``data`` is given."""
    if data is not None:
        return build()
    entry = cache.get(model, lambda: [{}, set()])
    if key not in entry[0]:
        entry[0][key] = build()
    return entry[0][key]


def _as_forward(fitted: object, n: int) -> ForwardModel:
    """A fitted fallback in the :class:`ForwardModel` interface (a forward model's ``predict(q, qd, tau)``)."""
    if isinstance(fitted, ForwardModel):
        return fitted
    fn = getattr(fitted, "predict", None)
    if not callable(fn):
        raise TypeError(f"a fallback builder must return a forward model with predict(q, qd, tau), got {type(fitted).__name__}")
    return LearnedForward(fn, n, fitted)


def fitted_fallback(fb: object, model: object, data: object, n: int, learned: np.ndarray | None,
                    cache: CompileCache, config: object = None) -> ForwardModel | None:
    """A :class:`FallbackFactory` fitted on the checked rows (``data``, else the model's ``fit_sample_``; cached per
    fitted model) as a :class:`ForwardModel` (``q̈ = 0`` on the joints where ``learned`` is False: the fitted
    fallback lost to zero there, held out); None where there are no rows or the fit fails (q̈ = 0); anything else
    as it is. ``config``: the fallback's training knobs (None: its builder's defaults)."""
    if not isinstance(fb, FallbackFactory):
        return fb
    if learned is not None and not np.any(learned):
        return None
    fitted = _fitted_factory(fb, model, data, n, cache, config)
    if fitted is None or learned is None or np.all(learned):
        return fitted
    keep = np.asarray(learned, dtype=np.float64)
    return LearnedForward(lambda q, qd, tau: np.asarray(fitted.predict(q, qd, tau), dtype=np.float64) * keep, n,
                          getattr(fitted, "model", None))


def checked_rows(model: object, data: object, n: int) -> tuple[tuple[np.ndarray, ...], np.ndarray | None] | None:
    """``((q, q̇, q̈, τ), q̈ noise std or None)`` of the checked rows (``data``, else the model's ``fit_sample_``), or
    None where there are none or they carry no ``τ``."""
    if data is not None:
        (q, qd, qdd), tau = data_arrays(data, n)
        meta = getattr(data, "meta", None)
        noise = meta.get("qdd_noise_std") if isinstance(meta, dict) else None
    else:
        sample = getattr(model, "fit_sample_", None)
        if sample is None:
            return None
        q, qd, qdd, tau = (np.asarray(sample[k], dtype=np.float64) for k in ("q", "qd", "qdd", "tau"))
        noise = sample.get("qdd_noise_std")
    if tau is None:
        return None
    noise = None if noise is None else np.asarray(noise, dtype=np.float64).reshape(-1)
    return (q, qd, qdd, tau), (noise if noise is not None and noise.shape == (n,) and np.isfinite(noise).all() else None)


def served_fallback(yardstick: object, model: object, data: object, n: int, measure: Identifiability,
                    cache: CompileCache, serving: tuple[str, ...], config: object = None) -> ForwardModel | None:
    """``fallback="auto"``'s q̈ on the joints handed over: per joint, the best held out of the yardstick's (the kNN,
    or q̈ = 0 where it lost to zero: ``measure.fallback_nmse``) and each of ``serving`` (the package's
    :data:`SERVING_FALLBACKS`: SE_FD, which must beat the best before it by :data:`SERVING_MARGIN`), fitted on
    the checked rows with ``config`` (the training knobs :func:`forward_model` chose); the ``served`` attribute of the
    result names each joint's (None: trusted). Cached per model in ``cache``."""
    def build() -> ForwardModel | None:
        base = fitted_fallback(yardstick, model, data, n, measure.fallback_learned, cache, config)
        learned = measure.fallback_learned
        served: list[str | None] = [None if t else ("knn" if base is not None and learned is not None and learned[j]
                                                    else "zero") for j, t in enumerate(measure.determined)]
        rows = checked_rows(model, data, n)
        if rows is None:
            return base
        (q, qd, qdd, tau), noise = rows
        handed = ~np.asarray(measure.determined, dtype=bool)
        best = np.asarray(measure.fallback_nmse, dtype=np.float64).copy()
        split = heldout_blocks(len(q), HELDOUT_FOLDS) if len(q) >= 2 * HELDOUT_FOLDS else None
        fitted: dict[str, tuple[object, np.ndarray]] = {}
        for name in serving:
            fac = FALLBACKS.get(name)
            if fac is None or split is None:
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    err = block_nmse(fac.heldout(q, qd, qdd, tau, split, qdd_noise_std=noise, config=config), qdd)
                    better = handed & (err < SERVING_MARGIN * best)
                    if better.any():
                        fitted[name] = (fac.fit(q, qd, qdd, tau, qdd_noise_std=noise, config=config), better)
            except (TypeError, ValueError, RuntimeError):  # too few rows, or a fit that fails: the yardstick serves
                continue
            for j in np.flatnonzero(better):
                served[j], best[j] = name, err[j]
        if not fitted:
            if base is not None:
                base.served = served
            return base
        models_ = [(m, np.array([s == name for s in served])) for name, (m, _) in fitted.items()]

        def predict(qq: np.ndarray, qqd: np.ndarray, tt: np.ndarray) -> np.ndarray:
            out = (np.zeros((len(qq), n)) if base is None
                   else np.asarray(base.accel(qq, qqd, tt).qdd, dtype=np.float64).reshape(len(qq), n).copy())
            for m, cols in models_:
                if cols.any():
                    out[:, cols] = np.asarray(m.predict(qq, qqd, tt), dtype=np.float64).reshape(len(qq), n)[:, cols]
            return out

        out = LearnedForward(predict, n, None)
        out.served = served
        return out

    return _cached(cache, model, data, ("served", id(measure), repr(config)), build)


def _fitted_factory(fb: FallbackFactory, model: object, data: object, n: int, cache: CompileCache,
                    config: object = None) -> ForwardModel | None:
    """:func:`fitted_fallback`'s fit, cached per fitted model where the rows are its own."""

    def build() -> ForwardModel | None:
        rows = checked_rows(model, data, n)
        if rows is None:
            return None
        try:
            return _as_forward(fb.fit(*rows[0], config=config), n)
        except (TypeError, ValueError):
            return None

    return _cached(cache, model, data, ("fallback", fb.name, repr(config)), build)
