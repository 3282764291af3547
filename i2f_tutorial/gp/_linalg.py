"""Linear algebra of the posteriors: Cholesky with jitter, triangular solves, denormal flushing (private).

Public names of :mod:`i2f_tutorial.gp`: :func:`flush_denormals`, :func:`cho_solve`,
:func:`cholesky_with_jitter`, :data:`MAX_JITTER_TRIES`, :func:`random_subset`; and the two factor
helpers of the SVGP representation, :func:`chol_of_inverse` and :func:`ql_lower`.
"""
from __future__ import annotations

import contextlib
import math
import warnings
from typing import Callable, Iterator

import numpy as np
import torch

from .._checks import check_number, check_seed

__all__ = ["flush_denormals", "cho_solve", "cholesky_with_jitter", "random_subset", "chol_of_inverse", "ql_lower",
           "MAX_JITTER_TRIES", "kernel_rows"]

#: Number of jitter escalations tried before a Cholesky failure is an error.
MAX_JITTER_TRIES = 8

def _flushing_denormals() -> bool:
    tiny = torch.finfo(torch.float64).tiny
    return float(torch.tensor(tiny / 4, dtype=torch.float64) * 1.0) == 0.0


@contextlib.contextmanager
def flush_denormals() -> Iterator[None]:
    """Within the block, CPU arithmetic flushes subnormal floats (``|x| < 2.2e-308``) to zero.

    An SE kernel with short lengthscales fills K with entries like ``exp(-800)``, and the
    Cholesky makes more of them; float64 arithmetic on subnormals is many times slower on x86
    (one UR10 joint's Cholesky at N = 10,000 on one thread: 22.9 s, 10.6 s flushed). What they
    change in any result is below 1e-300 in absolute terms. The previous mode is restored on exit
    (no effect where the CPU has no such mode). Also usable as a decorator.
    """
    before = _flushing_denormals()
    if not before:
        torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if not before:
            torch.set_flush_denormal(False)


def chol_of_inverse(L: torch.Tensor) -> torch.Tensor:
    """The lower factor C of ``(L L^T)^-1`` for a lower triangular, invertible L, without forming either matrix.

    ``(L L^T)^-1 = L^-T L^-1``; with the QR ``L^-1 = Q R`` it is ``R^T R``, so ``C = R^T`` (rows of R
    sign-flipped to a positive diagonal).
    """
    eye = torch.eye(L.shape[-1], dtype=L.dtype, device=L.device)
    _, R = torch.linalg.qr(torch.linalg.solve_triangular(L, eye, upper=False))
    sign = torch.where(R.diagonal() < 0, -1.0, 1.0).to(R.dtype)
    return (sign.unsqueeze(-1) * R).mT.contiguous()


def ql_lower(A: torch.Tensor) -> torch.Tensor:
    """The lower triangular L (positive diagonal) of the QL decomposition ``A = Q L`` of a square A: ``L^T L = A^T A``.

    With J the reversal permutation, the QR ``J A J = Q' R`` gives ``A = (J Q' J)(J R J)``, J R J lower.
    """
    _, R = torch.linalg.qr(A.flip(-2, -1))
    L = R.flip(-2, -1)
    sign = torch.where(L.diagonal() < 0, -1.0, 1.0).to(L.dtype)
    return (sign.unsqueeze(-1) * L).contiguous()


def random_subset(n_total: int, n_subset: int, seed: int) -> np.ndarray:
    """Sorted indices of a random subset of ``min(n_subset, n_total)`` rows (fixed by ``seed``, a non-negative integer)."""
    check_number("n_total", n_total, low=0, strict=False, integer=True)
    check_number("n_subset", n_subset, low=1, strict=False, integer=True)
    check_seed("seed", seed)
    if n_subset >= n_total:
        return np.arange(n_total)
    return np.sort(np.random.default_rng(seed).choice(n_total, size=n_subset, replace=False))


def cho_solve(L: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(L L^T)^-1 b`` for a lower Cholesky factor L, by two triangular solves (as LAPACK potrs).

    Bit-identical to ``torch.cholesky_solve(b, L)`` on the column-major factors of
    :func:`cholesky_with_jitter`, which copies L (0.75 GiB at N = 10,000); this copies nothing and
    reads only L's lower triangle.
    """
    z = torch.linalg.solve_triangular(L, b, upper=False)
    return torch.linalg.solve_triangular(L.mT, z, upper=True)


@torch.no_grad()
def cholesky_with_jitter(K: torch.Tensor, *, desc: str, rebuild: Callable[[], torch.Tensor] | None = None, warn: bool = True,
                          tril: bool = True) -> tuple[torch.Tensor, float]:
    """Lower Cholesky factor of the SPD matrix ``K``, computed in place; escalating jitter on failure.

    Tries ``K``, then ``K + j I`` with ``j = 1e-10 mean(diag K)`` (float64; float32 starts at its
    machine epsilon, 1.2e-7, below which jitter rounds away) growing tenfold, at most
    ``MAX_JITTER_TRIES`` times. Since the factorization overwrites ``K``, ``rebuild()`` must return a
    fresh copy for a retry (else a copy is kept before the first try).

    Returns:
        (L, jitter added): L is column-major (a transposed view of K's storage, as LAPACK wants
        it); with ``tril=False`` its strict upper triangle is left as garbage (LAPACK solves read
        only the lower one). Raises RuntimeError when every try fails; warns when jitter was needed.
    """
    scale = float(K.diagonal().abs().mean())
    if not math.isfinite(scale):
        raise RuntimeError(f"{desc}: the kernel matrix has non-finite entries")
    backup = None if rebuild is not None else K.clone()
    jitter = 0.0
    # float64: 1e-10 (as always); float32: its machine epsilon, since smaller jitter rounds away
    start = max(1e-10, torch.finfo(K.dtype).eps)
    info = torch.empty((), dtype=torch.int32, device=K.device)
    for attempt in range(MAX_JITTER_TRIES + 1):
        if attempt > 0:
            K = rebuild() if rebuild is not None else backup.clone()
            jitter = start * scale if attempt == 1 else jitter * 10.0
            K.diagonal().add_(jitter)
        # K is symmetric, so its transpose view is the same matrix in column-major (LAPACK) order:
        # factorizing that view in place spares torch two N x N copies and an out-of-place tril
        # (about 40 % of the time at N = 10,000), with bit-identical results.
        F = K.mT
        L, info = torch.linalg.cholesky_ex(F, out=(F, info))
        if int(info) == 0 and bool(torch.isfinite(L.diagonal()).all()):
            if jitter > 0 and warn:
                warnings.warn(f"{desc}: Cholesky of K + sigma^2 I needed jitter {jitter:.3g} on the diagonal",
                              RuntimeWarning, stacklevel=3)
            return (L.tril_() if tril else L), jitter
    hint = "" if K.dtype == torch.float64 else (
        f" in {str(K.dtype).removeprefix('torch.')}, whose round-off (about {torch.finfo(K.dtype).eps:.0e} of the "
        "largest eigenvalue) exceeds the noise: use dtype='float64'")
    raise RuntimeError(f"{desc}: K + sigma^2 I is not positive definite even with jitter {jitter:.3g}{hint}")


def kernel_rows(chunk: int, width: int) -> int:
    """Rows of a kernel block against ``width`` points held at once within ``chunk`` entries (at least 1)."""
    return max(1, chunk // max(width, 1))
