"""A servo run on the rig: the same Diagram, the hardware station behind its ports.

``run_hardware`` builds the closed loop around a hw.station.HardwareStation, checks the
arm stands at robot.start, and runs Drake's Simulator at real time
(``set_target_realtime_rate(1)``) frame by frame until an end rule of the supervisor, a
fault of the station (its name is the end reason: protective_stop, emergency_stop,
connection_lost, command_refused, stale_command, camera_lost) or a signal. The station is
stopped (the arm: servoStop, stopScript) on every way out. The history and metrics are a
simulated run's, without the truth (no true shape, no oracle).
"""

from __future__ import annotations

import numpy as np

from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.rig import RigError
from drake_rodservo.run.frames import EmptyRunError, ServoResult, SystemsFactory, run_loop
from drake_rodservo.servo.loop import ServoSystems, build_closed_loop


def check_start(s: Scenario, station) -> None:
    """The arm stands within hardware.start_tolerance_m of robot.start, else RigError."""
    at = station.driver.measured_pose()
    goal = np.array(s.robot.start[:2])
    miss = float(np.hypot(*(at[:2] - goal)))
    if not np.all(np.isfinite(at)) or miss > s.hardware.start_tolerance_m:
        raise RigError(f"the arm stands at ({at[0]:.4f}, {at[1]:.4f}) m, {miss * 1e3:.1f} mm from "
                       f"robot.start {s.robot.start[:2]}; jog it there first (allowed "
                       f"{s.hardware.start_tolerance_m * 1e3:.1f} mm)")  # fmt: skip


def run_hardware(s: Scenario, target, station, on_step=None, on_frame=None,
                 systems: SystemsFactory | None = None) -> ServoResult:  # fmt: skip
    """Servo on the rig (a hw.station.HardwareStation) to target.features (a
    run.target.Target, from a photograph: target_from_image) through the
    frame runner of every run (run.servo.run_loop); `on_frame(k, rgb)` gets every frame
    the servo saw, `on_step(k, {"pixel_error": px})` each frame's error, `systems(s)` the
    servo's systems (as run.servo.run_servo)."""
    try:
        check_start(s, station)
        make = ServoSystems.from_scenario if systems is None else systems
        loop = build_closed_loop(s, station, make(s))
        context = loop.diagram.CreateDefaultContext()
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
    except BaseException:
        station.stop()  # the arm stopped on every way out
        raise
    try:
        result = run_loop(loop, context, target.true_centerline, on_step=on_step, on_frame=on_frame)
    except EmptyRunError as e:
        raise RigError(str(e)) from e
    m = result.metrics
    m["hardware"] = {
        "commands_sent": station.driver.commands_sent,
        "camera_frames": station.camera.frames,
        "achieved_realtime_rate": m["sim_time_s"] / m["wall_time_s"]
        if m["wall_time_s"] > 0 else None,
    }  # fmt: skip
    return result
