"""The simulated world as one Drake Diagram: UR5 + elastic rod + clamp + table + camera.

``build_scene(scenario)`` returns a :class:`Scene` whose diagram exports

- input ``command``: planar grip command r = (x, y) or (x, y, yaw) (world frame, m, rad);
- output ``color_image``: the camera's RGBA image as the camera delivers it, with
  camera.noise_std of pixel noise (``sim.camera_noise``); the only output a controller
  may use;
- output ``command_clipped``: 1.0 when the workspace guard moved the last command;
- outputs ``gripper_pose`` (x, y, yaw of the held end) and ``true_centerline``
  (2 (N + 2) world x, y of the chain points, fixed end first), for tests, targets and
  plots only: nothing downstream of the camera reads them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    MakeRenderEngineGl,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineGlParams,
    RenderEngineVtkParams,
    Role,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import JacobianWrtVariable, PdControllerGains
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, Multiplexer
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from drake_rodservo.config.build import (
    camera_period,
    rod_geometry,
    start_command,
    workspace_guard,
)
from drake_rodservo.config.scenario import MODELS_DIR, Scenario
from drake_rodservo.core.linalg import solve
from drake_rodservo.core.rod_statics import static_equilibrium
from drake_rodservo.sim import ur5_model
from drake_rodservo.sim.camera_noise import CameraNoise
from drake_rodservo.sim.cropped_camera import CroppedColorCamera
from drake_rodservo.sim.raster import RasterCamera
from drake_rodservo.sim.rod import RodHandles, add_elastic_rod

PACKAGE_XML = MODELS_DIR / "package.xml"
UR5_URL = "package://drake_rodservo/ur5/ur5.sdf"
SCENE_URL = "package://drake_rodservo/scene.dmd.yaml"


def make_parser(plant: MultibodyPlant) -> Parser:
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PACKAGE_XML))
    return parser


def X_W_clamp(s: Scenario) -> RigidTransform:
    """Pose of the rod's fixed end: x along its tangent, in the plane z = rod.height."""
    x, y = s.rod.clamp_position
    return RigidTransform(
        RotationMatrix.MakeZRotation(np.radians(s.rod.clamp_angle_deg)), [x, y, s.rod.height]
    )


def X_W_grip(s: Scenario, r: np.ndarray) -> RigidTransform:
    """Grip frame pose for a planar command r = (x, y[, yaw]); q = 2 keeps the start yaw."""
    yaw = r[2] if len(r) == 3 else np.radians(s.robot.start[2])
    return RigidTransform(RotationMatrix.MakeZRotation(yaw), [r[0], r[1], s.rod.height])


class PlanarMotionCommand(LeafSystem):
    """Planar grip command r -> desired grip pose, through the workspace guard.

    .. pydrake_system::

        name: PlanarMotionCommand
        input_ports:
        - command
        output_ports:
        - X_WG_desired
        - clipped
    """

    def __init__(self, scenario: Scenario):
        super().__init__()
        self._scenario = scenario
        self._guard = workspace_guard(scenario)
        # The model value (what ``command.Allocate()`` gives) is the start pose: fixed at it,
        # a default Context holds the grip where it starts.
        self.command_port = self.DeclareVectorInputPort(
            "command", BasicVector(start_command(scenario))
        )
        # Both depend on the command alone (not on time): the differential IK reads the
        # pose at each of its steps, and it is computed once per new command.
        only_command = {self.command_port.ticket()}
        self.DeclareAbstractOutputPort(
            "X_WG_desired", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose,
            prerequisites_of_calc=only_command,
        )  # fmt: skip
        self.DeclareVectorOutputPort("clipped", 1, self._calc_clipped,
                                     prerequisites_of_calc=only_command)  # fmt: skip

    def _calc_pose(self, context, output):
        r, _ = self._guard.clip(self.command_port.Eval(context))
        output.set_value(X_W_grip(self._scenario, r))

    def _calc_clipped(self, context, output):
        output.SetAtIndex(0, float(self._guard.clip(self.command_port.Eval(context))[1]))


