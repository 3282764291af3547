"""One GP per joint: hyperparameters by marginal likelihood, the posterior as one object per representation (eq. 4).

:class:`JointGP` is the zero-mean GP that every model of :mod:`i2f_tutorial.models` fits once per
joint: :meth:`JointGP.fit_hyperparameters` maximizes the exact marginal likelihood of a subset (Adam,
then L-BFGS); :meth:`JointGP.fit_posterior` computes ``alpha = (K + sigma^2 I)^-1 y`` on all N rows with
one Cholesky (escalating jitter when needed, :func:`cholesky_with_jitter`). The posterior is an object
(:class:`ExactPosterior`, :class:`FeaturePosterior` for a kernel's explicit features,
:class:`InducingPosterior` for SGPR and SVGP), picked by name from :data:`POSTERIORS`.
Any GPyTorch kernel works; a kernel of :mod:`i2f_tutorial.kernels` brings its own fast paths.
"""
from __future__ import annotations

from ._joint import JointGP
from ._linalg import MAX_JITTER_TRIES, chol_of_inverse, cho_solve, cholesky_with_jitter, flush_denormals, ql_lower, random_subset
from .posteriors import (POSTERIORS, ExactPosterior, FeaturePosterior, InducingPosterior, Posterior, SVGPModel,
                         SVGPPosterior, Terms, fit_svgp, posterior_class, posterior_from_state, register_posterior)

__all__ = ["JointGP", "cho_solve", "cholesky_with_jitter", "flush_denormals", "random_subset", "MAX_JITTER_TRIES",
           "Posterior", "ExactPosterior", "FeaturePosterior", "InducingPosterior", "SVGPPosterior", "SVGPModel",
           "Terms", "POSTERIORS", "register_posterior", "posterior_class", "posterior_from_state", "fit_svgp",
           "chol_of_inverse", "ql_lower"]
