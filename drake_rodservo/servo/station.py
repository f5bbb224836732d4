"""What the servo needs of a station: a Diagram behind named ports, its faults, its stop.

A station is the world the servo acts on and sees: the simulated scene (sim.station), the
rig (hw.station) or a recording (hw.replay). Its Diagram has input ``command`` (the grip
command r, metres and radians) and outputs ``color_image`` (an ImageRgba8U) and
``command_clipped`` (1: the workspace guard clipped the command), and may have
``gripper_pose``, ``true_centerline`` and ``true_jacobian`` (logged where present; the
last feeds an estimator that asks for the truth). ``Station`` is the base: a station
without faults whose frames are advanced by the Simulator as they come.
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.systems.framework import Diagram


class StationError(RuntimeError):
    """A station that cannot go on (a simulation's solver failed, say): the frame runner
    ends the run with ``end_reason`` and this message."""

    end_reason = "station_failed"


REQUIRED_PORTS = {"inputs": ("command",), "outputs": ("color_image", "command_clipped")}


class PlainAdvance:
    """Advance a Simulator to a time, nothing retried (``used`` stays 0)."""

    used, events = 0, ()

    def advance(self, simulator, time: float, what: str) -> None:
        simulator.AdvanceTo(time)


@dataclass
class Station:
    """A Diagram with the station's ports (the module docstring), and its hooks for the
    frame runner (run.servo): ``fault``, ``advancer``, ``prepare`` and ``stop``."""

    diagram: Diagram

    def __post_init__(self):
        missing = [f"input {n}" for n in REQUIRED_PORTS["inputs"]
                   if not self.diagram.HasInputPort(n)] + [
            f"output {n}" for n in REQUIRED_PORTS["outputs"]
            if not self.diagram.HasOutputPort(n)]  # fmt: skip
        if missing:
            raise ValueError(f"station {self.diagram.get_name()}: no {', '.join(missing)} "
                             "(a station's ports: servo.station)")  # fmt: skip

    @property
    def fault(self) -> tuple[str, str]:
        """(fault, message) of the station's first fault; ('none', '') while none."""
        return "none", ""

    def advancer(self, rebuild):
        """What advances the loop frame by frame (``advance(simulator, t, what)``, ``used``,
        ``events``); `rebuild(s)`: the loop's Diagram for scenario s, for a station that
        rebuilds on a failure (the simulation's finer-step retry)."""
        return PlainAdvance()

    def prepare(self, simulator) -> None:
        """Set up the loop's Simulator before its first frame (the rig: real time)."""

    def stop(self) -> None:
        """Stop what the station drives; called on every way out of a run."""