class GroundTruth(LeafSystem):
    """Plant body poses -> true rod centerline and held-end pose (evaluation only)."""

    def __init__(self, plant: MultibodyPlant, rod: RodHandles, grip_frame):
        super().__init__()
        self._rod = rod
        self._indices = [b.index() for b in rod.bodies]
        self._grip_body = grip_frame.body().index()
        self._X_BG = grip_frame.GetFixedPoseInBodyFrame()
        self.poses_port = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        n = len(rod.bodies) + 1
        self.DeclareVectorOutputPort("true_centerline", 2 * n, self._calc_centerline)
        self.DeclareVectorOutputPort("gripper_pose", 3, self._calc_gripper)

    def _calc_centerline(self, context, output):
        poses = self.poses_port.Eval(context)
        starts = [poses[int(i)].translation()[:2] for i in self._indices]
        last = poses[int(self._indices[-1])]
        end = last.multiply([self._rod.geometry.link_lengths[-1], 0, 0])[:2]
        output.SetFromVector(np.concatenate(starts + [end]))

    def _calc_gripper(self, context, output):
        X_WG = self.poses_port.Eval(context)[int(self._grip_body)].multiply(self._X_BG)
        yaw = RollPitchYaw(X_WG.rotation()).yaw_angle()
        output.SetFromVector([*X_WG.translation()[:2], yaw])


@dataclass
class Scene:
    """The built diagram and the handles needed to initialise and inspect it."""

    scenario: Scenario
    diagram: Diagram
    plant: MultibodyPlant
    controller_plant: MultibodyPlant
    rod: RodHandles
    ur5: object
    diff_ik: DifferentialInverseKinematicsIntegrator
    camera: RgbdSensor
    q_ur5_start: np.ndarray  # UR5 joint angles at robot.start (also the plant's default)
    rod_angles_start: np.ndarray  # rod joint angles at robot.start (the plant's default)
    rebuild: object = None  # s -> the Diagram of scenario s built like this one's

    def set_start_state(self, context) -> None:
        """Put robot, rod and IK at the scenario's start pose with the rod at equilibrium.

        A default Context already is this start (the plant's default positions are the
        pose, and the differential IK starts from the measured joints at initialisation);
        this puts a used Context back there. `context`: the scene's own or a containing one.
        """
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.plant.SetPositions(plant_context, self.ur5, self.q_ur5_start)
        self.plant.SetPositions(plant_context, self.rod.instance, self.rod_angles_start)
        self.diff_ik.SetPositions(
            self.diff_ik.GetMyMutableContextFromRoot(context), self.q_ur5_start
        )

    def weld_gap(self, context) -> float:
        """Distance (m) between the rod's held end and the gripper's grip point."""
        pc = self.plant.GetMyContextFromRoot(context)
        last = self.rod.bodies[-1]
        p_end = self.plant.EvalBodyPoseInWorld(pc, last).multiply(
            [self.rod.geometry.link_lengths[-1], 0, 0]
        )
        p_grip = self.plant.GetFrameByName("grip", self.ur5).CalcPoseInWorld(pc).translation()
        return float(np.linalg.norm(p_end - p_grip))


