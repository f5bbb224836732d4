"""The servo's latency model (core.latency): what a late frame shows, the motion in
flight, and that the estimator and the law do better with it on a late plant than without."""

import dataclasses

import numpy as np
import pytest
from fake_robot import LinearRod

from drake_rodservo.config.build import servo_params
from drake_rodservo.core import servo
from drake_rodservo.core.control import SERVO, ControlParams, frame_command
from drake_rodservo.core.latency import ArmModel


def test_a_pure_delay_shows_the_command_of_age_plus_one_frames_before():
    arm = ArmModel(frame_age=2.0, lag_s=0.0, period=0.1)
    commands = [np.array([float(k)]) for k in range(8)]  # r_k = k
    state, r_prev = arm.initial(commands[0]), commands[0]
    for k in range(1, 8):
        r_k = commands[k]
        _, seen = arm.frame(state, r_prev)
        # the frame at t_k shows the grip at t_k - 2T, where r_k-3 had been reached
        assert seen[0] == max(k - 3, 0)
        assert arm.in_flight(state, r_prev)[0] == r_prev[0] - max(k - 3, 0)
        state, motion = arm.step(state, r_prev, r_k)
        assert motion[0] == (1.0 if k - 2 >= 1 else 0.0)  # dr_k-2, the next frame's news
        r_prev = r_k


def test_a_lag_approaches_the_command_by_its_time_constant():
    arm = ArmModel(frame_age=0.0, lag_s=0.1, period=0.1)
    state = arm.initial([0.0])
    for _ in range(1):
        state, _ = arm.step(state, [1.0], [1.0])
    assert arm.frame(state, [1.0])[1][0] == pytest.approx(1 - np.exp(-2.0))  # two periods


@pytest.mark.parametrize(("age", "lag"), [(-1.0, 0.0), (0.0, float("nan"))])
def test_a_negative_or_nan_latency_is_refused_by_name(age, lag):
    with pytest.raises(ValueError, match="ArmModel.(frame_age|lag_s)"):
        ArmModel(age, lag)


def test_off_the_estimators_motion_is_dr_itself():
    params = ControlParams(bound=np.array([1.0, 1.0]), motion_units=np.array([1e-3, 1e-3]),
                           r0=np.zeros(2), period=1 / 30)  # fmt: skip
    cmd = frame_command(params, np.zeros(2), np.eye(2), np.array([0.3, -0.2]), 1.0, SERVO)
    assert cmd.seen_dr is cmd.dr and cmd.arm_state is None


class LateRod(LinearRod):
    """A LinearRod seen through a rig's latency: its frame k shows the grip as a lagging
    arm had it `age` periods before (the twin's values, fixed: 2 periods, 0.1 s)."""

    def __init__(self, params, rng, age=2, lag_s=0.1):
        super().__init__(params, rng)
        self.truth = ArmModel(float(age), lag_s, params.period)
        self.state, self.r_prev = self.truth.initial(params.r0), np.asarray(params.r0, float)

    def frame(self, r_prev) -> np.ndarray:
        """s_k for the command r_k-1 held since the last frame."""
        self.state, _ = self.truth.step(self.state, self.r_prev, r_prev)
        self.r_prev = np.asarray(r_prev, float)
        return self.features(self.truth.frame(self.state, r_prev)[1])


def _run(params, rod, target, frames=400):
    state, errors, jerr = servo.initial_state(params), [], []
    for _ in range(frames):
        state, out = servo.step(params, state, rod.frame(state.command), target)
        if not out.babbling:
            errors.append(out.pixel_error)
            jerr.append(np.linalg.norm(out.jacobian - rod.A) / np.linalg.norm(rod.A))
    return np.array(errors), np.array(jerr)


def test_on_a_late_plant_the_model_keeps_J_right_and_the_law_from_overshooting(scenario):
    """At five times the paper's bound on a plant with the twin's latency, the model
    on against off (same seeded plants, same targets): a smaller J error after the
    approach and no overshoot past the threshold the run started above."""
    scenario.controller.v_max = 0.05
    params = servo_params(scenario)
    on = dataclasses.replace(params, arm=ArmModel(2.0, 0.1, params.period))
    results = {}
    for name, p in (("off", params), ("on", on)):
        rows = []
        for seed in range(4):
            rod = LateRod(p, np.random.default_rng(seed))
            target = rod.features(p.r0 + [0.02, -0.01])
            errors, jerr = _run(p, LateRod(p, np.random.default_rng(seed)), target)
            rows.append((np.median(jerr[len(jerr) // 2 :]), errors[-50:].max()))
        results[name] = np.array(rows)
    # J: the model's pairing is right (the plant is linear: J is exact when paired right)
    assert np.all(results["on"][:, 0] < 0.5 * results["off"][:, 0]), results
    assert np.all(results["on"][:, 1] < 1.0), results  # converged and held below 1 px
