"""The one typed scenario: every tunable of a run, loaded from YAML with errors that name the key.

A scenario file is a YAML mapping whose keys mirror the dataclasses below; any key may be
left out (the default applies). The default scenario is ``models/default.scenarios.yaml``.
Units are SI (metres, seconds, kilograms, pascals) except where a name ends in ``_deg``
(degrees) or ``_px`` (pixels). World frame W: the UR5 base frame, z up; the table top is
z = 0 and the rod moves in the plane z = ``rod.height``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from drake_rodservo.core.estimators import ESTIMATORS, kind_settings


def _models_dir() -> Path:
    """The models folder: the repository's models/, installed as drake_rodservo.models."""
    from importlib.resources import files

    return Path(str(files("drake_rodservo.models")))


MODELS_DIR = _models_dir()
DEFAULT_SCENARIO = MODELS_DIR / "default.scenarios.yaml"


class ScenarioError(ValueError):
    """A scenario key is unknown or holds a bad value; the message names the key."""


@dataclass
class RodConfig:
    """The elastic rod: a chain of rigid links joined by revolute joints about world z."""

    length: float = 0.5
    """Length (m) of the rod from the clamp to the held end."""
    diameter: float = 0.006
    """Diameter (m) of its circular cross-section (bending stiffness E I, mass, image width)."""
    youngs_modulus: float = 0.6e9
    """Young's modulus E (Pa); joint stiffness k = E I / l (DESIGN: matches the cantilever to
    0.07 %)."""
    density: float = 1150.0
    """Density (kg/m^3) of the rod material."""
    num_links: int = 20
    """Number of full-length links; the chain has half-length links at both ends."""
    damping: float = 0.02
    """Joint damping (N m s / rad) of every rod joint."""
    rest_curvature: float = 0.0
    """Curvature (1/m) of the unloaded rod; 0 is straight (uniform; see
    rest_curvature_profile)."""
    stiffness_profile: list[list[float]] = field(default_factory=list)
    """E I along the rod: [s / L, factor] knots, s / L in [0, 1] non-decreasing (two at one
    s make a step), factors > 0, linear between them, times the E I of youngs_modulus and
    diameter; empty: uniform. docs/RODS.md has a taper and a stiff section."""
    rest_curvature_profile: list[list[float]] = field(default_factory=list)
    """The unloaded rod's curvature along it: [s / L, kappa (1/m)] knots as
    stiffness_profile's; empty: the uniform rest_curvature."""
    yield_stress: float = 0.0
    """Pa; > 0 makes the rod plastic (sim.plastic, core.plasticity): a joint whose moment
    passes the yield moment sigma_y I / c keeps part of its bend; 0: elastic."""
    hardening: float = 0.05
    """A plastic rod's linear hardening: the yield moment grows by this times k per radian
    of plastic rotation."""
    clamp_position: list[float] = field(default_factory=lambda: [0.55, -0.30])
    """Fixed end (x, y) in the world frame."""
    clamp_angle_deg: float = 90.0
    """Direction of the rod's tangent at the fixed end, from world x."""
    height: float = 0.05
    """Height (m) above the world origin of the plane the rod moves in (the table top is below)."""
    grip_mass: float = 0.2
    """Mass of the gripper jaws added to the grasped link (keeps the weld tight)."""
    color: list[float] = field(default_factory=lambda: [0.1, 0.3, 0.95, 1.0])
    """RGBA in [0, 1] of the rod as rendered; must fall inside perception.rod_hsv_lower/upper."""


@dataclass
class RobotConfig:
    """The UR5 and its planar motion interface r = (x, y) or (x, y, yaw)."""

    start: list[float] = field(default_factory=lambda: [0.50, 0.06, 90.0])
    """Start grip pose: x, y of the held end and yaw_deg of its tangent (away from the clamp)."""
    num_commands: int = 2
    """q: 2 moves x, y at fixed yaw; 3 also turns the tool about z."""
    kp: list[float] = field(
        default_factory=lambda: [10000.0, 10000.0, 8000.0, 1500.0, 1500.0, 800.0]
    )
    """Proportional gains (N m / rad) of the UR5's six in-plant PD joint actuators."""
    kd: list[float] = field(default_factory=lambda: [240.0, 240.0, 200.0, 40.0, 40.0, 24.0])
    """Derivative gains (N m s / rad) of the same actuators."""
    reflected_inertia: list[float] = field(default_factory=lambda: [0.4, 0.4, 0.3, 0.1, 0.1, 0.1])
    """Rotor inertia times gear ratio squared (kg m^2) of each joint's drive."""
    max_tool_speed: float = 0.1
    """Cartesian speed limit of differential IK (m/s)."""
    stretch_margin: float = 0.03
    """The grip point stays at least this much closer to the clamp than the rod length."""
    min_clamp_distance: float = 0.10
    """The grip point stays at least this far from the clamp (no collision)."""


