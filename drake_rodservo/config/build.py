"""Validation of a scenario and the factories that turn its sections into core objects.

``load_scenario`` = parse (``config.scenario``) + ``validate``. Every ``make_*`` here takes the
scenario (or a section of it) and returns a core object with its settings passed
explicitly; no core module holds a default of its own.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drake_rodservo.config.scenario import (
    FeatureConfig,
    GainConfig,
    PerceptionConfig,
    RodConfig,
    Scenario,
    ScenarioError,
    parse_scenario,
)
from drake_rodservo.core.babbling import babbling_increments
from drake_rodservo.core.estimators import make_estimator as _make_estimator
from drake_rodservo.core.features import FeatureBasis
from drake_rodservo.core.gains import GainAdapter
from drake_rodservo.core.perception import PerceptionParams
from drake_rodservo.core.rod_statics import RodGeometry
from drake_rodservo.core.servo import ServoParams
from drake_rodservo.core.workspace import WorkspaceGuard


def load_scenario(path: str | Path | None = None, text: str | None = None) -> Scenario:
    """Load and validate a scenario from a YAML file (default: the default scenario) or text."""
    return validate(parse_scenario(path, text))


def _check(cond: bool, key: str, message: str, value) -> None:
    if not cond:
        raise ScenarioError(f"{key}: {message}, got {value!r}")


def validate(s: Scenario) -> Scenario:
    """Check values that parse but make no sense; raise ScenarioError naming the key."""
    r = s.rod
    for key in ("length", "diameter", "youngs_modulus", "density", "height"):
        _check(getattr(r, key) > 0, f"rod.{key}", "must be > 0", getattr(r, key))
    _check(r.num_links >= 2, "rod.num_links", "must be at least 2", r.num_links)
    _check(r.damping >= 0, "rod.damping", "must be >= 0", r.damping)
    _check(r.grip_mass >= 0, "rod.grip_mass", "must be >= 0", r.grip_mass)
    _check(len(r.clamp_position) == 2, "rod.clamp_position", "must be [x, y]", r.clamp_position)
    _check(len(r.color) == 4, "rod.color", "must be [r, g, b, a]", r.color)
    _check(
        abs(r.rest_curvature) * r.length < math.pi,
        "rod.rest_curvature",
        "must bend the rod by less than 180 degrees",
        r.rest_curvature,
    )
    b = s.robot
    _check(len(b.start) == 3, "robot.start", "must be [x, y, yaw_deg]", b.start)
    _check(b.num_commands in (2, 3), "robot.num_commands", "must be 2 or 3", b.num_commands)
    _check(len(b.kp) == 6 and min(b.kp) > 0, "robot.kp", "must be 6 positive gains", b.kp)
    _check(len(b.kd) == 6 and min(b.kd) >= 0, "robot.kd", "must be 6 gains >= 0", b.kd)
    _check(
        len(b.reflected_inertia) == 6 and min(b.reflected_inertia) >= 0,
        "robot.reflected_inertia",
        "must be 6 values >= 0",
        b.reflected_inertia,
    )
    _check(b.max_tool_speed > 0, "robot.max_tool_speed", "must be > 0", b.max_tool_speed)
    _check(
        0 <= b.stretch_margin < r.length,
        "robot.stretch_margin",
        "must lie in [0, rod.length)",
        b.stretch_margin,
    )
    _check(
        b.min_clamp_distance >= 0, "robot.min_clamp_distance", "must be >= 0", b.min_clamp_distance
    )
    _check_grip_pose(s, "robot.start", b.start)
    c = s.camera
    _check(
        c.width >= 16 and c.height >= 16,
        "camera.width",
        "image must be at least 16x16",
        (c.width, c.height),
    )
    _check(0 < c.fov_y_deg < 170, "camera.fov_y_deg", "must lie in (0, 170)", c.fov_y_deg)
    _check(len(c.position) == 3, "camera.position", "must be [x, y, z]", c.position)
    _check(len(c.rpy_deg) == 3, "camera.rpy_deg", "must be [roll, pitch, yaw]", c.rpy_deg)
    _check(c.rate_hz > 0, "camera.rate_hz", "must be > 0", c.rate_hz)
    _check(c.renderer in ("vtk", "gl"), "camera.renderer", "must be 'vtk' or 'gl'", c.renderer)
    p = s.plant
    _check(0 < p.time_step <= 0.01, "plant.time_step", "must lie in (0, 0.01]", p.time_step)
    _check(
        p.diff_ik_time_step >= p.time_step,
        "plant.diff_ik_time_step",
        "must be >= plant.time_step",
        p.diff_ik_time_step,
    )
    _check_via(s.perception, "perception", perception_params)
    _check_via(s.features, "features", feature_basis)
    _check(
        s.features.order + 1 < s.perception.num_points,
        "features.order",
        f"needs order + 1 < perception.num_points = {s.perception.num_points}",
        s.features.order,
    )
    e = s.estimator
    _check(e.kind in ("ukf", "lkf", "rls"), "estimator.kind", "must be ukf, lkf or rls", e.kind)
    _check(e.initial_jacobian in ("zeros", "random"), "estimator.initial_jacobian",
           "must be zeros or random", e.initial_jacobian)  # fmt: skip
    for key in ("initial_covariance", "ukf_a", "ukf_W", "lkf_R"):
        _check(getattr(e, key) > 0, f"estimator.{key}", "must be > 0", getattr(e, key))
    for key in ("min_motion", "deadzone", "ukf_U", "ukf_dU", "lkf_Q", "initial_jacobian_scale",
                "rls_max_covariance"):  # fmt: skip
        _check(getattr(e, key) >= 0, f"estimator.{key}", "must be >= 0", getattr(e, key))
    _check(0 < e.rls_forgetting <= 1, "estimator.rls_forgetting", "must lie in (0, 1]",
           e.rls_forgetting)  # fmt: skip
    _check(s.babbling.steps >= 0, "babbling.steps", "must be >= 0", s.babbling.steps)
    _check(s.babbling.amplitude >= 0, "babbling.amplitude", "must be >= 0", s.babbling.amplitude)
    _check_via(s.gain, "gain", gain_adapter)
    k = s.controller
    for key in ("v_max", "v_max_yaw", "motion_unit", "yaw_unit", "tolerance_px"):
        _check(getattr(k, key) > 0, f"controller.{key}", "must be > 0", getattr(k, key))
    for key in ("settle_steps", "stall_window", "max_steps", "lost_rod_frames"):
        _check(getattr(k, key) >= 1, f"controller.{key}", "must be >= 1", getattr(k, key))
    _check(k.law in ("qp", "clip"), "controller.law", "must be qp or clip", k.law)
    _check(k.hold_steps >= 0, "controller.hold_steps", "must be >= 0", k.hold_steps)
    rc = s.recovery
    _check(rc.max_attempts >= 0, "recovery.max_attempts", "must be >= 0", rc.max_attempts)
    _check(rc.error_ratio > 1, "recovery.error_ratio", "must be > 1", rc.error_ratio)
    _check(rc.error_px >= 0, "recovery.error_px", "must be >= 0", rc.error_px)
    _check(rc.covariance_inflation >= 1, "recovery.covariance_inflation", "must be >= 1",
           rc.covariance_inflation)  # fmt: skip
    _check(k.diverged_ratio > 1, "controller.diverged_ratio", "must be > 1", k.diverged_ratio)
    _check(k.diverged_px >= 0, "controller.diverged_px", "must be >= 0", k.diverged_px)
    _check(0 <= k.stall_improvement < 1, "controller.stall_improvement", "must lie in [0, 1)",
           k.stall_improvement)  # fmt: skip
    _check(len(s.task.target) == 3, "task.target", "must be [x, y, yaw_deg]", s.task.target)
    _check_grip_pose(s, "task.target", s.task.target)
    return s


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
    for name in ("rod_hsv_lower", "rod_hsv_upper", "marker_hsv_lower", "marker_hsv_upper"):
        v = getattr(c, name)
        if len(v) != 3 or not all(0 <= x <= 255 for x in v):
            raise ValueError(f"{name}: must be 3 values in [0, 255], got {v!r}")
    return PerceptionParams(
        num_points=c.num_points,
        rod_hsv_lower=tuple(c.rod_hsv_lower),
        rod_hsv_upper=tuple(c.rod_hsv_upper),
        marker_hsv_lower=tuple(c.marker_hsv_lower),
        marker_hsv_upper=tuple(c.marker_hsv_upper),
        opening_kernel=c.opening_kernel,
        max_gap=c.max_gap,
        roi_margin=c.roi_margin,
        sampling=c.sampling,
        smoothing=c.smoothing,
        refine_ends=c.refine_ends,
    )


def gain_adapter(c: GainConfig) -> GainAdapter:
    """The gain adapter of a scenario section."""
    return GainAdapter(criterion=c.criterion, lambda0=c.lambda0, d=c.d, eps=c.eps, w1=c.w1,
                       w2=c.w2)  # fmt: skip


def estimator_of(s: Scenario):
    """The Jacobian estimator of a scenario, for p features and q motion coordinates."""
    e = s.estimator
    p, q = feature_basis(s.features).size, s.robot.num_commands
    common = dict(
        initial_covariance=e.initial_covariance, min_motion=e.min_motion, deadzone=e.deadzone
    )
    if e.kind == "ukf":
        return _make_estimator("ukf", p, q, a=e.ukf_a, U=e.ukf_U, dU=e.ukf_dU, W=e.ukf_W, **common)
    if e.kind == "lkf":
        return _make_estimator("lkf", p, q, Q=e.lkf_Q, R=e.lkf_R, **common)
    return _make_estimator(
        "rls", p, q, forgetting=e.rls_forgetting, max_covariance=e.rls_max_covariance, **common
    )


def command_bound(s: Scenario):
    """Per-coordinate bound |dr_i| <= v_max T of one control period, in controller units."""
    k, period = s.controller, 1.0 / s.camera.rate_hz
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
        adapter=gain_adapter(s.gain),
        bound=command_bound(s),
        babbling=babbling_motions(s),
        motion_units=motion_units(s),
        J0=initial_jacobian(s),
        r0=start_command(s),
        law=s.controller.law,
        workspace=workspace_guard(s),
        max_recoveries=s.recovery.max_attempts,
        recovery_ratio=s.recovery.error_ratio,
        recovery_px=s.recovery.error_px,
        covariance_inflation=s.recovery.covariance_inflation,
    )
