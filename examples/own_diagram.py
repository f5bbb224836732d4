"""A Diagram of one's own: the scene, the servo's six systems, s* and Drake loggers.

    .venv/bin/python examples/own_diagram.py [--scenario FILE] [--seconds 40]

Every connection is made here by port name, so any system can be replaced by one's own
(another estimator, a gain rule, a real camera). The target s* is recorded first, open
loop (``record_target``); the servo then sees only the camera image.
"""

from __future__ import annotations

import argparse

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_rodservo import (
    EndRuleMonitor,
    FeatureExtractor,
    GainAdapter,
    JacobianEstimator,
    ServoSupervisor,
    ShapeController,
    build_scene,
    load_scenario,
    record_target,
)
from drake_rodservo.config.build import end_rule_params, perception_params, servo_params


def build(s, target_features):
    builder = DiagramBuilder()
    scene = builder.AddSystem(build_scene(s).diagram)  # UR5, rod, camera: "rodservo_scene"
    # each system from its own settings (the cores' dataclasses); the scenario maps onto them
    p = servo_params(s)
    extractor = builder.AddSystem(FeatureExtractor(perception_params(s.perception), p.basis,
                                                   p.period))  # fmt: skip
    estimator = builder.AddSystem(JacobianEstimator(p.estimator, p.J0, p.period,
                                                    p.min_visible_fraction))  # fmt: skip
    supervisor = builder.AddSystem(ServoSupervisor(p.supervisor(), p.r0))
    end_rules = builder.AddSystem(EndRuleMonitor(end_rule_params(s.controller), p.period))
    adapter = builder.AddSystem(GainAdapter(p.adapter, p.p, p.q, p.period))
    controller = builder.AddSystem(ShapeController(p.control(), p.p))
    s_star = builder.AddSystem(ConstantVectorSource(target_features))

    def connect(a, out, b, into):
        builder.Connect(a.GetOutputPort(out), b.GetInputPort(into))

    connect(scene, "color_image", extractor, "color_image")
    connect(s_star, "y0", extractor, "target")
    connect(estimator, "prediction", extractor, "prior")
    for name in ("features", "valid"):
        connect(extractor, name, supervisor, name)
        connect(extractor, name, estimator, name)
    connect(extractor, "visible_fraction", estimator, "visible_fraction")
    connect(extractor, "seen", supervisor, "seen")
    connect(s_star, "y0", supervisor, "target")
    connect(supervisor, "directive", estimator, "directive")
    for system in (supervisor, adapter, controller):
        connect(estimator, "jacobian", system, "jacobian")
    for system in (adapter, controller):
        connect(supervisor, "error", system, "error")
    connect(supervisor, "active", adapter, "active")
    connect(supervisor, "motion", controller, "motion")
    connect(adapter, "gain", controller, "gain")
    connect(controller, "dr", estimator, "dr")
    connect(controller, "command", supervisor, "command")
    connect(controller, "command", scene, "command")
    connect(supervisor, "progress", end_rules, "progress")
    connect(scene, "command_clipped", end_rules, "command_clipped")
    period = 1.0 / s.camera.rate_hz  # log frame k at k T, as the systems update
    logs = {
        name: LogVectorOutput(system.GetOutputPort(port), builder, period)
        for name, system, port in (
            ("pixel_error", supervisor, "pixel_error"),
            ("gain", adapter, "gain"),
            ("dr", controller, "dr"),
        )
    }
    return builder.Build(), end_rules, logs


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