@dataclass
class CameraConfig:
    """A static RGB camera above the table looking down (eye-to-hand)."""

    width: int = 640
    """Image width (px)."""
    height: int = 480
    """Image height (px)."""
    fov_y_deg: float = 50.0
    """Vertical field of view (degrees); the servo never reads it (uncalibrated)."""
    position: list[float] = field(default_factory=lambda: [0.45, -0.10, 0.75])
    """x, y, z (m) of the camera in the world frame."""
    rpy_deg: list[float] = field(default_factory=lambda: [180.0, 0.0, 90.0])
    """Roll-pitch-yaw of the camera frame C (z along the optical axis, x right, y down)."""
    rate_hz: float = 30.0
    """Frames per second: the control period T = 1 / rate_hz of every servo system."""
    renderer: str = "vtk"
    """"vtk" works headless everywhere; "gl" is faster but needs an X display; "raster"
    (sim.raster) draws the scene's boxes and cylinders as polygons on the CPU."""
    render_robot: bool = True
    """Render the arm and gripper (grey, outside the rod's and the marker's colour ranges):
    they pass over the rod in some poses. false: the paper's un-occluded view (the
    reproduction's regimes use it)."""
    noise_std: float = 0.0
    """Standard deviation (grey levels) of Gaussian noise added to every camera frame; 0 is
    the renderer's exact image. The noise of a frame is seeded by noise_seed and its time."""
    noise_seed: int = 0
    """Seed of the noise field (sim.camera_noise)."""
    table_as_background: bool = True
    """Draw the table top (which fills the view, flat and evenly lit) as the renderer's
    clear colour: the same image, 2.8 ms a frame faster at 640x480 (12.2 -> 9.4 ms). Only
    when neither the arm nor an occluder is rendered: with the whole arm in view VTK's
    clear colour came out black (Drake 1.51; some subsets of five arm links did it too,
    others not, and no rule was found), so the table is drawn."""
    crop_render: bool = True
    """Render only the window that the rod, the clamp and the marker (with the arm or an
    occluder drawn: the rod and the marker) cover and fill the rest with the background
    (sim.cropped_camera). With the table as the clear colour the same image but for a few
    edge pixels; with the arm or an occluder drawn the window is the full render's
    (everything in it drawn, the arm's links over the rod included) and outside it the
    table's colour: the arm is cut at the window's edge in saved frames. false: every
    frame rendered whole."""


@dataclass
class OccluderConfig:
    """A box above the table that hides what lies under it from the camera (a cable clip,
    a fixture, a hand): rendered only, it never touches the rod or the arm."""

    center: list[float] = field(default_factory=lambda: [0.45, -0.1, 0.1])
    """x, y, z (m) of the box centre in the world frame; its bottom must clear the rod."""
    size: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.02])
    """Edge lengths (m) along its x, y, z."""
    yaw_deg: float = 0.0
    """Turn about the world z axis."""
    color: list[float] = field(default_factory=lambda: [0.45, 0.4, 0.35, 1.0])
    """RGBA in [0, 1]; must fall outside the rod's and the marker's HSV ranges."""


