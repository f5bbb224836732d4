"""The damped shape-servo control law of eq. (30), bounded per coordinate (no pydrake).

dr_k = -(lambda I_q + J^T J)^-1 J^T e_k-1 (eq. 30), the minimiser of
Q = e_k^T e_k + lambda dr_k^T dr_k (eq. 28) under e_k = e_k-1 + J dr_k (eq. 26). The command
is then clipped per coordinate to |dr_i| <= v_max T (Section IV-D: the velocity bound per
motion coordinate times the control period T), which keeps its direction per axis.

``constrained_command`` puts the constraints inside the law instead (not in the paper):
the minimiser of eq. (28) over the motions that respect the bound and keep the grip point
in the set the rod allows (linearised at the current command), so that near the edge of
the workspace the servo slides along it rather than being clipped across it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from drake_rodservo.core.latency import ArmModel
from drake_rodservo.core.linalg import SingularMatrixError, solve


@lru_cache(maxsize=32)
def _uniform_matrix(basis, num_points: int) -> np.ndarray:
    """The design matrix B at num_points uniform rho (a basis is immutable: cached)."""
    B = basis.matrix(np.linspace(0.0, 1.0, num_points))
    B.setflags(write=False)
    return B


class ControlError(ValueError):
    """Input the control law cannot use (NaN, a singular Phi, bad sizes)."""


def damped_command(J: np.ndarray, e: np.ndarray, lam: float) -> np.ndarray:
    """Eq. (30): dr = -Phi^-1 J^T e with Phi = lambda I + J^T J (unbounded)."""
    J, e = np.asarray(J, dtype=float), np.asarray(e, dtype=float)
    if J.ndim != 2 or e.shape != (J.shape[0],):
        raise ControlError(f"J {J.shape} and e {e.shape} do not match")
    if not (np.isfinite(J).all() and np.isfinite(e).all() and np.isfinite(lam)):
        raise ControlError("J, e or lambda is not finite")
    phi = lam * np.eye(J.shape[1]) + J.T @ J  # eq. (30)
    try:
        return -solve(phi, J.T @ e, "Phi = lambda I + J^T J")
    except SingularMatrixError as err:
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
    diff = _uniform_matrix(basis, num_points) @ (np.asarray(s) - np.asarray(s_target)).reshape(
        -1, 2
    )
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


ERROR_POINTS = 50  # the uniform rho at which pixel errors and seen-weights are taken


def weighted_error(basis, e: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
    """The feature error e with the curve's points weighted: pinv(B) diag(w) B e, B at
    ERROR_POINTS uniform rho. With all weights 1 it is e; with the hidden part of a partial
    view weighted down, the error steers by what was seen, not by the completion."""
    if weights is None or np.all(np.asarray(weights) == 1.0):
        return np.asarray(e, dtype=float)
    B = _uniform_matrix(basis, ERROR_POINTS)
    E = np.asarray(e, dtype=float).reshape(-1, 2)
    control = np.linalg.lstsq(B, np.asarray(weights, dtype=float)[:, None] * (B @ E),
                              rcond=None)[0]  # fmt: skip
    return control.reshape(-1)


def box_constraints(bound) -> tuple[np.ndarray, np.ndarray]:
    """|dr_i| <= bound_i as rows G dr <= h."""
    bound = np.asarray(bound, dtype=float)
    q = len(bound)
    return np.vstack([np.eye(q), -np.eye(q)]), np.r_[bound, bound]


def workspace_constraints(
    guard, command: np.ndarray, motion_unit: float
) -> tuple[np.ndarray, np.ndarray]:
    """The grip point r + motion_unit dr stays within guard's annulus around the clamp,
    as rows G dr <= h linearised along the current radial direction u: the outer circle by
    its tangent line (exact to (motion_unit |dr|)^2 / 2 R), the inner one by the inner
    side of its tangent (conservative)."""
    offset = np.asarray(command[:2], dtype=float) - guard.clamp_xy
    dist = float(np.hypot(*offset))
    u = offset / dist if dist > 1e-12 else np.array([1.0, 0.0])
    row = np.zeros(len(command))
    row[:2] = motion_unit * u
    G = np.vstack([row, -row])
    h = np.array([guard.max_distance - dist, dist - guard.min_distance])
    return G, h


def constrained_command(
    J: np.ndarray, e: np.ndarray, lam: float, G: np.ndarray, h: np.ndarray, tol: float = 1e-9
) -> np.ndarray:
    """The minimiser of eq. (28), ||e + J dr||^2 + lambda ||dr||^2, subject to G dr <= h.

    Exact for the few variables of a shape servo (q <= 3): a strictly convex QP's solution
    is the equality-constrained minimiser on some set of at most q active rows. The sets
    are tried by size, those holding rows eq. (30) violates first; the first whose
    minimiser is feasible with multipliers >= 0 satisfies the KKT conditions, which for a
    convex QP are sufficient: it is the optimum (no solver tolerance, deterministic).
    Without active rows it is eq. (30). Raises ControlError when Phi is
    singular or no motion satisfies the constraints (h has a negative entry that no
    dr can meet, for example a command already outside the workspace).
    """
    dr_free = damped_command(J, e, lam)  # eq. (30); also checks sizes and finiteness
    G, h = np.atleast_2d(np.asarray(G, float)), np.asarray(h, float)
    if np.all(G @ dr_free <= h + tol):
        return dr_free
    q = J.shape[1]
    H = J.T @ J + lam * np.eye(q)
    g = J.T @ e

    def cost(dr):
        return float(dr @ H @ dr + 2 * g @ dr)

    violated = G @ dr_free - h
    order = sorted(range(len(h)), key=lambda i: -violated[i])  # most violated first
    best, best_cost = None, np.inf
    for size in range(1, q + 1):
        for rows in itertools.combinations(order, size):
            A, b = G[list(rows)], h[list(rows)]
            kkt = np.block([[H, A.T], [A, np.zeros((size, size))]])
            try:
                sol = solve(kkt, np.r_[-g, b], "the KKT matrix of eq. (28)")
            except SingularMatrixError:
                continue  # dependent rows (e.g. both sides of one bound)
            dr, multipliers = sol[:q], sol[q:]
            if not np.all(G @ dr <= h + tol):
                continue
            if np.all(multipliers >= -tol):
                return dr  # KKT: the optimum
            if cost(dr) < best_cost:  # feasible: keep in case round-off hides the KKT set
                best, best_cost = dr, cost(dr)
    if best is None:
        raise ControlError("no motion satisfies the bound and the workspace constraints")
    return best


# What a frame's motion is (the supervisor's plan; the controller's ``motion`` input).
HOLD, SERVO, SCRIPTED = range(3)  # no motion (no rod), the control law, a scripted motion


@dataclass(frozen=True, kw_only=True)
class ControlParams:
    """Settings of the shape controller; built from a scenario by ``ServoParams.control``."""

    bound: np.ndarray  # (q,) |dr_i| <= bound_i, controller units
    motion_units: np.ndarray  # (q,) metres (x, y) and radians (yaw) per controller unit
    r0: np.ndarray  # (q,) the start command (metres, radians)
    period: float  # T, seconds: the camera's, of which `bound` is the motion
    law: str = "qp"  # "clip" (the paper: eq. 30, clipped) or "qp" (constraints inside)
    workspace: object | None = None  # a core.workspace.WorkspaceGuard, for law "qp"
    arm: ArmModel = ArmModel()  # the latency the law assumes (core.latency); off by default

    def __post_init__(self):
        if self.law not in ("clip", "qp"):
            raise ValueError(f"law: must be clip or qp, got {self.law!r}")


@dataclass(frozen=True)
class FrameCommand:
    """The motion of one frame (``frame_command``)."""

    dr: np.ndarray  # (q,) the bounded motion commanded (controller units)
    command: np.ndarray  # (q,) r_k = r_k-1 + motion_units dr_k (metres, radians)
    saturated: bool  # a constraint bounded dr
    hold: bool  # no motion: no rod in view, or the law failed (a singular Phi)
    seen_dr: np.ndarray | None = None  # (q,) the motion the next frame shows against this
    # one (controller units; the estimator's dr): dr itself unless params.arm is on
    arm_state: np.ndarray | None = None  # the arm model's state after this frame (None: off)


def frame_command(
    params: ControlParams, command_prev, J, e, lam: float, mode: int, scripted=None,
    arm_state=None,
) -> FrameCommand:  # fmt: skip
    """dr_k and r_k of one frame. `mode` (core.supervisor): SERVO runs the control law
    (eq. 30 clipped, or eq. 28 under the constraints); SCRIPTED bounds (and, law "qp",
    keeps in the workspace) the motion `scripted`; HOLD does not move. With the arm model
    on (params.arm, its state `arm_state`), the law runs on e + J in_flight (core.latency)."""
    q = len(params.bound)
    units = np.asarray(params.motion_units, dtype=float)
    dr, saturated, hold = np.zeros(q), False, mode not in (SERVO, SCRIPTED)
    arm = params.arm
    if mode == SCRIPTED:
        dr, saturated = bound_command(np.asarray(scripted, dtype=float), params.bound)
        if params.law == "qp" and params.workspace is not None:
            dr = _project(params, command_prev, dr)
    elif mode == SERVO:
        if not arm.off:  # the error the commands in flight will leave (a Smith predictor)
            e = np.asarray(e) + np.asarray(J) @ (arm.in_flight(arm_state, command_prev) / units)
        try:
            dr, saturated = _control_law(params, J, e, lam, command_prev)
        except ControlError:
            dr, hold = np.zeros(q), True
    command = np.asarray(command_prev) + params.motion_units * dr
    if arm.off:
        return FrameCommand(dr, command, saturated, hold, dr)
    arm_next, seen = arm.step(arm_state, command_prev, command)
    return FrameCommand(dr, command, saturated, hold, seen / units, arm_next)


def _constraints(params: ControlParams, command) -> tuple[np.ndarray, np.ndarray]:
    """The bound and (if any) the workspace as rows G dr <= h at the command."""
    G, h = box_constraints(params.bound)
    if params.workspace is not None:
        Gw, hw = workspace_constraints(params.workspace, command, params.motion_units[0])
        G, h = np.vstack([G, Gw]), np.r_[h, np.maximum(hw, 0.0)]
    return G, h


def _control_law(params: ControlParams, J, e, lam, command) -> tuple[np.ndarray, bool]:
    """dr of the control law and whether a constraint bounded it (eq. 30's step violated
    it; a step that fits, even one that touches the bound, is not bounded)."""
    if params.law == "clip":
        return bound_command(damped_command(J, e, lam), params.bound)  # eq. (30), clipped
    G, h = _constraints(params, command)
    dr_free = damped_command(J, e, lam)  # eq. (30)
    if np.all(G @ dr_free <= h + 1e-9):  # constrained_command's own test: it would return it
        return dr_free, False
    return constrained_command(J, e, lam, G, h), True  # eq. (28) under the constraints


def _project(params: ControlParams, command, dr) -> np.ndarray:
    """The motion nearest dr that keeps the grip point in the workspace (and the bound)."""
    G, h = _constraints(params, command)
    return constrained_command(np.eye(len(params.bound)), -dr, 0.0, G, h)
