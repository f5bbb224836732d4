"""Control law (eq. 30) and gain adaptation (eq. 33, 35, 40, 43)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_rodservo.core.control import ControlError, bound_command, damped_command
from drake_rodservo.core.gains import (
    GainAdapter,
    GainError,
    iae_gradient,
    ise_gradient,
    jeu_gradient,
    one_step_cost,
)


def _random_case(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(0, 1.5, (18, 2))
    e = rng.normal(0, 20, 18)
    lam = float(rng.uniform(0.1, 10))
    return J, e, lam


def _fd(cost, lam, h=1e-4):
    return (cost(lam + h * lam) - cost(lam - h * lam)) / (2 * h * lam)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from(["ise", "iae", "jeu"]), st.floats(0.0, 1.0))
def test_gradients_equal_finite_differences_of_the_one_step_cost(seed, criterion, w1):
    J, e, lam = _random_case(seed)
    w2 = 1.0 - w1
    grad = {
        "ise": lambda: ise_gradient(J, e, lam),
        "iae": lambda: iae_gradient(J, e, lam),
        "jeu": lambda: jeu_gradient(J, e, lam, w1, w2),
    }[criterion]()
    fd = _fd(lambda lmb: one_step_cost(criterion, J, e, lmb, w1, w2), lam)
    assert abs(grad - fd) <= 1e-5 * max(abs(fd), 1e-8 * np.linalg.norm(e) ** 2)


def test_ise_gradient_equals_eq_40_as_printed():
    J, e, lam = _random_case(7)
    phi = lam * np.eye(2) + J.T @ J
    inv = np.linalg.inv(phi)
    printed = e @ J @ (np.eye(2) - inv @ J.T @ J) @ inv @ inv @ J.T @ e
    assert ise_gradient(J, e, lam) == pytest.approx(printed, rel=1e-10)
    assert printed >= 0  # Remark: ISE lowers lambda


def test_control_law_is_the_minimiser_of_eq_28():
    J, e, lam = _random_case(3)
    dr = damped_command(J, e, lam)

    def q_cost(d):
        e_next = e + J @ d
        return e_next @ e_next + lam * d @ d

    for delta in np.random.default_rng(0).normal(0, 1e-3, (20, 2)):
        assert q_cost(dr) <= q_cost(dr + delta)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31), st.floats(1e-4, 1.0))
def test_bound_holds_always(seed, bound):
    J, e, lam = _random_case(seed)
    dr, _ = bound_command(damped_command(J, e * 1e3, lam), bound)
    assert np.all(np.abs(dr) <= bound)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from(["fix", "ise", "iae", "jeu"]), st.floats(0, 10))
def test_lambda_never_goes_below_eps(seed, criterion, d):
    J, e, _ = _random_case(seed)
    adapter = GainAdapter(criterion=criterion, lambda0=7.2, d=d, eps=0.05, w1=0.0, w2=1.0)
    lam = adapter.lambda0
    for _ in range(20):
        lam = adapter.step(lam, J, e)
        assert lam >= 0.05


def _adapter(criterion="fix", **overrides):
    settings = dict(criterion=criterion, lambda0=7.2, d=0.001, eps=0.01, w1=0.5, w2=0.5)
    return GainAdapter(**{**settings, **overrides})


def test_fix_keeps_lambda_and_jeu_with_w2_raises_it():
    J, e, _ = _random_case(11)
    assert _adapter("fix", lambda0=2.8).step(2.8, J, e) == 2.8
    assert _adapter("jeu", w1=0.0, w2=1.0, d=0.1).step(7.2, J, e) > 7.2
    assert _adapter("ise", d=0.001).step(7.2, J, e) < 7.2


def test_bad_settings_and_inputs():
    with pytest.raises(GainError, match="criterion"):
        _adapter("itae")
    with pytest.raises(GainError, match="w1"):
        _adapter("jeu", w1=0.7, w2=0.7)
    with pytest.raises(GainError, match="lambda0"):
        _adapter(lambda0=0.001, eps=0.01)
    with pytest.raises(GainError, match="finite"):
        _adapter("ise").step(1.0, np.full((3, 2), np.nan), np.ones(3))
    with pytest.raises(ControlError, match="singular"):
        damped_command(np.zeros((3, 2)), np.ones(3), 0.0)
    with pytest.raises(ControlError, match="finite"):
        damped_command(np.ones((3, 2)), np.array([1, np.nan, 0]), 1.0)