@dataclass
class PerceptionConfig:
    """Centerline extraction (Section IV-A); HSV in OpenCV units (H 0-180, S, V 0-255)."""

    num_points: int = 50
    """N: points sampled along the centerline (eq. 1)."""
    rod_hsv_lower: list[int] = field(default_factory=lambda: [100, 120, 60])
    """Lower HSV bound of the rod colour."""
    rod_hsv_upper: list[int] = field(default_factory=lambda: [130, 255, 255])
    """Upper HSV bound of the rod colour."""
    color: str = "fixed"
    """fixed: the rod_hsv thresholds as given; auto: learned from the first camera frame
    (the rod at robot.start, before any motion) at and around the held end (color_at, or
    next to the marker), as ``rodservo colors`` does; rod_hsv_lower/upper and
    closing_kernel are then replaced by the learned values (a run's scenario.yaml shows
    them)."""
    color_at: list[float] = field(default_factory=list)
    """With color auto: a pixel (u, v) on the rod in the first frame, near its held end;
    empty: the nearest coloured pixel next to the marker."""
    marker_hsv_lower: list[int] = field(default_factory=lambda: [0, 150, 100])
    """Lower HSV bound of the gripper's red fiducial marker (it tells the held end)."""
    marker_hsv_upper: list[int] = field(default_factory=lambda: [10, 255, 255])
    """Upper HSV bound of the marker's colour."""
    opening_kernel: int = 3
    """Side (px) of the morphological opening that removes specks from the mask (1: none)."""
    closing_kernel: int = 1
    """Side (px) of a morphological closing before the opening (1: none): fills a
    highlight's streak outside the thresholds (``rodservo colors`` suggests one)."""
    max_gap: float = 2.9
    """Skeleton pixels within this distance (px) are neighbours (bridges one-pixel gaps)."""
    roi_margin: int = 12
    """Margin (px) around the rod-coloured region of interest found on a 1/4-scale image."""
    sampling: str = "uniform"
    """uniform (equal arc length on the smoothed path) or fps (the paper's farthest point
    sampling of skeleton pixels, 2-3x more frame-to-frame feature jitter)."""
    smoothing: float = 2.0
    """Smoothing (px, Gaussian) of the skeleton path before uniform sampling."""
    refine_ends: bool = True
    """Extend the path's ends to the mask's ends (the skeleton's ends jitter by a pixel)."""
    max_gap_fraction: float = 0.4
    """The widest hidden stretch (a gap between visible pieces, or a hidden end) allowed,
    as a fraction of the rod's length; a frame with a wider one holds no usable rod. A
    third of the rod, plus what the thinning loses at the cut ends and an occluder's
    rounded edges (a 30 % band measures 33-35 %)."""
    min_visible_fraction: float = 0.5
    """A frame showing less of the rod than this fraction holds no usable rod (a lost
    frame: controller.lost_rod_frames of them in a row end the run as lost_rod)."""
    prior_std_px: float = 3.0
    """With part of the rod hidden, the features are fitted to the visible points with the
    previous frame's features, moved by J dr, as a prior: the predicted curve at num_points
    points with this standard deviation (px) ..."""
    point_std_px: float = 0.5
    """... and the visible points with this one (px)."""


@dataclass
class FeatureConfig:
    """Regression features s (Section III-A); see drake_rodservo/features.py."""

    basis: str = "bspline"
    """bspline (default: a cubic B-spline, well conditioned) or the paper's polynomial,
    bezier, nurbs, sinusoidal. The paper's Bernstein-type bases amplify sub-pixel centerline
    jitter about 30x more (||pinv(B)|| 59 against 1.8): see README, "Why B-spline"."""
    order: int = 8
    """n: the basis has n + 1 functions, so s has 2 (n + 1) entries (x and y control points)."""
    weights: list[float] = field(default_factory=list)
    """NURBS weights w_0..w_n; empty means all equal (the paper's 0.327, which cancel)."""
    degree: int = 3
    """Degree m < n of the bspline basis (unused by the other bases)."""
    frequency_scale: float = 1.0
    """Multiplies the sinusoidal basis' arguments (1: as printed in eq. 6; pi: the half-range
    Fourier basis)."""


@dataclass
class EstimatorCommon:
    """Jacobian estimator (Section III-B); J is in pixels per controller motion unit. Each
    kind's own settings are a section named after it (``estimator.ukf.W``), made from the
    kind's class in core.estimators (its fields, defaults, docs and ranges): a kind is
    added in that one module."""

    kind: str = "ukf"
    """ukf (the paper's), lkf (Qian and Su 2002), rls (Hosoda and Asada 1994), broyden (the
    rank-one secant update, the field's model-free default), window (least squares over the
    last motions, after Lagneau et al. 2020) or oracle (the simulated rod's true Jacobian,
    simulation only: the ceiling of a Jacobian-based servo); docs/PEERS.md."""
    initial_covariance: float = 1.0
    """P0 = initial_covariance I; also the floor a recovery inflates the covariance to."""
    min_motion: float = 0.02
    """Updates are skipped for ||dr|| below this (controller units)."""
    min_visible_fraction: float = 0.6
    """Below this visible fraction of the rod a frame's features are mostly the prior: the
    estimator skips the update; above it, the update is weighted by the visible fraction
    (its measurement noise divided by it)."""
    deadzone: float = 0.0
    """Skip updates whose prediction error ||ds - J dr|| is below this (px); 0 = the paper.
    About 7 px with NURBS features stops the estimate drifting near the target."""
    oracle_every: int = 10
    """Frames between evaluations of the true Jacobian (sim.oracle) in a simulated run, for
    the estimate's error in the metrics (0: none); the oracle estimator evaluates every
    frame whatever this says."""
    oracle_step: float = 1.0
    """Central-difference step of the true Jacobian, in controller motion units."""
    initial_jacobian: str = "zeros"
    """zeros, or random (seeded by seed): a J0 that babbling corrects or, without it, not."""
    initial_jacobian_scale: float = 1.0
    """Standard deviation (px per motion unit) of the entries of a random J0."""
    seed: int = 0
    """Seed of a random initial_jacobian."""