def solve_ur5_ik(
    plant: MultibodyPlant, X_WG: RigidTransform, tol: float = 1e-9, q0=None
) -> np.ndarray:
    """UR5 joint angles placing the grip frame at X_WG (damped Newton with steps of at most
    0.2 rad, elbow up, tool down; from q0 when given, so that a path is followed
    continuously). Without q0 the angles are wrapped into [-pi, pi) (within the joints'
    +-2 pi limits)."""
    context = plant.CreateDefaultContext()
    grip = plant.GetFrameByName("grip")
    p = X_WG.translation()
    q = np.array([np.arctan2(p[1], p[0]) - np.pi, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0])
    if q0 is not None:
        q = np.asarray(q0, dtype=float).copy()
    for _ in range(200):
        plant.SetPositions(context, q)
        X = grip.CalcPoseInWorld(context)
        err_rot = (X_WG.rotation() @ X.rotation().inverse()).ToAngleAxis()
        err = np.concatenate([err_rot.angle() * err_rot.axis(), p - X.translation()])
        if np.linalg.norm(err) < tol:
            return q if q0 is not None else (q + np.pi) % (2 * np.pi) - np.pi
        J = plant.CalcJacobianSpatialVelocity(
            context,
            JacobianWrtVariable.kQDot,
            grip,
            [0, 0, 0],
            plant.world_frame(),
            plant.world_frame(),
        )
        dq = solve(J.T @ J + 1e-6 * np.eye(6), J.T @ err, "the damped IK's J^T J + 1e-6 I")
        q = q + dq * min(1.0, 0.2 / max(np.abs(dq).max(), 1e-12))
    raise ValueError(
        f"the UR5 cannot reach the grip pose at {p} (IK residual {np.linalg.norm(err):.2e})"
    )


def _add_ur5_controller_plant(s: Scenario) -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    make_parser(plant).AddModels(url=UR5_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.Finalize()
    return plant


RENDERER = "rodservo_renderer"
VTK_CLEAR_COLOR = (204 / 255, 229 / 255, 1.0, 1.0)  # RenderEngineVtkParams' default


def camera_config(s: Scenario) -> CameraConfig:
    """The scenario's camera as Drake's CameraConfig (intrinsics, clipping, depth range,
    pose X_PB in the world, frame rate, renderer): the one place its settings are read.
    The scene builds its sensor from ``MakeCameras()`` of it; ``ApplyCameraConfig`` is not
    used because the scene adds its own renderer (the table as background) and a cropped
    render, and publishes nothing on LCM."""
    c = s.camera
    return CameraConfig(
        name="camera", width=c.width, height=c.height,
        focal=CameraConfig.FovDegrees(y=c.fov_y_deg),
        clipping_near=0.05, clipping_far=5.0, z_near=0.06, z_far=4.9,
        X_PB=Transform(RigidTransform(RollPitchYaw(np.radians(c.rpy_deg)), c.position)),
        renderer_name=RENDERER,
        renderer_class="RenderEngineGl" if c.renderer == "gl" else "RenderEngineVtk",
        fps=c.rate_hz, rgb=True, depth=False,
    )  # fmt: skip


def _camera_core(s: Scenario) -> RenderCameraCore:
    return camera_config(s).MakeCameras()[0].core()


def X_W_camera(s: Scenario) -> RigidTransform:
    return camera_config(s).X_PB.GetDeterministicValue()


def _make_camera(s: Scenario, scene_graph, clear_color=None) -> RgbdSensor:
    c = s.camera
    if c.renderer == "raster":  # sim.raster: this project's CPU rasteriser, on the query
        background = VTK_CLEAR_COLOR if clear_color is None else (
            clear_color.r(), clear_color.g(), clear_color.b(), clear_color.a())  # fmt: skip
        return RasterCamera(scene_graph, _camera_core(s), X_W_camera(s), background)
    params = RenderEngineGlParams() if c.renderer == "gl" else RenderEngineVtkParams()
    if clear_color is not None:  # an Rgba; VTK wants its r, g, b as an array
        rgb = np.array([clear_color.r(), clear_color.g(), clear_color.b()])
        params.default_clear_color = clear_color if c.renderer == "gl" else rgb
    if c.renderer == "gl":
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineGl(params))
    else:
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(params))
    config = camera_config(s)
    color, depth = config.MakeCameras()
    camera = RgbdSensor(scene_graph.world_frame_id(), config.X_PB.GetDeterministicValue(),
                        color, depth)  # fmt: skip
    camera.set_name("camera")
    return camera


