"""The servo LeafSystems: ports, sizes, known input to known output."""

import numpy as np
import pytest

from drake_rodservo.control import bound_command, damped_command
from drake_rodservo.estimators import UKF
from drake_rodservo.gains import GainAdapter
from drake_rodservo.servo_systems import (
    BabblingSource,
    CartesianCommand,
    GainAdapterSystem,
    JacobianEstimatorSystem,
    ShapeServoController,
    babbling_offsets,
)

T = 1 / 30


def _step(system, context):
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))


def test_estimator_system_matches_the_core(rng):
    est = UKF(p=4, q=2)
    system = JacobianEstimatorSystem(est, np.zeros((4, 2)), T, 0.002)
    context = system.CreateDefaultContext()
    assert system.GetOutputPort("jacobian").size() == 8
    s0, s1, dr = rng.normal(size=4), rng.normal(size=4), np.array([0.3, -0.2])
    system.valid_port.FixValue(context, [1.0])
    system.dr_port.FixValue(context, dr)
    system.features_port.FixValue(context, s0)
    _step(system, context)  # first frame: remembers s0, no update
    assert system.GetOutputPort("updated").Eval(context)[0] == 0.0
    system.features_port.FixValue(context, s1)
    _step(system, context)
    expected, _ = est.update(est.initial_state(np.zeros((4, 2))), s1 - s0, dr)
    np.testing.assert_allclose(
        system.GetOutputPort("jacobian").Eval(context), est.jacobian(expected).reshape(-1)
    )
    assert system.GetOutputPort("prediction_error").Eval(context)[0] == pytest.approx(
        np.linalg.norm(s1 - s0)
    )
    # An invalid frame changes nothing.
    before = system.GetOutputPort("jacobian").Eval(context).copy()
    system.valid_port.FixValue(context, [0.0])
    system.features_port.FixValue(context, s1 + 5)
    _step(system, context)
    np.testing.assert_array_equal(system.GetOutputPort("jacobian").Eval(context), before)


def test_gain_system_matches_the_adapter_and_waits_for_babbling(rng):
    adapter = GainAdapter("ise", lambda0=7.2, d=0.01)
    system = GainAdapterSystem(adapter, 4, 2, T, 0.003)
    context = system.CreateDefaultContext()
    J, s, target = rng.normal(size=(4, 2)), rng.normal(size=4), rng.normal(size=4)
    system.jacobian_port.FixValue(context, J.reshape(-1))
    system.features_port.FixValue(context, s)
    system.target_port.FixValue(context, target)
    system.valid_port.FixValue(context, [1.0])
    system.babbling_port.FixValue(context, [1.0])
    _step(system, context)
    assert system.GetOutputPort("gain").Eval(context)[0] == 7.2
    system.babbling_port.FixValue(context, [0.0])
    _step(system, context)
    expected = adapter.step(7.2, J, s - target)
    assert system.GetOutputPort("gain").Eval(context)[0] == pytest.approx(expected)


def test_babbling_closes_its_loop_and_then_stops():
    offsets = babbling_offsets(16, 2.0, 0.0, 2)
    np.testing.assert_allclose(offsets[0], 0.0)
    np.testing.assert_allclose(offsets[-1], 0.0, atol=1e-12)
    system = BabblingSource(offsets, T, 0.004)
    context = system.CreateDefaultContext()
    total = np.zeros(2)
    for _ in range(16):
        assert system.GetOutputPort("active").Eval(context)[0] == 1.0
        total += system.GetOutputPort("dr").Eval(context)
        _step(system, context)
    np.testing.assert_allclose(total, 0.0, atol=1e-12)
    assert system.GetOutputPort("active").Eval(context)[0] == 0.0
    np.testing.assert_array_equal(system.GetOutputPort("dr").Eval(context), [0.0, 0.0])
    assert babbling_offsets(8, 1.0, 0.5, 3).shape == (9, 3)


def test_controller_applies_eq_30_with_its_bound(rng):
    system = ShapeServoController(4, 2, 0.3, T, 0.004)
    context = system.CreateDefaultContext()
    J, s, target = rng.normal(size=(4, 2)), rng.normal(size=4) * 10, rng.normal(size=4)
    for port, value in [
        (system.features_port, s), (system.valid_port, [1.0]), (system.jacobian_port, J.ravel()),
        (system.gain_port, [2.8]), (system.target_port, target),
        (system.babbling_dr_port, [0.1, 0.2]), (system.babbling_port, [0.0]),
    ]:  # fmt: skip
        port.FixValue(context, value)
    _step(system, context)
    expected, saturated = bound_command(damped_command(J, s - target, 2.8), 0.3)
    np.testing.assert_allclose(system.GetOutputPort("dr").Eval(context), expected)
    np.testing.assert_allclose(system.GetOutputPort("error").Eval(context), s - target)
    assert system.GetOutputPort("saturated").Eval(context)[0] == float(saturated)
    system.babbling_port.FixValue(context, [1.0])
    _step(system, context)
    np.testing.assert_allclose(system.GetOutputPort("dr").Eval(context), [0.1, 0.2])
    assert system.GetOutputPort("babbled").Eval(context)[0] == 1.0
    # A singular Phi (J = 0, lambda = 0) holds still instead of failing.
    system.babbling_port.FixValue(context, [0.0])
    system.jacobian_port.FixValue(context, np.zeros(8))
    system.gain_port.FixValue(context, [0.0])
    _step(system, context)
    np.testing.assert_array_equal(system.GetOutputPort("dr").Eval(context), [0.0, 0.0])
    assert system.GetOutputPort("hold").Eval(context)[0] == 1.0


def test_cartesian_command_integrates_in_metres():
    system = CartesianCommand(np.array([0.5, 0.1]), 0.001, T, 0.005)
    context = system.CreateDefaultContext()
    system.dr_port.FixValue(context, [0.3, -0.2])
    for _ in range(10):
        _step(system, context)
    np.testing.assert_allclose(system.GetOutputPort("command").Eval(context), [0.503, 0.098])
