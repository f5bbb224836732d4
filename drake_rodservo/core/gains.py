"""Auto-tuning of the control gain lambda (eq. 33) by ISE, IAE or JEU criteria (no pydrake).

Each criterion is a one-step cost of the error e_k = e_k-1 + J dr_k predicted with the
estimate J under dr_k = -Phi^-1 J^T e_k-1 (eq. 26, 30); its gradient in lambda is

- ISE, H = 1/2 e_k^T e_k: e_k-1^T J (I - Phi^-1 J^T J) Phi^-2 J^T e_k-1 (eq. 40);
- IAE, H = ||e_k||: the same numerator over ||e_k|| (eq. 43);
- JEU, H = 1/2 (w1 e_k^T e_k + w2 dr_k^T dr_k): (w1 e_k^T J + w2 dr_k^T) Phi^-2 J^T e_k-1
  (eq. 35), w1 + w2 = 1.

The paper writes each gradient as a sum over k; the update uses its newest term online:
lambda_k = max(eps, lambda_k-1 - d grad_k) (eq. 33). FIX keeps lambda constant.

Scaling (this project's rule; the paper gives numbers for its own units only). With
``scaling="fixed"`` lambda0 and d are the values used. With ``scaling="bound"`` they are
multiples of values read from the estimate J and the error when the control law takes over
(after babbling, or again after a recovery):

- lambda0 x lambda_b, where lambda_b is the smallest lambda at which eq. (30)'s step fits
  the bound |dr_i| <= b_i: the paper's intent, "lambda0 set to a large positive value to
  prevent control saturation", made exact (``bound_gain``);
- d x rho / b^2, rho the mean eigenvalue of J^T J and b the smallest bound: in a linear
  model, while lambda >> J^T J, ISE's gradient is ||J^T e||^2 / lambda^2 = ||dr||^2 and
  the lambda that keeps ||dr|| = b falls by rho per step, so d = rho / b^2 lets ISE's
  lambda follow the bound down as the error shrinks (``bound_rate``).

This project's criterion ``trust`` (not the paper's) needs the scaling "bound": every
active frame it sets lambda_k = lambda0 x lambda_b(J_k, e_k-1; (1 - margin) b), the
smallest damping whose step fits the bound less a margin (a trust region of radius
(1 - margin) b, as in Levenberg-Marquardt): far from the target the step fits inside the
bound with the margin to spare, so a lambda0 a little under 1 (the reproduction's +-1 %
jitter) does not reach the bound; near it lambda falls to eps and eq. (30) takes the
Gauss-Newton step.

Both are free of the motion unit: scaling the unit by u scales J by u, b by 1/u, lambda_b
by u^2 and the rate by u^4, so the motion in metres is the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_rodservo.core.linalg import solve

CRITERIA = ("fix", "ise", "iae", "jeu", "trust")
SCALINGS = ("fixed", "bound")


class GainError(ValueError):
    """Bad gain-adapter settings or input; the message names it."""


def _terms(J, e_prev, lam):
    J, e_prev = np.asarray(J, dtype=float), np.asarray(e_prev, dtype=float)
    phi = lam * np.eye(J.shape[1]) + J.T @ J
    g = solve(phi, J.T @ e_prev, "Phi = lambda I + J^T J")  # Phi^-1 J^T e
    dr = -g  # eq. (30)
    ddr = np.linalg.solve(phi, g)  # Phi checked above; d dr / d lambda = Phi^-2 J^T e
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


def bound_gain(J, e, bound, eps: float) -> float:
    """The smallest lambda >= eps at which eq. (30)'s step dr = -(lambda I + J^T J)^-1 J^T e
    fits |dr_i| <= bound_i (bisection on log lambda; with J^T J = V S V^T, dr(lambda) =
    -V (V^T J^T e / (lambda + S)) shrinks as lambda grows)."""
    J, e = np.asarray(J, dtype=float), np.asarray(e, dtype=float)
    bound = np.broadcast_to(np.asarray(bound, dtype=float), (J.shape[1],))
    S, V = np.linalg.eigh(J.T @ J)
    S = np.maximum(S, 0.0)
    g = V.T @ (J.T @ e)

    def fits(lam):
        return bool((np.abs(V @ (g / (lam + S))) <= bound).all())

    if fits(eps):
        return float(eps)
    low, high = np.log(eps), np.log(max(eps, float(np.abs(J.T @ e).max() / bound.min()))) + 1.0
    while not fits(np.exp(high)):
        high += 1.0
    for _ in range(40):  # log-lambda to 2^-40 e-folds
        mid = 0.5 * (low + high)
        low, high = (low, mid) if fits(np.exp(mid)) else (mid, high)
    return float(np.exp(high))


def bound_rate(J, bound) -> float:
    """rho / b^2: the mean eigenvalue of J^T J over the smallest bound squared (the d at
    which ISE's lambda follows lambda_b in a linear model; module docstring)."""
    J = np.asarray(J, dtype=float)
    return float(np.trace(J.T @ J) / J.shape[1] / np.min(bound) ** 2)


@dataclass(frozen=True, kw_only=True)
class GainAdapter:
    """lambda_k = max(eps, lambda_k-1 - d grad H) (eq. 33); settings: the scenario's ``gain``."""

    criterion: str = "fix"  # fix, ise, iae, jeu or trust
    lambda0: float = 2.8  # lambda at the first frame (scaling "bound": a multiple of lambda_b)
    d: float = 0.001  # learning rate of eq. (33) (scaling "bound": a multiple of rho / b^2)
    eps: float = 0.01  # lambda's lower bound
    w1: float = 0.5  # JEU's weight of the error
    w2: float = 0.5  # JEU's weight of the motion
    scaling: str = "fixed"  # fixed or bound (module docstring)
    bound: tuple = ()  # (q,) the control law's |dr_i| <= bound_i, for scaling "bound"
    margin: float = 0.05  # trust: each step aims at (1 - margin) of the bound

    def __post_init__(self):
        if self.criterion not in CRITERIA:
            raise GainError(f"criterion: unknown {self.criterion!r}; choose one of {CRITERIA}")
        if self.scaling not in SCALINGS:
            raise GainError(f"scaling: unknown {self.scaling!r}; choose one of {SCALINGS}")
        if self.criterion == "trust" and self.scaling != "bound":
            raise GainError("criterion: trust sets lambda from the bound: needs scaling 'bound'")
        if self.scaling == "bound" and not (len(self.bound) and min(self.bound) > 0):
            raise GainError(f"bound: scaling 'bound' needs bounds > 0, got {self.bound}")
        if self.scaling == "bound" and not (self.lambda0 > 0 and self.eps > 0):
            raise GainError(f"lambda0: need a factor > 0 and eps > 0, got {self.lambda0}")
        if self.scaling == "fixed" and not self.lambda0 >= self.eps > 0:
            raise GainError(f"lambda0: need lambda0 >= eps > 0, got {self.lambda0}, {self.eps}")
        if self.d < 0:
            raise GainError(f"d: the learning rate must be >= 0, got {self.d}")
        if not 0.0 <= self.margin < 1.0:
            raise GainError(f"margin: must lie in [0, 1), got {self.margin}")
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

    def step(self, lam_prev: float, J, e_prev, d: float | None = None) -> float:
        """One update of eq. (33) (learning rate d, default self.d); NaN input raises
        GainError."""
        if not (np.isfinite(J).all() and np.isfinite(e_prev).all()):
            raise GainError("J or e is not finite")
        d = self.d if d is None else d
        return max(self.eps, lam_prev - d * self.gradient(J, e_prev, lam_prev))

    def initial_state(self) -> np.ndarray:
        """The adapter's state [lambda, d, active]: lambda_k-1, the learning rate in use and
        whether the law ran at frame k-1."""
        if self.scaling == "bound":  # both set when the law first runs
            return np.array([self.eps, 0.0, 0.0])
        return np.array([self.lambda0, self.d, 0.0])

    def frame(self, state, J, e_prev, active: bool) -> np.ndarray:
        """The state after one frame; lambda_k is its first entry. While `active` (the
        control law runs on a valid frame): eq. (33) with the state's d; with scaling
        "bound", the first active frame after inactive ones first lifts lambda to lambda0 x
        lambda_b and sets d to self.d x rho / b^2 from this J (module docstring). Inactive:
        lambda stays. A step that fails (NaN, singular Phi) keeps lambda."""
        lam, d, was_active = (float(v) for v in state)
        if not active:
            return np.array([lam, d, 0.0])
        try:
            if self.criterion == "trust":
                inside = (1.0 - self.margin) * np.asarray(self.bound, dtype=float)
                lam = max(self.eps, self.lambda0 * bound_gain(J, e_prev, inside, self.eps))
                return np.array([lam, d, 1.0])
            if self.scaling == "bound" and not was_active:
                lam = max(lam, self.lambda0 * bound_gain(J, e_prev, self.bound, self.eps))
                d = self.d * bound_rate(J, self.bound)
            elif self.scaling == "fixed":
                d = self.d  # the settings' (the state's copy is the same unless they changed)
            lam = self.step(lam, J, e_prev, d)
        except ValueError:  # GainError and SingularMatrixError are ValueErrors
            pass
        return np.array([lam, d, 1.0])