def _kind_section(kind: str, cls) -> type:
    """The scenario section of an estimator kind's own settings: a dataclass of the fields
    its class (core.estimators) adds to the common ones, with their defaults."""
    own = [(f.name, f.type, field(default=f.default)) for f in kind_settings(cls)]
    section = dataclasses.make_dataclass(f"{cls.__name__}Settings", own)
    section.__module__ = __name__
    section.__doc__ = (f"The {kind} estimator's own settings (core.estimators.{cls.__name__}"
                       "; the class's docstring says what it does).")  # fmt: skip
    section.estimator_class = cls
    globals()[section.__name__] = section  # a module attribute, as a class written out
    return section


KIND_SECTIONS = {kind: _kind_section(kind, cls) for kind, cls in ESTIMATORS.items()
                 if kind_settings(cls)}  # fmt: skip
"""Estimator kind -> the dataclass of its section (kinds without own settings have none)."""

EstimatorConfig = dataclasses.make_dataclass(
    "EstimatorConfig",
    [(kind, section, field(default_factory=section)) for kind, section in KIND_SECTIONS.items()],
    bases=(EstimatorCommon,),
)
EstimatorConfig.__module__ = __name__
EstimatorConfig.__doc__ = EstimatorCommon.__doc__

MOVED_KEYS = {f"estimator.{kind}_{f.name}": f"estimator.{kind}.{f.name}"
              for kind, section in KIND_SECTIONS.items()
              for f in dataclasses.fields(section)}  # fmt: skip
"""Keys of older scenarios (flat estimator keys such as estimator.ukf_W) -> their names now."""


@dataclass
class BabblingConfig:
    """Small motions around the start pose that initialise the estimator (Remark 2)."""

    steps: int = 48
    """Control steps of babbling; 0 skips it (the paper's fault case 1)."""
    amplitude: float = 0.002
    """Radius (m) of the small circle the grip point babbles along."""
    yaw_amplitude_deg: float = 1.0
    """Yaw babbling amplitude when robot.num_commands is 3."""


@dataclass
class GainConfig:
    """The gain lambda of eq. (30): fixed (fix) or adapted by eq. (33) (ise, iae, jeu)."""

    criterion: str = "trust"
    """fix (lambda stays lambda0), ise, iae or jeu (eq. 40, 43, 35 in eq. 33), or trust
    (this project's, with scaling bound: each frame lambda0 times the smallest lambda whose
    step fits the bound)."""
    lambda0: float = 1.0
    """lambda at the first frame (the paper: 7.2 adapted, 2.8 fixed); with scaling bound, a
    multiple of the lambda at which the first step of eq. (30) just fits the bound."""
    d: float = 1.0
    """Learning rate d of eq. (33); with scaling bound, a multiple of rho / b^2 (rho: the
    mean eigenvalue of J^T J, b: the bound), the rate at which ISE's lambda follows the
    bound down in a linear model."""
    scaling: str = "bound"
    """fixed (lambda0 and d are the values) or bound (they are multiples of values read from
    J and e when the law takes over: lambda0 prevents saturation, d lets lambda track the
    bound; core.gains). The paper's numbers hold only in its units; the rule is unit-free."""
    eps: float = 0.01
    """lambda never drops below eps > 0 (eq. 33)."""
    trust_margin: float = 0.05
    """trust: each approach step aims at (1 - trust_margin) of the bound, so that the step
    keeps clear of the bound (a lambda0 1 % low still fits; 0: exactly at the bound)."""
    w1: float = 0.5
    """JEU's weight of the error (w1 + w2 = 1)."""
    w2: float = 0.5
    """JEU's weight of the motion; its one-step gradient vanishes at lambda = w2 / w1."""


