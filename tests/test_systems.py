"""The servo LeafSystems: ports, and that each delegates to its core (core.servo)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U
from synthetic import draw_rod

from drake_rodservo.config.build import feature_basis, perception_params, servo_params
from drake_rodservo.core import servo
from drake_rodservo.sim.systems import FeatureExtractor, ServoController


def _rgba(rgb):
    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[:, :, :3] = rgb
    image.mutable_data[:, :, 3] = 255
    return image


@pytest.fixture
def extractor(scenario):
    return FeatureExtractor(
        perception_params(scenario.perception), feature_basis(scenario.features)
    )


def test_feature_extractor_is_observe(scenario, extractor):
    context = extractor.CreateDefaultContext()
    rgb, _, _ = draw_rod(thickness=5)
    extractor.image_port.FixValue(context, _rgba(rgb))
    obs = extractor.observation_port.Eval(context)
    expected = servo.observe(rgb, perception_params(scenario.perception),
                             feature_basis(scenario.features))  # fmt: skip
    assert obs.valid
    np.testing.assert_array_equal(obs.features, expected.features)
    np.testing.assert_array_equal(extractor.GetOutputPort("features").Eval(context), obs.features)
    # A frame without the rod: invalid, with the reason, never NaN.
    extractor.image_port.FixValue(context, _rgba(np.full_like(rgb, 200)))
    obs = extractor.observation_port.Eval(context)
    assert not obs.valid and "no rod" in obs.message
    assert extractor.GetOutputPort("valid").Eval(context)[0] == 0.0


def _curve(bend):
    return lambda t: np.c_[520 - 400 * t, 240 + bend * np.sin(2 * np.pi * 0.8 * t) - 40 * t]


def test_controller_delegates_to_the_servo_step(scenario, extractor, rng):
    """Same dr sequence as core.servo.step on a recorded stream of images."""
    params = servo_params(scenario)
    period = 1 / 30
    controller = ServoController(params, period)
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    assert not controller.HasDirectFeedthrough(1, 0)  # target -> command
    x_context = extractor.CreateDefaultContext()
    frames = [draw_rod(curve=_curve(b), thickness=5)[0] for b in np.linspace(90, 60, 8)]
    frames[4] = np.full_like(frames[4], 200)  # one frame without a rod
    target = rng.normal(200, 30, params.p)
    controller.target_port.FixValue(context, target)
    state = servo.initial_state(params)
    for k, rgb in enumerate(frames):
        extractor.image_port.FixValue(x_context, _rgba(rgb))
        obs = extractor.observation_port.Eval(x_context)
        controller.observation_port.FixValue(context, obs)
        simulator.AdvanceTo((k + 0.5) * period)  # the update at k T has run
        state, expected = servo.step(params, state, obs.features if obs.valid else None, target)
        out, seen = controller.last_step(context)
        assert seen is obs or seen.valid == obs.valid
        np.testing.assert_array_equal(out.dr, expected.dr)
        np.testing.assert_array_equal(
            controller.GetOutputPort("command").Eval(context), expected.command
        )
    assert not out.babbling or len(params.babbling) > len(frames)
    assert controller.GetOutputPort("jacobian").size() == params.p * params.q


def test_set_params_servos_with_other_parameters_in_the_same_diagram(scenario, extractor, rng):
    """A controller whose context holds other parameters (set_params) steps as core.servo.step
    with those; parameters of another feature or command size are refused."""
    import copy

    other = copy.deepcopy(scenario)
    other.estimator.kind = "rls" if scenario.estimator.kind != "rls" else "ukf"
    params, params2 = servo_params(scenario), servo_params(other)
    controller = ServoController(params, 1 / 30)
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    controller.set_params(context, params2)
    target = rng.normal(200, 30, params.p)
    controller.target_port.FixValue(context, target)
    state, state2 = servo.initial_state(params), servo.initial_state(params2)
    for k, bend in enumerate(np.linspace(90, 70, 4)):
        x_context = extractor.CreateDefaultContext()
        rgb = draw_rod(curve=_curve(bend), thickness=5)[0]
        extractor.image_port.FixValue(x_context, _rgba(rgb))
        obs = extractor.observation_port.Eval(x_context)
        controller.observation_port.FixValue(context, obs)
        simulator.AdvanceTo((k + 0.5) / 30)
        state, _ = servo.step(params, state, obs.features, target)
        state2, _ = servo.step(params2, state2, obs.features, target)
    J = controller.GetOutputPort("jacobian").Eval(context)
    np.testing.assert_array_equal(J, params2.estimator.jacobian(state2.estimator).reshape(-1))
    assert not np.array_equal(J, params.estimator.jacobian(state.estimator).reshape(-1))
    smaller = copy.deepcopy(scenario)
    smaller.features.order -= 1
    with pytest.raises(ValueError, match="set_params: .* but this controller was built for"):
        controller.set_params(context, servo_params(smaller))
