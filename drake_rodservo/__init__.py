"""drake_rodservo: vision-based shape servoing of elastic rods, simulated in Drake.

Reproduces Qi et al., "Adaptive Shape Servoing of Elastic Rods using Parameterized
Regression Features and Auto-Tuning Motion Controls". The algorithm cores (features,
perception, estimators, gains, control law, supervisor, end rules) import no pydrake and
can drive a real robot; the Drake systems wrap them one per piece:

    from drake_rodservo import (load_scenario, build_scene, build_closed_loop,
        FeatureExtractor, JacobianEstimator, GainAdapter, ShapeController, ServoSupervisor)

The names are loaded on first use, so ``import drake_rodservo.core`` stays free of pydrake.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "load_scenario": "drake_rodservo.config.build",
    "Scenario": "drake_rodservo.config.scenario",
    "build_scene": "drake_rodservo.sim.scene",
    "build_closed_loop": "drake_rodservo.servo.loop",
    "connect_servo": "drake_rodservo.servo.loop",
    "ServoSystems": "drake_rodservo.servo.loop",
    "CameraNoise": "drake_rodservo.sim.camera_noise",
    "FeatureExtractor": "drake_rodservo.servo.systems",
    "JacobianEstimator": "drake_rodservo.servo.systems",
    "GainAdapter": "drake_rodservo.servo.systems",
    "ShapeController": "drake_rodservo.servo.systems",
    "ServoSupervisor": "drake_rodservo.servo.systems",
    "EndRuleMonitor": "drake_rodservo.servo.systems",
    "make_sim_station": "drake_rodservo.sim.station",
    "make_station": "drake_rodservo.run.station",
    "build_loop": "drake_rodservo.run.servo",
    "record_target": "drake_rodservo.run.target",
    "run_servo": "drake_rodservo.run.servo",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'drake_rodservo' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
