"""A failed plant step is retried with a finer one (issue 34.3), counted, and ends the run
only past plant.retries: tested by failing Drake's AdvanceTo on purpose mid-interval."""

import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario
from drake_rodservo.run.servo import run_servo
from drake_rodservo.run.target import record_target
from drake_rodservo.sim import motion

SCENARIO = (
    "camera: {width: 320, height: 240, render_robot: false}\nperception: {opening_kernel: 1}\n"
    "babbling: {steps: 6}\ntask: {target: [0.49, 0.07, 90.0]}\n"
    "controller: {max_steps: 30, hold_steps: 0, settle_steps: 3}\n"
)
FAIL_AT_FRAME = 10


def _failing(monkeypatch, times: int, when=lambda t: abs(t - FAIL_AT_FRAME / 30.0) < 1e-9):
    """AdvanceTo to a time `when` picks (default: frame FAIL_AT_FRAME's) fails `times`
    times: it stops halfway through the interval (the last good step there) and raises
    SAP's kind of error."""
    real, seen = motion._step_to, {"failures": 0}

    def step_to(simulator, time):
        if when(time) and seen["failures"] < times:
            seen["failures"] += 1
            t = simulator.get_context().get_time()
            real(simulator, t + 0.5 * (time - t))
            raise RuntimeError("SapSolver: the solver did not converge (injected)")
        real(simulator, time)

    monkeypatch.setattr(motion, "_step_to", step_to)
    return seen


@pytest.fixture(scope="module")
def plain():
    s = load_scenario(text=SCENARIO)
    target = record_target(s)
    return s, target, run_servo(s, target)


def test_a_failed_step_is_retried_finer_and_the_run_goes_on_with_every_frame(plain, monkeypatch):
    s, target, reference = plain
    seen = _failing(monkeypatch, times=1)
    result = run_servo(s, target)
    m, h = result.metrics, result.history
    assert seen["failures"] == 1 and m["simulation_retries"] == 1
    (t_retry,) = m["simulation_retry_times_s"]
    period = 1.0 / 30.0
    assert (FAIL_AT_FRAME - 1) * period < t_retry < FAIL_AT_FRAME * period
    assert result.end_reason == reference.end_reason != "simulation_failed"
    # every frame logged once, at its time: no frame lost or doubled by the retry
    assert len(h) == len(reference.history) and m["steps"] == len(h)
    np.testing.assert_allclose(np.diff(h.time), period, atol=1e-9)
    # before the failure the same run; after it, the finer plant's (close, not equal)
    k = FAIL_AT_FRAME - 1
    np.testing.assert_array_equal(h.command[:k], reference.history.command[:k])
    np.testing.assert_allclose(h.command, reference.history.command, atol=2e-4)
    assert reference.metrics["simulation_retries"] == 0


@pytest.mark.parametrize(("retries", "says"), [
    (0, "after 0 of plant.retries = 0 retries"),
    (1, "retried with a plant step of 0.0005 s"),
])  # fmt: skip
def test_past_its_retries_a_failed_step_ends_the_run_as_simulation_failed(
    plain, monkeypatch, retries, says
):
    s, target, _ = plain
    s = load_scenario(text=SCENARIO + f"plant: {{retries: {retries}}}\n")
    _failing(monkeypatch, times=10)  # the finer step fails too
    result = run_servo(s, target)
    assert result.end_reason == "simulation_failed"
    assert says in result.message and "injected" in result.message
    assert len(result.history) >= FAIL_AT_FRAME - 1  # what ran before is kept


def test_an_open_loop_motion_retries_too_so_a_target_is_recorded(plain, monkeypatch):
    from drake_rodservo.run.target import record_target

    s, target, _ = plain
    seen = _failing(monkeypatch, times=1, when=lambda t: t > 0.3)
    again = record_target(s)  # the motion to the target pose meets the failure once
    assert seen["failures"] == 1
    np.testing.assert_allclose(again.features, target.features, atol=0.3)  # px, of ~100
