"""The hardware station: the rig behind the simulated scene's port names.

``build_hardware_station(s, control, receive)`` returns a station (``servo.station``)
whose Diagram, named rodservo_station, has the ports the servo uses of any station: input
``command``; outputs ``color_image``, ``command_clipped`` and ``gripper_pose`` (measured),
plus ``status`` (the fault's index in hw.ur_driver.FAULTS). ``control`` and ``receive``
are ur_rtde's RTDEControlInterface and RTDEReceiveInterface (or fakes with their names).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pydrake.systems.framework import DiagramBuilder

from drake_rodservo.config.build import camera_period
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.rig import CommandLimits, RigFrames
from drake_rodservo.hw.camera import VideoCamera
from drake_rodservo.hw.ur_driver import URDriver, URDriverParams
from drake_rodservo.servo.station import Station


def rig_frames(s: Scenario) -> RigFrames:
    h = s.hardware
    x, y, yaw_deg = h.base_pose
    return RigFrames((x, y, math.radians(yaw_deg)), h.tool_height, tuple(h.tool_rotation),
                     math.radians(s.robot.start[2]))  # fmt: skip


def driver_params(s: Scenario) -> URDriverParams:
    h = s.hardware
    return URDriverParams(
        frames=rig_frames(s),
        limits=CommandLimits(tuple(h.workspace), h.max_step_m, math.radians(h.max_step_deg)),
        num_commands=s.robot.num_commands,
        period=camera_period(s),
        rate_hz=h.rate_hz,
        lookahead_s=h.lookahead_s,
        gain=h.servo_gain,
        stale_command_s=h.stale_command_s,
        mode=h.mode,
        speed_gain=h.speed_gain,
        max_speed=h.max_speed_m_s,
        robot_host=h.robot_host or None,
    )


@dataclass
class HardwareStation(Station):
    """The rig (servo.station's ports); its faults end a run by name, ``stop`` stops the
    arm and the camera, and its loop runs at `realtime` times real time."""

    driver: URDriver = None
    camera: VideoCamera = None
    realtime: float = 1.0

    @property
    def fault(self) -> tuple[str, str]:
        """(fault, message): the arm's first, else the camera's; ('none', '') while none."""
        if self.driver.fault != "none":
            return self.driver.fault, self.driver.fault_message
        if self.camera.fault != "none":
            return "camera_lost", (f"hardware.camera {self.camera.source}: no frame for "
                                   f"{self.camera.timeout_s} s {self.camera.fault_message}"
                                   ).rstrip()  # fmt: skip
        return "none", ""

    def prepare(self, simulator) -> None:
        simulator.set_target_realtime_rate(self.realtime)

    def stop(self) -> None:
        """Stop the arm (servoStop, stopScript) and the camera; on every way out."""
        try:
            self.driver.stop()
        finally:
            self.camera.stop()


def open_camera(s: Scenario) -> VideoCamera:
    """The rig's camera of scenario s (its first frame read)."""
    h = s.hardware
    return VideoCamera(h.camera, s.camera.width, s.camera.height, h.camera_timeout_s,
                       s.camera.rate_hz, h.camera_settle_s, h.camera_lock_exposure)  # fmt: skip


def build_hardware_station(s: Scenario, control, receive, realtime: float = 1.0,
                           camera: VideoCamera | None = None) -> HardwareStation:  # fmt: skip
    builder = DiagramBuilder()
    if camera is None:
        camera = open_camera(s)
    try:
        driver = URDriver(control, receive, driver_params(s))
    except BaseException:
        camera.stop()
        raise
    builder.AddSystem(camera)
    builder.AddSystem(driver)
    builder.ExportInput(driver.command_port, "command")
    builder.ExportOutput(camera.GetOutputPort("color_image"), "color_image")
    builder.ExportOutput(camera.GetOutputPort("frame_age"), "frame_age")
    for name in ("command_clipped", "gripper_pose", "status"):
        builder.ExportOutput(driver.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("rodservo_station")
    return HardwareStation(diagram, driver, camera, realtime)
