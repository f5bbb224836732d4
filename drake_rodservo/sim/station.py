"""The simulated station: the scene (plant, rod, camera) and the truth only a simulation has.

``make_sim_station(s, meshcat)`` returns a ``SimStation`` whose Diagram, named
rodservo_station, has the ports the servo uses of any station (``servo.loop``): input
``command``; outputs ``color_image``, ``command_clipped`` and ``gripper_pose``; and the
simulation's own: ``true_centerline`` (the plant's rod) and, where the scenario asks for
the true Jacobian (the oracle estimator, or ``estimator.oracle_every > 0``),
``true_jacobian`` (sim.oracle.TrueJacobian on the true centerline). The scene and the
oracle are reached through the station (``station.scene``, ``station.oracle``), never
through the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.systems.framework import DiagramBuilder

from drake_rodservo.config.build import oracle_frames
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.servo.station import Station
from drake_rodservo.sim.motion import FinerStepRetry
from drake_rodservo.sim.oracle import TrueJacobian
from drake_rodservo.sim.scene import Scene, build_scene


@dataclass
class SimStation(Station):
    """The simulated station of scenario `scenario` (see the module docstring); it has no
    fault (a simulation's failures are raised: sim.motion.SimulationError)."""

    scenario: Scenario = None
    scene: Scene = None
    oracle: TrueJacobian | None = None  # the true Jacobian, where the scenario asks for it

    def advancer(self, rebuild):
        """How the frame runner advances the loop: a failed plant step retried with a finer
        one (sim.motion.FinerStepRetry); `rebuild(s)`: the loop's Diagram for scenario s."""
        return FinerStepRetry(self.scenario, rebuild)


def make_sim_station(s: Scenario, meshcat=None) -> SimStation:
    """The simulated station of scenario s (its camera on; `meshcat`: draw the scene)."""
    scene = build_scene(s, with_camera=True, meshcat=meshcat)
    builder = DiagramBuilder()
    world = builder.AddSystem(scene.diagram)
    builder.ExportInput(world.GetInputPort("command"), "command")
    for name in ("color_image", "command_clipped", "gripper_pose", "true_centerline"):
        builder.ExportOutput(world.GetOutputPort(name), name)
    oracle = None
    if oracle_frames(s) > 0:
        oracle = builder.AddSystem(TrueJacobian.from_scenario(s))
        builder.Connect(world.GetOutputPort("true_centerline"), oracle.centerline_port)
        builder.ExportOutput(oracle.GetOutputPort("true_jacobian"), "true_jacobian")
    diagram = builder.Build()
    diagram.set_name("rodservo_station")
    return SimStation(diagram, s, scene, oracle)
