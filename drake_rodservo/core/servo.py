"""One step of the per-frame servo policy, as plain Python: the only place it is written.

``step(params, state, s_k, s_target) -> (state, StepOut)`` runs, for the camera frame k,

1. the Jacobian estimate (eq. 15-21) from the feature change ds = s_k - s_prev and the
   motion commanded since s_prev was seen (the sum of dr over frames without a rod);
2. the shape error e_k = s_k - s* (eq. 26);
3. the gain lambda_k (eq. 33), adapted only while servoing on a valid frame;
4. the motion dr_k: the babbling motion for the first ``len(params.babbling)`` frames
   (Remark 2), otherwise eq. (30); no motion (``hold``) on a frame without a rod or a
   singular Phi; then the per-coordinate bound |dr_i| <= v_max T;
5. the command r_k = r_k-1 + motion_unit dr_k (metres, radians).

``s_k`` is None when the frame holds no usable rod. The Drake LeafSystem
(``sim.systems.ServoController``), the real-robot loop (``examples/real_robot.py``) and the
circle experiment call this function; none re-implements any of it. Motions dr are in
controller units (``motion_unit`` metres each); the state is immutable (a new one per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_rodservo.core.control import ControlError, bound_command, damped_command
from drake_rodservo.core.estimators import EstimatorError
from drake_rodservo.core.features import FeatureBasis, FeatureError, fit
from drake_rodservo.core.gains import GainAdapter, GainError
from drake_rodservo.core.perception import PerceptionError, PerceptionParams, extract_centerline


@dataclass(frozen=True)
class Observation:
    """What one camera frame gives the servo: the centerline and its features, or why not."""

    valid: bool
    features: np.ndarray  # (p,) s = pinv(B) c, eq. (7); zeros when not valid
    centerline: np.ndarray  # (N, 2) pixels, first point at the marker end
    rho: np.ndarray  # (N,) normalised arc length
    residual: float  # mean ||c_i - (B s)_i|| (px)
    message: str  # why the frame is not valid ("" when it is)

    @staticmethod
    def invalid(p: int, num_points: int, message: str) -> Observation:
        return Observation(
            False, np.zeros(p), np.zeros((num_points, 2)), np.linspace(0, 1, num_points),
            float("nan"), message,
        )  # fmt: skip


def observe(image: np.ndarray, perception: PerceptionParams, basis: FeatureBasis) -> Observation:
    """Perception (Section IV-A) and features (Section III-A) of one RGB(A) frame."""
    try:
        c = extract_centerline(image, perception)
        f = fit(c.points, c.rho, basis)
    except (PerceptionError, FeatureError) as e:
        return Observation.invalid(basis.size, perception.num_points, str(e))
    return Observation(True, f.features, c.points, c.rho, float(f.residual), "")


@dataclass(frozen=True, kw_only=True)
class ServoParams:
    """Everything a servo step needs; built from a scenario by ``config.build.servo_params``."""

    basis: FeatureBasis
    estimator: object  # a UKF, LinearKF or RLS of core.estimators
    adapter: GainAdapter
    bound: np.ndarray  # (q,) |dr_i| <= bound_i, controller units
    babbling: np.ndarray  # (steps, q) babbling motions, controller units
    motion_unit: float  # metres (radians) per controller unit
    J0: np.ndarray  # (p, q) initial Jacobian estimate
    r0: np.ndarray  # (q,) start command (metres, radians)

    @property
    def p(self) -> int:
        return self.basis.size

    @property
    def q(self) -> int:
        return len(self.r0)


@dataclass(frozen=True)
class ServoState:
    """What the servo remembers between frames."""

    estimator: np.ndarray  # the estimator's flat state (J and its covariance)
    gain: float  # lambda_k-1
    frame: int  # frames seen so far (babbling runs for the first len(babbling))
    s_prev: np.ndarray | None  # features of the last valid frame
    dr_since_prev: np.ndarray  # motion (controller units) commanded since s_prev was seen
    command: np.ndarray  # r_k-1 (metres, radians)


@dataclass(frozen=True)
class StepOut:
    """What one step did; every field is logged per step by the runs."""

    dr: np.ndarray  # (q,) the bounded motion commanded (controller units)
    command: np.ndarray  # (q,) r_k (metres, radians)
    error: np.ndarray  # (p,) e_k = s_k - s* (the last valid one on a frame without a rod)
    jacobian: np.ndarray  # (p, q) J_k after this step's update
    gain: float  # lambda_k
    valid: bool  # the frame gave features
    babbling: bool  # dr came from babbling
    updated: bool  # the estimator updated J
    saturated: bool  # the bound clipped dr
    hold: bool  # no motion: no rod in view, or a singular Phi
    prediction_error: float  # a priori T2 of eq. (24): ||ds - J_k-1 dr||, NaN if no ds
    posterior_error: float  # a posteriori T2 (the paper's literal formula): ||ds - J_k dr||


def initial_state(params: ServoParams) -> ServoState:
    return ServoState(
        estimator=params.estimator.initial_state(params.J0),
        gain=params.adapter.lambda0,
        frame=0,
        s_prev=None,
        dr_since_prev=np.zeros(params.q),
        command=np.asarray(params.r0, dtype=float).copy(),
    )


def jacobian_of(params: ServoParams, state: ServoState) -> np.ndarray:
    return params.estimator.jacobian(state.estimator)


def step(
    params: ServoParams, state: ServoState, s_k: np.ndarray | None, s_target: np.ndarray
) -> tuple[ServoState, StepOut]:
    """One frame of the servo (see the module docstring for the order of its parts)."""
    est = params.estimator
    valid = s_k is not None and bool(np.all(np.isfinite(s_k)))
    x = state.estimator
    J_prior = est.jacobian(x)
    t2_prior = t2_post = float("nan")
    updated = False
    if valid and state.s_prev is not None:  # 1. eq. (15)-(21)
        ds, dr_prev = s_k - state.s_prev, state.dr_since_prev
        try:
            x, updated = est.update(x, ds, dr_prev)
        except EstimatorError:
            updated = False  # a NaN upstream: keep the last estimate
        J = est.jacobian(x)
        t2_prior = float(np.linalg.norm(ds - J_prior @ dr_prev))  # eq. (24), a priori
        t2_post = float(np.linalg.norm(ds - J @ dr_prev))  # eq. (24), a posteriori
    J = est.jacobian(x)
    s_ref = s_k if valid else state.s_prev
    e = (s_ref - s_target) if s_ref is not None else np.zeros(params.p)  # 2. eq. (26)
    babbling = state.frame < len(params.babbling)
    lam, hold = state.gain, False
    if babbling:  # 4. Remark 2
        dr = params.babbling[state.frame].copy()
    elif not valid:
        dr, hold = np.zeros(params.q), True
    else:
        try:
            lam = params.adapter.step(lam, J, e)  # 3. eq. (33)
        except (GainError, np.linalg.LinAlgError):
            pass  # keep lambda
        try:
            dr = damped_command(J, e, lam)  # eq. (30)
        except ControlError:
            dr, hold = np.zeros(params.q), True
    dr, saturated = bound_command(dr, params.bound)
    command = state.command + params.motion_unit * dr  # 5.
    new_state = ServoState(
        estimator=x,
        gain=lam,
        frame=state.frame + 1,
        s_prev=np.array(s_k, dtype=float) if valid else state.s_prev,
        dr_since_prev=dr if valid else state.dr_since_prev + dr,
        command=command,
    )
    out = StepOut(
        dr=dr,
        command=command,
        error=e,
        jacobian=J,
        gain=lam,
        valid=valid,
        babbling=babbling,
        updated=updated,
        saturated=saturated,
        hold=hold,
        prediction_error=t2_prior,
        posterior_error=t2_post,
    )
    return new_state, out
