"""Validation of a scenario and the factories that turn its sections into core objects.

``load_scenario`` = parse (``config.scenario``) + ``validate``. Every ``make_*`` here takes the
scenario (or a section of it) and returns a core object with its settings passed
explicitly; no core module holds a default of its own.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from drake_rodservo.config.scenario import (
    KIND_SECTIONS,
    ControllerConfig,
    FeatureConfig,
    PerceptionConfig,
    RodConfig,
    Scenario,
    ScenarioError,
    parse_scenario,
)
from drake_rodservo.core.babbling import babbling_increments
from drake_rodservo.core.end_rules import EndRuleParams
from drake_rodservo.core.estimators import ESTIMATORS
from drake_rodservo.core.estimators import make_estimator as _make_estimator
from drake_rodservo.core.features import FeatureBasis
from drake_rodservo.core.gains import CRITERIA, SCALINGS, GainAdapter
from drake_rodservo.core.latency import ArmModel
from drake_rodservo.core.oracle import OracleParams
from drake_rodservo.core.perception import PerceptionParams, hsv_inside
from drake_rodservo.core.rod_statics import RodGeometry, chain_points
from drake_rodservo.core.servo import ServoParams
from drake_rodservo.core.workspace import WorkspaceGuard


def load_scenario(path: str | Path | None = None, text: str | None = None) -> Scenario:
    """Load and validate a scenario from a YAML file (default: the default scenario) or text."""
    return validate(parse_scenario(path, text))


def _check(cond: bool, key: str, message: str, value) -> None:
    if not cond:
        raise ScenarioError(f"{key}: {message}, got {value!r}")


# Allowed ranges (inclusive) of every number a scenario holds: wide enough for any
# sensible rod, robot and camera, narrow enough that an accepted value never makes a run
# hang, exhaust memory or crash the physics. Keys not listed get structural checks below.
RANGES = {
    "rod.length": (0.1, 2.0),
    "rod.diameter": (1e-4, 0.05),
    "rod.youngs_modulus": (1e5, 1e12),
    "rod.density": (100.0, 20000.0),
    "rod.num_links": (4, 60),
    "rod.damping": (0.0, 10.0),
    "rod.clamp_angle_deg": (-360.0, 360.0),
    "rod.height": (0.005, 0.5),
    "rod.grip_mass": (0.0, 5.0),
    "robot.max_tool_speed": (0.01, 2.0),
    "robot.min_clamp_distance": (0.0, 1.0),
    "camera.width": (16, 4096),
    "camera.height": (16, 4096),
    "camera.fov_y_deg": (1.0, 170.0),
    "camera.rate_hz": (1.0, 120.0),
    "camera.noise_std": (0.0, 50.0),
    "camera.noise_seed": (0, 2**32 - 1),
    "plant.time_step": (1e-4, 0.01),
    "plant.diff_ik_time_step": (1e-4, 0.05),
    "perception.num_points": (10, 500),
    "perception.opening_kernel": (1, 15),
    "perception.closing_kernel": (1, 15),
    "perception.max_gap": (1.5, 20.0),
    "perception.roi_margin": (0, 200),
    "perception.smoothing": (0.0, 20.0),
    "perception.max_gap_fraction": (0.0, 0.5),
    "perception.min_visible_fraction": (0.05, 1.0),
    "perception.prior_std_px": (1e-3, 1e3),
    "perception.point_std_px": (1e-3, 1e2),
    "features.order": (1, 20),
    "features.degree": (1, 19),
    "features.frequency_scale": (1e-3, 100.0),
    "estimator.initial_covariance": (1e-9, 1e6),
    "estimator.min_motion": (0.0, 10.0),
    "estimator.deadzone": (0.0, 1e4),
    "estimator.min_visible_fraction": (0.0, 1.0),
    "estimator.initial_jacobian_scale": (0.0, 1e3),
    "estimator.oracle_every": (0, 100000),
    "estimator.oracle_step": (1e-4, 100.0),
    "estimator.seed": (0, 2**32 - 1),
    "babbling.steps": (0, 1000),
    "babbling.amplitude": (0.0, 0.02),
    "babbling.yaw_amplitude_deg": (0.0, 10.0),
    "rod.yield_stress": (0.0, 1e10),
    "rod.hardening": (0.0, 10.0),
    "gain.lambda0": (1e-6, 1e4),
    "gain.d": (0.0, 10.0),
    "gain.eps": (1e-9, 1e4),
    "gain.w1": (0.0, 1.0),
    "gain.w2": (0.0, 1.0),
    "gain.trust_margin": (0.0, 0.5),
    "controller.v_max": (1e-4, 0.2),
    "controller.v_max_yaw": (1e-3, 2.0),
    "controller.motion_unit": (1e-5, 0.1),
    "controller.yaw_unit": (1e-4, 1.0),
    "controller.tolerance_px": (1e-3, 100.0),
    "controller.settle_steps": (1, 1000),
    "controller.stall_window": (1, 10000),
    "controller.stall_improvement": (0.0, 0.99),
    "controller.max_steps": (1, 100000),
    "controller.hold_steps": (0, 10000),
    "controller.hold_resumes": (0, 100),
    "controller.diverged_ratio": (1.01, 100.0),
    "controller.diverged_px": (0.0, 1e4),
    "controller.lost_rod_frames": (1, 10000),
    "controller.hidden_weight": (0.0, 1.0),
    "controller.frame_age": (0.0, 10.0),
    "controller.arm_lag_s": (0.0, 1.0),
    "recovery.max_attempts": (0, 20),
    "recovery.error_ratio": (1.01, 100.0),
    "recovery.error_px": (0.0, 1e4),
    "recovery.covariance_inflation": (1.0, 1e6),
    "recovery.stall_steps": (0, 10000),
    "recovery.probe_radius": (0.0, 0.2),
    "plant.retries": (0, 100),
    "plant.retry_factor": (2, 64),
    "twin.command_lag_s": (0.0, 2.0),
    "twin.command_rate_hz": (1.0, 1000.0),
    "twin.seed": (0, 2**32 - 1),
    "hardware.rate_hz": (1.0, 1000.0),
    "hardware.lookahead_s": (0.03, 0.2),
    "hardware.servo_gain": (100.0, 2000.0),
    "hardware.tool_height": (-2.0, 2.0),
    "hardware.max_step_m": (1e-5, 0.05),
    "hardware.max_step_deg": (1e-3, 30.0),
    "hardware.speed_gain": (0.1, 100.0),
    "hardware.max_speed_m_s": (1e-3, 0.5),
    "hardware.start_tolerance_m": (1e-4, 0.1),
    "hardware.start_tolerance_deg": (0.01, 30.0),
    "hardware.approach_speed_m_s": (1e-3, 0.1),
    "hardware.stale_command_s": (0.01, 10.0),
    "hardware.camera_timeout_s": (0.05, 60.0),
    "hardware.camera_settle_s": (0.0, 60.0),
}
RANGES.update(
    {  # each estimator kind's own settings: their ranges are its class's
        f"estimator.{kind}.{name}": limits
        for kind, cls in ESTIMATORS.items()
        for name, limits in cls.SETTING_RANGES.items()
    }
)
CHOICES = {
    "camera.renderer": ("vtk", "gl", "raster"),
    "perception.sampling": ("uniform", "fps"),
    "perception.color": ("fixed", "auto"),
    "features.basis": ("bspline", "polynomial", "bezier", "nurbs", "sinusoidal"),
    "estimator.kind": tuple(ESTIMATORS),  # the kinds, listed once: core.estimators
    "estimator.initial_jacobian": ("zeros", "random"),
    "gain.criterion": CRITERIA,
    "gain.scaling": SCALINGS,
    "controller.law": ("qp", "clip"),
    "robot.num_commands": (2, 3),
    "hardware.mode": ("servoL", "speedL"),
}
LISTS = {  # key: (length, allowed range of each entry)
    "rod.clamp_position": (2, (-5.0, 5.0)),
    "rod.color": (4, (0.0, 1.0)),
    "robot.start": (3, None),
    "robot.kp": (6, (1e-3, 1e7)),
    "robot.kd": (6, (0.0, 1e6)),
    "robot.reflected_inertia": (6, (0.0, 100.0)),
    "camera.position": (3, (-10.0, 10.0)),
    "camera.rpy_deg": (3, (-360.0, 360.0)),
    "perception.rod_hsv_lower": (3, None),
    "perception.rod_hsv_upper": (3, None),
    "perception.marker_hsv_lower": (3, None),
    "perception.marker_hsv_upper": (3, None),
    "task.target": (3, None),
    "twin.frame_delay": (2, (0, 10)),
    "hardware.base_pose": (3, (-360.0, 360.0)),
    "hardware.tool_rotation": (3, (-7.0, 7.0)),
    "hardware.workspace": (4, (-3.0, 3.0)),
}


def _get(s: Scenario, key: str):
    value = s
    for name in key.split("."):  # section.key or section.kind.key
        value = getattr(value, name)
    return value


def _in(value, low, high) -> bool:
    return low <= value <= high


def validate(s: Scenario) -> Scenario:
    """Check values that parse but make no sense; raise ScenarioError naming the key."""
    for key, (low, high) in RANGES.items():
        v = _get(s, key)
        _check(_in(v, low, high), key, f"must lie in [{low:g}, {high:g}]", v)
    for key, allowed in CHOICES.items():
        v = _get(s, key)
        _check(v in allowed, key, f"must be one of {', '.join(map(str, allowed))}", v)
    for key, (length, bounds) in LISTS.items():
        v = _get(s, key)
        _check(len(v) == length, key, f"must hold {length} numbers", v)
        if bounds is not None:
            _check(all(_in(x, *bounds) for x in v), key,
                   f"every entry must lie in [{bounds[0]:g}, {bounds[1]:g}]", v)  # fmt: skip
    r, b = s.rod, s.robot
    _check(r.diameter <= r.length / 20, "rod.diameter", "must be at most rod.length / 20 "
           "(a rod, not a block)", r.diameter)  # fmt: skip
    _check(
        abs(r.rest_curvature) * r.length < math.pi,
        "rod.rest_curvature",
        "must bend the rod by less than 180 degrees",
        r.rest_curvature,
    )
    _check_profile(r.stiffness_profile, "rod.stiffness_profile", (0.01, 100.0))
    _check_profile(r.rest_curvature_profile, "rod.rest_curvature_profile", (-100.0, 100.0))
    _check(not (r.rest_curvature_profile and r.rest_curvature), "rod.rest_curvature_profile",
           "give one of rod.rest_curvature (uniform) and rod.rest_curvature_profile, not both",
           r.rest_curvature_profile)  # fmt: skip
    if r.rest_curvature_profile:
        _check_rest_shape(rod_geometry(r), r.rest_curvature_profile)
    _check(0 <= b.stretch_margin <= r.length / 2, "robot.stretch_margin",
           "must lie in [0, rod.length / 2]", b.stretch_margin)  # fmt: skip
    _check(b.min_clamp_distance < r.length - b.stretch_margin, "robot.min_clamp_distance",
           "must be less than rod.length - robot.stretch_margin", b.min_clamp_distance)  # fmt: skip
    d = s.twin.frame_delay
    _check(all(float(x).is_integer() for x in d) and d[0] <= d[1], "twin.frame_delay",
           "must be two whole numbers of periods, the first <= the second", d)  # fmt: skip
    hw = s.hardware.workspace
    _check(hw[0] < hw[1] and hw[2] < hw[3], "hardware.workspace",
           "must be x_min < x_max, y_min < y_max", hw)  # fmt: skip
    p = s.plant
    _check(p.diff_ik_time_step >= p.time_step, "plant.diff_ik_time_step",
           "must be >= plant.time_step", p.diff_ik_time_step)  # fmt: skip
    _check(camera_period(s) >= 2 * p.time_step, "camera.rate_hz",
           f"the camera period must span at least two plant steps ({2 * p.time_step:g} s)",
           s.camera.rate_hz)  # fmt: skip
    c = s.perception
    for name in ("rod_hsv", "marker_hsv"):
        lower, upper = getattr(c, f"{name}_lower"), getattr(c, f"{name}_upper")
        for bound, key in (
            (lower, f"perception.{name}_lower"),
            (upper, f"perception.{name}_upper"),
        ):
            ok = _in(bound[0], 0, 180) and _in(bound[1], 0, 255) and _in(bound[2], 0, 255)
            _check(ok, key, "must be H in [0, 180], S and V in [0, 255] (OpenCV units)", bound)
        _check(all(lo <= hi for lo, hi in zip(lower[1:], upper[1:], strict=True)),
               f"perception.{name}_upper", f"must be >= perception.{name}_lower in S and V "
               "(a hue range may wrap through 0 = 180: lower H > upper H reads as [lower, "
               "180] or [0, upper], a red)", upper)  # fmt: skip
    at = c.color_at
    w, h = s.camera.width, s.camera.height
    _check(len(at) == 0 or (len(at) == 2 and _in(at[0], 0, w - 1) and _in(at[1], 0, h - 1)),
           "perception.color_at", f"must be empty or a pixel (u, v) in the {w} x {h} image",
           at)  # fmt: skip
    _check_via(s.perception, "perception", perception_params)
    _check(
        s.features.order + 1 < s.perception.num_points,
        "features.order",
        f"needs order + 1 < perception.num_points = {s.perception.num_points}",
        s.features.order,
    )
    _check_via(s.features, "features", feature_basis)
    _check_conditioning(s)
    _check_via(s, "gain", gain_adapter)
    _check(abs(s.gain.w1 + s.gain.w2 - 1) < 1e-9, "gain.w1", "w1 + w2 must be 1", s.gain.w1)
    _check(s.gain.scaling == "bound" or s.gain.eps <= s.gain.lambda0, "gain.eps",
           "must be <= gain.lambda0", s.gain.eps)  # fmt: skip
    k = s.controller
    _check(k.settle_steps <= k.max_steps, "controller.settle_steps",
           "must be <= controller.max_steps", k.settle_steps)  # fmt: skip
    for key in ("robot.start", "task.target"):
        pose = _get(s, key)
        _check(all(math.isfinite(x) for x in pose), key, "must be finite", pose)
        _check(_in(pose[2], -360.0, 360.0), key, "yaw_deg must lie in [-360, 360]", pose)
        _check_grip_pose(s, key, pose)
        _check_rod_shape(s, key, pose)
    _check(bool(s.task.name.strip()), "task.name", "must not be empty", s.task.name)
    for i, box in enumerate(s.occluders):
        _check_occluder(s, f"occluders[{i}]", box)
    return s


def _check_rest_shape(geometry, knots) -> None:
    """The unloaded rod a rest-curvature profile makes, before any simulation: it turns by
    less than 180 degrees between the clamp and any point (the net turn alone lets two
    halves each coil 430 degrees), and it does not cross itself."""
    key = "rod.rest_curvature_profile"
    heading = np.concatenate([[0.0], np.cumsum(geometry.rest_angles)])  # of each link
    worst = int(np.argmax(np.abs(heading)))
    _check(abs(heading[worst]) < math.pi, key, f"must turn the rod by less than 180 degrees "
           f"from the clamp to any point (it turns {math.degrees(heading[worst]):.0f} by "
           f"link {worst}: a clamped rod cannot hold that coil)", knots)  # fmt: skip
    points = chain_points(geometry, geometry.rest_angles, np.zeros(2), 0.0)
    for i in range(len(points) - 1):  # segments i and j > i + 1 must not cross
        for j in range(i + 2, len(points) - 1):
            if _segments_cross(points[i], points[i + 1], points[j], points[j + 1]):
                _check(False, key, f"makes a rest shape that crosses itself (links {i} and "
                       f"{j})", knots)  # fmt: skip


def _segments_cross(a, b, c, d) -> bool:
    """Whether the segments ab and cd cross at a point inside both."""

    def side(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


def _check_profile(knots, key: str, values: tuple[float, float]) -> None:
    """[s / L, value] knots: pairs, s in [0, 1] non-decreasing (two at one s make a step;
    a third there would have no effect and is refused), values in range."""
    if not knots:
        return
    _check(all(len(k) == 2 for k in knots), key, "each knot must be [s / L, value]", knots)
    s = [k[0] for k in knots]
    for a, b, c in zip(s, s[1:], s[2:], strict=False):
        _check(not (a == b == c), key, f"three knots at s / L = {a:g}: two make a step, a "
               "third's value would have no effect", knots)  # fmt: skip
    _check(all(0.0 <= x <= 1.0 for x in s), key, "every s / L must lie in [0, 1]", knots)
    _check(all(a <= b for a, b in zip(s, s[1:], strict=False)), key,
           "the knots' s / L must be sorted (non-decreasing; two at one s make a step)",
           knots)  # fmt: skip
    low, high = values
    _check(all(low <= k[1] <= high for k in knots), key,
           f"every value must lie in [{low:g}, {high:g}]", knots)  # fmt: skip


def _check_occluder(s: Scenario, key: str, box) -> None:
    """An occluder: a real box above the rod, not of the rod's or the marker's colour."""
    import cv2

    _check(len(box.center) == 3 and all(_in(x, -10.0, 10.0) for x in box.center),
           f"{key}.center", "must hold 3 numbers in [-10, 10] (m)", box.center)  # fmt: skip
    _check(len(box.size) == 3 and all(_in(x, 1e-3, 2.0) for x in box.size),
           f"{key}.size", "must hold 3 edge lengths in [0.001, 2] (m)", box.size)  # fmt: skip
    _check(_in(box.yaw_deg, -360.0, 360.0), f"{key}.yaw_deg", "must lie in [-360, 360]",
           box.yaw_deg)  # fmt: skip
    _check(len(box.color) == 4 and all(_in(x, 0.0, 1.0) for x in box.color),
           f"{key}.color", "must hold 4 numbers (RGBA) in [0, 1]", box.color)  # fmt: skip
    rod_top = s.rod.height + s.rod.diameter / 2
    bottom = box.center[2] - box.size[2] / 2
    _check(bottom > rod_top + 0.005, f"{key}.center", f"the box's bottom (z = {bottom:.3f} m) "
           f"must clear the rod's top (z = {rod_top:.3f} m) by 5 mm: an occluder hides the "
           "rod, it never touches it", box.center)  # fmt: skip
    rgb = np.uint8(np.round(255 * np.array(box.color[:3])))[None, None, :]
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[0, 0]
    c = s.perception
    for name in ("rod", "marker"):
        lower, upper = getattr(c, f"{name}_hsv_lower"), getattr(c, f"{name}_hsv_upper")
        inside = hsv_inside(hsv, lower, upper)
        _check(not inside, f"{key}.color", f"is inside the {name}'s HSV range "
               f"(HSV {tuple(int(v) for v in hsv)}): the camera would take the box for the "
               f"{name}", box.color)  # fmt: skip


def _check_conditioning(s: Scenario) -> None:
    """The design matrix at N uniform points must be usable (cond < 1e10)."""
    basis = feature_basis(s.features)
    B = basis.matrix(np.linspace(0.0, 1.0, s.perception.num_points))
    cond = float(np.linalg.cond(B))
    _check(cond < 1e10, "features.order", f"the {basis.name} design matrix of this order is "
           f"numerically singular at {s.perception.num_points} points (condition number "
           f"{cond:.1e}); lower the order or use bspline", s.features.order)  # fmt: skip


def _check_rod_shape(s: Scenario, key: str, pose) -> None:
    """The rod can take a shape with its held end at this pose (static equilibrium)."""
    from drake_rodservo.core.rod_statics import static_equilibrium

    try:
        static_equilibrium(
            rod_geometry(s.rod),
            np.array(s.rod.clamp_position),
            math.radians(s.rod.clamp_angle_deg),
            np.array(pose[:2]),
            math.radians(pose[2]),
        )
    except ValueError as e:
        raise ScenarioError(f"{key}: the rod cannot take this pose: {e}, got {pose!r}") from e


def _check_grip_pose(s: Scenario, key: str, pose: list[float]) -> None:
    """A grip pose must lie where the rod allows: not stretched, not inside the clamp."""
    r, b = s.rod, s.robot
    dist = math.dist(pose[:2], r.clamp_position)
    allowed = r.length - b.stretch_margin
    _check(dist <= allowed, key, f"grip point is {dist:.3f} m from the clamp, farther than "
           f"rod.length - robot.stretch_margin = {allowed:.3f} m allows", pose)  # fmt: skip
    _check(dist >= b.min_clamp_distance, key, f"grip point is {dist:.3f} m from the clamp, "
           "nearer than robot.min_clamp_distance", pose)  # fmt: skip


def _check_via(config, key: str, build) -> None:
    """Build a core object from a config section, renaming its error to the full key."""
    try:
        build(config)
    except ValueError as e:
        raise ScenarioError(f"{key}.{e}") from e


def perception_params(c: PerceptionConfig) -> PerceptionParams:
    """The perception core's parameters for a scenario section."""
    return PerceptionParams(
        num_points=c.num_points,
        rod_hsv_lower=tuple(c.rod_hsv_lower),
        rod_hsv_upper=tuple(c.rod_hsv_upper),
        marker_hsv_lower=tuple(c.marker_hsv_lower),
        marker_hsv_upper=tuple(c.marker_hsv_upper),
        opening_kernel=c.opening_kernel,
        closing_kernel=c.closing_kernel,
        max_gap=c.max_gap,
        roi_margin=c.roi_margin,
        sampling=c.sampling,
        smoothing=c.smoothing,
        refine_ends=c.refine_ends,
        max_gap_fraction=c.max_gap_fraction,
        min_visible_fraction=c.min_visible_fraction,
        prior_std_px=c.prior_std_px,
        point_std_px=c.point_std_px,
    )


