"""The end rules of a servo run (core.end_rules), from error sequences."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from drake_rodservo.config.build import load_scenario
from drake_rodservo.core.end_rules import END_REASONS, EndRules


def _feed(k, errors, valid=None, clipped=None, probing=None):
    """The end reason after feeding the errors (None: the run goes on), and the rules."""
    rules = EndRules(k)
    x = rules.initial()
    for i, e in enumerate(errors):
        x = rules.update(x, e, True if valid is None else valid[i],
                         bool(clipped and clipped[i]), bool(probing and probing[i]))  # fmt: skip
        if rules.reason(x):
            break
    return rules.reason(x), rules, x


def test_end_reasons_from_error_sequences():
    k = load_scenario(text="controller: {settle_steps: 3, stall_window: 10, max_steps: 100, "
                      "hold_steps: 0}").controller  # fmt: skip
    assert _feed(k, [30.0, 10.0, 1.0, 1.0, 1.0])[0] == "converged"
    assert _feed(k, [30.0, 10.0, 1.0, 1.0])[0] is None  # two below: not yet
    assert _feed(k, [30.0, 50.0])[0] == "diverged"
    assert _feed(k, [30.0, 29.0], clipped=[False, True])[0] == "workspace"
    k.lost_rod_frames = 5
    assert _feed(k, [30.0] + [29.0] * 4, valid=[True] + [False] * 4)[0] is None
    assert _feed(k, [30.0] + [29.0] * 5, valid=[True] + [False] * 5)[0] == "lost_rod"
    flat = list(np.linspace(30, 20, 10)) + [20.0] * 10
    assert _feed(k, flat)[0] == "stalled"
    assert _feed(k, list(np.linspace(30, 3, 20)))[0] is None
    # No progress on the start error: stalled one window after the start, not before.
    assert _feed(k, [30.0] * 10)[0] is None
    assert _feed(k, [30.0] * 11)[0] == "stalled"
    assert _feed(k, list(np.linspace(30, 25, 11)))[0] is None
    assert _feed(k, list(np.linspace(30, 3, 100)))[0] == "max_steps"
    # The stall boundary: an improvement of just under stall_improvement is none.
    before = [30.0] + [20.0] * 9
    assert _feed(k, before + [20.0 * (1 - 0.0299)] * 10)[0] == "stalled"
    assert _feed(k, before + [20.0 * (1 - 0.0301)] * 10)[0] is None
    exact = (1 - k.stall_improvement) * 20.0  # an improvement of exactly 3 % is progress
    assert _feed(k, before + [exact] * 10)[0] is None


def test_holding_after_converging_ends_as_converged_or_drifted():
    k = load_scenario(text="controller: {settle_steps: 2, hold_steps: 3, tolerance_px: 2.0, "
                      "hold_resumes: 0}").controller  # fmt: skip
    reason, rules, x = _feed(k, [30.0, 1.0, 1.0])
    assert reason is None and rules.holding(x)
    assert _feed(k, [30.0, 1.0, 1.0, 1.5, 0.5, 1.9])[0] == "converged"
    reason, rules, x = _feed(k, [30.0, 1.0, 1.0, 1.5, 2.5, 1.0])
    assert reason == "drifted" and "2.50 px" in rules.message(x)


def test_a_hold_the_error_leaves_resumes_the_servo_up_to_hold_resumes_times():
    k = load_scenario(text="controller: {settle_steps: 2, hold_steps: 3, tolerance_px: 2.0, "
                      "hold_resumes: 1}").controller  # fmt: skip
    left = [30.0, 1.0, 1.0, 1.5, 2.5]  # settled, held one step, then the error left
    reason, rules, x = _feed(k, left)
    assert reason is None and not rules.holding(x) and rules.get(x, "steps") == 3
    reason, rules, x = _feed(k, left + [3.0, 1.0])  # servo steps again: not yet settled
    assert reason is None and not rules.holding(x) and rules.get(x, "steps") == 5
    reason, rules, x = _feed(k, left + [3.0, 1.0, 1.0, 1.9, 0.5, 1.2])  # settled, held 3
    assert reason == "converged" and "after 1 hold the error left" in rules.message(x)
    assert "at most 1.90 px" in rules.message(x)  # the last hold's worst, not the 2.5
    reason, rules, x = _feed(k, left + [1.0, 1.0, 0.5, 2.2, 1.0])  # the resumes are used up
    assert reason == "drifted" and "2.20 px" in rules.message(x)
    # Frames without a rod while holding are lost: with lost_rod_frames of them, lost_rod
    k.lost_rod_frames, k.hold_steps = 3, 60
    errors = [30.0, 1.0, 1.0] + [1.0] * 3
    assert _feed(k, errors, valid=[True] * 3 + [False] * 3)[0] == "lost_rod"
    assert _feed(k, errors, valid=[True] * 3 + [False, True, False])[0] is None


def test_a_probes_frames_neither_stall_nor_diverge_but_can_lose_the_rod():
    k = load_scenario(text="controller: {stall_window: 10, lost_rod_frames: 5}").controller
    errors = [30.0] * 8 + [60.0] * 40 + [30.0, 60.0]
    probing = [False] * 8 + [True] * 40 + [False, False]
    reason, rules, x = _feed(k, errors[:49], probing=probing[:49])
    assert reason is None and rules.get(x, "steps") == 9  # a probe's frames are no steps
    assert _feed(k, errors, probing=probing)[0] == "diverged"  # outside a probe it diverges
    reason, _, _ = _feed(k, [30.0] + [np.inf] * 5, valid=[True] + [False] * 5,
                         probing=[False] + [True] * 5)  # fmt: skip
    assert reason == "lost_rod"


@given(st.lists(st.floats(0.0, 100.0), min_size=1, max_size=60), st.integers(2, 12))
def test_the_ring_of_recent_errors_gives_the_stall_rule_of_whole_lists(errors, window):
    """The stall rule on the state's ring equals min(errors[:-w]) vs min(errors[-w:])."""
    k = load_scenario().controller
    k.stall_window, k.max_steps, k.tolerance_px = window, 1000, -1.0  # only the stall rule
    k.diverged_ratio = k.diverged_px = 1e9
    reason, _, _ = _feed(k, errors)
    stalled_at = None
    for n in range(window + 1, len(errors) + 1):
        seen = errors[:n]
        if min(seen[-window:]) > (1 - k.stall_improvement) * min(seen[:-window]):
            stalled_at = n
            break
    assert (reason == "stalled") == (stalled_at is not None)
    assert reason in (None, "stalled") and "stalled" in END_REASONS


