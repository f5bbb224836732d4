"""The whole closed loop of the paper as one Diagram: camera to robot and back.

```
scene.color_image -> CenterlineExtractor -> ShapeFeatureSystem -> s_k
s_k, dr_k-1 -> JacobianEstimatorSystem -> J_k -> GainAdapterSystem -> lambda_k
s_k, s*, J_k, lambda_k, babbling -> ShapeServoController -> dr_k
dr_k -> CartesianCommand (r_k = r_k-1 + dr_k) -> scene.command
```

Every stage updates at the camera period T; stage i runs at offset i * STAGE_OFFSET, so
one frame crosses the loop within the period in which it was taken. Exported ports:
input ``target`` (s*); outputs ``features``, ``feature_valid``, ``centerline``, ``rho``,
``jacobian``, ``gain``, ``dr``, ``error``, ``saturated``, ``hold``, ``babbling`` (this
step's dr came from babbling),
``prediction_error``, ``command``, ``command_clipped``, and the scene's evaluation outputs
``true_centerline`` and ``gripper_pose`` (never read by the loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_rodservo.perception_systems import CenterlineExtractor, ShapeFeatureSystem
from drake_rodservo.scenario import (
    Scenario,
    command_bound,
    estimator_of,
    feature_basis,
    gain_adapter,
    perception_params,
)
from drake_rodservo.scene import Scene, build_scene, start_command
from drake_rodservo.servo_systems import (
    BabblingSource,
    CartesianCommand,
    GainAdapterSystem,
    JacobianEstimatorSystem,
    ShapeServoController,
    babbling_offsets,
)

STAGE_OFFSET = 0.001  # s between pipeline stages within one camera period


@dataclass
class ClosedLoop:
    scenario: Scenario
    diagram: Diagram
    scene: Scene
    period: float

    @property
    def pipeline_delay(self) -> float:
        """Time after a frame at which the whole loop has reacted to it."""
        return 6 * STAGE_OFFSET


def initial_jacobian(s: Scenario) -> np.ndarray:
    """J0 of the estimator: zeros, or seeded random entries (a wrong initial model)."""
    p, q = 2 * (s.features.order + 1), s.robot.num_commands
    if s.estimator.initial_jacobian == "zeros":
        return np.zeros((p, q))
    rng = np.random.default_rng(s.estimator.seed)
    return rng.normal(0.0, s.estimator.initial_jacobian_scale, (p, q))


def build_closed_loop(s: Scenario, meshcat=None) -> ClosedLoop:
    """The closed-loop Diagram for scenario s (see the module docstring)."""
    period = 1.0 / s.camera.rate_hz
    if 6 * STAGE_OFFSET >= period:
        raise ValueError(f"camera.rate_hz: {s.camera.rate_hz} Hz leaves no time for the loop")
    scene = build_scene(s, with_camera=True, meshcat=meshcat)
    params, basis, estimator = (
        perception_params(s.perception),
        feature_basis(s.features),
        estimator_of(s),
    )
    p, q, unit = basis.size, s.robot.num_commands, s.controller.motion_unit

    builder = DiagramBuilder()
    world = builder.AddSystem(scene.diagram)
    extractor = builder.AddSystem(CenterlineExtractor(params, period, 0.0))
    features = builder.AddSystem(
        ShapeFeatureSystem(basis, params.num_points, period, 1 * STAGE_OFFSET)
    )
    jacobian = builder.AddSystem(
        JacobianEstimatorSystem(estimator, initial_jacobian(s), period, 2 * STAGE_OFFSET)
    )
    gain = builder.AddSystem(
        GainAdapterSystem(gain_adapter(s.gain), p, q, period, 3 * STAGE_OFFSET)
    )
    offsets = babbling_offsets(
        s.babbling.steps,
        s.babbling.amplitude / unit,
        np.radians(s.babbling.yaw_amplitude_deg) / unit,
        q,
    )
    babbling = builder.AddSystem(BabblingSource(offsets, period, 4 * STAGE_OFFSET))
    bound = command_bound(s)  # |dr_i| <= v_max T, in controller units
    controller = builder.AddSystem(ShapeServoController(p, q, bound, period, 4 * STAGE_OFFSET))
    command = builder.AddSystem(CartesianCommand(start_command(s), unit, period, 5 * STAGE_OFFSET))

    c = builder.Connect
    c(world.GetOutputPort("color_image"), extractor.image_port)
    c(extractor.GetOutputPort("centerline"), features.centerline_port)
    c(extractor.GetOutputPort("rho"), features.rho_port)
    c(extractor.GetOutputPort("valid"), features.valid_in_port)
    c(features.GetOutputPort("features"), jacobian.features_port)
    c(features.GetOutputPort("valid"), jacobian.valid_port)
    c(controller.GetOutputPort("dr"), jacobian.dr_port)
    c(jacobian.GetOutputPort("jacobian"), gain.jacobian_port)
    c(features.GetOutputPort("features"), gain.features_port)
    c(features.GetOutputPort("valid"), gain.valid_port)
    c(babbling.GetOutputPort("active"), gain.babbling_port)
    c(features.GetOutputPort("features"), controller.features_port)
    c(features.GetOutputPort("valid"), controller.valid_port)
    c(jacobian.GetOutputPort("jacobian"), controller.jacobian_port)
    c(gain.GetOutputPort("gain"), controller.gain_port)
    c(babbling.GetOutputPort("dr"), controller.babbling_dr_port)
    c(babbling.GetOutputPort("active"), controller.babbling_port)
    c(controller.GetOutputPort("dr"), command.dr_port)
    c(command.GetOutputPort("command"), world.GetInputPort("command"))

    builder.ExportInput(gain.target_port, "target")
    builder.ConnectInput("target", controller.target_port)
    exports = {
        "features": features.GetOutputPort("features"),
        "feature_valid": features.GetOutputPort("valid"),
        "residual": features.GetOutputPort("residual"),
        "centerline": extractor.GetOutputPort("centerline"),
        "rho": extractor.GetOutputPort("rho"),
        "jacobian": jacobian.GetOutputPort("jacobian"),
        "prediction_error": jacobian.GetOutputPort("prediction_error"),
        "gain": gain.GetOutputPort("gain"),
        "dr": controller.GetOutputPort("dr"),
        "error": controller.GetOutputPort("error"),
        "saturated": controller.GetOutputPort("saturated"),
        "hold": controller.GetOutputPort("hold"),
        "babbling": controller.GetOutputPort("babbled"),
        "command": command.GetOutputPort("command"),
    }
    for name in ("command_clipped", "true_centerline", "gripper_pose", "color_image"):
        exports[name] = world.GetOutputPort(name)
    for name, port in exports.items():
        builder.ExportOutput(port, name)
    diagram = builder.Build()
    diagram.set_name("rodservo_closed_loop")
    return ClosedLoop(s, diagram, scene, period)