def gain_adapter(s: Scenario) -> GainAdapter:
    """The gain adapter of a scenario (its gain section; the controller's bound, for the
    scaling "bound")."""
    c = s.gain
    return GainAdapter(criterion=c.criterion, lambda0=c.lambda0, d=c.d, eps=c.eps, w1=c.w1,
                       w2=c.w2, scaling=c.scaling, margin=c.trust_margin,
                       bound=tuple(float(b) for b in command_bound(s)))  # fmt: skip


def estimator_of(s: Scenario):
    """The Jacobian estimator of a scenario, for p features and q motion coordinates: its
    kind's class (core.estimators.ESTIMATORS) with the common settings and the kind's own
    section (``estimator.KIND``)."""
    e = s.estimator
    p, q = feature_basis(s.features).size, s.robot.num_commands
    common = dict(
        initial_covariance=e.initial_covariance, min_motion=e.min_motion, deadzone=e.deadzone
    )
    own = dataclasses.asdict(getattr(e, e.kind)) if e.kind in KIND_SECTIONS else {}
    return _make_estimator(e.kind, p, q, **common, **own)


def camera_period(s: Scenario) -> float:
    """The camera period T (s): one frame, one update of every servo system."""
    return 1.0 / s.camera.rate_hz


def command_bound(s: Scenario):
    """Per-coordinate bound |dr_i| <= v_max T of one control period, in controller units."""
    k, period = s.controller, camera_period(s)
    speeds = np.array([k.v_max, k.v_max, k.v_max_yaw][: s.robot.num_commands])
    return speeds * period / motion_units(s)


