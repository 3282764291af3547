"""The learned fallbacks of the joints the data do not determine: their builders, registered by name (private).

Public through :mod:`i2f_tutorial.inverse2forward`. A builder lives with the model family it builds (the models
package registers its kNN forward regressor and SE_FD), so this package needs no import of it; a
:class:`FallbackFactory` fits one on the rows :func:`~i2f_tutorial.inverse2forward.validated_identifiability`
checks, held out as the model is.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ["FallbackFactory", "FALLBACK_CACHE", "FALLBACKS", "DEFAULT_FALLBACK", "register_fallback"]


class FallbackFactory:
    """A learned forward model fitted on the checked rows themselves: :func:`~i2f_tutorial.inverse2forward.forward_model`'s
    default fallback for the joints the data do not determine (``fallback="auto"``).

    ``fit(q, qd, qdd, tau) -> ForwardModel`` fits it (a registered builder, :func:`register_fallback`: the library's
    are a k-nearest-neighbour regressor of ``q̈`` on standardized ``(q, q̇, τ)``, ``"knn"``, and SE_FD, ``"se_fd"``).
    A builder that takes the keyword ``qdd_noise_std`` gets the q̈ estimate's noise per joint where the rows carry it
    (a log read by :meth:`Dataset.from_arrays <i2f_tutorial.data.Dataset.from_arrays>`); one that takes ``config``
    gets the served model's ``config`` where it is a ``config_type`` (SE_FD's: a
    :class:`~i2f_tutorial.models.TrainingConfig`), so a learned fallback is fitted with the knobs the model was. The
    last fits are kept per rows and knobs (:data:`FALLBACK_CACHE`): models fitted on the same data with the same
    knobs share one fallback fit.

    Args:
        name: the builder's name (for reports). fit: the builder. config_type: the knobs' type it takes (None: any).
    """

    def __init__(self, name: str, fit: Callable[..., Any], config_type: type | None = None) -> None:
        import inspect

        self.name, self._fit, self.config_type = str(name), fit, config_type
        try:
            params = inspect.signature(fit).parameters
        except (TypeError, ValueError):
            params = {}
        self._noise, self._config = "qdd_noise_std" in params, "config" in params
        self._fits: dict[str, Any] = {}

    def _kwargs(self, qdd_noise_std: np.ndarray | None, config: Any) -> dict:
        """The keywords the builder takes, of those given."""
        kw: dict = {"qdd_noise_std": qdd_noise_std} if self._noise and qdd_noise_std is not None else {}
        if self._config and config is not None and (self.config_type is None or isinstance(config, self.config_type)):
            kw["config"] = config
        return kw

    def fit(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray, *,
            qdd_noise_std: np.ndarray | None = None, config: Any = None) -> Any:
        """The fallback fitted on these rows (the same rows and knobs again: the same fitted object)."""
        import hashlib

        kw = self._kwargs(qdd_noise_std, config)
        h = hashlib.sha1()
        for a in (q, qd, qdd, tau) + ((kw["qdd_noise_std"],) if "qdd_noise_std" in kw else ()):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(repr(kw.get("config")).encode())  # the knobs the builder gets (None: its defaults)
        key = h.hexdigest()
        if key not in self._fits:
            self._fits[key] = self._fit(q, qd, qdd, tau, **kw)
            while len(self._fits) > FALLBACK_CACHE:
                self._fits.pop(next(iter(self._fits)))
        return self._fits[key]

    def heldout(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau: np.ndarray,
                split: list[tuple[np.ndarray, np.ndarray]], *, qdd_noise_std: np.ndarray | None = None,
                config: Any = None) -> np.ndarray:
        """``(m, n)`` the fallback's ``q̈`` at every row, each block's from a fallback fitted on the other blocks.

        A fallback with ``conditioned_on`` (a GP: SE_FD) is fitted once on every row and each block predicted by its
        posterior conditioned on the other blocks, its hyperparameters kept (as the inverse model's own check); any
        other is refitted per block.
        """
        out = np.empty_like(qdd)
        kw = self._kwargs(qdd_noise_std, config)
        whole = self.fit(q, qd, qdd, tau, qdd_noise_std=qdd_noise_std, config=config) if self._noise else None
        if whole is not None and callable(getattr(whole, "conditioned_on", None)):
            for tr, va in split:
                out[va] = np.asarray(whole.conditioned_on(q[tr], qd[tr], tau[tr], qdd[tr]).predict(q[va], qd[va], tau[va]),
                                     dtype=np.float64).reshape(len(va), -1)
            return out
        for tr, va in split:
            out[va] = np.asarray(self._fit(q[tr], qd[tr], qdd[tr], tau[tr], **kw).predict(q[va], qd[va], tau[va]),
                                 dtype=np.float64).reshape(len(va), -1)
        return out

    def __repr__(self) -> str:
        return f"FallbackFactory({self.name!r})"


#: Fitted fallbacks a :class:`FallbackFactory` keeps (the last ones, per rows and knobs).
FALLBACK_CACHE = 4

#: The registered fallback builders, by name (:func:`register_fallback`); ``"auto"`` uses :data:`DEFAULT_FALLBACK`.
FALLBACKS: dict[str, FallbackFactory] = {}
#: The builder ``fallback="auto"`` checks the solve against (the models package registers ``"knn"`` on import).
DEFAULT_FALLBACK = "knn"


def register_fallback(name: str, fit: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], Any],
                      config_type: type | None = None) -> FallbackFactory:
    """Register a fallback builder ``fit(q, qd, qdd, tau) -> forward model`` under ``name`` (replacing one);
    ``config_type``: the type of the knobs its keyword ``config`` takes (:class:`FallbackFactory`).

    A builder lives with the model family it builds (the models package registers its kNN forward regressor), so
    this package needs no import of it.

    Returns:
        The :class:`FallbackFactory`.
    Raises:
        TypeError: a name that is not a string or a builder that is not callable.
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"a fallback's name must be a non-empty string, got {name!r}")
    if not callable(fit):
        raise TypeError(f"a fallback builder must be callable fit(q, qd, qdd, tau) -> forward model, got {type(fit).__name__}")
    FALLBACKS[name] = FallbackFactory(name, fit, config_type)
    return FALLBACKS[name]
