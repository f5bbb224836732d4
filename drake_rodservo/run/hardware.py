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

import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_rodservo.config.build import feature_basis
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.rig import RigError
from drake_rodservo.io import signals
from drake_rodservo.run.metrics import run_metrics
from drake_rodservo.run.servo import ServoResult, frame_history, frame_reporter
from drake_rodservo.run.target import Target
from drake_rodservo.sim.closed_loop import build_closed_loop


def check_start(s: Scenario, station) -> None:
    """The arm stands within hardware.start_tolerance_m of robot.start, else RigError."""
    at = station.driver.measured_pose()
    goal = np.array(s.robot.start[:2])
    miss = float(np.hypot(*(at[:2] - goal)))
    if not np.all(np.isfinite(at)) or miss > s.hardware.start_tolerance_m:
        raise RigError(f"the arm stands at ({at[0]:.4f}, {at[1]:.4f}) m, {miss * 1e3:.1f} mm from "
                       f"robot.start {s.robot.start[:2]}; jog it there first (allowed "
                       f"{s.hardware.start_tolerance_m * 1e3:.1f} mm)")  # fmt: skip


def run_hardware(s: Scenario, target: Target, station, on_step=None, on_frame=None,
                 realtime: float = 1.0) -> ServoResult:  # fmt: skip
    """Servo on the rig to target.features; `on_frame(k, rgb)` gets every frame the servo
    saw, `on_step(k, {"pixel_error": px})` each frame's error (as run.servo.run_servo)."""
    try:
        check_start(s, station)
        loop = build_closed_loop(s, station=station.diagram)
        context = loop.diagram.CreateDefaultContext()
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
        simulator = Simulator(loop.diagram, context)
        supervisor = loop.supervisor

        def monitor(root_context):
            if station.fault[0] != "none":
                return EventStatus.ReachedTermination(loop.diagram, station.fault[0])
            return supervisor.monitor(root_context)

        simulator.set_monitor(monitor)
        simulator.set_target_realtime_rate(realtime)
        simulator.Initialize()
        reason, message, exit_code = None, "", None

        save_frame = frame_reporter(loop, context, on_frame)
        save_frame()
        wall0 = time.perf_counter()
        try:
            with signals.deferred() as check_signal:
                while True:
                    frame = supervisor.frames(context)
                    simulator.AdvanceTo((frame + 1) * loop.period)
                    if on_step is not None:
                        on_step(frame, {"pixel_error": supervisor.last_pixel_error(context)})
                    fault, why = station.fault
                    if fault != "none":
                        reason, message = fault, why
                        break
                    if supervisor.end_reason(context) is not None:
                        break
                    save_frame()
                    check_signal()
        except KeyboardInterrupt as e:
            reason, exit_code = "interrupted", signals.exit_code(e)
            message = (
                f"interrupted ({signals.describe(e)}) after {supervisor.frames(context)} frames"
            )
        wall = time.perf_counter() - wall0
    finally:
        station.stop()  # the arm stopped on every way out
    if reason is None:
        reason, message = supervisor.end_reason(context), supervisor.end_message(context)
    history = frame_history(loop, context)
    if len(history) == 0:
        raise RigError(f"the run ended before its first frame: {reason}: {message}")
    metrics = run_metrics(s, history, reason, message, None, wall, feature_basis(s.features))
    metrics["hardware"] = {
        "commands_sent": station.driver.commands_sent,
        "camera_frames": station.camera.frames,
        "achieved_realtime_rate": metrics["sim_time_s"] / wall if wall > 0 else None,
    }
    return ServoResult(reason, message, history, metrics, exit_code)