def motion_units(s: Scenario) -> np.ndarray:
    """Metres (x, y) and radians (yaw) per controller unit of each motion coordinate."""
    k = s.controller
    return np.array([k.motion_unit, k.motion_unit, k.yaw_unit][: s.robot.num_commands])


def feature_basis(c: FeatureConfig) -> FeatureBasis:
    """The feature basis of a scenario section."""
    return FeatureBasis(
        name=c.basis,
        order=c.order,
        weights=tuple(c.weights) if c.weights else None,
        degree=c.degree,
        frequency_scale=c.frequency_scale,
    )


def rod_geometry(r: RodConfig) -> RodGeometry:
    """The discretised chain of the scenario's rod."""
    return RodGeometry.make(
        length=r.length,
        diameter=r.diameter,
        youngs_modulus=r.youngs_modulus,
        density=r.density,
        num_links=r.num_links,
        rest_curvature=r.rest_curvature,
        stiffness_profile=r.stiffness_profile,
        rest_curvature_profile=r.rest_curvature_profile,
    )


def workspace_guard(s: Scenario) -> WorkspaceGuard:
    """The grip poses the rod allows: within rod.length - stretch_margin of the clamp,
    at least min_clamp_distance from it."""
    return WorkspaceGuard(
        clamp_xy=np.array(s.rod.clamp_position),
        max_distance=s.rod.length - s.robot.stretch_margin,
        min_distance=s.robot.min_clamp_distance,
    )


