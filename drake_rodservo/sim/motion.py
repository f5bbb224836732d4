"""Open-loop gripper motions in the scene: slow straight-line moves and settling.

Used by ``rodservo shape``, by target recording and by the demo. The simulator advances
in small steps while the ``command`` input follows a straight line at a bounded speed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import InitializeParams, Simulator

from drake_rodservo.config.build import start_command, workspace_guard
from drake_rodservo.servo.station import StationError
from drake_rodservo.sim.scene import Scene


class UnreachableGripError(ValueError):
    """A grip pose outside the set the rod and robot allow."""


class SimulationError(StationError):
    """The physics failed (Drake's solver did not converge); the message says where."""

    end_reason = "simulation_failed"


class RodNotAtRestError(SimulationError):
    """The rod still moved after the longest settle (``SceneRun.settle_to_rest``)."""


REST_STEP_S = 0.25  # the rod is at rest when no point of it moved farther than
REST_TOLERANCE_M = 5e-5  # this over the last REST_STEP_S (0.2 mm/s)
MAX_REST_S = 20.0  # the longest settle: a rod still moving then is not at rest


def _step_to(simulator, time: float) -> None:
    simulator.AdvanceTo(time)  # (the one call a test replaces to inject a solver failure)


def advance_to(simulator, time: float, what: str, retry: FinerStepRetry | None = None) -> None:
    """simulator.AdvanceTo(time), its solver failures raised as SimulationError; with
    `retry`, a failure is first retried with a finer plant step (FinerStepRetry)."""
    if retry is not None:
        return retry.advance(simulator, time, what)
    try:
        _step_to(simulator, time)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0]
        t = simulator.get_context().get_time()
        raise SimulationError(
            f"the simulation failed at t = {t:.3f} s while {what}: {first} (a pose the arm or "
            "the rod reaches only through a violent or singular motion?)"
        ) from e


class FinerStepRetry:
    """A failed plant step retried with a finer one (SAP does not converge when a step
    is too long for the motion it meets; Drake's pydrake exposes no SAP tolerances to
    loosen instead): the Context, as it stands after the last step that succeeded, is
    copied into the same Diagram built with plant.time_step / plant.retry_factor (built
    once, on the first failure), which advances over the rest of the interval; its state
    is copied back and the run goes on with the plant's own step. At most plant.retries
    per run; ``used`` counts them and ``events`` says when. A retry that fails too, or a
    failure past the budget, raises SimulationError with the count.

    `build(s)`: the Diagram of scenario s with the failing one's structure (the same
    systems: a closed loop's or a scene's ``rebuild``)."""

    def __init__(self, s, build):
        self.s, self._build = s, build
        self.retries, self.factor = int(s.plant.retries), int(s.plant.retry_factor)
        self.used, self.events = 0, []
        self._fine = None

    @property
    def fine_step(self) -> float:
        return self.s.plant.time_step / self.factor

    def advance(self, simulator, time: float, what: str) -> None:
        try:
            advance_to(simulator, time, what)
        except SimulationError as e:
            if self.used >= self.retries or self._build is None:
                raise SimulationError(f"{e} [after {self.used} of plant.retries = {self.retries} "
                                      "retries with a finer plant step]") from e  # fmt: skip
            self.used += 1
            self.events.append((simulator.get_context().get_time(), str(e)))
            self._retry(simulator, time, what)

    def _retry(self, simulator, time: float, what: str) -> None:
        context = simulator.get_mutable_context()
        if self._fine is None:
            s = copy.deepcopy(self.s)
            s.plant.time_step = self.fine_step
            self._fine = self._build(s)
        diagram = simulator.get_system()
        fine_context = self._fine.CreateDefaultContext()
        copy_state(diagram, context, self._fine, fine_context)
        for i in range(diagram.num_input_ports()):  # the fixed inputs (target, command)
            port = diagram.get_input_port(i)
            if port.HasValue(context):
                self._fine.get_input_port(i).FixValue(fine_context, port.Eval(context))
        fine = Simulator(self._fine, fine_context)
        fine.Initialize(InitializeParams(suppress_initialization_events=True))
        advance_to(fine, time, f"{what}, retried with a plant step of {self.fine_step:g} s")
        copy_state(self._fine, fine_context, diagram, context)
        # the run's own simulator from there: its events at `time` (a frame's logs) now
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))


