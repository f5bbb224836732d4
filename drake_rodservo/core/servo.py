"""The per-frame servo policy as plain Python: the composition of its five pieces.

``step(params, state, s_k, s_target) -> (state, StepOut)`` runs, for the camera frame k,
the pieces that the Drake Diagram runs as LeafSystems (``servo.systems``), in the order of
the dataflow, each written once in its own core module:

1. ``core.supervisor.assess``: the shape error e_k = s_k - s* (eq. 26) and what the
   supervisor decides before J_k is known (a recovery starts, a probe found a branch);
2. ``core.estimators.estimate_frame``: J_k from ds = s_k - s_prev and the motion commanded
   since s_prev was seen (eq. 15-21), skipped or inflated as the supervisor says;
3. ``core.supervisor.plan``: the motion's mode (the babbling of Remark 2, a recovery's or
   a probe's scripted motion, the control law, or no motion on a frame without a rod);
4. ``core.gains.GainAdapter.frame``: the gain lambda_k (eq. 33) while the law runs;
5. ``core.control.frame_command``: dr_k (eq. 30 clipped, or eq. 28 under the bound and the
   workspace) and r_k = r_k-1 + motion_units dr_k.

``s_k`` is None when the frame holds no usable rod. The real-robot loop
(``examples/real_robot.py``), the circle experiment and the replay of a shared babbling
call this function; the Diagram's systems call the same pieces, and a test checks that
both give the same numbers. Motions dr are in controller units (``motion_units``: metres
for x, y, radians for yaw, per unit); the state is immutable (a new one per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_rodservo.core import supervisor
from drake_rodservo.core.control import ERROR_POINTS, ControlParams, frame_command
from drake_rodservo.core.estimators import estimate_frame, latch_motion
from drake_rodservo.core.features import FeatureBasis, FeatureError, fit, fit_partial, reconstruct
from drake_rodservo.core.gains import GainAdapter
from drake_rodservo.core.latency import ArmModel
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

    def seen_mask(self) -> np.ndarray:
        """(ERROR_POINTS,) 1 where the curve at uniform rho was seen, 0 where completed."""
        grid = np.linspace(0.0, 1.0, ERROR_POINTS)
        c = self.extraction
        if not self.valid or c is None or not c.partial or c.weights is None:
            return np.ones(ERROR_POINTS)
        seen_rho = c.rho[c.weights > BRIDGED]
        if len(seen_rho) == 0:
            return np.zeros(ERROR_POINTS)
        near = np.abs(grid[:, None] - seen_rho[None, :]).min(axis=1)
        return (near <= 1.0 / (ERROR_POINTS - 1)).astype(float)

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

    `prior`: the features this frame is expected to show (``predicted_features``: the last
    valid frame's moved by J dr), or None. A fully visible rod is fitted as in the paper (eq. 7)
    whatever the prior; a partial view (see core.perception.extract_centerline) is placed
    along the prior's curve and fitted to the visible points with the prior
    (core.features.fit_partial), so the hidden part is completed by the prediction.
    Without a prior a partial view's gaps are bridged and the observation says so.
    `length_px`: the rod's length in the image (``curve_length`` of the target's features,
    say), over which a partial view's rho is measured; default: the prior curve's length.
    `start`: the pixel the held end is nearest (default: the marker).
    """
    guide = None
    if prior is not None and np.isfinite(prior).all():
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
    seen = (
        f"{100 * c.visible_fraction:.0f} % of the rod in view"
        if c.coverage_known
        else f"{c.length_px:.0f} px of rod seen (its length is unknown: coverage unknown)"
    )
    note = (
        f"{seen} in {c.pieces} piece(s), "
        + ("completed with the prior" if c.guided else
           "no previous shape: gaps bridged by smooth continuation from the held end")
    )  # fmt: skip
    return Observation(
        True, f.features, reconstruct(f.features, rho, basis), rho, float(f.residual), note,
        c.visible_fraction, c.points[c.weights > BRIDGED], c.guided, c,
    )  # fmt: skip


HELD_SEEN_PX = 3.0  # the visible rod starts this near the held end's pixel: seen to it
HIDDEN_WEIGHT = 0.25  # fit weight of the completed stretch of a hidden held end


