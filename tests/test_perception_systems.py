"""The perception LeafSystems: ports, known input to known output, bad frames flagged."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageRgba8U
from synthetic import draw_rod

from drake_rodservo.features import FeatureBasis, fit
from drake_rodservo.perception import PerceptionParams, extract_centerline
from drake_rodservo.perception_systems import CenterlineExtractor, ShapeFeatureSystem

PERIOD = 1 / 30


def _rgba(rgb):
    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[:, :, :3] = rgb
    image.mutable_data[:, :, 3] = 255
    return image


def _step(system, context):
    """Run the periodic discrete update once."""
    state = system.EvalUniquePeriodicDiscreteUpdate(context)
    context.SetDiscreteState(state)


def test_extractor_ports_and_known_output():
    params = PerceptionParams(num_points=40)
    system = CenterlineExtractor(params, PERIOD)
    context = system.CreateDefaultContext()
    assert system.GetOutputPort("centerline").size() == 80
    assert system.GetOutputPort("rho").size() == 40
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0  # nothing seen yet
    rgb, _, _ = draw_rod(thickness=5)
    system.image_port.FixValue(context, _rgba(rgb))
    _step(system, context)
    expected = extract_centerline(rgb, params)
    np.testing.assert_array_equal(system.GetOutputPort("centerline").Eval(context), expected.flat)
    np.testing.assert_array_equal(system.GetOutputPort("rho").Eval(context), expected.rho)
    np.testing.assert_allclose(system.GetOutputPort("marker").Eval(context), expected.marker)
    assert system.GetOutputPort("valid").Eval(context)[0] == 1.0
    assert not system.HasDirectFeedthrough(0, 0)


def test_extractor_holds_the_last_good_centerline_on_a_bad_frame():
    system = CenterlineExtractor(PerceptionParams(), PERIOD)
    context = system.CreateDefaultContext()
    rgb, _, _ = draw_rod(thickness=5)
    system.image_port.FixValue(context, _rgba(rgb))
    _step(system, context)
    good = system.GetOutputPort("centerline").Eval(context).copy()
    system.image_port.FixValue(context, _rgba(np.full_like(rgb, 200)))  # the rod is gone
    _step(system, context)
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0
    assert system.GetOutputPort("failures").Eval(context)[0] == 1.0
    np.testing.assert_array_equal(system.GetOutputPort("centerline").Eval(context), good)
    assert "no rod" in system.last_error


def test_feature_system_known_output_and_invalid_input(rng):
    basis = FeatureBasis("nurbs", 8)
    system = ShapeFeatureSystem(basis, 50, PERIOD)
    context = system.CreateDefaultContext()
    assert system.GetOutputPort("features").size() == 18
    rho = np.linspace(0, 1, 50)
    points = np.c_[400 * rho, 60 * np.sin(4 * rho)] + rng.normal(0, 0.5, (50, 2))
    system.centerline_port.FixValue(context, points.reshape(-1))
    system.rho_port.FixValue(context, rho)
    system.valid_in_port.FixValue(context, [1.0])
    _step(system, context)
    expected = fit(points, rho, basis)
    np.testing.assert_allclose(system.GetOutputPort("features").Eval(context), expected.features)
    assert system.GetOutputPort("residual").Eval(context)[0] == pytest.approx(expected.residual)
    assert system.GetOutputPort("valid").Eval(context)[0] == 1.0
    # Invalid upstream: flag it, keep the last good features.
    system.valid_in_port.FixValue(context, [0.0])
    _step(system, context)
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0
    np.testing.assert_allclose(system.GetOutputPort("features").Eval(context), expected.features)
    # A NaN centerline is refused the same way, never propagated.
    bad = points.reshape(-1).copy()
    bad[7] = np.nan
    system.centerline_port.FixValue(context, bad)
    system.valid_in_port.FixValue(context, [1.0])
    _step(system, context)
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0
    assert np.all(np.isfinite(system.GetOutputPort("features").Eval(context)))


def test_image_port_type():
    system = CenterlineExtractor(PerceptionParams(), PERIOD)
    assert (
        system.image_port.Allocate().get_value().__class__
        is AbstractValue.Make(ImageRgba8U()).get_value().__class__
    )
