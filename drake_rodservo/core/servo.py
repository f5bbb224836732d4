"""One step of the per-frame servo policy, as plain Python: the only place it is written.

``step(params, state, s_k, s_target) -> (state, StepOut)`` runs, for the camera frame k,

1. the Jacobian estimate (eq. 15-21) from the feature change ds = s_k - s_prev and the
   motion commanded since s_prev was seen (the sum of dr over frames without a rod);
2. the shape error e_k = s_k - s* (eq. 26);
3. the gain lambda_k (eq. 33), adapted only while servoing on a valid frame;
4. the motion dr_k: a scripted motion while one is queued (the babbling of Remark 2 at the
   start, a recovery's), otherwise the control law: ``law = "clip"`` is the paper's eq. (30)
   clipped per coordinate to |dr_i| <= v_max T, ``law = "qp"`` the minimiser of eq. (28)
   under that bound and the workspace (core.control.constrained_command); no motion
   (``hold``) on a frame without a rod or a singular Phi;
5. the command r_k = r_k-1 + motion_units * dr_k (metres, radians).

Recovery (not in the paper; ``max_recoveries`` > 0): when the pixel error of a servo step
has grown to ``recovery_ratio`` times the best seen and by ``recovery_px`` (a wrong
estimate drives the rod away), or has not improved by 3 % for ``stall_steps`` steps while
above ``floor_px`` (the estimate is wrong in a direction the motions stopped exciting:
after long saturated motion along one direction, J^T e = 0 away from the target), the
estimate's covariance is inflated by ``covariance_inflation`` and the servo drives back to
the best pose seen and babbles there again before it resumes. At most ``max_recoveries``
times per run.

Probe (not in the paper; ``probe_radius`` > 0): the first stall of a run is met by a
compass probe instead. An elastic rod has branches: driven along a path, it can snap
through a fold to another equilibrium, and a target recorded past the fold lies on a
branch that no descent on the start's branch reaches (measured: the two stalled small
benchmark tasks, 22 px from their targets with an accurate J; their targets' recording
paths snap 1-2 cm from the start). From the best pose the grip goes out ``probe_radius``
and back along 8 planar directions, in the order the current estimate predicts best. The
first frame whose error is below ``1 - PROBE_IMPROVEMENT`` times the best (the rod took a
better branch) ends the probe: that frame's jump does not update the estimate, whose
covariance is inflated, and the servo babbles there (J differs between branches) and
resumes.

``s_k`` is None when the frame holds no usable rod. The Drake LeafSystem
(``sim.systems.ServoController``), the real-robot loop (``examples/real_robot.py``) and the
circle experiment call this function; none re-implements any of it. Motions dr are in
controller units (``motion_units``: metres for x, y, radians for yaw, per unit); the state
is immutable (a new one per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_rodservo.core.control import (
    ControlError,
    bound_command,
    box_constraints,
    constrained_command,
    damped_command,
    pixel_error,
    workspace_constraints,
)
from drake_rodservo.core.estimators import EstimatorError
from drake_rodservo.core.features import FeatureBasis, FeatureError, fit, fit_partial, reconstruct
from drake_rodservo.core.gains import GainAdapter, GainError
from drake_rodservo.core.perception import (
    Centerline,
    PerceptionError,
    PerceptionParams,
    extract_centerline,
)


@dataclass(frozen=True)
class Observation:
    """What one camera frame gives the servo: the centerline and its features, or why not."""

    def __deepcopy__(self, memo):
        return self  # immutable: Drake copies abstract state values often (0.5 ms a frame)

    valid: bool
    features: np.ndarray  # (p,) s = pinv(B) c, eq. (7); zeros when not valid
    centerline: np.ndarray  # (N, 2) pixels, first point at the marker end (of a partial
    # view: the completed curve B s at N equally spaced rho)
    rho: np.ndarray  # (N,) normalised arc length
    residual: float  # mean ||c_i - (B s)_i|| (px) over the points seen
    message: str  # why the frame is not valid ("" when it is); a note on a partial view
    visible_fraction: float = 1.0  # of the rod's length in view
    seen: np.ndarray | None = None  # (M, 2) the visible points of a partial view
    guided: bool = False  # a partial view completed with the prior (else: gaps bridged)
    extraction: Centerline | None = None  # what perception found (path, marker), to draw

    @staticmethod
    def invalid(p: int, num_points: int, message: str) -> Observation:
        return Observation(
            False, np.zeros(p), np.zeros((num_points, 2)), np.linspace(0, 1, num_points),
            float("nan"), message, 0.0,
        )  # fmt: skip


def observe(
    image: np.ndarray,
    perception: PerceptionParams,
    basis: FeatureBasis,
    prior: np.ndarray | None = None,
    length_px: float | None = None,
    start: np.ndarray | None = None,
) -> Observation:
    """Perception (Section IV-A) and features (Section III-A) of one RGB(A) frame.

    `prior`: the features this frame is expected to show (``prediction``: the last valid
    frame's moved by J dr), or None. A fully visible rod is fitted as in the paper (eq. 7)
    whatever the prior; a partial view (see core.perception.extract_centerline) is placed
    along the prior's curve and fitted to the visible points with the prior
    (core.features.fit_partial), so the hidden part is completed by the prediction.
    Without a prior a partial view's gaps are bridged and the observation says so.
    `length_px`: the rod's length in the image (``curve_length`` of the target's features,
    say), over which a partial view's rho is measured; default: the prior curve's length.
    `start`: the pixel the held end is nearest (default: the marker).
    """
    guide = None
    if prior is not None and np.all(np.isfinite(prior)):
        guide = reconstruct(prior, np.linspace(0.0, 1.0, GUIDE_SAMPLES), basis)
    else:
        prior = None
    try:
        c = extract_centerline(image, perception, start=start, guide=guide, length=length_px)
        if not c.partial:
            f = fit(c.points, c.rho, basis)
            return Observation(True, f.features, c.points, c.rho, float(f.residual), "",
                               extraction=c)  # fmt: skip
        f = fit_partial(c.points, c.rho, basis, c.weights, prior if c.guided else None,
                        perception.prior_std_px, perception.point_std_px,
                        perception.num_points)  # fmt: skip
    except (PerceptionError, FeatureError) as e:
        return Observation.invalid(basis.size, perception.num_points, str(e))
    rho = np.linspace(0.0, 1.0, perception.num_points)
    note = (
        f"{100 * c.visible_fraction:.0f} % of the rod in view in {c.pieces} piece(s), "
        + ("completed with the prior" if c.guided else
           "no previous shape: gaps bridged by smooth continuation from the marker end")
    )  # fmt: skip
    return Observation(
        True, f.features, reconstruct(f.features, rho, basis), rho, float(f.residual), note,
        c.visible_fraction, c.points[c.weights > BRIDGED], c.guided, c,
    )  # fmt: skip


GUIDE_SAMPLES = 400  # points of the prior's curve that a partial view is placed along


def curve_length(features: np.ndarray, basis: FeatureBasis) -> float:
    """Arc length (px) of the curve B s of features s."""
    curve = reconstruct(features, np.linspace(0.0, 1.0, GUIDE_SAMPLES), basis)
    return float(np.linalg.norm(np.diff(curve, axis=0), axis=1).sum())


BRIDGED = 0.5  # points of a lower fit weight were bridged, not seen


def prediction(params: ServoParams, state: ServoState) -> np.ndarray | None:
    """The features the next frame should show: the last valid frame's moved by the motion
    commanded since, through the current estimate (s_prev + J dr); None before any."""
    if state.s_prev is None:
        return None
    return state.s_prev + params.estimator.jacobian(state.estimator) @ state.dr_since_prev


STALL_IMPROVEMENT = 0.03  # an improvement by less than this fraction is no progress
PROBE_IMPROVEMENT = 0.25  # a probe ends when the error fell by this fraction of the best
PROBE_DIRECTIONS = 8  # planar directions of a probe, 45 degrees apart


@dataclass(frozen=True, kw_only=True)
class ServoParams:
    """Everything a servo step needs; built from a scenario by ``config.build.servo_params``."""

    basis: FeatureBasis
    estimator: object  # a UKF, LinearKF or RLS of core.estimators
    adapter: GainAdapter
    bound: np.ndarray  # (q,) |dr_i| <= bound_i, controller units
    babbling: np.ndarray  # (steps, q) babbling motions, controller units
    motion_units: np.ndarray  # (q,) metres (x, y) and radians (yaw) per controller unit
    J0: np.ndarray  # (p, q) initial Jacobian estimate
    r0: np.ndarray  # (q,) start command (metres, radians)
    law: str = "qp"  # "clip" (the paper: eq. 30, clipped) or "qp" (constraints inside)
    workspace: object | None = None  # a core.workspace.WorkspaceGuard, for law "qp"
    max_recoveries: int = 0  # 0: no recovery (the paper)
    recovery_ratio: float = 1.3
    recovery_px: float = 5.0
    covariance_inflation: float = 10.0
    stall_steps: int = 0  # 0: no recovery from a stall
    floor_px: float = 0.0  # no stall recovery below this error (the servo's tolerance)
    min_visible_fraction: float = 0.0  # below: no estimator update (a partial view)
    probe_radius: float = 0.0  # metres; 0: no probe (a stall recovers by babbling)

    def __post_init__(self):
        if self.law not in ("clip", "qp"):
            raise ValueError(f"law: must be clip or qp, got {self.law!r}")

    @property
    def p(self) -> int:
        return self.basis.size

    @property
    def q(self) -> int:
        return len(self.r0)


@dataclass(frozen=True)
class ServoState:
    """What the servo remembers between frames."""

    def __deepcopy__(self, memo):
        return self  # immutable: Drake copies abstract state values often (0.5 ms a frame)

    estimator: np.ndarray  # the estimator's flat state (J and its covariance)
    gain: float  # lambda_k-1
    s_prev: np.ndarray | None  # features of the last valid frame
    dr_since_prev: np.ndarray  # motion (controller units) commanded since s_prev was seen
    command: np.ndarray  # r_k-1 (metres, radians)
    script: np.ndarray  # (m, q) scripted motions still to run (babbling, recovery)
    babbling: bool  # the script is the initial babbling
    best_error_px: float  # the least pixel error seen while servoing
    best_command: np.ndarray  # the command at which it was seen
    recoveries: int  # recoveries started so far
    mark_px: float  # the error at the last improvement by 3 %
    since_mark: int  # servo steps since then
    probing: bool = False  # the script is a probe (it ends at a better branch)
    probed: bool = False  # a probe ran in this run (at most one)


@dataclass(frozen=True)
class StepOut:
    """What one step did; every field is logged per step by the runs."""

    def __deepcopy__(self, memo):
        return self  # immutable: Drake copies abstract state values often (0.5 ms a frame)

    dr: np.ndarray  # (q,) the bounded motion commanded (controller units)
    command: np.ndarray  # (q,) r_k (metres, radians)
    error: np.ndarray  # (p,) e_k = s_k - s* (the last valid one on a frame without a rod)
    jacobian: np.ndarray  # (p, q) J_k after this step's update
    gain: float  # lambda_k
    valid: bool  # the frame gave features
    babbling: bool  # dr came from the initial babbling
    recovering: bool  # dr came from a recovery's script (or this step started one)
    probing: bool  # dr came from a probe (a recovery that ends at a better branch)
    pixel_error: float  # RMS distance (px) of B s to B s* (of the last valid features)
    updated: bool  # the estimator updated J
    saturated: bool  # the bound clipped dr
    hold: bool  # no motion: no rod in view, or a singular Phi
    prediction_error: float  # a priori T2 of eq. (24): ||ds - J_k-1 dr||, NaN if no ds
    posterior_error: float  # a posteriori T2 (the paper's literal formula): ||ds - J_k dr||


def initial_state(params: ServoParams) -> ServoState:
    return ServoState(
        estimator=params.estimator.initial_state(params.J0),
        gain=params.adapter.lambda0,
        s_prev=None,
        dr_since_prev=np.zeros(params.q),
        command=np.asarray(params.r0, dtype=float).copy(),
        script=np.asarray(params.babbling, dtype=float),
        babbling=len(params.babbling) > 0,
        best_error_px=float("inf"),
        best_command=np.asarray(params.r0, dtype=float).copy(),
        recoveries=0,
        mark_px=float("inf"),
        since_mark=0,
    )


def step(
    params: ServoParams,
    state: ServoState,
    s_k: np.ndarray | None,
    s_target: np.ndarray,
    visible: float = 1.0,
) -> tuple[ServoState, StepOut]:
    """One frame of the servo (see the module docstring for the order of its parts).

    `visible`: the fraction of the rod the frame showed (Observation.visible_fraction).
    Below params.min_visible_fraction the features are mostly the prior, not a measurement,
    and the estimator skips the update; above it, the update's measurement noise is divided
    by the visible fraction."""
    est = params.estimator
    valid = s_k is not None and bool(np.all(np.isfinite(s_k)))
    x = state.estimator
    J_prior = est.jacobian(x)
    t2_prior = t2_post = float("nan")
    updated = False
    s_ref = s_k if valid else state.s_prev  # the last valid features
    err_px = pixel_error(params.basis, s_ref, s_target) if s_ref is not None else np.inf
    # a probe's frame with a much lower error: the rod snapped to another branch, and the
    # jump ds is no effect of dr (no update from it)
    found = valid and state.probing and err_px < (1 - PROBE_IMPROVEMENT) * state.best_error_px
    if valid and state.s_prev is not None and not found:  # 1. eq. (15)-(21)
        ds, dr_prev = s_k - state.s_prev, state.dr_since_prev
        weight = min(visible, 1.0) if visible >= params.min_visible_fraction else 0.0
        try:
            x, updated = est.update(x, ds, dr_prev, weight) if weight > 0 else (x, False)
        except EstimatorError:
            updated = False  # a NaN upstream: keep the last estimate
        J = est.jacobian(x)
        t2_prior = float(np.linalg.norm(ds - J_prior @ dr_prev))  # eq. (24), a priori
        t2_post = float(np.linalg.norm(ds - J @ dr_prev))  # eq. (24), a posteriori
    J = est.jacobian(x)
    e = (s_ref - s_target) if s_ref is not None else np.zeros(params.p)  # 2. eq. (26)
    script, babbling, lam, hold = (
        state.script,
        state.babbling and len(state.script) > 0,
        state.gain,
        False,
    )
    best_px, best_r, recoveries = state.best_error_px, state.best_command, state.recoveries
    mark_px, since_mark = state.mark_px, state.since_mark
    probing, probed = state.probing, state.probed
    if found:  # a better branch: relearn J there (babbling), then servo from there
        x = est.inflate(x, params.covariance_inflation)
        script, probing = np.asarray(params.babbling, dtype=float), False
    if valid and len(script) == 0:
        if err_px < (1 - STALL_IMPROVEMENT) * mark_px:
            mark_px, since_mark = err_px, 0
        else:
            since_mark += 1
        if err_px < best_px:
            best_px, best_r = err_px, state.command
        elif kind := _needs_recovery(params, err_px, best_px, since_mark, recoveries):
            x = est.inflate(x, params.covariance_inflation)
            back = _path(params, state.command, best_r)
            if kind == "stalled" and params.probe_radius > 0 and not probed:
                script = np.vstack([back, _probe(params, J, e, best_r)])
                probing = probed = True
            else:
                script = np.vstack([back, params.babbling])
            recoveries, mark_px, since_mark = recoveries + 1, float("inf"), 0
    recovering = len(script) > 0 and not babbling
    if len(script) > 0:  # 4. scripted: babbling (Remark 2) or a recovery
        dr, script = script[0].copy(), script[1:]
        dr, saturated = bound_command(dr, params.bound)
        if params.law == "qp" and params.workspace is not None:
            dr = _project(params, state.command, dr)
    elif not valid:
        dr, hold, saturated = np.zeros(params.q), True, False
    else:
        try:
            lam = params.adapter.step(lam, J, e)  # 3. eq. (33)
        except (GainError, np.linalg.LinAlgError):
            pass  # keep lambda
        try:
            dr, saturated = _control_law(params, J, e, lam, state.command)
        except ControlError:
            dr, hold, saturated = np.zeros(params.q), True, False
    command = state.command + params.motion_units * dr  # 5.
    new_state = ServoState(
        estimator=x,
        gain=lam,
        s_prev=np.array(s_k, dtype=float) if valid else state.s_prev,
        dr_since_prev=dr if valid else state.dr_since_prev + dr,
        command=command,
        script=script,
        babbling=babbling and len(script) > 0,
        best_error_px=best_px,
        best_command=best_r,
        recoveries=recoveries,
        mark_px=mark_px,
        since_mark=since_mark,
        probing=probing and len(script) > 0,
        probed=probed,
    )
    out = StepOut(
        dr=dr,
        command=command,
        error=e,
        jacobian=est.jacobian(x),
        gain=lam,
        valid=valid,
        babbling=babbling,
        recovering=recovering,
        probing=probing and recovering,
        pixel_error=float(err_px),
        updated=updated,
        saturated=saturated,
        hold=hold,
        prediction_error=t2_prior,
        posterior_error=t2_post,
    )
    return new_state, out


def _control_law(params: ServoParams, J, e, lam, command) -> tuple[np.ndarray, bool]:
    """dr of the control law and whether a constraint bounded it."""
    if params.law == "clip":
        return bound_command(damped_command(J, e, lam), params.bound)  # eq. (30), clipped
    G, h = box_constraints(params.bound)
    if params.workspace is not None:
        Gw, hw = workspace_constraints(params.workspace, command, params.motion_units[0])
        G, h = np.vstack([G, Gw]), np.r_[h, np.maximum(hw, 0.0)]
    dr = constrained_command(J, e, lam, G, h)  # eq. (28) under the constraints
    return dr, bool(np.any(G @ dr >= h - 1e-9))


def _project(params: ServoParams, command, dr) -> np.ndarray:
    """The motion nearest dr that keeps the grip point in the workspace (and the bound)."""
    G, h = box_constraints(params.bound)
    Gw, hw = workspace_constraints(params.workspace, command, params.motion_units[0])
    G, h = np.vstack([G, Gw]), np.r_[h, np.maximum(hw, 0.0)]
    return constrained_command(np.eye(params.q), -dr, 0.0, G, h)


def _needs_recovery(
    params: ServoParams, err_px: float, best_px: float, since_mark: int, recoveries: int
) -> str | None:
    """Why a recovery should start now ("grown", "stalled"), or None."""
    if recoveries >= params.max_recoveries or not np.isfinite(best_px):
        return None
    if err_px > params.recovery_ratio * best_px and err_px > best_px + params.recovery_px:
        return "grown"
    if 0 < params.stall_steps <= since_mark and err_px > params.floor_px:
        return "stalled"
    return None


def _probe(params: ServoParams, J: np.ndarray, e: np.ndarray, centre) -> np.ndarray:
    """The motions of a compass probe from `centre` (controller units): out probe_radius
    and back along PROBE_DIRECTIONS planar directions, those the estimate predicts to lower
    the error most (||e + J d||) first; the other coordinates (yaw) stay. A leg that would
    leave the workspace is shortened, so that every leg returns to the centre."""
    angles = 2 * np.pi * np.arange(PROBE_DIRECTIONS) / PROBE_DIRECTIONS
    legs = np.zeros((PROBE_DIRECTIONS, params.q))
    legs[:, :2] = (
        params.probe_radius / params.motion_units[:2] * np.c_[np.cos(angles), np.sin(angles)]
    )
    legs = [d * _reach(params, centre, d) for d in legs]
    legs = sorted(legs, key=lambda d: float(np.linalg.norm(e + J @ d)))
    zero = np.zeros(params.q)
    return np.vstack([np.vstack([_path(params, zero, d * params.motion_units),
                                 _path(params, d * params.motion_units, zero)])
                      for d in legs])  # fmt: skip


def _reach(params: ServoParams, centre, leg) -> float:
    """The largest share (in twentieths) of the motion `leg` (controller units) from
    `centre` (metres, radians) whose path stays in the workspace."""
    if params.workspace is None:
        return 1.0
    steps = np.linspace(0.0, 1.0, 21)
    inside = [params.workspace.allows(np.asarray(centre) + s * leg * params.motion_units)
              for s in steps]  # fmt: skip
    return 1.0 if all(inside) else float(steps[max(int(np.argmin(inside)) - 1, 0)])


def _path(params: ServoParams, start, goal) -> np.ndarray:
    """Equal bounded steps (controller units) along the straight line from start to goal."""
    delta = (np.asarray(goal) - np.asarray(start)) / params.motion_units
    n = int(np.ceil(np.max(np.abs(delta) / params.bound))) if np.any(delta) else 0
    return np.tile(delta / max(n, 1), (n, 1))