def start_command(s: Scenario) -> np.ndarray:
    """The start grip pose as a command vector r0 of size robot.num_commands (m, rad)."""
    x, y, yaw_deg = s.robot.start
    return np.array([x, y, np.radians(yaw_deg)][: s.robot.num_commands])


def initial_jacobian(s: Scenario) -> np.ndarray:
    """J0 of the estimator: zeros, or seeded random entries (a wrong initial model)."""
    p, q = feature_basis(s.features).size, s.robot.num_commands
    if s.estimator.initial_jacobian == "zeros":
        return np.zeros((p, q))
    rng = np.random.default_rng(s.estimator.seed)
    return rng.normal(0.0, s.estimator.initial_jacobian_scale, (p, q))


def babbling_motions(s: Scenario) -> np.ndarray:
    """The babbling motions (steps, q) of Remark 2, in controller units."""
    return babbling_increments(
        s.babbling.steps,
        s.babbling.amplitude / s.controller.motion_unit,
        math.radians(s.babbling.yaw_amplitude_deg) / s.controller.yaw_unit,
        s.robot.num_commands,
    )


def servo_params(s: Scenario) -> ServoParams:
    """The parameters of the one servo step (core.servo) for scenario s."""
    return ServoParams(
        basis=feature_basis(s.features),
        estimator=estimator_of(s),
        adapter=gain_adapter(s),
        bound=command_bound(s),
        babbling=babbling_motions(s),
        motion_units=motion_units(s),
        period=camera_period(s),
        J0=initial_jacobian(s),
        r0=start_command(s),
        law=s.controller.law,
        workspace=workspace_guard(s),
        max_recoveries=s.recovery.max_attempts,
        recovery_ratio=s.recovery.error_ratio,
        recovery_px=s.recovery.error_px,
        covariance_inflation=s.recovery.covariance_inflation,
        stall_steps=s.recovery.stall_steps,
        probe_radius=s.recovery.probe_radius,
        floor_px=s.controller.tolerance_px,
        min_visible_fraction=s.estimator.min_visible_fraction,
        hidden_weight=s.controller.hidden_weight,
        arm=ArmModel(s.controller.frame_age, s.controller.arm_lag_s, camera_period(s)),
    )


