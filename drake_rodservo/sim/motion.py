"""Open-loop gripper motions in the scene: slow straight-line moves and settling.

Used by ``rodservo shape``, by target recording and by the demo. The simulator advances
in small steps while the ``command`` input follows a straight line at a bounded speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_rodservo.config.build import start_command, workspace_guard
from drake_rodservo.sim.scene import Scene


class UnreachableGripError(ValueError):
    """A grip pose outside the set the rod and robot allow."""


class SimulationError(RuntimeError):
    """The physics failed (Drake's solver did not converge); the message says where."""


def advance_to(simulator, time: float, what: str) -> None:
    """simulator.AdvanceTo(time), its solver failures raised as SimulationError."""
    try:
        simulator.AdvanceTo(time)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0]
        t = simulator.get_context().get_time()
        raise SimulationError(
            f"the simulation failed at t = {t:.3f} s while {what}: {first} (a pose the arm or "
            "the rod reaches only through a violent or singular motion?)"
        ) from e


@dataclass
class SceneRun:
    """A scene with its simulator and context; the command is the context's fixed input."""

    scene: Scene
    simulator: Simulator

    @staticmethod
    def start(scene: Scene) -> SceneRun:
        context = scene.diagram.CreateDefaultContext()
        scene.set_start_state(context)
        r0 = start_command(scene.scenario)
        scene.diagram.GetInputPort("command").FixValue(context, r0)
        simulator = Simulator(scene.diagram, context)
        simulator.Initialize()
        return SceneRun(scene, simulator)

    @property
    def context(self):
        return self.simulator.get_mutable_context()

    @property
    def time(self) -> float:
        return self.context.get_time()

    @property
    def command(self) -> np.ndarray:
        """The grip command r the scene's ``command`` input holds now."""
        return np.array(self.scene.diagram.GetInputPort("command").Eval(self.context))

    def output(self, name: str):
        return self.scene.diagram.GetOutputPort(name).Eval(self.context)

    def set_command(self, r: np.ndarray) -> None:
        self.scene.diagram.GetInputPort("command").FixValue(self.context, np.asarray(r, float))

    def advance(self, duration: float) -> None:
        r = self.command
        advance_to(self.simulator, self.time + duration, f"commanding the grip pose {r.round(4)}")

    def move_to(self, r_goal, speed: float = 0.05, step: float = 0.02, on_step=None) -> None:
        """Move the command along a straight line to r_goal at `speed` (m/s, rad/s)."""
        r_goal = np.asarray(r_goal, dtype=float)
        check_reachable(self.scene, r_goal)
        r0 = self.command.copy()
        check_arm_reach(self.scene, r0, r_goal)
        n = max(1, int(np.ceil(np.max(np.abs(r_goal - r0)) / (speed * step))))
        for i in range(1, n + 1):
            self.set_command(r0 + (r_goal - r0) * i / n)
            self.advance(step)
            if on_step is not None:
                on_step(self)

    def settle(self, duration: float = 1.0) -> None:
        self.advance(duration)


def check_reachable(scene: Scene, r: np.ndarray) -> None:
    """Raise UnreachableGripError if the workspace guard would move r."""
    if not np.all(np.isfinite(r)):
        raise UnreachableGripError(f"grip pose {r} is not finite")
    guard = workspace_guard(scene.scenario)
    if not guard.allows(r):
        dist = float(np.hypot(*(np.asarray(r[:2]) - guard.clamp_xy)))
        raise UnreachableGripError(
            f"grip pose ({r[0]:.3f}, {r[1]:.3f}) is {dist:.3f} m from the clamp; the rod allows "
            f"{guard.min_distance:.3f} m to {guard.max_distance:.3f} m "
            "(rod.length - robot.stretch_margin, robot.min_clamp_distance)"
        )


def check_arm_reach(scene: Scene, r_from: np.ndarray, r_to: np.ndarray, step: float = 0.01):
    """Raise UnreachableGripError unless the UR5 can follow the straight grip path: inverse
    kinematics converges every `step` metres (and 2 degrees of yaw) along it, without a
    jump of the joints."""
    from drake_rodservo.sim.scene import X_W_grip, solve_ur5_ik

    s = scene.scenario
    turn = abs(float(r_to[2] - r_from[2])) if len(r_to) == 3 and len(r_from) == 3 else 0.0
    n = max(1, int(np.ceil(np.linalg.norm(np.asarray(r_to[:2]) - r_from[:2]) / step)),
            int(np.ceil(turn / np.radians(2.0))))  # fmt: skip
    q = None
    for i in range(n + 1):
        r = r_from + (np.asarray(r_to) - r_from) * i / n
        try:
            q_next = solve_ur5_ik(scene.controller_plant, X_W_grip(s, r), q0=q)
        except ValueError as e:
            raise UnreachableGripError(
                f"the UR5 cannot reach the grip pose ({r[0]:.3f}, {r[1]:.3f}) on the way to "
                f"({r_to[0]:.3f}, {r_to[1]:.3f}): {e}"
            ) from e
        if q is not None and np.max(np.abs(q_next - q)) > 0.5:
            raise UnreachableGripError(
                f"the UR5 would swing its joints by {np.max(np.abs(q_next - q)):.2f} rad near "
                f"({r[0]:.3f}, {r[1]:.3f}) on the way to ({r_to[0]:.3f}, {r_to[1]:.3f}): a "
                "singular or out-of-reach path"
            )
        q = q_next
