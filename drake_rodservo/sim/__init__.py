"""The simulated station: the UR5 model, the rod plant, the scene, the camera, the truth."""

from drake_rodservo.sim.camera_noise import CameraNoise
from drake_rodservo.sim.scene import build_scene
from drake_rodservo.sim.station import SimStation, make_sim_station

__all__ = ["CameraNoise", "SimStation", "build_scene", "make_sim_station"]
