"""Drake: the UR5 model, the rod plant, the scene, the servo LeafSystems, the closed loop."""

from drake_rodservo.sim.camera_noise import CameraNoise
from drake_rodservo.sim.closed_loop import ServoSystems, build_closed_loop, connect_servo
from drake_rodservo.sim.scene import build_scene
from drake_rodservo.sim.systems import (
    FeatureExtractor,
    GainAdapter,
    JacobianEstimator,
    ServoSupervisor,
    ShapeController,
)

__all__ = [
    "CameraNoise",
    "FeatureExtractor",
    "GainAdapter",
    "JacobianEstimator",
    "ServoSupervisor",
    "ServoSystems",
    "ShapeController",
    "build_closed_loop",
    "build_scene",
    "connect_servo",
]
