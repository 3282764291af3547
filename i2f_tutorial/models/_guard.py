"""GIP's kernel guard on a log (private module): the blocked held-out check, and the SE fits one process keeps.

:func:`heldout_errors` is the check :meth:`PerJointGP.fit <i2f_tutorial.models.InverseDynamicsGP.fit>` makes of each
GIP joint fitted on a log (``TrainingConfig.kernel_guard``); :func:`cached_hyperparameters` and
:func:`keep_hyperparameters` let a joint fitted again with SE on the same rows and knobs (the guard's SE beside an SE
model of the same data) load the first fit's hyperparameters instead of refitting them.
"""
from __future__ import annotations

import copy
import hashlib
import math
import warnings
from collections import OrderedDict
from typing import Any

import torch

from ..gp import JointGP

__all__ = ["GUARD_FOLDS", "HYPER_CACHE", "heldout_errors", "hyper_key", "cached_hyperparameters",
           "keep_hyperparameters"]

#: Time blocks of the kernel guard's held-out check (:func:`heldout_errors`).
GUARD_FOLDS = 5
#: SE hyperparameter fits one process keeps (their kernel and noise state only, a few kB each).
HYPER_CACHE = 32
_HYPERS: "OrderedDict[str, tuple[dict, list[float], bool]]" = OrderedDict()
def heldout_errors(gp: JointGP, x: torch.Tensor, y: torch.Tensor, folds: int = GUARD_FOLDS) -> tuple[float, float]:
    """Blocked held-out errors of a fitted joint GP and of the training mean, on time-ordered rows ``(x, y)``.

    The rows are cut into ``folds`` contiguous blocks (:func:`~i2f_tutorial.data.blocked_folds`, a purge gap of 1 %
    of the rows). Each block is predicted by the exact posterior (eq. 4) of ``gp``'s kernel and noise conditioned on
    the other blocks (no hyperparameter refitted), and by the other blocks' mean.

    Args:
        gp: a joint GP with fitted hyperparameters. x: ``(m, d)`` inputs. y: ``(m,)`` targets in ``gp``'s
            standardized units, in time order.
    Returns:
        ``(gp_nmse, mean_nmse)``: each squared error pooled over the blocks, over ``y``'s variance; ``(nan, nan)``
        for fewer than ``4 folds`` rows or constant targets, and ``gp_nmse`` inf where a posterior cannot be
        factorized.
    """
    from ..data import blocked_folds

    m = int(y.shape[0])
    var = float(y.var()) if m > 1 else 0.0
    if m < 4 * folds or not var > 0:
        return math.nan, math.nan
    kept, gp.posterior = gp.posterior, None
    try:
        probe = copy.deepcopy(gp)
    finally:
        gp.posterior = kept
    probe.y_mean, probe.y_scale = 0.0, 1.0
    err_gp = err_mean = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a probe's jitter retries are not the model's
        for train, val in blocked_folds(m, folds, m // 100):
            err_mean += float(((y[train].mean() - y[val]) ** 2).sum())
            try:
                probe.fit_posterior(x[train], y[train], keep_cholesky=False)
                with torch.no_grad():
                    err_gp += float(((probe.mean(x[val]) - y[val]) ** 2).sum())
            except (RuntimeError, ValueError):
                err_gp = math.inf
    return err_gp / (m * var), err_mean / (m * var)


def hyper_key(model_class: str, config: Any, xs: torch.Tensor, ys: torch.Tensor, floor: float) -> str:
    """The digest of everything an SE joint's hyperparameter stage depends on: the model class, the training knobs
    (``config.as_dict()``), the subset's inputs ``xs`` and standardized targets ``ys``, the noise floor, and torch's
    thread count (another count sums in another order: the last bits of the fit differ)."""
    h = hashlib.sha256(repr((model_class, str(xs.dtype), str(xs.device), tuple(xs.shape), float(floor),
                             torch.get_num_threads(), sorted(config.as_dict().items()))).encode())
    for t in (xs, ys):
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def cached_hyperparameters(key: str | None, gp: JointGP) -> list[float] | None:
    """Load the hyperparameters kept under ``key`` into ``gp`` (a fresh joint GP of the same kernel) and return
    their loss history; None where none are kept (``key`` None, or not fitted in this process). The stage uses no
    random numbers, so the loaded fit is the one a refit would make, bit for bit."""
    if key is None or key not in _HYPERS:
        return None
    _HYPERS.move_to_end(key)
    state, hist, fired = _HYPERS[key]
    gp.load_state_dict(state)
    gp.lengthscale_guard = fired
    return list(hist)


def keep_hyperparameters(key: str | None, gp: JointGP, hist: list[float]) -> None:
    """Keep ``gp``'s fitted hyperparameters (kernel and noise state, the lengthscale guard's flag) under ``key``,
    the oldest of more than :data:`HYPER_CACHE` dropped; nothing for ``key`` None."""
    if key is None:
        return
    _HYPERS[key] = ({k: v.detach().clone() for k, v in gp.state_dict().items()}, list(hist),
                    bool(getattr(gp, "lengthscale_guard", False)))
    while len(_HYPERS) > HYPER_CACHE:
        _HYPERS.popitem(last=False)

