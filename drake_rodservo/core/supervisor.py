"""The servo's supervisor, beyond the paper: babbling, recovery and probe (no pydrake).

Per camera frame the supervisor first *assesses* the frame (``assess``: the shape error
e_k = s_k - s*, eq. 26, its size in pixels, and whether a recovery starts or a probe found
a better branch, which tells the estimator to skip or inflate), and then, with this
frame's Jacobian estimate, *plans* the motion (``plan``): a scripted motion while a script
runs, no motion on a frame without a rod, or the control law's.

- Babbling (Remark 2): the small scripted motions ``babbling`` at the start.
- Recovery (``max_recoveries`` > 0): when the pixel error of a servo step has grown to
  ``recovery_ratio`` times the best seen and by ``recovery_px`` (a wrong estimate drives
  the rod away), or has not improved by 3 % for ``stall_steps`` steps while above
  ``floor_px`` (after long saturated motion along one direction, J^T e = 0 away from the
  target), the estimate's covariance is inflated by ``covariance_inflation`` and the servo
  drives back to the best pose seen and babbles there again. At most ``max_recoveries``.
- Probe (``probe_radius`` > 0): the first stall is met by a compass probe instead. An
  elastic rod has branches: a target recorded past a fold lies on a branch that no descent
  on the start's branch reaches. From the best pose the grip goes out ``probe_radius`` and
  back along 8 planar directions, those the estimate predicts best first. The first frame
  whose error is below ``1 - PROBE_IMPROVEMENT`` times the best ends it: that frame's jump
  updates no estimate, the covariance is inflated, and the servo babbles there.

The state is one flat vector (``SupervisorLayout``), so that a Drake system keeps it as
discrete state: a script is kept as its kind, its position and the few numbers it is built
from (``script``), never as a list of motions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_rodservo.core.control import HOLD, SCRIPTED, SERVO, pixel_error, weighted_error

STALL_IMPROVEMENT = 0.03  # an improvement by less than this fraction is no progress
PROBE_IMPROVEMENT = 0.25  # a probe ends when the error fell by this fraction of the best
PROBE_DIRECTIONS = 8  # planar directions of a probe, 45 degrees apart

# Script kinds (what the queued motions are).
NO_SCRIPT, BABBLING, RECOVERY, PROBE, RELEARN = range(5)
# RECOVERY: back to the best pose, then babbling; PROBE: back, then the compass legs;
# RELEARN: babbling where a probe found a better branch.


@dataclass(frozen=True, kw_only=True)
class SupervisorParams:
    """Settings of the supervisor; built from a scenario by ``ServoParams.supervisor``."""

    basis: object  # core.features.FeatureBasis (for the pixel error)
    bound: np.ndarray  # (q,) |dr_i| <= bound_i, controller units
    babbling: np.ndarray  # (steps, q) babbling motions, controller units
    motion_units: np.ndarray  # (q,) metres (x, y) and radians (yaw) per controller unit
    period: float  # T, seconds: the camera's, of which `bound` is the motion
    workspace: object | None = None  # a core.workspace.WorkspaceGuard (probe legs)
    max_recoveries: int = 0
    recovery_ratio: float = 1.3
    recovery_px: float = 5.0
    covariance_inflation: float = 10.0
    stall_steps: int = 0
    floor_px: float = 0.0
    probe_radius: float = 0.0
    hidden_weight: float = 1.0  # the control error's weight of a partial view's hidden part

    @property
    def p(self) -> int:
        return self.basis.size

    @property
    def q(self) -> int:
        return len(self.bound)


class SupervisorLayout:
    """Named slices of the supervisor's flat state vector, for p features, q commands."""

    def __init__(self, p: int, q: int):
        self.p, self.q = p, q
        sizes = {
            "kind": 1, "pos": 1, "back_from": q, "back_to": q, "legs": PROBE_DIRECTIONS * q,
            "best_px": 1, "best_command": q, "recoveries": 1, "mark_px": 1, "since_mark": 1,
            "probed": 1, "s_ref": p,
        }  # fmt: skip
        self.slices, start = {}, 0
        for name, n in sizes.items():
            self.slices[name] = slice(start, start + n)
            start += n
        self.size = start

    def get(self, x: np.ndarray, name: str):
        v = x[self.slices[name]]
        return float(v[0]) if len(v) == 1 and name not in ("s_ref",) else v

    def initial(self, params: SupervisorParams, r0: np.ndarray) -> np.ndarray:
        x = np.zeros(self.size)
        self.set(x, kind=BABBLING if len(params.babbling) else NO_SCRIPT, pos=0,
                 best_px=np.inf, best_command=r0, mark_px=np.inf, s_ref=np.nan)  # fmt: skip
        return x

    def set(self, x: np.ndarray, **values) -> np.ndarray:
        for name, v in values.items():
            x[self.slices[name]] = v
        return x


