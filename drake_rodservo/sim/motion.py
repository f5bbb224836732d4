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
        self.simulator.AdvanceTo(self.time + duration)

    def move_to(self, r_goal, speed: float = 0.05, step: float = 0.02, on_step=None) -> None:
        """Move the command along a straight line to r_goal at `speed` (m/s, rad/s)."""
        r_goal = np.asarray(r_goal, dtype=float)
        check_reachable(self.scene, r_goal)
        r0 = self.command.copy()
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