def test_a_stall_message_claims_no_more_than_its_errors():
    """At the tolerance the target was reached (not unreachable); near it, no evidence of
    unreachability; only a stall far from the target says 'probably unreachable'."""
    k = load_scenario(text="controller: {tolerance_px: 2.0, settle_steps: 5, stall_window: 10, "
                      "max_steps: 1000, hold_steps: 0}").controller  # fmt: skip
    wobble = [1.5, 2.5] * 20  # below the tolerance, never 5 frames in a row
    for errors, says, never in (
        ([30.0, 10.0] + wobble, "the tolerance was reached", "unreachable"),
        ([30.0] + [3.0] * 30, "within 1.5 x the tolerance", "probably unreachable"),
        ([30.0] + [12.0] * 30, "probably unreachable", "tolerance was reached"),
    ):
        reason, rules, x = _feed(k, errors)
        assert reason == "stalled"
        assert says in rules.message(x) and never not in rules.message(x)


def test_a_stall_after_holds_that_were_lost_says_so():
    """The paper's configuration settled (47 frames below the tolerance), lost each hold
    and stalled: its message said the error never stayed below for settle_steps."""
    k = load_scenario(text="controller: {tolerance_px: 2.0, settle_steps: 5, stall_window: 10, "
                      "max_steps: 1000, hold_steps: 20, hold_resumes: 2}").controller  # fmt: skip
    settle_then_lose = [1.0] * 5 + [1.0] * 3 + [2.5]  # settles, holds 3 frames, leaves
    errors = [30.0, 10.0] + settle_then_lose * 2 + [1.5, 2.5] * 20
    reason, rules, x = _feed(k, errors)
    assert reason == "stalled" and rules.get(x, "resumes") == 2
    message = rules.message(x)
    assert "settled below the tolerance (2.0 px for 5 steps) 2 times" in message
    assert "each hold was lost" in message
    assert "did not stay below it" not in message and "unreachable" not in message
