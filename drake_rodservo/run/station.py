"""One station factory for the simulation and the rig: the same named ports either way.

``make_station(s)`` is the simulated station (sim.station: the scene, and the truth only
a simulation has); ``make_station(s, hardware=(control, receive))`` the rig's
(hw.station: ur_rtde's RTDEControlInterface and RTDEReceiveInterface, or objects with
their methods). Either is a ``servo.station.Station``: input ``command``, outputs
``color_image``, ``command_clipped``, ``gripper_pose``; the loop around it is
``servo.loop.build_closed_loop(s, station, systems)``.
"""

from __future__ import annotations

from drake_rodservo.config.scenario import Scenario
from drake_rodservo.hw.station import build_hardware_station
from drake_rodservo.servo.station import Station
from drake_rodservo.sim.station import make_sim_station


def make_station(s: Scenario, meshcat=None, hardware: tuple | None = None,
                 realtime: float = 1.0, camera=None) -> Station:  # fmt: skip
    """The station of scenario s: simulated (`meshcat`: draw it), or the rig where
    `hardware` is (control, receive), run at `realtime` times real time (`camera`: an
    opened hw.camera.VideoCamera, default opened here)."""
    if hardware is None:
        return make_sim_station(s, meshcat)
    control, receive = hardware
    return build_hardware_station(s, control, receive, realtime, camera)
