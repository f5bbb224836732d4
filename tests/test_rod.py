import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ExternallyAppliedSpatialForce,
    MultibodyPlantConfig,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from drake_rodservo.config.build import rod_geometry
from drake_rodservo.config.scenario import RodConfig
from drake_rodservo.core.rod_statics import bow_side, chain_points, static_equilibrium
from drake_rodservo.sim.rod import add_elastic_rod


def _cantilever_tip_deflection(rod: RodConfig, force: float) -> float:
    """Tip deflection (m) of the Drake rod model, clamped along +x, tip force along +y."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap"), builder
    )
    handles = add_elastic_rod(plant, rod, rod_geometry(rod), RigidTransform())
    plant.set_gravity_enabled(handles.instance, False)
    plant.Finalize()
    n = handles.geometry.num_joints
    target = builder.AddSystem(ConstantVectorSource(np.zeros(2 * n)))
    builder.Connect(target.get_output_port(), plant.get_desired_state_input_port(handles.instance))
    tip = ExternallyAppliedSpatialForce()
    tip.body_index = handles.bodies[-1].index()
    tip.p_BoBq_B = [handles.geometry.link_lengths[-1], 0, 0]
    tip.F_Bq_W = SpatialForce([0, 0, 0], [0, force, 0])
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make([tip])))
    builder.Connect(source.get_output_port(), plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.0)
    pc = plant.GetMyContextFromRoot(simulator.get_context())
    end = plant.EvalBodyPoseInWorld(pc, handles.bodies[-1]).multiply(tip.p_BoBq_B)
    assert np.all(np.isfinite(end))
    return float(end[1])


@pytest.mark.parametrize("num_links", [10, 20])
def test_cantilever_deflection_matches_beam_theory(num_links):
    rod = RodConfig(num_links=num_links, grip_mass=0.0)
    force = 0.002  # N, small enough for linear beam theory
    second_moment = np.pi * rod.diameter**4 / 64
    expected = force * rod.length**3 / (3 * rod.youngs_modulus * second_moment)
    measured = _cantilever_tip_deflection(rod, force)
    assert abs(measured - expected) / expected < 0.01


def test_geometry_half_links_at_both_ends():
    geo = rod_geometry(RodConfig(length=0.6, num_links=12))
    assert len(geo.link_lengths) == 13 and geo.num_joints == 12
    assert geo.link_lengths[0] == geo.link_lengths[-1] == pytest.approx(0.025)
    assert geo.link_lengths.sum() == pytest.approx(0.6)


def test_static_equilibrium_meets_both_ends(rng):
    geo = rod_geometry(RodConfig())
    base = np.array([0.55, -0.3])
    for _ in range(5):
        end = base + rng.uniform(0.1, 0.32) * np.array(
            [np.cos(a := rng.uniform(1.2, 1.9)), np.sin(a)]
        )
        yaw = rng.uniform(np.pi / 2 - 0.6, np.pi / 2 + 0.6)
        angles = static_equilibrium(geo, base, np.pi / 2, end, yaw)
        pts = chain_points(geo, angles, base, np.pi / 2)
        np.testing.assert_allclose(pts[-1], end, atol=1e-7)
        assert np.pi / 2 + angles.sum() == pytest.approx(yaw, abs=1e-7)


def test_static_equilibrium_refuses_a_stretched_pose():
    geo = rod_geometry(RodConfig(length=0.5))
    with pytest.raises(ValueError, match="no rod shape reaches"):
        static_equilibrium(geo, np.zeros(2), 0.0, np.array([0.6, 0.0]), 0.0)


def test_start_shapes_near_a_pose_bend_the_same_way_and_vary_continuously():
    """On a 5 mm grid of held poses around the default start, every shape bows to the same
    side, and neighbouring poses give neighbouring shapes (no mirror flips)."""
    geo = rod_geometry(RodConfig())
    base, base_angle = np.array([0.55, -0.3]), np.pi / 2
    xs, ys = 0.50 + 0.005 * np.arange(-3, 4), 0.06 + 0.005 * np.arange(-3, 4)
    shapes = {}
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            angles = static_equilibrium(geo, base, base_angle, np.array([x, y]), np.pi / 2)
            shapes[i, j] = chain_points(geo, angles, base, base_angle)
    assert {bow_side(pts) for pts in shapes.values()} == {1}
    worst = 0.0
    for (i, j), pts in shapes.items():
        for di, dj in ((1, 0), (0, 1)):
            if (i + di, j + dj) in shapes:
                worst = max(worst, np.abs(shapes[i + di, j + dj] - pts).max())
    # A 5 mm move of the held end moves no point of the rod by more than 15 mm (a mirror
    # flip moves the middle by about 100 mm).
    assert worst < 0.015
    # The mirror shape exists too; the rule, not round-off, picks the side.
    mirror = static_equilibrium(geo, base, base_angle, np.array([0.50, 0.06]), np.pi / 2, bow=-1)
    assert bow_side(chain_points(geo, mirror, base, base_angle)) == -1
