"""Auto-tuning of the control gain lambda (eq. 33) by ISE, IAE or JEU criteria (no pydrake).

Each criterion is a one-step cost of the error e_k = e_k-1 + J dr_k predicted with the
estimate J under dr_k = -Phi^-1 J^T e_k-1 (eq. 26, 30); its gradient in lambda is

- ISE, H = 1/2 e_k^T e_k: e_k-1^T J (I - Phi^-1 J^T J) Phi^-2 J^T e_k-1 (eq. 40);
- IAE, H = ||e_k||: the same numerator over ||e_k|| (eq. 43);
- JEU, H = 1/2 (w1 e_k^T e_k + w2 dr_k^T dr_k): (w1 e_k^T J + w2 dr_k^T) Phi^-2 J^T e_k-1
  (eq. 35), w1 + w2 = 1.

The paper writes each gradient as a sum over k; the update uses its newest term online:
lambda_k = max(eps, lambda_k-1 - d grad_k) (eq. 33). FIX keeps lambda constant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CRITERIA = ("fix", "ise", "iae", "jeu")


class GainError(ValueError):
    """Bad gain-adapter settings or input; the message names it."""


def _terms(J, e_prev, lam):
    J, e_prev = np.asarray(J, dtype=float), np.asarray(e_prev, dtype=float)
    phi = lam * np.eye(J.shape[1]) + J.T @ J
    g = np.linalg.solve(phi, J.T @ e_prev)  # Phi^-1 J^T e
    dr = -g  # eq. (30)
    ddr = np.linalg.solve(phi, g)  # d dr / d lambda = Phi^-2 J^T e
    e_next = e_prev + J @ dr  # eq. (26)
    return dr, ddr, e_next


def ise_gradient(J, e_prev, lam) -> float:
    """Eq. (40): e_k-1^T J (I - Phi^-1 J^T J) Phi^-2 J^T e_k-1 = e_k^T J dDr/dlambda."""
    _, ddr, e_next = _terms(J, e_prev, lam)
    return float(e_next @ (np.asarray(J) @ ddr))


def iae_gradient(J, e_prev, lam) -> float:
    """Eq. (43): the ISE numerator over ||e_k||."""
    _, ddr, e_next = _terms(J, e_prev, lam)
    norm = np.linalg.norm(e_next)
    return 0.0 if norm == 0 else float(e_next @ (np.asarray(J) @ ddr) / norm)


def jeu_gradient(J, e_prev, lam, w1: float, w2: float) -> float:
    """Eq. (35): (w1 e_k^T J + w2 dr_k^T) Phi^-2 J^T e_k-1."""
    dr, ddr, e_next = _terms(J, e_prev, lam)
    return float((w1 * e_next @ np.asarray(J) + w2 * dr) @ ddr)


def one_step_cost(criterion: str, J, e_prev, lam, w1: float = 0.5, w2: float = 0.5) -> float:
    """The cost whose lambda-derivative each gradient is (for tests and plots)."""
    dr, _, e_next = _terms(J, e_prev, lam)
    if criterion == "ise":
        return 0.5 * float(e_next @ e_next)
    if criterion == "iae":
        return float(np.linalg.norm(e_next))
    if criterion == "jeu":
        return 0.5 * float(w1 * e_next @ e_next + w2 * dr @ dr)
    raise GainError(f"criterion: no cost for {criterion!r}")


@dataclass(frozen=True, kw_only=True)
class GainAdapter:
    """lambda_k = max(eps, lambda_k-1 - d grad H) (eq. 33); settings: the scenario's ``gain``."""

    criterion: str = "fix"  # fix, ise, iae or jeu
    lambda0: float = 2.8  # lambda at the first frame
    d: float = 0.001  # learning rate of eq. (33)
    eps: float = 0.01  # lambda's lower bound
    w1: float = 0.5  # JEU's weight of the error
    w2: float = 0.5  # JEU's weight of the motion

    def __post_init__(self):
        if self.criterion not in CRITERIA:
            raise GainError(f"criterion: unknown {self.criterion!r}; choose one of {CRITERIA}")
        if not self.lambda0 >= self.eps > 0:
            raise GainError(f"lambda0: need lambda0 >= eps > 0, got {self.lambda0}, {self.eps}")
        if self.d < 0:
            raise GainError(f"d: the learning rate must be >= 0, got {self.d}")
        if min(self.w1, self.w2) < 0 or abs(self.w1 + self.w2 - 1) > 1e-9:
            raise GainError(f"w1: need w1, w2 >= 0 with w1 + w2 = 1, got {self.w1}, {self.w2}")

    def gradient(self, J, e_prev, lam) -> float:
        if self.criterion == "ise":
            return ise_gradient(J, e_prev, lam)
        if self.criterion == "iae":
            return iae_gradient(J, e_prev, lam)
        if self.criterion == "jeu":
            return jeu_gradient(J, e_prev, lam, self.w1, self.w2)
        return 0.0

    def step(self, lam_prev: float, J, e_prev) -> float:
        """One update of eq. (33); NaN input raises GainError."""
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(e_prev))):
            raise GainError("J or e is not finite")
        return max(self.eps, lam_prev - self.d * self.gradient(J, e_prev, lam_prev))

    def frame(self, lam_prev: float, J, e_prev, active: bool) -> float:
        """lambda_k of one servo frame: eq. (33) when `active` (the control law runs on a
        valid frame), else lambda_k-1; a step that fails (NaN, singular Phi) keeps it."""
        if not active:
            return lam_prev
        try:
            return self.step(lam_prev, J, e_prev)
        except (GainError, np.linalg.LinAlgError):
            return lam_prev