def observe_held(
    image: np.ndarray,
    perception: PerceptionParams,
    basis: FeatureBasis,
    held_px: np.ndarray,
    into_rod: np.ndarray,
) -> Observation:
    """A first view (no prior) whose held end may be hidden, the arm over it, with the held
    end's pixel `held_px` and the rod's direction there `into_rod` (image, from the held
    end into the rod) known from the grip pose: the visible rod from its end nearest the
    held end, and the hidden stretch between them completed by a cubic Hermite curve that
    leaves the held end along `into_rod` and meets the visible rod along its own tangent
    (the same smooth continuation as a partial view's bridges). Refused when that stretch
    is longer than perception.max_gap_fraction of the rod; a view seen to the held end is
    observe's (the held end as its start)."""
    from scipy.interpolate import CubicHermiteSpline

    held_px, into_rod = np.asarray(held_px, dtype=float), np.asarray(into_rod, dtype=float)
    try:
        c = extract_centerline(image, perception, start=held_px)
    except PerceptionError as e:
        return Observation.invalid(basis.size, perception.num_points, str(e))
    gap = float(np.linalg.norm(c.path[0] - held_px))
    if c.partial or gap <= HELD_SEEN_PX:
        return observe(image, perception, basis, start=held_px)
    k = min(8, len(c.path) - 1)
    along = c.path[k] - c.path[0]
    along /= max(np.linalg.norm(along), 1e-9)
    into_rod = into_rod / max(np.linalg.norm(into_rod), 1e-9)
    bridge = CubicHermiteSpline([0.0, 1.0], np.vstack([held_px, c.path[0]]),
                                np.vstack([into_rod * gap, along * gap]))  # fmt: skip
    full = np.vstack([bridge(np.linspace(0.0, 1.0, max(int(gap), 2) + 1))[:-1], c.path])
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(full, axis=0), axis=1))]
    start = int(len(full) - len(c.path))
    hidden = float(arc[start] / arc[-1])
    if hidden > perception.max_gap_fraction:
        return Observation.invalid(basis.size, perception.num_points, (
            f"the rod's held end is hidden over {100 * hidden:.0f} % of its length (from the "
            f"grip pose's pixel to the nearest rod end, {gap:.0f} px), more than "
            f"perception.max_gap_fraction = {perception.max_gap_fraction}"))  # fmt: skip
    rho = np.linspace(0.0, 1.0, perception.num_points)
    points = np.c_[np.interp(rho * arc[-1], arc, full[:, 0]),
                   np.interp(rho * arc[-1], arc, full[:, 1])]  # fmt: skip
    weights = np.where(rho < hidden, HIDDEN_WEIGHT, 1.0)
    try:
        f = fit(points, rho, basis)
    except FeatureError as e:
        return Observation.invalid(basis.size, perception.num_points, str(e))
    extraction = Centerline(points, rho, c.marker, full, c.dropped_px, 1.0 - hidden, 1,
                            False, weights, True, float(arc[-1] - arc[start]))  # fmt: skip
    note = (f"the held end hidden: {100 * hidden:.0f} % of the rod ({gap:.0f} px) completed "
            "from the grip pose")  # fmt: skip
    return Observation(True, f.features, points, rho, float(f.residual), note, 1.0 - hidden,
                       points[weights > BRIDGED], False, extraction)  # fmt: skip


GUIDE_SAMPLES = 400  # points of the prior's curve that a partial view is placed along


def curve_length(features: np.ndarray, basis: FeatureBasis) -> float:
    """Arc length (px) of the curve B s of features s."""
    curve = reconstruct(features, np.linspace(0.0, 1.0, GUIDE_SAMPLES), basis)
    return float(np.linalg.norm(np.diff(curve, axis=0), axis=1).sum())


BRIDGED = 0.5  # points of a lower fit weight were bridged, not seen


@dataclass(frozen=True, kw_only=True)
class ServoParams:
    """Everything a servo step needs; built from a scenario by ``config.build.servo_params``."""

    basis: FeatureBasis
    estimator: object  # a UKF, LinearKF or RLS of core.estimators
    adapter: GainAdapter
    bound: np.ndarray  # (q,) |dr_i| <= bound_i = v_max_i T / motion_unit_i, controller units
    babbling: np.ndarray  # (steps, q) babbling motions, controller units
    motion_units: np.ndarray  # (q,) metres (x, y) and radians (yaw) per controller unit
    period: float  # T, seconds: the camera's, of which `bound` is the motion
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
    hidden_weight: float = 1.0  # the control error's weight of a partial view's hidden part
    arm: ArmModel = ArmModel()  # the latency the servo assumes (core.latency); off by default

    def __post_init__(self):
        if self.law not in ("clip", "qp"):
            raise ValueError(f"law: must be clip or qp, got {self.law!r}")

    @property
    def p(self) -> int:
        return self.basis.size

    @property
    def q(self) -> int:
        return len(self.r0)

    def supervisor(self) -> supervisor.SupervisorParams:
        """The supervisor's share of these parameters."""
        return supervisor.SupervisorParams(
            basis=self.basis, bound=self.bound, babbling=self.babbling,
            motion_units=self.motion_units, period=self.period, workspace=self.workspace,
            max_recoveries=self.max_recoveries, recovery_ratio=self.recovery_ratio,
            recovery_px=self.recovery_px, covariance_inflation=self.covariance_inflation,
            stall_steps=self.stall_steps, floor_px=self.floor_px,
            probe_radius=self.probe_radius, hidden_weight=self.hidden_weight,
        )  # fmt: skip

    def control(self) -> ControlParams:
        """The shape controller's share of these parameters."""
        return ControlParams(bound=self.bound, motion_units=self.motion_units, r0=self.r0,
                             period=self.period, law=self.law, workspace=self.workspace,
                             arm=self.arm)  # fmt: skip