@dataclass
class ControllerConfig:
    """The control law of eq. (30), its bound, and when a run ends."""

    v_max: float = 0.01
    """Velocity bound per planar coordinate (m/s): |dr_i| <= v_max T."""
    v_max_yaw: float = 0.1
    """Velocity bound of the yaw coordinate (rad/s) when robot.num_commands is 3."""
    motion_unit: float = 0.001
    """Metres per unit of the x, y motion dr seen by estimator, gain and control law: with
    millimetres, J^T J is O(1) and the paper's lambda values (2.8, 7.2) are comparable."""
    yaw_unit: float = 0.01
    """Radians per unit of the yaw motion (q = 3). 10 mrad turns the image of the rod about
    as much as 1 mm moves it; with 1 mrad the yaw column of J is 10x smaller than the
    others, lambda damps yaw to a crawl below the estimator's min_motion, and the servo
    settles 8 px from a turned-tool target (measured)."""
    tolerance_px: float = 2.0
    """Converged when the RMS pixel distance of B s to B s* stays below this ..."""
    settle_steps: int = 15
    """... for this many consecutive steps."""
    stall_window: int = 240
    """Stalled when the best error of the last window steps ..."""
    stall_improvement: float = 0.03
    """... improved on the best before it by less than this fraction."""
    max_steps: int = 2400
    """A run ends as max_steps after this many servo steps (babbling not counted)."""
    law: str = "qp"
    """qp: the minimiser of eq. (28) under the bound and the workspace (slides along the
    edge); clip: the paper's eq. (30) clipped per coordinate."""
    hold_steps: int = 60
    """After converging, the servo holds the shape this many steps; the run is converged
    only if the error stays below tolerance_px meanwhile (else it ends as drifted) ..."""
    hold_resumes: int = 2
    """... unless this many holds have not yet ended so: then the hold ends at the frame
    the error leaves the tolerance and the servo goes on (settle, hold again), under the
    stall and max_steps rules. 0: the first such hold ends the run (drifted), as 2 of 30
    far tasks of a benchmark did before this key (docs/RESULTS.md)."""
    stop_on_clip: bool = True
    """End the run when the workspace guard clips a command."""
    diverged_ratio: float = 1.5
    """Diverged when the pixel error grows to this multiple of its value at the start ..."""
    diverged_px: float = 10.0
    """... and by at least this many pixels."""
    lost_rod_frames: int = 30
    """Lost when this many consecutive frames hold no usable rod."""
    frame_age: float = 0.0
    """The latency the servo assumes (core.latency): a frame shows the rod as it was this
    many camera periods before it reached the servo. With arm_lag_s, the law servoes the
    error its commands in flight will leave (e + J in_flight: a Smith predictor) and the
    estimator pairs each ds with the motion the frames show. 0 and 0: off (the paper)."""
    arm_lag_s: float = 0.0
    """... and the arm follows the command with a first-order lag of this time constant (s;
    servoL's lookahead). `benchmark --twin --compensate` sets both from the twin."""
    hidden_weight: float = 0.1
    """Weight, in the control error, of the part of a partial view that was completed from
    the prediction rather than seen (1: the whole completed curve, as a full view; the
    paper's method sees the whole rod). 0.1 turned the yaw class's one failure, a held end
    hidden by the wrist, into a convergence with UKF, LKF and RLS (docs/RESULTS.md)."""


@dataclass
class RecoveryConfig:
    """What the servo does when the error grows (not in the paper): inflate the estimate's
    covariance, drive back to the best pose seen, babble there, resume."""

    max_attempts: int = 2
    """Recoveries per run; 0 turns recovery off (the paper)."""
    error_ratio: float = 1.3
    """A recovery starts when the pixel error grew to this multiple of the best seen ..."""
    error_px: float = 5.0
    """... and by at least this many pixels."""
    covariance_inflation: float = 10.0
    """A recovery sets the estimator's covariance to this times P plus P0."""
    stall_steps: int = 60
    """A recovery also starts when the error has not improved by 3 % for this many steps
    (while above controller.tolerance_px); 0 turns that off."""
    probe_radius: float = 0.02
    """The first stall of a run is met by a compass probe (m): the grip goes this far out
    and back along 8 directions until the error falls by a quarter (the rod snapped to a
    better branch; core.servo); 0 turns probing off (a stall recovers by babbling)."""


