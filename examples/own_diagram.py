"""A Diagram of one's own: a scene, the servo's six systems, s* and Drake loggers.

    .venv/bin/python examples/own_diagram.py [--scenario FILE] [--seconds 40]

The servo's systems are wired to each other by ``connect_servo`` (the loop's order,
composed once); the rest is connected here by port name: the scene's camera into the
extractor, the controller's command into the scene, s* from a ConstantVectorSource, and
loggers. Any system can be one's own (``ServoSystems.from_scenario(s, estimator=...)``),
as can the scene (a station with the ports of ``servo.station``). The target s* is
recorded first, open loop (``record_target``); the servo then sees only the camera image.
"""

from __future__ import annotations

import argparse

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_rodservo import (
    ServoSystems,
    build_scene,
    connect_servo,
    load_scenario,
    record_target,
)
from drake_rodservo.config.build import camera_period


def build(s, target_features):
    builder = DiagramBuilder()
    scene = builder.AddSystem(build_scene(s).diagram)  # UR5, rod, camera: "rodservo_scene"
    servo = ServoSystems.from_scenario(s)  # each system from the scenario's settings
    for system in servo.all():
        builder.AddSystem(system)
    connect_servo(builder, servo)  # the six to each other
    s_star = builder.AddSystem(ConstantVectorSource(target_features))

    def connect(a, out, b, into):
        builder.Connect(a.GetOutputPort(out), b.GetInputPort(into))

    connect(scene, "color_image", servo.extractor, "color_image")
    connect(s_star, "y0", servo.extractor, "target")
    connect(s_star, "y0", servo.supervisor, "target")
    connect(servo.controller, "command", scene, "command")
    connect(scene, "command_clipped", servo.end_rules, "command_clipped")
    period = camera_period(s)  # log frame k at k T, as the systems update
    logs = {
        name: LogVectorOutput(system.GetOutputPort(port), builder, period)
        for name, system, port in (
            ("pixel_error", servo.supervisor, "pixel_error"),
            ("gain", servo.adapter, "gain"),
            ("dr", servo.controller, "dr"),
        )
    }
    return builder.Build(), servo.end_rules, logs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None, help="scenario YAML (default: the default)")
    parser.add_argument("--seconds", type=float, default=40.0, help="simulated time at most")
    args = parser.parse_args()
    s = load_scenario(args.scenario)
    target = record_target(s)
    diagram, end_rules, logs = build(s, target.features)
    simulator = Simulator(diagram)  # a default Context is the start pose
    simulator.set_monitor(end_rules.monitor)  # the end rules end the simulation
    simulator.Initialize()
    simulator.AdvanceTo(args.seconds)
    context = simulator.get_context()
    errors = logs["pixel_error"].FindLog(context).data()[0]
    print(f"{end_rules.end_reason(context) or 'still running'}: {end_rules.end_message(context)}")
    print(
        f"{end_rules.frames(context)} frames, pixel error {errors[0]:.1f} -> "
        f"{np.nanmin(errors[-5:]):.2f} px, lambda {logs['gain'].FindLog(context).data()[0, -1]}"
    )


if __name__ == "__main__":
    main()
