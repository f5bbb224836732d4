"""Linear solves that behave the same on every BLAS: a stated condition cutoff (no pydrake).

``np.linalg.solve`` and ``np.linalg.inv`` decide "singular" by an exact zero pivot, so a
matrix that is singular in exact arithmetic (the normal matrix of eq. 7 on a degenerate
sample, a rank-deficient J^T J without damping) raises ``LinAlgError`` on one CPU's kernel
and returns a huge, meaningless inverse on another's. Every solve of a normal matrix or a
covariance in this project goes through :func:`solve` or :func:`inverse` instead: the
matrix's 2-norm condition number (from its singular values) is checked against
``1 / rcond`` first, and a matrix beyond it raises :class:`SingularMatrixError` with a
message that names what was singular. Only a matrix whose condition number lies within
round-off of the cutoff can be judged differently by two kernels.
"""

from __future__ import annotations

import numpy as np

RCOND = 1e-12
"""Default cutoff: a matrix whose smallest singular value is below RCOND times its largest
is singular. At 1e-12 a solve keeps at least about 4 significant digits in double
precision (eps = 2.2e-16)."""

MACHINE_RCOND = float(np.finfo(float).eps)
"""The loosest meaningful cutoff: beyond cond = 1 / eps an inverse carries no digit."""


class SingularMatrixError(ValueError):
    """A matrix too badly conditioned to solve with; the message names it and its
    condition number."""


def condition_number(A: np.ndarray) -> np.ndarray:
    """The 2-norm condition number of A (or of each matrix of a stack): inf where singular
    or not finite."""
    A = np.asarray(A, dtype=float)
    if not np.isfinite(A).all():
        return np.full(A.shape[:-2], np.inf)[()]
    s = np.linalg.svd(A, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(s[..., -1] > 0, s[..., 0] / s[..., -1], np.inf)
    return cond[()]


def check_conditioned(A: np.ndarray, what: str, rcond: float = RCOND) -> None:
    """Raise SingularMatrixError naming `what` if A (or any matrix of a stack) has a
    condition number above 1 / rcond."""
    A = np.asarray(A, dtype=float)
    if A.ndim < 2 or A.shape[-1] != A.shape[-2]:
        raise SingularMatrixError(f"{what}: expected a square matrix, got shape {A.shape}")
    cond = np.max(condition_number(A))
    if not cond <= 1.0 / rcond:
        raise SingularMatrixError(
            f"{what} is singular to the stated cutoff: condition number {cond:.3g} "
            f"exceeds 1 / rcond = {1.0 / rcond:.3g}"
        )


def solve(A: np.ndarray, b: np.ndarray, what: str, rcond: float = RCOND) -> np.ndarray:
    """x = A^-1 b for a square A (or a stack), after the condition check of
    check_conditioned (SingularMatrixError names `what`)."""
    check_conditioned(A, what, rcond)
    return np.linalg.solve(A, b)


def inverse(A: np.ndarray, what: str, rcond: float = RCOND) -> np.ndarray:
    """A^-1 for a square A (or a stack), after the condition check of check_conditioned."""
    check_conditioned(A, what, rcond)
    return np.linalg.inv(A)
