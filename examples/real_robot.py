"""Drive a robot with the pydrake-free cores: the loop a real UR5 + camera would run.

Everything the controller needs comes from numpy/OpenCV/scipy modules (perception,
features, estimators, gains, control); only `Robot` below talks to hardware. Here `Robot`
is the simulator (so the script runs anywhere); on a real setup replace its two methods
with your camera driver and your robot's Cartesian increment command (e.g. URScript
servoL/speedL), keeping the units: frames in RGB uint8, motions in metres.

    .venv/bin/python examples/real_robot.py [--steps 400]
"""

from __future__ import annotations

import argparse

import numpy as np
from threadpoolctl import threadpool_limits

from drake_rodservo.control import bound_command, damped_command, pixel_error
from drake_rodservo.features import fit
from drake_rodservo.perception import PerceptionError, extract_centerline
from drake_rodservo.scenario import (
    command_bound,
    estimator_of,
    feature_basis,
    gain_adapter,
    load_scenario,
    perception_params,
)
from drake_rodservo.servo_systems import babbling_offsets


class Robot:
    """The hardware interface: a camera frame in, a Cartesian increment out."""

    def __init__(self, scenario):
        from drake_rodservo.motion import SceneRun
        from drake_rodservo.scene import build_scene

        self._run = SceneRun.start(build_scene(scenario))
        self._period = 1.0 / scenario.camera.rate_hz

    def frame(self) -> np.ndarray:
        return np.array(self._run.output("color_image").data)[:, :, :3]

    def move_by(self, dr_m: np.ndarray) -> None:
        self._run.set_command(self._run.command + dr_m)
        self._run.advance(self._period)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    s = load_scenario()
    params, basis = perception_params(s.perception), feature_basis(s.features)
    estimator, adapter = estimator_of(s), gain_adapter(s.gain)
    unit, bound = s.controller.motion_unit, command_bound(s)

    # The target: drive there once (here with the simulator's own motion) and keep s*.
    from drake_rodservo.servo import record_target

    s_target = record_target(s).features

    robot = Robot(s)
    p, q = basis.size, s.robot.num_commands
    state = estimator.initial_state(np.zeros((p, q)))
    lam = adapter.lambda0
    babble = np.diff(
        babbling_offsets(s.babbling.steps, s.babbling.amplitude / unit, 0.0, q), axis=0
    )
    s_prev, dr = None, np.zeros(q)
    for k in range(args.steps):
        try:
            c = extract_centerline(robot.frame(), params)
        except PerceptionError as e:
            print(f"step {k}: {e}; holding still")
            robot.move_by(np.zeros(q))
            continue
        features = fit(c.points, c.rho, basis).features
        if s_prev is not None:
            state, _ = estimator.update(state, features - s_prev, dr)  # eq. (15)-(21)
        s_prev = features
        J, e = estimator.jacobian(state), features - s_target
        if k < len(babble):
            dr = babble[k]  # Remark 2
        else:
            lam = adapter.step(lam, J, e)  # eq. (33)
            dr = damped_command(J, e, lam)  # eq. (30)
        dr, _ = bound_command(dr, bound)
        robot.move_by(unit * dr)
        err = pixel_error(basis, features, s_target)
        if k % 50 == 0:
            print(f"step {k:4d}: pixel error {err:6.2f} px, lambda {lam:.2f}")
        if k > len(babble) and err < s.controller.tolerance_px:
            print(f"step {k}: converged, pixel error {err:.2f} px")
            break


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):  # tiny matrices: no BLAS threads
        main()
