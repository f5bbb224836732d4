"""The one servo step (core.servo.step) as plain Python: its policy, tested once."""

import dataclasses

import numpy as np
import pytest
from fake_robot import LinearRod, SnappingRod

from drake_rodservo.config.build import servo_params
from drake_rodservo.core import servo, supervisor
from drake_rodservo.core.control import damped_command
from drake_rodservo.core.gains import bound_gain


@pytest.fixture
def params(scenario):
    return servo_params(scenario)


def _run(params, rod, target, frames, invalid=()):
    state, outs = servo.initial_state(params), []
    for k in range(frames):
        s_k = None if k in invalid else rod.features(state.command)
        state, out = servo.step(params, state, s_k, target)
        outs.append(out)
    return state, outs


def test_babbling_comes_first_closes_its_loop_and_then_eq_30_takes_over(params, rng):
    rod = LinearRod(params, rng)
    target = rod.features(params.r0 + [0.01, -0.005])
    nb = len(params.babbling)
    state, outs = _run(params, rod, target, nb + 1)
    assert all(o.babbling for o in outs[:nb]) and not outs[nb].babbling
    np.testing.assert_allclose([o.dr for o in outs[:nb]], params.babbling)
    np.testing.assert_allclose(outs[nb - 1].command, params.r0, atol=1e-12)  # closed loop
    # Frame nb: lambda from the updated J (the default "trust": the smallest lambda whose
    # step fits the bound less the margin), then dr by eq. (30), inside the bound, not
    # clipped.
    J, e = outs[nb].jacobian, outs[nb].error
    assert params.adapter.criterion == "trust" and params.adapter.margin == 0.05
    inside = (1 - params.adapter.margin) * params.bound
    lam = max(params.adapter.eps, bound_gain(J, e, inside, params.adapter.eps))
    assert outs[nb].gain == pytest.approx(lam)
    expected = damped_command(J, e, outs[nb].gain)
    assert np.all(np.abs(expected) <= params.bound * (1 + 1e-9)) and not outs[nb].saturated
    np.testing.assert_allclose(outs[nb].dr, expected)
    np.testing.assert_allclose(outs[nb].command, params.r0 + params.motion_units * expected)


def test_estimator_update_and_both_forms_of_t2(params, rng):
    rod = LinearRod(params, rng)
    target = rod.features(params.r0)
    state = servo.initial_state(params)
    state, first = servo.step(params, state, rod.features(state.command), target)
    assert np.isnan(first.prediction_error) and not first.updated  # nothing to compare yet
    x_before = state.estimator
    s1 = rod.features(state.command)
    state, out = servo.step(params, state, s1, target)
    ds, dr = s1 - rod.features(params.r0), first.dr
    expected_x, _ = params.estimator.update(x_before, ds, dr)
    np.testing.assert_allclose(out.jacobian, params.estimator.jacobian(expected_x))
    J_prior = params.estimator.jacobian(x_before)
    assert out.prediction_error == pytest.approx(np.linalg.norm(ds - J_prior @ dr))
    assert out.posterior_error == pytest.approx(np.linalg.norm(ds - out.jacobian @ dr))
    assert out.posterior_error < out.prediction_error


def test_a_frame_without_a_rod_holds_and_the_next_update_uses_all_motion_since(params, rng):
    rod = LinearRod(params, rng)
    target = rod.features(params.r0 + [0.01, 0.0])
    nb = len(params.babbling)
    k_bad = nb + 5
    _, outs = _run(params, rod, target, k_bad + 1, invalid={k_bad})
    bad = outs[k_bad]
    assert bad.hold and not bad.valid and not bad.updated
    np.testing.assert_array_equal(bad.dr, 0.0)
    np.testing.assert_array_equal(bad.jacobian, outs[k_bad - 1].jacobian)
    # While babbling, a blind frame still moves: the next update sees both motions.
    p2 = dataclasses.replace(params, babbling=params.babbling[:10])
    state = servo.initial_state(p2)
    seen = []
    for k in range(6):
        s_k = None if k == 3 else rod.features(state.command)
        x_prev = state.estimator
        state, out = servo.step(p2, state, s_k, target)
        seen.append((x_prev, out, s_k))
    x_prev, out4, s4 = seen[4]
    ds = s4 - seen[2][2]
    motion = seen[2][1].dr + seen[3][1].dr
    expected, _ = p2.estimator.update(x_prev, ds, motion)
    np.testing.assert_allclose(out4.jacobian, p2.estimator.jacobian(expected))


def test_servo_converges_on_a_linear_rod(params, rng):
    for trial in range(5):  # five seeded linear rods and targets
        rod = LinearRod(params, np.random.default_rng(trial))
        offset = np.random.default_rng(100 + trial).uniform(-0.02, 0.02, params.q)
        target = rod.features(params.r0 + offset)
        state, outs = _run(params, rod, target, len(params.babbling) + 400)
        assert np.linalg.norm(outs[-1].error) < 1e-3 * np.linalg.norm(
            outs[len(params.babbling)].error
        )
        np.testing.assert_allclose(state.command, params.r0 + offset, atol=1e-5)


def test_nan_features_count_as_a_frame_without_a_rod(params, rng):
    rod = LinearRod(params, rng)
    state = servo.initial_state(params)
    s = rod.features(state.command)
    s[3] = np.nan
    state, out = servo.step(params, state, s, rod.features(params.r0))
    assert not out.valid and state.s_prev is None


