"""The damped shape-servo control law of eq. (30), bounded per coordinate (no pydrake).

dr_k = -(lambda I_q + J^T J)^-1 J^T e_k-1 (eq. 30), the minimiser of
Q = e_k^T e_k + lambda dr_k^T dr_k (eq. 28) under e_k = e_k-1 + J dr_k (eq. 26). The command
is then clipped per coordinate to |dr_i| <= v_max T (Section IV-D: the velocity bound per
motion coordinate times the control period T), which keeps its direction per axis.
"""

from __future__ import annotations

import numpy as np


class ControlError(ValueError):
    """Input the control law cannot use (NaN, a singular Phi, bad sizes)."""


def damped_command(J: np.ndarray, e: np.ndarray, lam: float) -> np.ndarray:
    """Eq. (30): dr = -Phi^-1 J^T e with Phi = lambda I + J^T J (unbounded)."""
    J, e = np.asarray(J, dtype=float), np.asarray(e, dtype=float)
    if J.ndim != 2 or e.shape != (J.shape[0],):
        raise ControlError(f"J {J.shape} and e {e.shape} do not match")
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(e)) and np.isfinite(lam)):
        raise ControlError("J, e or lambda is not finite")
    phi = lam * np.eye(J.shape[1]) + J.T @ J  # eq. (30)
    try:
        return -np.linalg.solve(phi, J.T @ e)
    except np.linalg.LinAlgError as err:
        raise ControlError(
            f"Phi = lambda I + J^T J is singular (lambda = {lam}); J has rank "
            f"{np.linalg.matrix_rank(J)} of {J.shape[1]}"
        ) from err


def bound_command(dr: np.ndarray, bound) -> tuple[np.ndarray, bool]:
    """Clip coordinate i to [-bound_i, bound_i] (bound: a scalar or one per coordinate);
    report whether anything was clipped."""
    clipped = np.clip(dr, -bound, bound)
    return clipped, bool(np.any(clipped != dr))


def pixel_error(basis, s: np.ndarray, s_target: np.ndarray, num_points: int = 50) -> float:
    """RMS distance (pixels) between the centerlines B s and B s* at uniform rho."""
    rho = np.linspace(0.0, 1.0, num_points)
    diff = basis.matrix(rho) @ (np.asarray(s) - np.asarray(s_target)).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))