def build_scene(s: Scenario, with_camera: bool = True, meshcat=None) -> Scene:
    """Build the world Diagram for scenario s (see the module docstring for its ports)."""
    builder = DiagramBuilder()
    # Unsampled output ports: the plant then steps by a discrete update, as the servo's
    # systems do, and all updates at a camera frame are computed from one Context. (With
    # sampled ports it steps by an unrestricted update, applied first, which made every
    # frame that falls on a plant step render and perceive twice.)
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=s.plant.time_step,
            discrete_contact_approximation="sap",
            use_sampled_output_ports=False,
        ),
        builder,
    )
    parser = make_parser(plant)
    parser.AddModels(url=SCENE_URL)
    ur5 = plant.GetModelInstanceByName("ur5")
    clamp = plant.GetModelInstanceByName("clamp")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("clamp_base", clamp), X_W_clamp(s))
    rod = add_elastic_rod(plant, s.rod, rod_geometry(s.rod), X_W_clamp(s))
    # The SDFormat parser made one actuator per joint (with its effort limit): make them PD.
    for i, joint_name in enumerate(ur5_model.JOINT_NAMES):
        actuator = plant.GetJointActuatorByName(joint_name, ur5)
        actuator.set_controller_gains(PdControllerGains(p=s.robot.kp[i], d=s.robot.kd[i]))
        actuator.set_default_gear_ratio(1.0)
        actuator.set_default_rotor_inertia(s.robot.reflected_inertia[i])
    grip = plant.GetFrameByName("grip", ur5)
    X_BG = grip.GetFixedPoseInBodyFrame()
    plant.AddWeldConstraint(
        rod.bodies[-1], RigidTransform([rod.geometry.link_lengths[-1], 0, 0]), grip.body(), X_BG
    )
    # A position-controlled UR5 compensates its own weight; the rod moves in a horizontal
    # plane whose joints carry its weight.
    plant.set_gravity_enabled(ur5, False)
    plant.set_gravity_enabled(rod.instance, False)
    _add_occluders(plant, s)
    plant.Finalize()
    controller_plant = _add_ur5_controller_plant(s)
    q_ur5, rod_angles = start_positions(s, controller_plant, rod)
    plant.SetDefaultPositions(ur5, q_ur5)
    plant.SetDefaultPositions(rod.instance, rod_angles)

    if s.rod.yield_stress > 0:  # a plastic rod: its rest angles move (sim.plastic)
        from drake_rodservo.core.plasticity import yield_moment
        from drake_rodservo.sim.plastic import PlasticRod

        plastic = builder.AddSystem(PlasticRod(
            rod.geometry.stiffness, rod.geometry.rest_angles,
            yield_moment(s.rod.yield_stress, s.rod.diameter), s.rod.hardening,
            s.plant.time_step))  # fmt: skip
        builder.Connect(plant.get_state_output_port(rod.instance), plastic.state_port)
        builder.Connect(plastic.get_output_port(), plant.get_desired_state_input_port(rod.instance))
    else:
        rest = np.concatenate([rod.geometry.rest_angles, np.zeros(rod.geometry.num_joints)])
        rod_target = builder.AddSystem(ConstantVectorSource(rest))
        builder.Connect(rod_target.get_output_port(),
                        plant.get_desired_state_input_port(rod.instance))  # fmt: skip

    diff_ik = builder.AddSystem(
        DifferentialInverseKinematicsIntegrator(
            controller_plant,
            controller_plant.world_frame(),
            controller_plant.GetFrameByName("grip"),
            s.plant.diff_ik_time_step,
            _diff_ik_parameters(s, controller_plant),
        )
    )
    # At initialisation the integrator starts from the measured joint angles (the plant's
    # default positions are the start pose), so a default Context is a valid start.
    builder.Connect(plant.get_state_output_port(ur5), diff_ik.GetInputPort("robot_state"))
    diff_ik.set_name("differential_ik")
    command = builder.AddSystem(PlanarMotionCommand(s))
    command.set_name("planar_motion_command")
    builder.Connect(command.GetOutputPort("X_WG_desired"), diff_ik.GetInputPort("X_AE_desired"))
    # PD toward the IK joint targets with zero desired speed: a well-damped position servo.
    # (The staircase derivative of the IK output as desired speed made the tool overshoot
    # a 0.3 mm step by 29 % one camera period later.)
    zero_speed = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    desired = builder.AddSystem(Multiplexer([6, 6]))
    builder.Connect(diff_ik.get_output_port(), desired.get_input_port(0))
    builder.Connect(zero_speed.get_output_port(), desired.get_input_port(1))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(ur5))
    if s.twin.enabled:  # the rig's arm: a first-order lag at the robot's rate
        from drake_rodservo.sim.twin import CommandLag

        lag = builder.AddSystem(CommandLag(start_command(s), s.twin.command_lag_s,
                                           s.twin.command_rate_hz))  # fmt: skip
        builder.Connect(lag.GetOutputPort("command"), command.command_port)
        builder.ExportInput(lag.command_port, "command")
    else:
        builder.ExportInput(command.command_port, "command")
    builder.ExportOutput(command.GetOutputPort("clipped"), "command_clipped")

    truth = builder.AddSystem(GroundTruth(plant, rod, grip))
    truth.set_name("ground_truth")
    builder.Connect(plant.get_body_poses_output_port(), truth.poses_port)
    builder.ExportOutput(truth.GetOutputPort("true_centerline"), "true_centerline")
    builder.ExportOutput(truth.GetOutputPort("gripper_pose"), "gripper_pose")

    camera = cropped = None
    if with_camera:
        if not s.camera.render_robot:
            _hide_arm_from_camera(plant, scene_graph, ur5)
        clear_color = None
        if s.camera.table_as_background and not s.camera.render_robot and not s.occluders:
            clear_color = _table_to_background(plant, scene_graph)
        camera = builder.AddSystem(_make_camera(s, scene_graph, clear_color))
        builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
        color = camera.color_image_output_port()
        if s.camera.renderer == "raster":
            pass  # it draws only the shapes: no window to crop
        elif clear_color is not None and s.camera.crop_render:
            cropped = builder.AddSystem(
                CroppedColorCamera(scene_graph, _camera_core(s), X_W_camera(s))
            )
        elif s.camera.crop_render:  # the arm or an occluder drawn, the table as geometry
            cropped = builder.AddSystem(CroppedColorCamera(
                scene_graph, _camera_core(s), X_W_camera(s),
                window_ids=_perceived_geometry(plant, scene_graph, ur5), fill="dominant",
            ))  # fmt: skip
        if cropped is not None:
            cropped.set_name("cropped_camera")
            builder.Connect(scene_graph.get_query_output_port(), cropped.get_input_port())
            color = cropped.GetOutputPort("color_image")
        if s.camera.noise_std > 0:
            noise = builder.AddSystem(CameraNoise(s.camera.noise_std, s.camera.noise_seed))
            builder.Connect(color, noise.image_port)
            color = noise.GetOutputPort("color_image")
        if s.twin.enabled:  # the rig's camera: frames 1-3 periods old
            from drake_rodservo.sim.twin import FrameDelay

            delay = builder.AddSystem(FrameDelay(camera_period(s),
                                                 tuple(s.twin.frame_delay), s.twin.seed,
                                                 s.camera.width, s.camera.height))  # fmt: skip
            builder.Connect(color, delay.image_port)
            color = delay.GetOutputPort("color_image")
        builder.ExportOutput(color, "color_image")
        builder.ExportOutput(camera.label_image_output_port(), "label_image")
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("rodservo_scene")
    if cropped is not None:
        cropped.calibrate(diagram.CreateDefaultContext())
    return Scene(s, diagram, plant, controller_plant, rod, ur5, diff_ik, camera, q_ur5, rod_angles,
                 lambda s2: build_scene(s2, with_camera, meshcat).diagram)  # fmt: skip


