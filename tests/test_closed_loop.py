"""Short closed-loop runs, camera and all: an easy target converges, an unreachable stalls."""

import json

import numpy as np
import pytest

from drake_rodservo.app.cli import main
from drake_rodservo.config.build import feature_basis, load_scenario
from drake_rodservo.core.control import pixel_error
from drake_rodservo.run.servo import build_loop, run_servo
from drake_rodservo.run.target import record_target

pytestmark = pytest.mark.slow

EASY = """
task: {target: [0.475, 0.03, 90.0], name: easy}
babbling: {steps: 24}
controller: {tolerance_px: 1.5, settle_steps: 5, max_steps: 400}
"""


@pytest.fixture(scope="module")
def easy_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("easy")
    scenario = folder / "easy.yaml"
    scenario.write_text(EASY)
    assert main(["run", str(scenario), "--estimator", "ukf", "--out", str(folder / "out")]) == 0
    return load_scenario(scenario), folder / "out"


def test_easy_target_converges_below_2_px(easy_run):
    s, out = easy_run
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "converged"
    history = np.load(out / "history.npz")
    final = pixel_error(
        feature_basis(s.features), history["features"][-1], history["target_features"]
    )
    assert final < 2.0
    assert metrics["initial_error_px"] > 10 * final  # it had somewhere to go
    assert metrics["true_shape_error_m"] < 0.003
    assert metrics["max_abs_dr_m"] <= s.controller.v_max / s.camera.rate_hz + 1e-12
    steps = (metrics["steps"],)
    assert history["T1"].shape == history["prediction_error"].shape == steps
    assert metrics["T2_posterior_mean_px"] <= metrics["T2_prior_mean_px"]
    # the default gain (trust) sets the motion: no approach step clipped (its margin keeps
    # each 5 % inside the bound), lambda falls
    assert metrics["approach_saturated_fraction"] == 0.0
    assert metrics["approach_gain_last"] < 0.5 * metrics["approach_gain_first"]
    assert metrics["reached_tolerance"]
    for name in ("summary.png", "error.png", "dr.png", "gain.png", "shapes.png",
                 "world_shapes.png", "estimator.png"):  # fmt: skip
        assert (out / name).stat().st_size > 1000


def test_loop_never_reads_the_plant(easy_run):
    """The servo's inputs come only from the camera image (and s*)."""
    s, _ = easy_run
    loop = build_loop(s)
    station = loop.diagram.GetSubsystemByName("rodservo_station")
    assert station is loop.station.diagram
    assert not station.HasOutputPort("label_image")  # the scene's, not the station's
    for name in ("true_centerline", "gripper_pose"):
        port = station.GetOutputPort(name)
        # exported and logged for evaluation, but wired to no system of the servo
        for system in loop.systems.all():
            for i in range(system.num_input_ports()):
                assert loop.diagram.AreConnected(port, system.get_input_port(i)) is False
    # the true Jacobian (for J's error) is logged, and fed to no servo system
    assert loop.station.oracle is not None and "true_jacobian" in loop.loggers
    truth = station.GetOutputPort("true_jacobian")
    for system in loop.systems.all():
        for i in range(system.num_input_ports()):
            assert loop.diagram.AreConnected(truth, system.get_input_port(i)) is False


def test_the_oracle_in_the_loop_changes_no_run_and_the_oracle_kind_converges():
    """Evaluating the true J every 5 frames leaves a UKF run bit for bit the same (its
    event shares the servo's times); the run's metrics carry J's error; the oracle
    estimator (J = the truth every frame) converges."""
    text = """
babbling: {steps: 24}
task: {target: [0.475, 0.03, 90.0], name: easy}
controller: {tolerance_px: 1.5, settle_steps: 5, max_steps: 150, hold_steps: 5}
"""
    runs = {}
    for every in (0, 5):
        s = load_scenario(text=text + f"estimator: {{oracle_every: {every}}}\n")
        runs[every] = run_servo(s, record_target(s))
    a, b = runs[0].history, runs[5].history
    for name in ("features", "dr", "command", "jacobian", "gain", "true_centerline"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.true_jacobian is None and runs[0].metrics["jacobian_error_median"] is None
    m = runs[5].metrics
    assert m["jacobian_error_evaluations"] >= len(b) // 5 - 1
    assert 0 < m["jacobian_error_median"] < 1.5
    s = load_scenario(text=text + "estimator: {kind: oracle}\n")
    oracle = run_servo(s, record_target(s))
    assert oracle.end_reason == "converged", oracle.message
    assert oracle.metrics["jacobian_error_median"] == 0.0  # its J is the truth


def test_unreachable_target_ends_as_stalled():
    s = load_scenario(
        text="""
babbling: {steps: 24}
controller: {stall_window: 30, max_steps: 600}
"""
    )
    # A shape made with the tool turned by 30 degrees: the x, y servo cannot turn it.
    target = record_target(s, grip=[0.50, 0.06, 120.0])
    result = run_servo(s, target)
    assert result.end_reason == "stalled"
    assert "unreachable" in result.message
    assert result.metrics["servo_steps"] < 600
    assert result.metrics["final_error_px"] > 2.0


def test_yaw_servo_reaches_a_shape_the_planar_servo_cannot():
    """With q = 3 the servo also turns the tool: a turned-tool target becomes reachable."""
    s = load_scenario(
        text="""
robot: {num_commands: 3}
task: {target: [0.50, 0.06, 120.0]}
controller: {max_steps: 400}
"""
    )
    result = run_servo(s, record_target(s))
    assert result.end_reason == "converged", result.message
    assert result.metrics["final_error_px"] < 2.0
    assert result.history.dr.shape[1] == 3
    bound = s.controller.v_max_yaw / s.camera.rate_hz / s.controller.yaw_unit
    assert np.abs(result.history.dr[:, 2]).max() <= bound + 1e-12
