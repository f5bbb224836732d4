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

from drake_rodservo.rod import RodGeometry, add_elastic_rod, chain_points, static_equilibrium
from drake_rodservo.scenario import RodConfig


def _cantilever_tip_deflection(rod: RodConfig, force: float) -> float:
    """Tip deflection (m) of the Drake rod model, clamped along +x, tip force along +y."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap"), builder
    )
    handles = add_elastic_rod(plant, rod, RigidTransform())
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
    geo = RodGeometry.from_config(RodConfig(length=0.6, num_links=12))
    assert len(geo.link_lengths) == 13 and geo.num_joints == 12
    assert geo.link_lengths[0] == geo.link_lengths[-1] == pytest.approx(0.025)
    assert geo.link_lengths.sum() == pytest.approx(0.6)


def test_static_equilibrium_meets_both_ends(rng):
    geo = RodGeometry.from_config(RodConfig())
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
    geo = RodGeometry.from_config(RodConfig(length=0.5))
    with pytest.raises(ValueError, match="no rod shape reaches"):
        static_equilibrium(geo, np.zeros(2), 0.0, np.array([0.6, 0.0]), 0.0)
