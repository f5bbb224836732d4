"""The whole closed loop of the paper as one Diagram: camera to robot and back.

```
scene.color_image -> FeatureExtractor -> observation (centerline, s_k, valid)
observation, s* -> ServoController (core.servo.step: J_k, lambda_k, dr_k, r_k) -> command
ServoController.prediction (s_prev + J dr, from its state) -> FeatureExtractor.prior
s* -> FeatureExtractor.target (its curve's length: the rod's length in the image)
command -> scene.command (workspace guard, differential IK, UR5)
```

The controller updates once per camera period T; within the update the order of the
stages is the order of the code in ``core.servo.step``. Exported ports: input ``target``
(s*); outputs ``observation``, ``features``, ``feature_valid``, ``step`` (the last
StepOut and its Observation), ``command``, ``dr``, ``jacobian``, ``gain``,
``command_clipped``, ``color_image`` and the scene's evaluation outputs
``true_centerline`` and ``gripper_pose`` (never read by the loop).
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_rodservo.config.build import feature_basis, perception_params, servo_params
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.sim.scene import Scene, build_scene, camera_frame
from drake_rodservo.sim.systems import FeatureExtractor, ServoController


@dataclass
class ClosedLoop:
    scenario: Scenario
    diagram: Diagram
    scene: Scene
    controller: ServoController
    period: float


def build_closed_loop(s: Scenario, meshcat=None) -> ClosedLoop:
    """The closed-loop Diagram for scenario s (see the module docstring)."""
    period = 1.0 / s.camera.rate_hz
    scene = build_scene(s, with_camera=True, meshcat=meshcat)
    builder = DiagramBuilder()
    world = builder.AddSystem(scene.diagram)
    extractor = builder.AddSystem(
        FeatureExtractor(
            perception_params(s.perception),
            feature_basis(s.features),
            camera=lambda image, t: camera_frame(s, image, t),
        )
    )
    controller = builder.AddSystem(ServoController(servo_params(s), period))
    builder.Connect(world.GetOutputPort("color_image"), extractor.image_port)
    builder.Connect(extractor.observation_port, controller.observation_port)
    builder.Connect(controller.GetOutputPort("prediction"), extractor.prior_port)
    builder.Connect(controller.GetOutputPort("command"), world.GetInputPort("command"))
    builder.ExportInput(controller.target_port, "target")
    builder.ConnectInput("target", extractor.target_port)
    exports = {
        "observation": extractor.observation_port,
        "features": extractor.GetOutputPort("features"),
        "feature_valid": extractor.GetOutputPort("valid"),
    }
    for name in ("step", "command", "dr", "jacobian", "gain"):
        exports[name] = controller.GetOutputPort(name)
    for name in ("command_clipped", "true_centerline", "gripper_pose", "color_image"):
        exports[name] = world.GetOutputPort(name)
    for name, port in exports.items():
        builder.ExportOutput(port, name)
    diagram = builder.Build()
    diagram.set_name("rodservo_closed_loop")
    return ClosedLoop(s, diagram, scene, controller, period)
