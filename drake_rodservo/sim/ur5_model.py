"""UR5 kinematic and inertial facts, its DH forward kinematics, and the SDFormat writer.

The SDFormat file ``models/ur5/ur5.sdf`` is generated from the constants below by
``python -m drake_rodservo.sim.ur5_model`` (a test checks it is up to date), so the model and
the DH chain it is tested against share one source of truth. Every link frame is the
standard DH frame i of the UR5 (Universal Robots' published parameters), so joint i
rotates link i about the z axis of frame i-1 and q = 0 is the DH zero configuration.
No controller reads this module: it describes the simulated robot only.
"""

from __future__ import annotations

import numpy as np

from drake_rodservo.config.scenario import MODELS_DIR

# Universal Robots' published DH parameters of the UR5 (metres, radians).
DH_D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
DH_A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])

BASE_MASS = 4.0
LINK_MASSES = np.array([3.7, 8.393, 2.275, 1.219, 1.219, 0.1879])
# Centres of mass in the DH link frames (Universal Robots' published dynamics).
LINK_COMS = np.array(
    [
        [0.0, -0.02561, 0.00193],
        [0.2125, 0.0, 0.11336],
        [0.15, 0.0, 0.0265],
        [0.0, -0.0018, 0.01634],
        [0.0, 0.0018, 0.01634],
        [0.0, 0.0, -0.001159],
    ]
)
LINK_RADII = np.array([0.06, 0.054, 0.04, 0.035, 0.035, 0.032])
JOINT_SPEED_LIMIT = np.deg2rad(180.0)
JOINT_EFFORT_LIMITS = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])
JOINT_NAMES = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]
LINK_NAMES = [
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
]
# The gripper: a post down from the flange (along the flange z axis) and an L-shaped finger
# at its foot reaching FINGER_REACH back along -x; the grip frame sits at the finger's tip
# with z pointing opposite the flange z axis and x along flange x (the held end's tangent,
# away from the clamp). The wrist thus stands FINGER_REACH beyond the rod's held end, and
# a camera above the table sees that end instead of the wrist's top.
GRIPPER_LENGTH = 0.10
FINGER_REACH = 0.10
FINGER_SECTION = 0.02
GRIPPER_MASS = 0.3
# The red fiducial marker sits on top of the finger, ahead of the grip point along grip x,
# so that the camera sees it beside (not on top of) the held end of the rod.
MARKER_OFFSET = 0.035
MARKER_RADIUS = 0.012
# Colours: light grey links, dark grey joint housings and gripper (none within the rod's blue
# or the marker's red HSV range).
LINK_COLOR = "0.62 0.63 0.64 1"
COVER_COLOR = "0.22 0.22 0.24 1"
GRIPPER_COLOR = "0.15 0.15 0.15 1"


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """4x4 homogeneous transform Rz(theta) Tz(d) Tx(a) Rx(alpha) of the standard DH chain."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_forward_kinematics(q: np.ndarray) -> np.ndarray:
    """Pose (4x4) of the tool flange (DH frame 6) in the base frame for joint angles q."""
    q = np.asarray(q, dtype=float)
    if q.shape != (6,):
        raise ValueError(f"q must have shape (6,), got {q.shape}")
    T = np.eye(4)
    for i in range(6):
        T = T @ dh_transform(q[i], DH_D[i], DH_A[i], DH_ALPHA[i])
    return T


def _cylinder_inertia(mass: float, radius: float, length: float) -> tuple[float, ...]:
    """Diagonal inertia of a solid cylinder (axis along x) about its centre of mass."""
    ixx = 0.5 * mass * radius**2
    iyy = mass * (3 * radius**2 + length**2) / 12.0
    return ixx, iyy, iyy


def _cylinder_between(p: np.ndarray, q: np.ndarray) -> tuple[str, float]:
    """SDF pose string and length of a cylinder whose axis joins points p and q."""
    mid = 0.5 * (p + q)
    axis = q - p
    length = float(np.linalg.norm(axis))
    z = axis / length
    # Rotation taking the cylinder's z axis onto `axis`, written as roll-pitch-yaw.
    pitch = np.arccos(np.clip(z[2], -1.0, 1.0))
    yaw = np.arctan2(z[1], z[0])
    pose = f"{mid[0]:.6f} {mid[1]:.6f} {mid[2]:.6f} 0 {pitch:.6f} {yaw:.6f}"
    return pose, length


def _link_sdf(i: int) -> str:
    name, parent = LINK_NAMES[i], "base_link" if i == 0 else LINK_NAMES[i - 1]
    a, d, alpha = DH_A[i], DH_D[i], DH_ALPHA[i]
    length = max(abs(a), abs(d), 0.08)
    ixx, iyy, izz = _cylinder_inertia(LINK_MASSES[i], LINK_RADII[i], length)
    # Origin of frame i-1 (the joint axis this link turns about) seen from frame i.
    s, c = np.sin(alpha), np.cos(alpha)
    p_prev = -np.array([a, s * d, c * d])
    # Drawn as cylinders (a tube per link, a housing along each joint axis), as a UR5 looks:
    # VTK's tessellated capsules and spheres cost 4.4 ms of a 9.3 ms render of the default
    # start's cropped window on the CPU renderer, these cylinders 0.7 ms (repeated renders).
    visuals = ""
    if np.linalg.norm(p_prev) > 1e-9:
        pose, seg = _cylinder_between(p_prev, np.zeros(3))
        visuals = f"""
      <visual name="{name}_visual">
        <pose>{pose}</pose>
        <geometry><cylinder>
          <radius>{LINK_RADII[i] * 0.8:.4f}</radius><length>{seg:.6f}</length>
        </cylinder></geometry>
        <material><diffuse>{LINK_COLOR}</diffuse></material>
      </visual>"""
    visuals += f"""
      <visual name="{name}_joint_visual">
        <geometry><cylinder>
          <radius>{LINK_RADII[i]:.4f}</radius><length>{2 * LINK_RADII[i]:.4f}</length>
        </cylinder></geometry>
        <material><diffuse>{COVER_COLOR}</diffuse></material>
      </visual>"""
    com = LINK_COMS[i]
    return f"""
    <link name="{name}">
      <pose relative_to="{parent}">{a:.6f} 0 {d:.6f} {alpha:.10f} 0 0</pose>
      <inertial>
        <pose>{com[0]} {com[1]} {com[2]} 0 0 0</pose>
        <mass>{LINK_MASSES[i]}</mass>
        <inertia><ixx>{ixx:.6g}</ixx><iyy>{iyy:.6g}</iyy><izz>{izz:.6g}</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>{visuals}
    </link>
    <joint name="{JOINT_NAMES[i]}" type="revolute">
      <pose relative_to="{parent}">0 0 0 0 0 0</pose>
      <parent>{parent}</parent>
      <child>{name}</child>
      <axis>
        <xyz expressed_in="{parent}">0 0 1</xyz>
        <limit>
          <lower>{-2 * np.pi:.6f}</lower><upper>{2 * np.pi:.6f}</upper>
          <effort>{JOINT_EFFORT_LIMITS[i]}</effort><velocity>{JOINT_SPEED_LIMIT:.6f}</velocity>
        </limit>
        <dynamics><damping>0.5</damping></dynamics>
      </axis>
    </joint>"""


def ur5_sdf() -> str:
    """The UR5 (with its gripper, grip frame and fiducial marker) as SDFormat text."""
    links = "".join(_link_sdf(i) for i in range(6))
    g, d, w = GRIPPER_LENGTH, FINGER_REACH, FINGER_SECTION
    return f"""<?xml version="1.0"?>
