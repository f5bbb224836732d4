"""run_servos: the babbling simulated once for several estimators gives each its own run."""

import copy

import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario
from drake_rodservo.run.servo import run_servo, run_servos
from drake_rodservo.run.target import record_target

pytestmark = pytest.mark.slow

SMALL = """
camera: {width: 320, height: 240, render_robot: false, noise_std: 1.0, noise_seed: 3}
perception: {opening_kernel: 1}
babbling: {steps: 6}
controller: {max_steps: 12, hold_steps: 0, settle_steps: 1}
"""


def test_shared_babbling_gives_every_estimator_its_own_run():
    base = load_scenario(text=SMALL)
    target = record_target(base)
    scenarios = []
    for kind, lambda0 in (("ukf", None), ("lkf", None), ("rls", 3.0)):
        s = copy.deepcopy(base)
        s.estimator.kind = kind
        if lambda0 is not None:
            s.gain.lambda0 = lambda0
        scenarios.append(s)
    moved = copy.deepcopy(base)
    moved.babbling.amplitude *= 2  # babbles otherwise: runs on its own
    scenarios.append(moved)
    sharing = []
    shared = run_servos(scenarios, target, sharing)
    assert len(sharing) == 2 and sharing[-1] is scenarios[2]  # lkf and rls shared, not moved
    for s, got in zip(scenarios, shared, strict=True):
        alone = run_servo(s, target)
        assert got.end_reason == alone.end_reason
        assert len(got.history) == len(alone.history) > 6
        for name, value in alone.history.arrays().items():
            np.testing.assert_array_equal(getattr(got.history, name), value, err_msg=name)
