"""Drive a robot with the pydrake-free cores: the loop a real UR5 + camera would run.

The loop is ``core.servo.observe`` (perception and features, as the FeatureExtractor
system), ``core.servo.step`` (the estimator, supervisor, gain adapter and controller
pieces that the Diagram's systems run, composed in the same order) and the supervisor's
end rules (``core.end_rules``): no policy of its own. Its settings come from a scenario
(``config.build.servo_params``). Only `SimulatedRobot` below touches the simulator; on a
real setup write a class with the same two methods around your camera driver and your
robot's Cartesian command (e.g. URScript servoL), keeping the units: frames RGB uint8,
poses in metres and radians. The target s* comes from an image of the desired shape.

    .venv/bin/python examples/real_robot.py [--steps 400] [--scenario FILE]
"""

from __future__ import annotations

import argparse

import numpy as np
from threadpoolctl import threadpool_limits

from drake_rodservo.config.build import (
    feature_basis,
    load_scenario,
    perception_params,
    servo_params,
)
from drake_rodservo.core import servo
from drake_rodservo.core.end_rules import EndRules


class SimulatedRobot:
    """The hardware interface: a camera frame in, an absolute grip pose command out."""

    def __init__(self, scenario):
        from drake_rodservo.sim.motion import SceneRun  # the only pydrake import
        from drake_rodservo.sim.scene import build_scene

        self._run = SceneRun.start(build_scene(scenario))
        self._period = 1.0 / scenario.camera.rate_hz

    def frame(self) -> np.ndarray:
        return np.array(self._run.output("color_image").data)[:, :, :3]

    def move_to(self, r: np.ndarray) -> None:
        """Command the grip pose r (x, y[, yaw]) and wait one camera period."""
        self._run.set_command(r)
        self._run.advance(self._period)


def target_image(scenario) -> np.ndarray:
    """An image of the desired shape (here: the simulator driven to task.target)."""
    from drake_rodservo.run.target import record_target

    return record_target(scenario).image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--scenario", default=None, help="scenario YAML (default: the default)")
    args = parser.parse_args()
    s = load_scenario(args.scenario)
    params = servo_params(s)
    perception, basis = perception_params(s.perception), feature_basis(s.features)

    goal = servo.observe(target_image(s), perception, basis)
    if not goal.valid:
        raise SystemExit(f"the target image holds no rod: {goal.message}")
    robot = SimulatedRobot(s)
    state, rules = servo.initial_state(params), EndRules(s.controller)
    end = rules.initial()
    for k in range(args.steps):
        obs = servo.observe(robot.frame(), perception, basis)
        if not obs.valid:
            print(f"step {k}: {obs.message}; holding still")
        state, out = servo.step(params, state, obs.features if obs.valid else None,
                                goal.features, obs.visible_fraction)  # fmt: skip
        robot.move_to(out.command)
        if not out.babbling:  # the supervisor's end rules (a real guard sends `clipped`)
            end = rules.update(end, out.pixel_error, out.valid, False, out.probing)
        if k % 50 == 0:
            print(f"step {k:4d}: pixel error {out.pixel_error:6.2f} px, lambda {out.gain:.2f}")
        if rules.reason(end):
            print(f"step {k}: {rules.reason(end)}: {rules.message(end)}")
            break


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):  # tiny matrices: no BLAS threads
        main()
