"""The elastic rod in a Drake MultibodyPlant: bodies, midpoint joints, PD stiffness.

The chain's geometry and statics are in ``core.rod_statics``; this module adds it to a
plant. The stiffness k = E I / l of each joint is an in-plant PD actuator (implicit in SAP,
stable at large time steps) whose target is the rest angle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_rodservo.core.rod_statics import RodGeometry


@dataclass
class RodHandles:
    """What the scene keeps of the rod it added to a plant."""

    instance: object  # ModelInstanceIndex
    bodies: list
    geometry: RodGeometry


def add_elastic_rod(plant, rod, geo: RodGeometry, X_W_clamp) -> RodHandles:
    """Add the rod's bodies, joints and PD 'stiffness' actuators to a (discrete) plant.

    `rod` is the scenario's RodConfig (diameter, grip mass, damping, colour), `geo` its chain.

    Body 0 is welded to the world at X_W_clamp (x along the rod's fixed-end tangent).
    The caller connects the returned instance's desired state (rest angles, zero speed).
    """
    from pydrake.geometry import Cylinder
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.tree import PdControllerGains, RevoluteJoint, SpatialInertia

    instance = plant.AddModelInstance("rod")
    radius = rod.diameter / 2
    bodies = []
    R_body_cylinder = RotationMatrix.MakeYRotation(np.pi / 2)  # cylinder z axis -> body x axis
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
            RigidTransform(R_body_cylinder, [(start + end) / 2, 0, 0]),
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
        k = float(np.broadcast_to(geo.stiffness, (geo.num_joints,))[j - 1])
        actuator.set_controller_gains(PdControllerGains(p=k, d=rod.damping))
    return RodHandles(instance=instance, bodies=bodies, geometry=geo)


def _fixed_offset_frame(name, body, x):
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, body.body_frame(), RigidTransform([x, 0.0, 0.0]))
