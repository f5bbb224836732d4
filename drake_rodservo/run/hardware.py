"""A servo run on the rig: the same Diagram, the hardware station behind its ports.

``run_hardware`` checks that the arm stands at robot.start in all six coordinates, builds
the closed loop around a hw.station.HardwareStation and runs it through the frame runner
of every run (run.frames.run_loop) at real time until an end rule, a fault of the
station (its name is the end reason: protective_stop, emergency_stop, connection_lost,
data_frozen, program_stopped, command_refused, command_failed, stale_command,
camera_lost) or a signal. The station is stopped (the arm: servoStop, stopScript) on
every way out. The history and metrics are a simulated run's, without the truth (no true
shape, no oracle), plus the rig's counts.
"""

from __future__ import annotations

import numpy as np

from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.rig import RigError, start_offset
from drake_rodservo.run.frames import (
    EmptyRunError,
    ServoResult,
    SystemsFactory,
    run_loop,
    servo_systems,
)
from drake_rodservo.servo.loop import build_closed_loop


def check_start(s: Scenario, station) -> None:
    """The TCP stands at robot.start in all six coordinates (within hardware.
    start_tolerance_m in x, y, z and start_tolerance_deg in orientation), else RigError
    before any motion: the first servo command would otherwise move the arm there at
    servo speed (a plunge from above, a turn)."""
    h, driver = s.hardware, station.driver
    at = driver.measured_base_pose()
    if at.shape != (6,) or not np.all(np.isfinite(at)):
        raise RigError(f"the arm's pose reads {at.tolist()}: not a pose (the robot's data?)")
    goal, miss, turn = start_offset(driver.params.frames, s.robot.start, at)
    if np.linalg.norm(miss) > h.start_tolerance_m or turn > h.start_tolerance_deg:
        raise RigError(
            f"the TCP stands at {np.round(at[:3], 4).tolist()} m (base frame), "
            f"{np.linalg.norm(miss) * 1e3:.1f} mm from robot.start's "
            f"{np.round(goal[:3], 4).tolist()} (dx, dy, dz {np.round(miss * 1e3, 1).tolist()} "
            f"mm) and turned {turn:.1f} deg from its orientation; jog it there first "
            f"(allowed {h.start_tolerance_m * 1e3:.1f} mm, {h.start_tolerance_deg:g} deg)"
        )


def run_hardware(s: Scenario, target, station, on_step=None, on_frame=None,
                 systems: SystemsFactory | None = None) -> ServoResult:  # fmt: skip
    """Servo on the rig (a hw.station.HardwareStation) to target.features (a
    run.target.Target, from a photograph: target_from_image) through the
    frame runner of every run (run.servo.run_loop); `on_frame(k, rgb)` gets every frame
    the servo saw, `on_step(k, {"pixel_error": px})` each frame's error, `systems(s)` the
    servo's systems (as run.servo.run_servo)."""
    try:
        check_start(s, station)
        loop = build_closed_loop(s, station, servo_systems(s, systems))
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
        "stop_errors": station.driver.stop_errors,  # stop calls that failed (the link gone)
        "camera_frames": station.camera.frames,
        "camera": station.camera.report(),  # delivered size, FOURCC, rate; failures, repeats
        "achieved_realtime_rate": m["sim_time_s"] / m["wall_time_s"]
        if m["wall_time_s"] > 0 else None,
    }  # fmt: skip
    return result