@dataclass
class TaskConfig:
    """A target is a grip pose: s* is recorded there, then the servo starts from robot.start."""

    target: list[float] = field(default_factory=lambda: [0.44, -0.02, 90.0])
    """x, y (m) and yaw_deg of the grip pose whose image gives s*."""
    name: str = "default"
    """A label for outputs and reports."""
    target_image: str = ""
    """A photograph of the desired shape taken by the same camera (an image file of the
    camera's size; relative paths from the working directory): s* is extracted from it with
    this scenario's perception and features, and task.target is not driven to (the run's
    true shape error is then unknown); empty: s* is recorded at task.target."""
    atlas: str = ""
    """An atlas file (``rodservo explore``; relative paths from the working directory):
    ``run`` and ``benchmark`` judge the target by it before any motion and guide the
    reachable ones, as ``--atlas`` does (which overrides it); empty: none."""


@dataclass
class PlantConfig:
    """The simulation's time steps (Drake's discrete MultibodyPlant with SAP)."""

    time_step: float = 0.002
    """Plant step (s); the rod's implicit PD stiffness keeps SAP stable up to about 1e-2."""
    diff_ik_time_step: float = 0.01
    """Period (s) of the differential IK integrator that turns grip poses into joint targets."""
    retries: int = 3
    """A failed plant step (SAP did not converge) is retried this many times per run, each
    over the rest of its interval with the step divided by retry_factor; then the run ends
    as simulation_failed."""
    retry_factor: int = 4
    """The retry's plant step is time_step / retry_factor."""


@dataclass
class TwinConfig:
    """The rig's latency in the simulation (sim.twin; ``benchmark --twin`` turns it on)."""

    enabled: bool = False
    """Off: the ideal simulation (the newest frame, the arm on the command)."""
    frame_delay: list[int] = field(default_factory=lambda: [1, 3])
    """Frames arrive this many camera periods old (each frame's drawn from the range; a
    Logitech C270 through OpenCV: 1-3), never older than the last one delivered."""
    command_lag_s: float = 0.1
    """Time constant (s) of the arm's first-order lag behind the command (servoL's
    lookahead)."""
    command_rate_hz: float = 125.0
    """The robot's command rate (CB3: 125 Hz): the lag is updated at it."""
    seed: int = 0
    """Seed of the frames' delays."""


@dataclass
class HardwareConfig:
    """The real rig (``rodservo run --hardware``, docs/HARDWARE.md): a UR arm through ur_rtde
    and a camera through OpenCV. Unused in simulation."""

    robot_host: str = ""
    """The robot controller's address (ur_rtde's hostname); required on the rig."""
    camera: str = "0"
    """The camera: a device index ("0"), a video file (played at its own rate, standing in
    for the camera) or a URL."""
    mode: str = "servoL"
    """How the arm is driven: ``servoL`` (each period the pose, the robot's own tracking
    with lookahead_s and servo_gain) or ``speedL`` (each period a TCP velocity toward the
    commanded pose: speed_gain times the pose error, at most max_speed_m_s)."""
    rate_hz: float = 125.0
    """servoL/speedL commands per second (CB3: 125, e-Series up to 500)."""
    lookahead_s: float = 0.1
    """servoL's lookahead time (0.03-0.2 s: smoother, and about that much lag)."""
    servo_gain: float = 300.0
    """servoL's proportional gain (100-2000)."""
    speed_gain: float = 5.0
    """speedL: 1/s, the velocity toward the commanded pose per unit of pose error."""
    max_speed_m_s: float = 0.05
    """speedL: the largest TCP speed commanded (m/s); the yaw rate is at most 1 rad/s."""
    base_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """x, y (m) and yaw (deg) of the robot's base frame (ur_rtde's, the DH base) in the
    world frame of the scenario's poses."""
    tool_height: float = 0.2
    """z (m) of the tool in the base frame: every command keeps it (a planar task)."""
    tool_rotation: list[float] = field(default_factory=lambda: [3.14159265, 0.0, 0.0])
    """The tool's orientation at yaw 0 as a rotation vector (rad) in the base frame; a
    command's yaw turns it about the base's z."""
    workspace: list[float] = field(default_factory=lambda: [0.30, 0.70, -0.30, 0.30])
    """x_min, x_max, y_min, y_max (m, world): a command outside is never sent."""
    max_step_m: float = 0.002
    """A command may move the tool at most this far from the previous one (m)."""
    max_step_deg: float = 2.0
    """A command may turn the tool at most this far from the previous one (deg; q = 3)."""
    start_tolerance_m: float = 0.005
    """The TCP must stand within this of robot.start's position in all three coordinates
    (x, y, and z at tool_height) to begin: the run is refused otherwise, no motion made."""
    approach_speed_m_s: float = 0.02
    """`run --hardware --approach`: the TCP speed (m/s) of the straight moveL that brings
    an arm standing elsewhere to robot.start before the servo (after a confirmation)."""
    start_tolerance_deg: float = 2.0
    """... and its orientation within this angle of the start's (tool_rotation turned by
    robot.start's yaw)."""
    stale_command_s: float = 0.5
    """No new command for this long: the streaming stops the arm (a watchdog)."""
    camera_settle_s: float = 1.0
    """A camera device's auto exposure and white balance are locked this long after it
    opened (the colour thresholds were learned under fixed light)."""
    camera_lock_exposure: bool = True
    """Lock them (false: leave the device's automatic control on)."""
    camera_timeout_s: float = 2.0
    """No new frame for this long: the run ends (lost camera)."""