def start_positions(s: Scenario, controller_plant, rod: RodHandles):
    """UR5 joint angles and rod joint angles at robot.start, the rod at static equilibrium
    on the side chosen by ``core.rod_statics.static_equilibrium`` (never by round-off)."""
    X_WG = X_W_grip(s, start_command(s))
    q_ur5 = solve_ur5_ik(controller_plant, X_WG)
    yaw = RollPitchYaw(X_WG.rotation()).yaw_angle()
    angles = static_equilibrium(
        rod.geometry,
        X_W_clamp(s).translation()[:2],
        np.radians(s.rod.clamp_angle_deg),
        X_WG.translation()[:2],
        yaw,
    )
    return q_ur5, angles


def _diff_ik_parameters(s: Scenario, plant: MultibodyPlant):
    params = DifferentialInverseKinematicsParameters(6, 6)
    v_max = ur5_model.JOINT_SPEED_LIMIT
    params.set_joint_velocity_limits((-np.full(6, v_max), np.full(6, v_max)))
    v = s.robot.max_tool_speed
    params.set_end_effector_translational_velocity_limits([-v] * 3, [v] * 3)
    return params


def _table_to_background(plant, scene_graph):
    """Stop rendering the table top; return its diffuse colour to use as the clear colour."""
    inspector = scene_graph.model_inspector()
    table = plant.GetModelInstanceByName("table")
    colors = []
    for body_index in plant.GetBodyIndices(table):
        for geometry_id in plant.GetVisualGeometriesForBody(plant.get_body(body_index)):
            props = inspector.GetPerceptionProperties(geometry_id)
            if props is not None:
                colors.append(props.GetProperty("phong", "diffuse"))
                scene_graph.RemoveRole(plant.get_source_id(), geometry_id, Role.kPerception)
    return colors[0]