@dataclass(frozen=True)
class ServoState:
    """What the servo remembers between frames: each piece's state."""

    def __deepcopy__(self, memo):
        return self  # immutable

    estimator: np.ndarray  # the estimator's flat state (J and its covariance)
    s_prev: np.ndarray | None  # features of the last valid frame (the estimator's)
    dr_since_prev: np.ndarray  # motion (controller units) commanded since s_prev was seen
    gain: np.ndarray  # the gain adapter's state [lambda_k-1, d, active] (core.gains)
    command: np.ndarray  # r_k-1 (metres, radians; the controller's)
    supervisor: np.ndarray  # the supervisor's flat state (core.supervisor.SupervisorLayout)
    arm: np.ndarray | None = None  # the arm model's state (core.latency; None: off)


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
    r0 = np.asarray(params.r0, dtype=float).copy()
    layout = supervisor.SupervisorLayout(params.p, params.q)
    return ServoState(
        estimator=params.estimator.initial_state(params.J0),
        s_prev=None,
        dr_since_prev=np.zeros(params.q),
        gain=params.adapter.initial_state(),
        command=r0,
        supervisor=layout.initial(params.supervisor(), r0),
        arm=None if params.arm.off else params.arm.initial(r0),
    )


def step(
    params: ServoParams,
    state: ServoState,
    s_k: np.ndarray | None,
    s_target: np.ndarray,
    visible: float = 1.0,
    seen: np.ndarray | None = None,
) -> tuple[ServoState, StepOut]:
    """One frame of the servo (see the module docstring for the order of its pieces).

    `visible`: the fraction of the rod the frame showed (Observation.visible_fraction);
    below params.min_visible_fraction the estimator skips the update. `seen`: where the
    curve was seen (Observation.seen_mask), for the control error of a partial view."""
    sp, layout = params.supervisor(), supervisor.SupervisorLayout(params.p, params.q)
    a = supervisor.assess(sp, layout, state.supervisor, s_k, s_target, seen)  # 1.
    s_k = np.asarray(s_k, dtype=float) if a.valid else None
    est = estimate_frame(params.estimator, state.estimator, state.s_prev,
                         state.dr_since_prev, s_k, visible, params.min_visible_fraction,
                         skip=a.found, inflation=a.inflation)  # fmt: skip # 2.
    sup, plan = supervisor.plan(sp, layout, state.supervisor, a, est.jacobian,
                                state.command, s_k)  # fmt: skip # 3.
    gain = params.adapter.frame(state.gain, est.jacobian, a.error,
                                active=plan.mode == supervisor.SERVO)  # fmt: skip # 4.
    lam = float(gain[0])
    cmd = frame_command(params.control(), state.command, est.jacobian, a.error, lam,
                        plan.mode, plan.scripted, state.arm)  # fmt: skip # 5.
    s_prev, dr_since = latch_motion(state.s_prev, state.dr_since_prev, s_k, cmd.seen_dr)
    new_state = ServoState(est.state, s_prev, dr_since, gain, cmd.command, sup, cmd.arm_state)
    out = StepOut(
        dr=cmd.dr,
        command=cmd.command,
        error=a.error,
        jacobian=est.jacobian,
        gain=lam,
        valid=a.valid,
        babbling=plan.babbling,
        recovering=plan.recovering,
        probing=plan.probing,
        pixel_error=a.pixel_error,
        updated=est.updated,
        saturated=cmd.saturated,
        hold=cmd.hold,
        prediction_error=est.prediction_error,
        posterior_error=est.posterior_error,
    )
    return new_state, out