def test_a_stall_from_an_unexcited_direction_is_recovered_by_babbling_again(scenario, rng):
    """J0 blind to the second motion coordinate: eq. (30) never moves along it, so the
    servo stalls away from the target; a recovery babbles, learns it, and converges."""
    scenario.estimator.kind = "lkf"
    scenario.babbling.steps = 24
    base = servo_params(scenario)
    rod = LinearRod(base, rng)
    J0 = rod.A.copy()
    J0[:, 1] = 0.0
    target = rod.features(base.r0 + [0.004, 0.006])
    ends = {}
    for attempts in (0, 2):
        params = dataclasses.replace(
            base, J0=J0, max_recoveries=attempts, stall_steps=40, floor_px=0.5
        )
        # no initial babbling (the fault), but a recovery babbles with params.babbling
        state = _without_babbling(params, servo.initial_state(params))
        for _ in range(600):
            state, out = servo.step(params, state, rod.features(state.command), target)
        ends[attempts] = (out.pixel_error, _recoveries(params, state))
    assert ends[0][0] > 5.0 and ends[0][1] == 0  # stalled, never moved along r_2
    assert ends[2][0] < 0.05 and ends[2][1] >= 1  # recovered and converged


def test_a_growing_error_starts_a_recovery_that_returns_to_the_best_pose(params, rng):
    rod = LinearRod(params, rng)
    target = rod.features(params.r0 + [0.01, 0.0])
    sure = dataclasses.replace(params.estimator, initial_covariance=1e-8, U=0.0, dU=0.0)
    wrong = dataclasses.replace(params, J0=-rod.A, babbling=params.babbling[:0],
                                estimator=sure, max_recoveries=1)  # fmt: skip
    state = servo.initial_state(wrong)
    for _ in range(400):
        state, out = servo.step(wrong, state, rod.features(state.command), target)
        if out.recovering:
            break
    assert out.recovering and _recoveries(wrong, state) == 1
    # the recovery's script first drives back to the best pose seen (the start)
    for _ in range(200):
        state, out = servo.step(wrong, state, rod.features(state.command), target)
        if np.allclose(state.command, wrong.r0, atol=1e-9):
            break
    np.testing.assert_allclose(state.command, wrong.r0, atol=1e-9)


def test_a_stall_on_the_wrong_branch_is_met_by_a_probe_that_finds_the_target_branch(params, rng):
    """The target lies on the second branch 8 mm along x; on the first, the error's
    minimum lies 12 mm the other way (a stationary point with an accurate J, the two
    stalled benchmark tasks). Without a probe the servo stalls there; with one it snaps."""
    rod = SnappingRod(params, rng, 0.0)
    perp = rng.normal(0.0, 1.0, params.p)
    perp -= rod.A @ np.linalg.lstsq(rod.A, perp, rcond=None)[0]  # outside the range of A
    rod.offset = 0.8 * perp / np.linalg.norm(perp) * np.sqrt(params.p) * 25 + rod.A @ [-20, 0]
    target = rod.features(params.r0 + [0.008, 0.0])
    rod.snapped = False
    ends = {}
    for radius in (0.0, 0.02):
        probe = dataclasses.replace(params, J0=rod.A, max_recoveries=1, stall_steps=40,
                                    floor_px=0.5, probe_radius=radius)  # fmt: skip
        state, rod.snapped, probed = servo.initial_state(probe), False, 0
        for _ in range(1500):
            state, out = servo.step(probe, state, rod.features(state.command), target)
            probed += out.probing
        ends[radius] = (out.pixel_error, probed, rod.snapped)
    assert ends[0.0][0] > 10.0 and ends[0.0][1] == 0 and not ends[0.0][2]  # stalled
    assert ends[0.02][0] < 0.05 and ends[0.02][1] > 0 and ends[0.02][2]  # snapped, converged


def test_a_probe_at_the_workspace_edge_shortens_its_legs_and_returns_to_its_centre(params):
    guard = params.workspace
    centre = params.r0.copy()
    centre[:2] = guard.clamp_xy + (guard.max_distance - 0.005) * np.array([0.0, 1.0])
    probe = dataclasses.replace(params, probe_radius=0.02)
    J, e = np.ones((params.p, params.q)), np.ones(params.p)
    layout = supervisor.SupervisorLayout(params.p, params.q)
    x = layout.set(
        layout.initial(probe.supervisor(), centre),
        kind=supervisor.PROBE,
        back_from=centre,
        back_to=centre,
        legs=supervisor.probe_legs(probe.supervisor(), J, e, centre).ravel(),
    )
    motions = supervisor.script(probe.supervisor(), layout, x)
    path = centre + np.cumsum(motions * params.motion_units, axis=0)
    assert np.all([guard.allows(r) for r in path])  # no leg leaves the workspace
    np.testing.assert_allclose(path[-1], centre, atol=1e-12)  # and it ends at the centre
    reach = np.abs(path[:, :2] - centre[:2]).max()
    assert 0.019 < reach <= 0.02 + 1e-12  # the legs along the edge keep their length


def _without_babbling(params, state):
    layout = supervisor.SupervisorLayout(params.p, params.q)
    x = layout.set(state.supervisor.copy(), kind=supervisor.NO_SCRIPT)
    return dataclasses.replace(state, supervisor=x)


def _recoveries(params, state) -> int:
    return int(supervisor.SupervisorLayout(params.p, params.q).get(state.supervisor, "recoveries"))