def _add_occluders(plant: MultibodyPlant, s: Scenario) -> None:
    """The scenario's occluders: boxes welded to the world, visual only (no collision)."""
    for i, box in enumerate(s.occluders):
        X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, np.radians(box.yaw_deg)), box.center)
        plant.RegisterVisualGeometry(
            plant.world_body(), X_WB, Box(*box.size), f"occluder_{i}", np.array(box.color)
        )


def _perceived_geometry(plant, scene_graph, ur5) -> list:
    """The geometries the perception looks for, whose boxes set a cropped render's window:
    the rod and the marker (not the arm's links, the table, the clamp or an occluder: each
    is drawn where it falls in the window, over the rod or beside it). Without the clamp's
    box the window of the default start is 352 x 160 instead of 384 x 192."""
    inspector = scene_graph.model_inspector()
    skip = set()
    for model in (ur5, *(plant.GetModelInstanceByName(m) for m in ("table", "clamp"))):
        for body_index in plant.GetBodyIndices(model):
            for gid in plant.GetVisualGeometriesForBody(plant.get_body(body_index)):
                if not inspector.GetName(gid).endswith("fiducial_marker"):
                    skip.add(gid)
    for gid in plant.GetVisualGeometriesForBody(plant.world_body()):
        if "occluder_" in inspector.GetName(gid):
            skip.add(gid)
    return [gid for gid in inspector.GetAllGeometryIds()
            if gid not in skip and inspector.GetPerceptionProperties(gid) is not None]  # fmt: skip


def _hide_arm_from_camera(plant, scene_graph, ur5) -> None:
    """Drop the perception role of the robot's geometry except the fiducial marker."""
    inspector = scene_graph.model_inspector()
    for body_index in plant.GetBodyIndices(ur5):
        for geometry_id in plant.GetVisualGeometriesForBody(plant.get_body(body_index)):
            if not inspector.GetName(geometry_id).endswith("fiducial_marker"):
                scene_graph.RemoveRole(plant.get_source_id(), geometry_id, Role.kPerception)