def end_rule_params(c: ControllerConfig) -> EndRuleParams:
    """The end rules' thresholds of a scenario's controller section."""
    return EndRuleParams(**{f.name: getattr(c, f.name) for f in dataclasses.fields(EndRuleParams)})


def project_to_image(s: Scenario, p_W: np.ndarray) -> np.ndarray:
    """Pixel (u, v) of world points (M, 3) in the scenario's camera (pinhole, fov_y)."""
    c = s.camera
    R_WC = Rotation.from_euler("xyz", np.radians(c.rpy_deg)).as_matrix()  # Drake's RPY
    p_C = (np.asarray(p_W) - np.asarray(c.position)) @ R_WC  # rows: R_CW (p_W - p_WC)
    f = 0.5 * c.height / math.tan(0.5 * math.radians(c.fov_y_deg))
    u = f * p_C[:, 0] / p_C[:, 2] + 0.5 * c.width
    v = f * p_C[:, 1] / p_C[:, 2] + 0.5 * c.height
    return np.c_[u, v]


def oracle_frames(s: Scenario) -> int:
    """Frames between evaluations of the true Jacobian in a simulated run: every frame for
    the oracle estimator, estimator.oracle_every otherwise (0: no oracle in the loop)."""
    return 1 if s.estimator.kind == "oracle" else int(s.estimator.oracle_every)


def oracle_params(s: Scenario, every: int | None = None):
    """The parameters of the true Jacobian (core.oracle, sim.oracle.TrueJacobian) for
    scenario s, evaluated every `every` frames (default oracle_frames(s))."""
    every = oracle_frames(s) if every is None else every
    if every < 1:
        raise ValueError("oracle: evaluated every 0 frames (estimator.oracle_every is 0)")
    height = s.rod.height

    def project(xy: np.ndarray) -> np.ndarray:
        return project_to_image(s, np.c_[xy, np.full(len(xy), height)])

    return OracleParams(
        geometry=rod_geometry(s.rod),
        project=project,
        basis=feature_basis(s.features),
        num_points=s.perception.num_points,
        motion_units=motion_units(s),
        step=s.estimator.oracle_step,
        every=every,
        period=camera_period(s),
    )
