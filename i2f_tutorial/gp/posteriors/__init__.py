"""One posterior object per representation, and the table that picks one by name (eq. 4).

:data:`POSTERIORS` maps each :attr:`TrainingConfig.method <i2f_tutorial.models.TrainingConfig>` name
to its :class:`Posterior` class; the models look the method up once and call its ``fit``. A new
representation is one subclass of :class:`Posterior` and one line, ``POSTERIORS["name"] = MyPosterior``
(or :func:`register_posterior`); ``TrainingConfig(method="name")`` then accepts it.
"""
from __future__ import annotations

from typing import Any

import gpytorch

from .base import FitKnobs, Posterior, PosteriorHost, Terms, block_prior
from .exact import ExactPosterior
from .features import FeaturePosterior
from .inducing import InducingPosterior
from .svgp import SVGPModel, SVGPPosterior, fit_svgp

__all__ = ["POSTERIORS", "register_posterior", "posterior_class", "posterior_from_state", "Posterior",
           "ExactPosterior", "FeaturePosterior", "InducingPosterior", "SVGPPosterior", "SVGPModel", "fit_svgp",
           "Terms", "PosteriorHost", "FitKnobs", "block_prior"]

#: Method name -> posterior class (``exact``: one N x N Cholesky; ``weight_space``: the kernel's explicit
#: features; ``inducing``: SGPR; ``svgp``: GPyTorch's SVGP, kept as an inducing posterior).
POSTERIORS: dict[str, type[Posterior]] = {
    "exact": ExactPosterior,
    "weight_space": FeaturePosterior,
    "inducing": InducingPosterior,
    "svgp": SVGPPosterior,
}


def register_posterior(name: str, cls: type[Posterior]) -> type[Posterior]:
    """Add (or replace) the representation ``name`` of :data:`POSTERIORS`; returns ``cls``.

    Raises:
        TypeError: ``cls`` is not a :class:`Posterior` subclass. ValueError: ``name`` is not a non-empty str.
    """
    if not (isinstance(cls, type) and issubclass(cls, Posterior)):
        raise TypeError(f"a posterior must be a Posterior subclass, got {cls!r}")
    if not isinstance(name, str) or not name:
        raise ValueError(f"a posterior's name must be a non-empty str, got {name!r}")
    POSTERIORS[name] = cls
    return cls


def posterior_class(method: str) -> type[Posterior]:
    """The posterior class of ``method`` (a key of :data:`POSTERIORS`).

    Raises:
        ValueError: an unknown name (the message lists the registered ones).
    """
    try:
        return POSTERIORS[method]
    except (KeyError, TypeError):
        raise ValueError(f"method must be one of {tuple(POSTERIORS)}, got {method!r}") from None


def posterior_from_state(kernel: gpytorch.kernels.Kernel, state: dict[str, Any], *, noise_var: float) -> Posterior:
    """The posterior a model file's joint entry holds (format 2: its ``posterior`` name where recorded, else
    inducing factors make an inducing posterior, mean weights a weight-space one, and the rest an exact one)."""
    name = state.get("posterior")
    if name is None:
        name = "inducing" if state.get("inducing") is not None else "weight_space" if state.get("weights") is not None else "exact"
    return posterior_class(name).from_state(kernel, state, noise_var=noise_var)