@dataclass
class Scenario:
    """A whole run. This docstring and the dataclasses above define the YAML format: one
    section per field below, each key of a section documented where it is defined."""

    rod: RodConfig = field(default_factory=RodConfig)
    """The elastic rod (RodConfig)."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    """The UR5, its start pose and its motion interface (RobotConfig)."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    """The static camera (CameraConfig)."""
    plant: PlantConfig = field(default_factory=PlantConfig)
    """The simulation's time steps (PlantConfig)."""
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    """Centerline extraction (PerceptionConfig)."""
    features: FeatureConfig = field(default_factory=FeatureConfig)
    """The regression features (FeatureConfig)."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    """The Jacobian estimator (EstimatorConfig)."""
    babbling: BabblingConfig = field(default_factory=BabblingConfig)
    """The initial babbling of Remark 2 (BabblingConfig)."""
    gain: GainConfig = field(default_factory=GainConfig)
    """The gain lambda and its adaptation (GainConfig)."""
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    """The control law, its bound and the end rules (ControllerConfig)."""
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    """Recovery and the compass probe, beyond the paper (RecoveryConfig)."""
    task: TaskConfig = field(default_factory=TaskConfig)
    """The target grip pose (TaskConfig)."""
    occluders: list[OccluderConfig] = field(default_factory=list)
    """Boxes above the table that hide parts of the rod from the camera (none by default)."""
    twin: TwinConfig = field(default_factory=TwinConfig)
    """The rig's latency in the simulation (TwinConfig), off by default."""
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    """The real rig (HardwareConfig); unused in simulation."""


def _cut(text: str, limit: int = 400) -> str:
    return text if len(text) <= limit else text[:limit] + " ..."


