"""The closed loop as the design card asks: named systems, one update each, a valid start."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import RgbdSensor

import drake_rodservo
from drake_rodservo.config.build import load_scenario, start_command
from drake_rodservo.run.servo import build_loop
from drake_rodservo.sim.scene import build_scene

pytestmark = pytest.mark.slow

SMALL = """
camera: {width: 320, height: 240, render_robot: false}
perception: {opening_kernel: 1}
babbling: {steps: 6}
"""

SERVO = ("feature_extractor", "jacobian_estimator", "gain_adapter", "shape_controller",
         "servo_supervisor", "end_rules")  # fmt: skip


def test_the_closed_loop_holds_every_piece_named_with_one_update_each():
    s = load_scenario(text=SMALL)
    loop = build_loop(s)
    station = loop.diagram.GetSubsystemByName("rodservo_station")
    scene = station.GetSubsystemByName("rodservo_scene")
    assert isinstance(scene.GetSubsystemByName("plant"), MultibodyPlant)
    assert isinstance(scene.GetSubsystemByName("camera"), RgbdSensor)
    period = 1.0 / s.camera.rate_hz
    for name in SERVO:
        system = loop.diagram.GetSubsystemByName(name)
        assert isinstance(system, LeafSystem)
        assert isinstance(system, getattr(drake_rodservo, type(system).__name__))
        if name == "feature_extractor":
            continue  # its update latches an Observation (abstract state)
        event = system.GetUniquePeriodicDiscreteUpdateAttribute()
        assert event.period_sec() == pytest.approx(period) and event.offset_sec() == 0.0
        context = system.CreateDefaultContext()
        for i in range(system.num_input_ports()):  # default inputs fixed
            port = system.get_input_port(i)
            port.FixValue(context, port.Allocate())
        system.EvalUniquePeriodicDiscreteUpdate(context)  # works alone, no Simulator


def test_the_scene_from_a_default_context_holds_the_grip_at_the_start(capfd):
    s = load_scenario(text=SMALL)
    scene = build_scene(s, with_camera=False)
    context = scene.diagram.CreateDefaultContext()
    command = scene.diagram.GetInputPort("command")
    np.testing.assert_array_equal(command.Allocate().get_value().get_value(), start_command(s))
    command.FixValue(context, command.Allocate())
    simulator = Simulator(scene.diagram, context)
    simulator.Initialize()
    poses = []
    for t in np.linspace(0.1, 1.0, 10):
        simulator.AdvanceTo(t)
        poses.append(scene.diagram.GetOutputPort("gripper_pose").Eval(context)[:2].copy())
    drift = np.linalg.norm(np.array(poses) - start_command(s)[:2], axis=1)
    assert drift.max() < 1e-3
    assert "Differential IK" not in capfd.readouterr().err


def test_a_default_context_starts_the_loop_as_the_explicit_start_state_does():
    s = load_scenario(text=SMALL)
    logs = []
    for explicit in (False, True):
        loop = build_loop(s)
        context = loop.diagram.CreateDefaultContext()
        if explicit:
            loop.station.scene.set_start_state(context)
        loop.diagram.GetInputPort("target").FixValue(
            context, np.zeros(loop.systems.estimator.estimator.p)
        )
        simulator = Simulator(loop.diagram, context)
        simulator.Initialize()
        simulator.AdvanceTo(4.5 * loop.period)
        logs.append(loop.loggers["features"].FindLog(context).data().copy())
    assert logs[0].shape[1] == 5
    np.testing.assert_allclose(logs[0], logs[1], atol=1e-6)


def test_the_method_snippet_builds_the_systems():
    """METHOD.md's 'Build your own diagram' code runs as written."""
    import re
    from pathlib import Path

    method = (Path(__file__).parents[1] / "docs" / "METHOD.md").read_text()
    section = method[method.index("### Build your own diagram") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace = {}
    exec(code.replace('load_scenario("my.yaml")', "load_scenario()"), namespace)
    estimator = namespace["estimator"]
    assert estimator.get_name() == "jacobian_estimator"
    assert estimator.GetOutputPort("jacobian").size() == 18 * 2
