"""A target shape: drive the robot to a grip pose, let the rod settle, keep s* from the image."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drake_rodservo.config.build import feature_basis, perception_params, project_to_image
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.core.perception import PerceptionError, held_end_seed, rgb_frame, rod_colors
from drake_rodservo.core.rod_statics import wrap_angle
from drake_rodservo.core.servo import observe, observe_held
from drake_rodservo.run.threads import single_threaded
from drake_rodservo.sim.motion import RodNotAtRestError, SceneRun, SimulationError
from drake_rodservo.sim.scene import build_scene


@dataclass
class Target:
    grip: np.ndarray  # x, y (m), yaw (rad) of the grip pose that made the shape
    features: np.ndarray  # s*
    centerline: np.ndarray  # (N, 2) pixels
    rho: np.ndarray
    true_centerline: np.ndarray | None  # (M, 2) world metres, for evaluation only; None for
    # a target from an image (task.target_image: no grip pose made it here)
    image: np.ndarray  # RGB frame
    reached: np.ndarray  # x, y (m), yaw (rad) the gripper actually reached
    settled_s: float | None = None  # s held at the grip pose until the rod came to rest


class GripNotReachedError(ValueError):
    """The robot did not reach the grip pose it was sent to; the message says by how much."""


REACH_TOLERANCE_M = 1e-3
REACH_TOLERANCE_DEG = 1.0
RETRY_SPEEDS = (1.0, 0.6, 0.4)  # x the recording speed, tried in turn after a SAP failure


def check_reached(goal, reached) -> None:
    """Raise GripNotReachedError unless reached is within 1 mm and 1 degree of goal."""
    miss_m = float(np.hypot(*(np.asarray(reached[:2]) - np.asarray(goal[:2]))))
    miss_deg = abs(np.degrees(wrap_angle(float(reached[2] - goal[2]))))
    if miss_m > REACH_TOLERANCE_M or miss_deg > REACH_TOLERANCE_DEG:
        raise GripNotReachedError(
            f"the gripper stopped {miss_m * 1e3:.2f} mm and {miss_deg:.2f} deg from the grip "
            f"pose ({goal[0]:.3f}, {goal[1]:.3f}, {np.degrees(goal[2]):.1f} deg); allowed "
            f"{REACH_TOLERANCE_M * 1e3:.0f} mm, {REACH_TOLERANCE_DEG:.0f} deg (robot too slow or "
            "too weak, or the rod too stiff for this pose?)"
        )


_LEARNED: dict[str, tuple] = {}  # scenario text -> learned (lower, upper, closing_kernel)


def with_learned_colors(s: Scenario) -> Scenario:
    """The scenario with ``perception.color: auto`` resolved: the rod's HSV thresholds (and
    closing kernel) learned from the first camera frame, the rod at robot.start before any
    motion, at perception.color_at or next to the marker (``core.perception.rod_colors``);
    `s` itself when its colours are fixed. The same scenario learns the same values (the
    frame is rendered deterministically), once per process. Raises PerceptionError naming
    the key when the frame gives no rod colour there."""
    c = s.perception
    if c.color != "auto":
        return s
    unlearned = copy.deepcopy(s)  # the key leaves out what is learned: a learned scenario
    for name in ("rod_hsv_lower", "rod_hsv_upper", "closing_kernel"):  # finds its values
        setattr(unlearned.perception, name, None)
    key = dump_scenario(unlearned)
    if key not in _LEARNED:
        with single_threaded():
            image = np.array(rgb_frame(SceneRun.start(build_scene(s)).output("color_image")))
        params = perception_params(c)
        try:
            seed = c.color_at if c.color_at else held_end_seed(image[:, :, :3], params)
            colors = rod_colors(image[:, :, :3], seed)
        except PerceptionError as e:
            where = f"at perception.color_at {c.color_at}" if c.color_at else "at the marker"
            raise PerceptionError(f"perception.color auto ({where}, first frame): {e}") from e
        _LEARNED[key] = (list(colors.lower), list(colors.upper), colors.closing_kernel)
    learned = copy.deepcopy(s)
    lower, upper, kernel = _LEARNED[key]
    learned.perception.rod_hsv_lower, learned.perception.rod_hsv_upper = list(lower), list(upper)
    learned.perception.closing_kernel = kernel
    return learned


MAX_TARGET_IMAGE_BYTES = 200_000_000


def _header_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from an image file's header, without decoding it; None if unknown."""
    import warnings

    try:
        from PIL import Image

        limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # the size is ours to
        try:  # judge: PIL's decompression-bomb warning (and its error, past twice its limit)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                with Image.open(path) as image:  # reads the header only
                    return image.size
        finally:
            Image.MAX_IMAGE_PIXELS = limit
    except Exception:  # noqa: BLE001 (not an image PIL knows: OpenCV will say)
        return None