def copy_state(source, source_context, target, target_context) -> None:
    """Time, state and parameters of one Diagram's Context into another's built the same
    way (systems paired in the order they were added, recursively), but SceneGraph's: its
    state names the geometry of its own diagram, which the target's SceneGraph holds, and
    of a MultibodyPlant its discrete state alone (q, v; the same by build otherwise)."""
    from pydrake.geometry import SceneGraph
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.framework import Diagram

    target_context.SetTime(source_context.get_time())

    def pair(a, b):
        if isinstance(a, SceneGraph):
            return
        if isinstance(a, Diagram):
            for x, y in zip(a.GetSystems(), b.GetSystems(), strict=True):
                if type(x) is not type(y):
                    raise TypeError(f"copy_state: {x.get_name()} is a {type(x).__name__}, its "
                                    f"pair a {type(y).__name__}: not the same diagram")  # fmt: skip
                pair(x, y)
            return
        into = b.GetMyMutableContextFromRoot(target_context)
        out_of = a.GetMyContextFromRoot(source_context)
        if isinstance(a, MultibodyPlant):  # q, v alone: its other state and its parameters
            for i in range(out_of.num_discrete_state_groups()):  # name geometry too
                into.SetDiscreteState(i, out_of.get_discrete_state(i).get_value())
            return
        into.SetStateAndParametersFrom(out_of)

    pair(source, target)


@dataclass
class SceneRun:
    """A scene with its simulator and context; the command is the context's fixed input."""

    scene: Scene
    simulator: Simulator
    retry: FinerStepRetry | None = field(default=None)

    @staticmethod
    def start(scene: Scene) -> SceneRun:
        context = scene.diagram.CreateDefaultContext()
        scene.set_start_state(context)
        r0 = start_command(scene.scenario)
        scene.diagram.GetInputPort("command").FixValue(context, r0)
        simulator = Simulator(scene.diagram, context)
        simulator.Initialize()
        return SceneRun(scene, simulator, FinerStepRetry(scene.scenario, scene.rebuild))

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
        self._advance_until(self.time + duration)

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

    def settle_to_rest(self, duration: float = 1.0, tolerance_m: float = REST_TOLERANCE_M,
                       max_duration: float = MAX_REST_S) -> float:  # fmt: skip
        """Hold the command `duration` s and on, in REST_STEP_S steps, until no point of the
        rod's true centerline moved farther than `tolerance_m` over the last step (the last
        step of `duration` counts: a rod at rest by then is held exactly `duration`).
        Returns the seconds held. Near a fold the rod's slowest mode takes seconds to die
        out (seed 13's far 18 still moved 10 mm after 1 s, 36 mm in all): a shape kept
        before is one no grip pose holds. Raises RodNotAtRestError when the rod still
        moves after `max_duration` s."""
        t0 = self.time
        t_end = t0 + max(duration, REST_STEP_S)

        def shape():
            return np.asarray(self.output("true_centerline"), dtype=float).reshape(-1, 2)

        self._advance_until(t_end - REST_STEP_S)
        before = shape()
        self._advance_until(t_end)
        now = shape()
        while (moved := float(np.linalg.norm(now - before, axis=1).max())) > tolerance_m:
            if self.time - t0 >= max_duration:
                raise RodNotAtRestError(
                    f"the rod still moves {1e3 * moved:.2f} mm per {REST_STEP_S} s after "
                    f"{self.time - t0:.1f} s at the grip pose {self.command.round(4)} (more "
                    f"than {1e3 * tolerance_m:.2f} mm): it does not come to rest there"
                )
            before = now
            self._advance_until(self.time + REST_STEP_S)
            now = shape()
        return self.time - t0

    def _advance_until(self, time: float) -> None:
        advance_to(self.simulator, time, f"commanding the grip pose {self.command.round(4)}",
                   self.retry)  # fmt: skip


def check_reachable(scene: Scene, r: np.ndarray) -> None:
    """Raise UnreachableGripError if the workspace guard would move r."""
    if not np.isfinite(r).all():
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