def _convert(tp, value, path: str):
    """Convert a YAML value to type tp, raising ScenarioError naming `path`."""
    if dataclasses.is_dataclass(tp):
        return _from_dict(tp, value, path)
    origin = typing.get_origin(tp)
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"{path}: expected a list, got {_quote(value)}")
        return [_convert(item_tp, v, f"{path}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: expected true or false, got {_quote(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected an integer, got {_quote(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {_quote(value)}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ScenarioError(f"{path}: must be finite, got {_quote(value)}")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {_quote(value)}")
        return value
    raise TypeError(f"unsupported scenario field type {tp} at {path}")  # a bug, not bad input


def _from_dict(cls, data, path: str = ""):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{path or 'scenario'}: expected a mapping, got {_quote(data)}")
    prefix = f"{path}." if path else ""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        moved = MOVED_KEYS.get(f"{prefix}{key}")
        if moved is not None:
            raise ScenarioError(f"{prefix}{key}: this key has moved: write {moved} (a section "
                                "per estimator kind; docs/CONFIG.md, Migration)")  # fmt: skip
        if key not in names:
            same_case = [n for n in names if n.lower() == str(key).lower()]
            close = same_case or difflib.get_close_matches(str(key)[:80], names, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ScenarioError(f"{prefix}{str(key)[:80]}: unknown key{hint}; known keys: "
                                f"{', '.join(names)}")  # fmt: skip
    return cls(**{k: _convert(hints[k], v, f"{prefix}{k}") for k, v in data.items()})


def parse_scenario(path: str | Path | None = None, text: str | None = None) -> Scenario:
    """Parse a scenario from a YAML file (default: the default scenario) or text; unknown
    keys and wrong types raise ScenarioError. ``config.build.load_scenario`` also validates."""
    if text is None:
        path = Path(path) if path is not None else DEFAULT_SCENARIO
        if path.is_dir():
            raise ScenarioError(f"scenario {path}: is a directory, not a YAML file")
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {path}")
        raw = path.read_bytes()
        if len(raw) > 1_000_000:
            raise ScenarioError(f"scenario {path}: {len(raw)} bytes is no scenario (max 1 MB)")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ScenarioError(
                f"scenario {path}: not a UTF-8 text file (byte {e.start}: {raw[e.start]:#04x})"
            ) from e
        if "\x00" in text:
            raise ScenarioError(f"scenario {path}: not a text file (it holds NUL bytes)")
    where = f"scenario {path}" if path is not None else "scenario"
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{where} is not valid YAML: {_cut(str(e))}") from e
    except (ValueError, OverflowError, RecursionError) as e:  # e.g. a 5000-digit integer
        raise ScenarioError(f"{where}: a value YAML cannot read: {_cut(str(e))}") from e
    return _from_dict(Scenario, data)


MAX_DEPTH = 16  # nesting of a scenario's YAML (it needs 3)


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader for scenarios: a key twice in a mapping, an anchor or alias (& *: an
    alias bomb expands without bound), or nesting deeper than MAX_DEPTH are refused by
    name; numbers are read as YAML 1.2 reads them (1e-3 is a number, not a string); merge
    keys (<<: {...}) are accepted."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.events.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"aliases (*{event.anchor}) are not allowed in a scenario; write "
                "the value out", event.start_mark)  # fmt: skip
        event = self.peek_event()
        if getattr(event, "anchor", None):
            raise yaml.composer.ComposerError(
                None, None, f"anchors (&{event.anchor}) are not allowed in a scenario",
                event.start_mark)  # fmt: skip
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {MAX_DEPTH} levels", event.start_mark
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # merged keys may be overridden by explicit ones
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, f"a key must be a name, got {_quote(key)}", key_node.start_mark
                ) from None
            if duplicate:
                line = key_node.start_mark.line + 1
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (line {line}; first on line "
                    f"{seen[key]})", key_node.start_mark
                )  # fmt: skip
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


# Plain scalars are resolved as YAML 1.2's core schema does, not as PyYAML's YAML 1.1:
# booleans are true and false only (yes, no, on, off stay strings, so a bool key given one
# is refused by name), integers are decimal, 0o octal or 0x hexadecimal (no 1:30 read as
# the sexagesimal 90, no 0777 as octal 511, no 1_000), floats as 1.2 writes them (1e-3).
_CORE_TAGS = {"tag:yaml.org,2002:bool", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"}
_UniqueKeyLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in _CORE_TAGS]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
for _tag, _pattern, _first in (
    ("tag:yaml.org,2002:bool", r"^(?:true|True|TRUE|false|False|FALSE)$", "tTfF"),
    ("tag:yaml.org,2002:int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", "-+0123456789"),
    ("tag:yaml.org,2002:float",
     r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
     r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$", "-+0123456789."),
):  # fmt: skip
    _UniqueKeyLoader.add_implicit_resolver(_tag, re.compile(_pattern), list(_first))


def _construct_core_int(loader, node) -> int:
    """An integer of YAML 1.2's core schema: decimal (a leading 0 is no octal), 0o, 0x."""
    text = loader.construct_scalar(node)
    if text.startswith(("0o", "0x")):
        return int(text[2:], 8 if text[1] == "o" else 16)
    return int(text, 10)


_UniqueKeyLoader.add_constructor("tag:yaml.org,2002:int", _construct_core_int)


def _quote(value, limit: int = 80) -> str:
    """repr(value), cut to its first `limit` characters."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def dump_scenario(s: Scenario) -> str:
    """The scenario as YAML text that load_scenario reads back to an equal Scenario."""
    return yaml.safe_dump(dataclasses.asdict(s), sort_keys=False, default_flow_style=None)
