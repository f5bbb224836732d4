"""The real rig's frames and command checks, without pydrake (docs/HARDWARE.md).

A servo command r = (x, y) or (x, y, yaw) is a grip pose in the world frame of the
scenario (metres, radians). The arm takes TCP poses [x, y, z, rx, ry, rz] (a rotation
vector) in its base frame B (ur_rtde's: the DH base), placed at (x_B, y_B, yaw_B) in the
world. The task is planar: every pose keeps the tool at ``tool_height`` and at the
orientation ``tool_rotation`` turned about z by the command's yaw (relative to the
start's). ``check_command`` refuses, before anything is sent, a command outside the
workspace box, farther than ``max_step_m`` from the previous one or turned more than
``max_step_rad`` from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


class RigError(ValueError):
    """The rig cannot start or go on (no camera, the arm away from robot.start); the
    message says why."""


@dataclass(frozen=True)
class RigFrames:
    base_pose: tuple[float, float, float]  # x, y (m), yaw (rad) of B in the world
    tool_height: float  # z (m) of the tool in B
    tool_rotation: tuple[float, float, float]  # rotation vector of the tool at yaw 0, in B
    start_yaw: float  # rad: the command yaw at which the tool has tool_rotation

    def to_base(self, r: np.ndarray) -> list[float]:
        """The TCP pose in B of a world command r (x, y[, yaw])."""
        xb, yb, yawb = self.base_pose
        c, s = math.cos(yawb), math.sin(yawb)
        dx, dy = r[0] - xb, r[1] - yb
        turn = (r[2] if len(r) > 2 else self.start_yaw) - self.start_yaw
        rot = Rotation.from_rotvec([0.0, 0.0, turn]) * Rotation.from_rotvec(self.tool_rotation)
        return [c * dx + s * dy, -s * dx + c * dy, self.tool_height, *rot.as_rotvec()]

    def to_world(self, pose) -> np.ndarray:
        """(x, y, yaw) in the world of a TCP pose in B (yaw: the command's convention)."""
        xb, yb, yawb = self.base_pose
        c, s = math.cos(yawb), math.sin(yawb)
        x, y = pose[0], pose[1]
        rel = Rotation.from_rotvec(pose[3:6]) * Rotation.from_rotvec(self.tool_rotation).inv()
        turn = rel.as_rotvec()[2]
        return np.array([xb + c * x - s * y, yb + s * x + c * y, self.start_yaw + turn])


def pose_offset(tcp, goal) -> tuple[np.ndarray, float]:
    """(miss, turn): a TCP pose's position offset from a goal pose (m, 3) and its turn from
    it (degrees); both poses [x, y, z, rx, ry, rz] in one frame."""
    tcp, goal = np.asarray(tcp, dtype=float), np.asarray(goal, dtype=float)
    turn = (Rotation.from_rotvec(tcp[3:6]) * Rotation.from_rotvec(goal[3:6]).inv()).magnitude()
    return tcp[:3] - goal[:3], math.degrees(turn)


def start_offset(frames: RigFrames, start, tcp) -> tuple[np.ndarray, np.ndarray, float]:
    """(goal, miss, turn): robot.start (x, y, yaw in degrees, as the scenario gives it) as
    a TCP pose in B, and the measured TCP's offset from it (``pose_offset``)."""
    x, y, yaw_deg = start
    goal = np.array(frames.to_base(np.array([x, y, math.radians(yaw_deg)])))
    return (goal, *pose_offset(tcp, goal))


@dataclass(frozen=True)
class CommandLimits:
    workspace: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (m, world)
    max_step_m: float  # largest move between two commands (m)
    max_step_rad: float = math.radians(2.0)  # largest turn between two commands (q = 3)


def check_command(limits: CommandLimits, previous, r) -> str | None:
    """Why the command r may not be sent (None: it may): not finite, outside the workspace
        box, farther than max_step_m from `previous` (None: the first) or, with a yaw, turned
    more than max_step_rad from it."""
    r = np.asarray(r, dtype=float)
    if not np.isfinite(r).all():
        return f"command {r.tolist()} is not finite"
    x0, x1, y0, y1 = limits.workspace
    if not (x0 <= r[0] <= x1 and y0 <= r[1] <= y1):
        return (f"command ({r[0]:.4f}, {r[1]:.4f}) m lies outside the workspace box "
                f"x [{x0}, {x1}], y [{y0}, {y1}] (hardware.workspace)")  # fmt: skip
    if previous is not None:
        step = float(np.hypot(*(r[:2] - np.asarray(previous, dtype=float)[:2])))
        if step > limits.max_step_m:
            return (f"command step {step * 1e3:.2f} mm exceeds {limits.max_step_m * 1e3:.2f} mm "
                    "(hardware.max_step_m)")  # fmt: skip
        if len(r) > 2 and len(previous) > 2:
            turn = abs(float(r[2]) - float(previous[2]))
            if turn > limits.max_step_rad:
                return (f"command turn {math.degrees(turn):.3f} deg exceeds "
                        f"{math.degrees(limits.max_step_rad):.3f} deg "
                        "(hardware.max_step_deg)")  # fmt: skip
    return None