@dataclass(frozen=True)
class Assessment:
    """What a frame says before this frame's Jacobian is known (``assess``)."""

    valid: bool  # the frame gave finite features
    error: np.ndarray  # (p,) e_k = s_ref - s* (s_ref: this frame's features, else the last)
    pixel_error: float  # RMS distance (px) of B s_ref to B s* (inf before any valid frame)
    found: bool  # a probe's frame on a better branch: no estimator update from its jump
    start: str | None  # a recovery starts: "grown" or "stalled"
    mark_px: float  # the supervisor's bookkeeping after this frame
    since_mark: int
    best_px: float
    improved: bool  # this frame's error is the best seen (its pose becomes the best)
    inflation: float  # the estimator inflates its covariance by this after its update (0: no)


@dataclass(frozen=True)
class Plan:
    """The motion of this frame (``plan``)."""

    mode: int  # HOLD (no rod), SERVO (the control law) or SCRIPTED
    scripted: np.ndarray  # (q,) the scripted motion (zeros unless SCRIPTED), unbounded
    babbling: bool  # the motion is the initial babbling
    recovering: bool  # the motion comes from a recovery's script (or one started now)
    probing: bool  # the motion comes from a probe


def usable(s_k) -> bool:
    """A frame's features are a measurement: given and finite."""
    return s_k is not None and bool(np.isfinite(s_k).all())


def assess(
    params: SupervisorParams,
    layout: SupervisorLayout,
    x: np.ndarray,
    s_k,
    s_target,
    seen=None,
) -> Assessment:
    """The frame's error and the supervisor's decisions that do not need this frame's J.

    `seen` (ERROR_POINTS,): 1 where a partial view's curve was seen, 0 where it was
    completed from the prior (None: all seen); the control error weighs the completed part
    by params.hidden_weight (core.control.weighted_error). The pixel error, which the end
    rules and the recovery read, stays that of the whole curve."""
    valid = usable(s_k)
    s_ref = np.asarray(s_k, dtype=float) if valid else layout.get(x, "s_ref")
    has_ref = bool(np.isfinite(s_ref).all())
    err_px = pixel_error(params.basis, s_ref, s_target) if has_ref else np.inf
    e = (s_ref - s_target) if has_ref else np.zeros(layout.p)  # eq. (26)
    if valid and seen is not None and params.hidden_weight != 1.0:
        w = np.where(np.asarray(seen) > 0.5, 1.0, params.hidden_weight)
        e = weighted_error(params.basis, e, w)
    kind, best_px = int(layout.get(x, "kind")), layout.get(x, "best_px")
    mark_px, since_mark = layout.get(x, "mark_px"), int(layout.get(x, "since_mark"))
    found = valid and kind == PROBE and err_px < (1 - PROBE_IMPROVEMENT) * best_px
    start, improved = None, False
    if valid and kind == NO_SCRIPT:
        if err_px < (1 - STALL_IMPROVEMENT) * mark_px:
            mark_px, since_mark = err_px, 0
        else:
            since_mark += 1
        if err_px < best_px:
            best_px, improved = err_px, True
        else:
            start = needs_recovery(params, err_px, best_px, since_mark,
                                   int(layout.get(x, "recoveries")))  # fmt: skip
    inflation = params.covariance_inflation if (found or start) else 0.0
    return Assessment(valid, e, float(err_px), found, start, mark_px, since_mark, best_px,
                      improved, inflation)  # fmt: skip