def target_from_image(s: Scenario, path: Path) -> Target:
    """s* from a photograph of the desired shape (task.target_image) taken by the scenario's
    camera: the scenario's perception and features on it, as on a servo frame (no prior:
    the whole rod must be in view). PerceptionError names the file and what is wrong: no
    such file, not an image, another size than the camera's, no usable rod."""
    import cv2

    where = f"task.target_image {path}"
    if not path.is_file():
        raise PerceptionError(f"{where}: no such file" if not path.exists()
                              else f"{where}: not a regular file")  # fmt: skip
    if path.stat().st_size > MAX_TARGET_IMAGE_BYTES:
        raise PerceptionError(f"{where}: {path.stat().st_size} bytes is no camera frame")
    header = _header_size(path)  # read before decoding (a small PNG can be huge decoded)
    if header is not None and header != (s.camera.width, s.camera.height):
        raise PerceptionError(
            f"{where}: {header[0]} x {header[1]} px (its header), the "
            f"camera's frames are {s.camera.width} x {s.camera.height}"
        )
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise PerceptionError(f"{where}: not an image OpenCV can read")
    h, w = bgr.shape[:2]
    if (w, h) != (s.camera.width, s.camera.height):
        camera = f"{s.camera.width} x {s.camera.height} (camera.width, camera.height)"
        raise PerceptionError(f"{where}: {w} x {h} px, the camera's frames are {camera}")
    image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    obs = observe(image, perception_params(s.perception), feature_basis(s.features))
    if not obs.valid:
        raise PerceptionError(f"{where}: holds no usable rod: {obs.message}")
    unknown = np.full(3, np.nan)
    return Target(unknown, obs.features, obs.centerline, obs.rho, None, image, unknown)


def held_end_in_image(s: Scenario, grip) -> tuple[np.ndarray, np.ndarray]:
    """The held end's pixel and the rod's direction there (into the rod, image units) for a
    grip pose (x, y, yaw rad): the held end sits at the grip point at rod.height, the rod
    leaving it against the yaw (the yaw is the held end's tangent, toward the grip)."""
    x, y, yaw = (float(v) for v in grip)
    away = np.array([x - 0.01 * np.cos(yaw), y - 0.01 * np.sin(yaw)])
    uv = project_to_image(s, np.array([[x, y, s.rod.height], [*away, s.rod.height]]))
    return uv[0], uv[1] - uv[0]


def record_target(s: Scenario, grip=None, speed: float = 0.05, settle: float = 1.0) -> Target:
    """Drive from robot.start to a grip pose (default: task.target) and record s* there.

    The tool turns to the target's yaw even when the servo commands only x, y, so a target
    of another yaw is a shape the servo cannot reach (fault case 2). The rod follows the
    motion in the simulation, so the target shape is the one the rod reaches from its start
    shape, kept once the rod is at rest there (``SceneRun.settle_to_rest``, at least
    `settle` s; RodNotAtRestError, a SimulationError, if it never is). Raises
    UnreachableGripError (sim.motion) for a pose the rod does not allow,
    GripNotReachedError when the gripper did not get there (1 mm, 1 degree) and
    PerceptionError when the target image holds no usable rod.

    When Drake's SAP solver fails on the way (SimulationError: the rod snapping through
    faster than the steps resolve), the recording starts again from the start at
    RETRY_SPEEDS x `speed` (the same straight path, slower): of the benchmark's targets of
    seed 0, yaw 23 (of 90 in small, large, yaw) and far 11 (of 12 far) failed at 5 cm/s,
    both recorded at 3 cm/s.
    """
    s = with_learned_colors(s)
    if grip is None and s.task.target_image:
        return target_from_image(s, Path(s.task.target_image))
    x, y, yaw_deg = s.task.target if grip is None else grip
    recorder = copy.deepcopy(s)
    recorder.robot.num_commands = 3
    with single_threaded():  # as in run_servo: same round-off
        moving = None  # a RodNotAtRestError: said after whether the grip got there
        for i, factor in enumerate(RETRY_SPEEDS):
            try:
                run = SceneRun.start(build_scene(recorder))
                run.move_to([x, y, np.radians(yaw_deg)], speed=factor * speed)
                settled = run.settle_to_rest(settle)  # s*: a shape the pose holds
                break
            except RodNotAtRestError as e:  # not the solver's: a slower path would not help
                moving = e
                break
            except SimulationError as e:
                if i + 1 == len(RETRY_SPEEDS):
                    raise SimulationError(f"{e} (recording the target at {factor * speed:.3g} "
                                          f"m/s, after {i} slower tries)") from e  # fmt: skip
        reached = np.array(run.output("gripper_pose"))
        goal = np.array([x, y, np.radians(yaw_deg)])
        check_reached(goal, reached)  # a gripper short of the pose moves the rod on
        if moving is not None:
            raise moving
        image = np.array(rgb_frame(run.output("color_image")))[:, :, :3]
        obs = observe(image, perception_params(s.perception), feature_basis(s.features))
        if not obs.valid and "held end looks hidden" in obs.message:  # the arm over it
            obs = observe_held(image, perception_params(s.perception), feature_basis(s.features),
                               *held_end_in_image(s, [x, y, np.radians(yaw_deg)]))  # fmt: skip
    true = np.asarray(run.output("true_centerline")).reshape(-1, 2)
    if not obs.valid:
        raise PerceptionError(f"the target image holds no usable rod: {obs.message}")
    return Target(goal, obs.features, obs.centerline, obs.rho, true, image, reached, settled)
