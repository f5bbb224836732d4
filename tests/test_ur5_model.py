import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_rodservo.sim import ur5_model
from drake_rodservo.sim.scene import UR5_URL, make_parser


def _ur5_plant():
    plant = MultibodyPlant(0.0)
    make_parser(plant).AddModels(url=UR5_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.Finalize()
    return plant


def test_forward_kinematics_matches_dh_chain(rng):
    plant = _ur5_plant()
    context = plant.CreateDefaultContext()
    flange = plant.GetFrameByName("tool0")
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 6)
        plant.SetPositions(context, q)
        X = flange.CalcPoseInWorld(context).GetAsMatrix4()
        T = ur5_model.dh_forward_kinematics(q)
        assert np.abs(X[:3, 3] - T[:3, 3]).max() < 1e-6
        assert np.abs(X[:3, :3] - T[:3, :3]).max() < 1e-6


def test_dh_chain_zero_configuration_reach():
    # At q = 0 the UR5 arm is stretched along -x: a2 + a3 away, d4 sideways, d1 - d5 high.
    T = ur5_model.dh_forward_kinematics(np.zeros(6))
    d, a = ur5_model.DH_D, ur5_model.DH_A
    np.testing.assert_allclose(T[:3, 3], [a[1] + a[2], -(d[3] + d[5]), d[0] - d[4]], atol=1e-12)


def test_model_facts():
    plant = _ur5_plant()
    assert plant.num_positions() == 6
    masses = [plant.GetBodyByName(n).default_mass() for n in ur5_model.LINK_NAMES]
    np.testing.assert_allclose(masses, ur5_model.LINK_MASSES)
    for i, name in enumerate(ur5_model.JOINT_NAMES):
        joint = plant.GetJointByName(name)
        np.testing.assert_allclose(joint.velocity_upper_limits(), [np.pi], rtol=1e-6)
        actuator = plant.GetJointActuatorByName(name)
        assert actuator.effort_limit() == ur5_model.JOINT_EFFORT_LIMITS[i]


def test_committed_sdf_is_generated_from_the_constants():
    assert ur5_model.SDF_PATH.read_text() == ur5_model.ur5_sdf()