def plan(
    params: SupervisorParams,
    layout: SupervisorLayout,
    x: np.ndarray,
    a: Assessment,
    J: np.ndarray,
    command_prev: np.ndarray,
    s_k,
) -> tuple[np.ndarray, Plan]:
    """This frame's motion plan and the supervisor's next state, given J_k and r_k-1."""
    x = np.array(x, dtype=float)
    kind = int(layout.get(x, "kind"))
    babbling = kind == BABBLING
    layout.set(x, mark_px=a.mark_px, since_mark=a.since_mark, best_px=a.best_px)
    if a.improved:
        layout.set(x, best_command=command_prev)
    if a.found:  # a better branch: relearn J there (babbling), then servo from there
        layout.set(x, kind=RELEARN, pos=0)
    elif a.start is not None:
        best_r = layout.get(x, "best_command")
        layout.set(x, back_from=command_prev, back_to=best_r, pos=0)
        if a.start == "stalled" and params.probe_radius > 0 and not layout.get(x, "probed"):
            layout.set(x, kind=PROBE, probed=1, legs=probe_legs(params, J, a.error, best_r).ravel())
        else:
            layout.set(x, kind=RECOVERY)
        layout.set(x, recoveries=layout.get(x, "recoveries") + 1, mark_px=np.inf, since_mark=0)
    kind, scripted = int(layout.get(x, "kind")), np.zeros(layout.q)
    motions = script(params, layout, x)
    if len(motions) == 0:  # nothing to run (no babbling and no way back)
        layout.set(x, kind=NO_SCRIPT, pos=0)
        kind = NO_SCRIPT
    recovering = kind != NO_SCRIPT and not babbling
    probing = kind == PROBE
    if kind != NO_SCRIPT:
        pos = int(layout.get(x, "pos"))
        scripted = motions[pos].copy()
        layout.set(x, pos=pos + 1)
        if pos + 1 >= len(motions):
            layout.set(x, kind=NO_SCRIPT, pos=0)
        mode = SCRIPTED
    else:
        mode = SERVO if a.valid else HOLD
    if a.valid:
        layout.set(x, s_ref=s_k)
    return x, Plan(mode, scripted, babbling, recovering, probing and recovering)


def script(params: SupervisorParams, layout: SupervisorLayout, x: np.ndarray) -> np.ndarray:
    """The motions (m, q) of the script the state x runs (controller units)."""
    kind = int(layout.get(x, "kind"))
    if kind in (BABBLING, RELEARN):
        return np.asarray(params.babbling, dtype=float)
    back = path(params, layout.get(x, "back_from"), layout.get(x, "back_to"))
    if kind == RECOVERY:
        return np.vstack([back, params.babbling])
    if kind == PROBE:
        zero, u = np.zeros(layout.q), params.motion_units
        legs = layout.get(x, "legs").reshape(PROBE_DIRECTIONS, layout.q)
        return np.vstack([back] + [np.vstack([path(params, zero, d * u), path(params, d * u, zero)])
                                   for d in legs])  # fmt: skip
    return np.zeros((0, layout.q))


def needs_recovery(
    params: SupervisorParams, err_px: float, best_px: float, since_mark: int, recoveries: int
) -> str | None:
    """Why a recovery should start now ("grown", "stalled"), or None."""
    if recoveries >= params.max_recoveries or not np.isfinite(best_px):
        return None
    if err_px > params.recovery_ratio * best_px and err_px > best_px + params.recovery_px:
        return "grown"
    if 0 < params.stall_steps <= since_mark and err_px > params.floor_px:
        return "stalled"
    return None


def probe_legs(params: SupervisorParams, J: np.ndarray, e: np.ndarray, centre) -> np.ndarray:
    """The legs (PROBE_DIRECTIONS, q) of a compass probe from `centre` (controller units):
    probe_radius along planar directions 45 degrees apart, those the estimate predicts to
    lower the error most (||e + J d||) first; the other coordinates (yaw) stay. A leg that
    would leave the workspace is shortened, so that every leg returns to the centre."""
    angles = 2 * np.pi * np.arange(PROBE_DIRECTIONS) / PROBE_DIRECTIONS
    q = len(params.bound)
    legs = np.zeros((PROBE_DIRECTIONS, q))
    legs[:, :2] = (
        params.probe_radius / params.motion_units[:2] * np.c_[np.cos(angles), np.sin(angles)]
    )
    legs = [d * _reach(params, centre, d) for d in legs]
    return np.array(sorted(legs, key=lambda d: float(np.linalg.norm(e + J @ d))))


def _reach(params: SupervisorParams, centre, leg) -> float:
    """The largest share (in twentieths) of the motion `leg` (controller units) from
    `centre` (metres, radians) whose path stays in the workspace."""
    if params.workspace is None:
        return 1.0
    steps = np.linspace(0.0, 1.0, 21)
    inside = [params.workspace.allows(np.asarray(centre) + s * leg * params.motion_units)
              for s in steps]  # fmt: skip
    return 1.0 if all(inside) else float(steps[max(int(np.argmin(inside)) - 1, 0)])


def path(params: SupervisorParams, start, goal) -> np.ndarray:
    """Equal bounded steps (controller units) along the straight line from start to goal."""
    delta = (np.asarray(goal) - np.asarray(start)) / params.motion_units
    n = int(np.ceil(np.max(np.abs(delta) / params.bound))) if np.any(delta) else 0
    return np.tile(delta / max(n, 1), (n, 1))
