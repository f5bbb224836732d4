"""The Diagram of the servo's systems and the pure loop (core.servo.step) give one policy.

On scripted streams (babbling, frames without a rod, partial views, NaN features, a
growing error and its recovery, a stall, its probe and another branch), every frame's dr,
J, lambda, command and mode of the systems, simulated by Drake, equal core.servo.step's.
"""

import dataclasses

import numpy as np
import pytest
from fake_camera import seen_for, servo_diagram
from fake_robot import LinearRod, SnappingRod
from pydrake.systems.analysis import Simulator

from drake_rodservo.config.build import servo_params
from drake_rodservo.core import servo
from drake_rodservo.core.end_rules import EndRules


def _pure(params, k_config, rod, target, frames, spoil=None):
    state, outs, rules = servo.initial_state(params), [], EndRules(k_config)
    end = rules.initial()
    for k in range(frames):
        s_k, visible = rod.features(state.command), 1.0
        if spoil is not None:
            s_k, visible = spoil(k, s_k)
        state, out = servo.step(params, state, s_k, target, visible, seen_for(visible))
        outs.append((out, rules.holding(end)))  # holding since an earlier frame
        if not out.babbling:
            end = rules.update(end, out.pixel_error, out.valid, False, out.probing)
        if rules.reason(end):
            break
    return outs, rules.reason(end)


def _simulated(params, k_config, rod, target, frames, spoil=None):
    diagram, systems, logs = servo_diagram(params, k_config, rod, target, spoil)
    simulator = Simulator(diagram)
    simulator.set_monitor(systems.end_rules.monitor)
    simulator.Initialize()
    context = simulator.get_context()
    simulator.AdvanceTo(frames * params.period)
    count = systems.end_rules.frames(context)
    data = {name: log.FindLog(context).data()[:, :count] for name, log in logs.items()}
    return data, systems.end_rules.end_reason(context), count


def _compare(params, k_config, make_rod, target, frames, spoil=None):
    outs, reason = _pure(params, k_config, make_rod(), target, frames, spoil)
    data, sim_reason, count = _simulated(params, k_config, make_rod(), target, frames, spoil)
    assert count == len(outs) and sim_reason == reason
    pure = {
        "dr": [o.dr for o, _ in outs],
        "command": [params.r0] + [o.command for o, _ in outs[:-1]],  # the held r_k-1
        "jacobian": [o.jacobian.reshape(-1) for o, _ in outs],
        "gain": [[o.gain] for o, _ in outs],
        "error": [o.error for o, _ in outs],
        "pixel_error": [[o.pixel_error] for o, _ in outs],
        "status": [[o.saturated, o.hold] for o, _ in outs],
        "diagnostics": [[o.updated, o.prediction_error, o.posterior_error] for o, _ in outs],
        "supervisor_status": [
            [o.babbling, o.recovering, o.probing, holding] for o, holding in outs
        ],  # fmt: skip
    }
    for name, rows in pure.items():
        got = data[name][:4] if name == "supervisor_status" else data[name]
        np.testing.assert_array_equal(got, np.array(rows, dtype=float).T, err_msg=name)
    return outs, reason


@pytest.fixture
def params(scenario):
    return servo_params(scenario)


def test_babbling_blind_nan_and_partial_frames(params, scenario):
    def spoil(k, s):
        if k % 17 == 5:
            return None, 0.0
        if k % 23 == 7:
            s = s.copy()
            s[2] = np.nan
        return s, (0.5 if k % 11 == 3 else 0.1 if k % 13 == 4 else 1.0)

    target = LinearRod(params, np.random.default_rng(7)).features(params.r0 + [0.01, 0.004])
    params = dataclasses.replace(params, hidden_weight=0.1)  # partial views weighted
    outs, _ = _compare(params, scenario.controller,
                       lambda: LinearRod(params, np.random.default_rng(7)), target, 200,
                       spoil)  # fmt: skip
    kinds = [(o.babbling, o.hold, o.valid) for o, _ in outs]
    assert sum(b for b, _, _ in kinds) == len(params.babbling)
    assert sum(h for _, h, _ in kinds) > 5 and sum(not v for _, _, v in kinds) > 10


def test_a_growing_error_its_recovery_and_the_end(params, scenario):
    rod = LinearRod(params, np.random.default_rng(11))
    sure = dataclasses.replace(params.estimator, initial_covariance=1e-8, U=0.0, dU=0.0)
    wrong = dataclasses.replace(params, J0=-rod.A, babbling=params.babbling[:0],
                                estimator=sure, max_recoveries=2)  # fmt: skip
    target = rod.features(params.r0 + [0.01, 0.0])
    outs, reason = _compare(wrong, scenario.controller,
                            lambda: LinearRod(params, np.random.default_rng(11)), target,
                            400)  # fmt: skip
    assert sum(o.recovering for o, _ in outs) > 10 and reason is not None


def test_a_stall_its_probe_and_the_other_branch_then_holding(params, scenario):
    rng = np.random.default_rng(3)
    rod = SnappingRod(params, np.random.default_rng(3), 0.0)
    perp = rng.normal(0.0, 1.0, params.p)
    perp -= rod.A @ np.linalg.lstsq(rod.A, perp, rcond=None)[0]
    offset = 0.8 * perp / np.linalg.norm(perp) * np.sqrt(params.p) * 25 + rod.A @ [-20, 0]
    probe = dataclasses.replace(params, J0=rod.A, max_recoveries=1, stall_steps=40,
                                floor_px=0.5, probe_radius=0.02)  # fmt: skip
    target = SnappingRod(params, np.random.default_rng(3), offset).features_on(
        params.r0 + [0.008, 0.0], True)  # fmt: skip
    outs, reason = _compare(probe, scenario.controller,
                            lambda: SnappingRod(params, np.random.default_rng(3), offset),
                            target, 1500)  # fmt: skip
    assert sum(o.probing for o, _ in outs) > 0 and any(h for _, h in outs)
    assert reason == "converged"


def test_the_arm_model_on_gives_one_policy_too(params, scenario):
    """With the latency model on (core.latency: a frame two and a half periods old, an arm
    lag of 0.1 s), the systems (the controller's second state group, its seen_dr port to
    the estimator) and core.servo.step still agree frame by frame."""
    from drake_rodservo.core.latency import ArmModel

    late = dataclasses.replace(params, arm=ArmModel(2.5, 0.1, params.period))
    target = LinearRod(params, np.random.default_rng(5)).features(params.r0 + [0.01, 0.004])
    rod = lambda: LinearRod(params, np.random.default_rng(5))  # noqa: E731
    outs, _ = _compare(late, scenario.controller, rod, target, 300)
    assert sum(not o.babbling for o, _ in outs) > 100
