"""core.oracle: the true Jacobian of the discretised rod through the camera (no pydrake)."""

import math

import numpy as np
import pytest

from drake_rodservo.config.build import oracle_params
from drake_rodservo.core.oracle import (
    OracleError,
    chain_angles,
    relative_error,
    resample,
    shape_features,
    true_jacobian,
)
from drake_rodservo.core.rod_statics import chain_points, static_equilibrium


def _shape(pr, scenario, grip):
    base = np.array(scenario.rod.clamp_position)
    angle = math.radians(scenario.rod.clamp_angle_deg)
    theta = static_equilibrium(pr.geometry, base, angle, np.array(grip[:2]), grip[2])
    return chain_points(pr.geometry, theta, base, angle)


@pytest.fixture
def pr(scenario):
    return oracle_params(scenario, 1)


def test_chain_angles_invert_chain_points(pr, rng):
    theta = rng.normal(0, 0.1, pr.geometry.num_joints)
    pts = chain_points(pr.geometry, theta, np.array([0.5, -0.3]), 1.2)
    angles, base = chain_angles(pts)
    np.testing.assert_allclose(angles, theta, atol=1e-12)
    assert base == pytest.approx(1.2)
    line = resample(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]]), 5)
    np.testing.assert_allclose(line, [[0, 0], [1, 0], [1, 1], [1, 2], [1, 3]], atol=1e-12)


def test_true_jacobian_predicts_the_features_of_a_moved_grip(pr, scenario):
    """s(r + dr) = s(r) + J dr + O(|dr|^2): J from the oracle at the start predicts the
    features of the shape 2 units away to within a few hundredths of the change."""
    start = np.array([*scenario.robot.start[:2], math.radians(scenario.robot.start[2])])
    pts = _shape(pr, scenario, start)
    J = true_jacobian(pr.geometry, pts, pr.project, pr.basis, pr.num_points, pr.motion_units)
    assert J.shape == (pr.basis.size, 2)
    s0 = shape_features(pts, pr.project, pr.basis, pr.num_points)
    for dr in (np.array([2.0, 0.0]), np.array([-1.0, 2.0])):
        moved = start.copy()
        moved[:2] += dr * pr.motion_units
        s1 = shape_features(_shape(pr, scenario, moved), pr.project, pr.basis, pr.num_points)
        assert np.linalg.norm(s1 - s0 - J @ dr) < 0.03 * np.linalg.norm(s1 - s0)
    # the step hardly matters over two decades (the statics are smooth)
    J_fine = true_jacobian(pr.geometry, pts, pr.project, pr.basis, pr.num_points,
                           pr.motion_units, step=0.1)  # fmt: skip
    assert relative_error(J_fine, J) < 1e-4


def test_no_shape_at_a_perturbed_pose_is_an_oracle_error(pr, scenario):
    """A grip at the rod's full length from the clamp cannot move farther."""
    base = np.array(scenario.rod.clamp_position)
    straight = chain_points(pr.geometry, np.zeros(pr.geometry.num_joints), base,
                            math.radians(scenario.rod.clamp_angle_deg))  # fmt: skip
    with pytest.raises(OracleError, match=r"coordinate 0 moved by 1.0 units: no rod shape"):
        true_jacobian(pr.geometry, straight, pr.project, pr.basis, pr.num_points,
                      pr.motion_units)  # fmt: skip


def test_relative_error():
    J = np.array([[3.0, 0.0], [0.0, 4.0]])
    assert relative_error(J, J) == 0.0
    assert relative_error(np.zeros((2, 2)), J) == 1.0
    assert math.isnan(relative_error(J, np.full((2, 2), np.nan)))