<!-- Generated by `python -m drake_rodservo.sim.ur5_model`; do not edit by hand. -->
<sdf version="1.9">
  <model name="ur5">
    <link name="base_link">
      <inertial>
        <pose>0 0 0.03 0 0 0</pose>
        <mass>{BASE_MASS}</mass>
        <inertia><ixx>0.0072</ixx><iyy>0.0072</iyy><izz>0.0072</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="base_visual">
        <pose>0 0 0.03 0 0 0</pose>
        <geometry><cylinder><radius>0.075</radius><length>0.06</length></cylinder></geometry>
        <material><diffuse>0.3 0.3 0.3 1</diffuse></material>
      </visual>
    </link>{links}
    <link name="gripper">
      <pose relative_to="wrist_3_link">0 0 0 0 0 0</pose>
      <inertial>
        <pose>{-d / 3:.4f} 0 {2 * g / 3:.4f} 0 0 0</pose>
        <mass>{GRIPPER_MASS}</mass>
        <inertia><ixx>4e-4</ixx><iyy>6e-4</iyy><izz>4e-4</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="gripper_post">
        <pose>0 0 {g / 2} 0 0 0</pose>
        <geometry><box><size>0.03 0.04 {g}</size></box></geometry>
        <material><diffuse>{GRIPPER_COLOR}</diffuse></material>
      </visual>
      <visual name="gripper_finger">
        <pose>{-d / 2 + w / 4:.4f} 0 {g - w / 2:.4f} 0 0 0</pose>
        <geometry><box><size>{d + w / 2:.4f} {w} {w}</size></box></geometry>
        <material><diffuse>{GRIPPER_COLOR}</diffuse></material>
      </visual>
      <visual name="fiducial_marker">
        <pose>{-d + MARKER_OFFSET:.4f} 0 {g - w - 0.002:.4f} 0 0 0</pose>
        <geometry><cylinder><radius>{MARKER_RADIUS}</radius><length>0.004</length></cylinder></geometry>
        <material><diffuse>0.9 0.05 0.05 1</diffuse></material>
      </visual>
    </link>
    <joint name="flange_to_gripper" type="fixed">
      <parent>wrist_3_link</parent>
      <child>gripper</child>
    </joint>
    <frame name="tool0" attached_to="wrist_3_link"/>
    <frame name="grip" attached_to="gripper">
      <pose relative_to="gripper">{-d:.4f} 0 {g} {np.pi:.10f} 0 0</pose>
    </frame>
  </model>
</sdf>
"""


SDF_PATH = MODELS_DIR / "ur5" / "ur5.sdf"

if __name__ == "__main__":
    SDF_PATH.write_text(ur5_sdf())
    print(f"wrote {SDF_PATH}")
