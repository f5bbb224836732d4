"""The discretised elastic rod: chain geometry, its static equilibrium, and its Drake model.

The rod of length L is cut into N links of length l = L / N; the joints sit at the links'
midpoints, so the chain is a half-length link at each end with N - 1 full links between
(N + 1 bodies, N revolute joints about world z). A joint of stiffness k = E I / l then
reproduces the cantilever deflection P L^3 / (3 E I) to O(1 / (4 N^2)) (midpoint rule).
The stiffness is an in-plant PD actuator per joint (implicit in SAP, stable at large time
steps) whose target is the rest angle. Body j's frame sits at its proximal end with x
along the rod and z along world z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from drake_rodservo.scenario import RodConfig


@dataclass(frozen=True)
class RodGeometry:
    """Lengths and stiffness of the discretised rod (no pydrake)."""

    link_lengths: np.ndarray  # (N + 1,) lengths of the bodies, half links at both ends
    stiffness: float  # k = E I / l (N m / rad)
    rest_angles: np.ndarray  # (N,) joint angles of the unloaded rod
    link_masses: np.ndarray  # (N + 1,)

    @staticmethod
    def from_config(rod: RodConfig) -> RodGeometry:
        n = rod.num_links
        seg = rod.length / n
        lengths = np.full(n + 1, seg)
        lengths[0] = lengths[-1] = seg / 2
        area = np.pi * rod.diameter**2 / 4
        second_moment = np.pi * rod.diameter**4 / 64
        return RodGeometry(
            link_lengths=lengths,
            stiffness=rod.youngs_modulus * second_moment / seg,
            rest_angles=np.full(n, rod.rest_curvature * seg),
            link_masses=rod.density * area * lengths,
        )

    @property
    def num_joints(self) -> int:
        return len(self.rest_angles)


def chain_points(
    geometry: RodGeometry, angles: np.ndarray, p_base: np.ndarray, base_angle: float
) -> np.ndarray:
    """Points (N + 2, 2) of the chain: fixed end, every joint, held end (world x, y)."""
    headings = base_angle + np.concatenate([[0.0], np.cumsum(angles)])
    steps = geometry.link_lengths[:, None] * np.c_[np.cos(headings), np.sin(headings)]
    return np.vstack([p_base, p_base + np.cumsum(steps, axis=0)])


def wrap_angle(a: float) -> float:
    """Angle wrapped into (-pi, pi]."""
    return float(np.pi - np.mod(np.pi - a, 2 * np.pi))


def static_equilibrium(
    geometry: RodGeometry,
    p_base: np.ndarray,
    base_angle: float,
    p_end: np.ndarray,
    end_angle: float,
    initial: np.ndarray | None = None,
) -> np.ndarray:
    """Joint angles of least bending energy with both ends held (a discrete elastica).

    Minimises sum k / 2 (theta - theta_rest)^2 subject to the held end's position and
    tangent angle; the total turn is taken on the branch nearest the rest shape. Raises
    ValueError when no chain of this length reaches the held pose.
    """
    p_base, p_end = np.asarray(p_base, float), np.asarray(p_end, float)
    rest = geometry.rest_angles
    turn = rest.sum() + wrap_angle(end_angle - base_angle - rest.sum())

    def end_error(theta):
        return chain_points(geometry, theta, p_base, base_angle)[-1] - p_end

    def end_jacobian(theta):
        # Turning joint i (at chain point i + 1) swings the end about it: z x (end - joint).
        pts = chain_points(geometry, theta, p_base, base_angle)
        lever = pts[-1] - pts[1:-1]
        return np.vstack([-lever[:, 1], lever[:, 0]])

    def solve(x0):
        return minimize(
            lambda th: 0.5 * np.sum((th - rest) ** 2),
            x0,
            jac=lambda th: th - rest,
            constraints=[
                {"type": "eq", "fun": end_error, "jac": end_jacobian},
                {
                    "type": "eq",
                    "fun": lambda th: np.array([th.sum() - turn]),
                    "jac": lambda th: np.ones((1, len(th))),
                },
            ],
            method="SLSQP",
            options={"maxiter": 500, "ftol": 1e-14},
        )

    n = geometry.num_joints
    if initial is not None:
        guesses = [np.asarray(initial, float)]
    else:
        # A straight chain cannot shorten to first order, so start from bent shapes: the
        # first two bending modes, both signs, on top of a uniform turn.
        s_mode = np.linspace(0, 1, n)
        guesses = [
            np.full(n, turn / n) + a * np.sin(w * np.pi * s_mode) / n
            for w in (1.0, 2.0)
            for a in (2.0, -2.0)
        ]
    results = [solve(x0) for x0 in guesses]
    feasible = [r for r in results if np.linalg.norm(end_error(r.x)) < 1e-7]
    result = min(feasible or results, key=lambda r: r.fun)
    gap = np.linalg.norm(end_error(result.x))
    if gap > 1e-6:
        raise ValueError(
            f"no rod shape reaches the grip pose {p_end} at {np.degrees(end_angle):.1f} deg "
            f"(closest end {gap * 1e3:.2f} mm away)"
        )
    return result.x


@dataclass
class RodHandles:
    """What the scene keeps of the rod it added to a plant."""

    instance: object  # ModelInstanceIndex
    bodies: list
    geometry: RodGeometry


def add_elastic_rod(plant, rod: RodConfig, X_W_clamp) -> RodHandles:
    """Add the rod's bodies, joints and PD 'stiffness' actuators to a (discrete) plant.

    Body 0 is welded to the world at X_W_clamp (x along the rod's fixed-end tangent).
    The caller connects the returned instance's desired state (rest angles, zero speed).
    """
    from pydrake.geometry import Cylinder
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.tree import PdControllerGains, RevoluteJoint, SpatialInertia

    geo = RodGeometry.from_config(rod)
    instance = plant.AddModelInstance("rod")
    radius = rod.diameter / 2
    bodies = []
    X_cylinder = RotationMatrix.MakeYRotation(np.pi / 2)  # cylinder z axis -> body x axis
    last = len(geo.link_lengths) - 1
    for j, (length, mass) in enumerate(zip(geo.link_lengths, geo.link_masses, strict=True)):
        if j == last:
            mass += rod.grip_mass
        M = SpatialInertia.SolidCylinderWithMass(mass, radius, length, [1.0, 0.0, 0.0])
        body = plant.AddRigidBody(f"rod_link_{j}", instance, M.Shift([-length / 2, 0, 0]))
        # Cylinders (cheaper to render than capsules by 3x) overlap by half a radius at each
        # joint so that a bent joint shows no gap; the rod's two ends stay flush.
        start = 0.0 if j == 0 else -radius / 2
        end = length + (0.0 if j == last else radius / 2)
        plant.RegisterVisualGeometry(
            body,
            RigidTransform(X_cylinder, [(start + end) / 2, 0, 0]),
            Cylinder(radius, end - start),
            f"rod_visual_{j}",
            np.array(rod.color),
        )
        bodies.append(body)
    plant.WeldFrames(plant.world_frame(), bodies[0].body_frame(), X_W_clamp)
    for j in range(1, len(bodies)):
        parent = bodies[j - 1]
        joint_frame = plant.AddFrame(
            _fixed_offset_frame(f"rod_joint_{j}_parent", parent, geo.link_lengths[j - 1])
        )
        joint = plant.AddJoint(
            RevoluteJoint(f"rod_joint_{j}", joint_frame, bodies[j].body_frame(), [0, 0, 1])
        )
        actuator = plant.AddJointActuator(f"rod_stiffness_{j}", joint)
        actuator.set_controller_gains(PdControllerGains(p=geo.stiffness, d=rod.damping))
    return RodHandles(instance=instance, bodies=bodies, geometry=geo)


def _fixed_offset_frame(name, body, x):
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, body.body_frame(), RigidTransform([x, 0.0, 0.0]))
