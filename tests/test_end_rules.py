"""The end rules of a servo run, from error sequences."""

import numpy as np

from drake_rodservo.config.build import load_scenario
from drake_rodservo.run.end_rules import end_check


def test_end_reasons_from_error_sequences():
    s = load_scenario(text="controller: {settle_steps: 3, stall_window: 10, max_steps: 100}")
    s = s.controller
    assert end_check(s, [30.0, 10.0, 1.0, 1.0, 1.0], 5, 0, False)[0] == "converged"
    assert end_check(s, [30.0, 50.0], 2, 0, False)[0] == "diverged"
    assert end_check(s, [30.0, 29.0], 2, 0, True)[0] == "workspace"
    assert end_check(s, [30.0, 29.0], 2, 30, False)[0] == "lost_rod"
    flat = list(np.linspace(30, 20, 10)) + [20.0] * 10
    assert end_check(s, flat, 20, 0, False)[0] == "stalled"
    assert end_check(s, list(np.linspace(30, 3, 20)), 20, 0, False)[0] is None
    # No progress on the start error: stalled one window after the start, not before.
    assert end_check(s, [30.0] * 10, 10, 0, False)[0] is None
    assert end_check(s, [30.0] * 11, 11, 0, False)[0] == "stalled"
    assert end_check(s, list(np.linspace(30, 25, 11)), 11, 0, False)[0] is None
    assert end_check(s, list(np.linspace(30, 3, 100)), 100, 0, False)[0] == "max_steps"


def test_a_probes_frames_neither_stall_nor_diverge_but_can_lose_the_rod():
    from drake_rodservo.run.end_rules import RunEnd

    s = load_scenario(text="controller: {stall_window: 10, lost_rod_frames: 5}").controller
    rules = RunEnd(s)
    for _ in range(8):
        assert rules.update(30.0, True, False) == (None, "")
    for _ in range(40):  # a probe: the error doubles and does not improve for 40 frames
        assert rules.update(60.0, True, False, probing=True) == (None, "")
    assert len(rules.errors_px) == 8  # its frames are not servo steps of the end rules
    assert rules.update(30.0, True, False)[0] is None  # still within one window
    assert rules.update(60.0, True, False)[0] == "diverged"  # outside a probe it diverges
    rules = RunEnd(s)
    rules.update(30.0, True, False)
    reasons = [rules.update(np.inf, False, False, probing=True)[0] for _ in range(5)]
    assert reasons == [None] * 4 + ["lost_rod"]
