"""Control law (eq. 30) and gain adaptation (eq. 33, 35, 40, 43)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_rodservo.core.control import (
    ControlError,
    bound_command,
    box_constraints,
    constrained_command,
    damped_command,
    workspace_constraints,
)
from drake_rodservo.core.gains import (
    GainAdapter,
    GainError,
    bound_gain,
    bound_rate,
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
    # relative, with a floor near a zero crossing of the gradient (the finite difference
    # itself is good to about 1e-8 ||e||^2 there)
    assert abs(grad - fd) <= 1e-5 * max(abs(fd), 1e-7 * np.linalg.norm(e) ** 2)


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


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([2, 3]))
def test_constrained_command_solves_the_qp_of_eq_28(seed, q):
    """Against scipy's SLSQP on random Jacobians, errors and box + half-plane constraints."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    J, e, lam = rng.normal(0, 2, (18, q)), rng.normal(0, 30, 18), rng.uniform(0.1, 5)
    G_box, h_box = box_constraints(np.full(q, 0.33))
    extra = rng.normal(size=(1, q))
    G, h = np.vstack([G_box, extra]), np.r_[h_box, rng.uniform(0.0, 0.2)]
    dr = constrained_command(J, e, lam, G, h)
    assert np.all(G @ dr <= h + 1e-9)

    def cost(x):
        return float(np.sum((e + J @ x) ** 2) + lam * x @ x)

    ref = minimize(cost, np.zeros(q), constraints=[{"type": "ineq", "fun": lambda x: h - G @ x}],
                   method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})  # fmt: skip
    assert cost(dr) <= cost(ref.x) + 1e-6 * max(1.0, abs(cost(ref.x)))


def test_constrained_command_is_eq_30_inside_and_slides_along_the_workspace_edge():
    from drake_rodservo.core.workspace import WorkspaceGuard

    rng = np.random.default_rng(4)
    J, e = rng.normal(0, 2, (18, 2)), rng.normal(0, 0.1, 18)
    G, h = box_constraints([10.0, 10.0])
    np.testing.assert_allclose(constrained_command(J, e, 2.8, G, h), damped_command(J, e, 2.8))
    # At the outer edge, a target beyond it in x: the motion has no outward component.
    guard = WorkspaceGuard(clamp_xy=np.zeros(2), max_distance=0.4, min_distance=0.1)
    r = np.array([0.0, 0.4])  # on the edge, radial direction +y
    J = np.vstack([np.eye(2)] * 9)
    e = -np.tile([1.0, 1.0], 9)  # the error pulls to +x and +y (outward)
    Gw, hw = workspace_constraints(guard, r, 0.001)
    Gb, hb = box_constraints([0.33, 0.33])
    dr = constrained_command(J, e, 1.0, np.vstack([Gb, Gw]), np.r_[hb, hw])
    assert dr[1] <= 1e-9 and dr[0] > 0.1  # slides along the edge toward +x


def test_the_weighted_error_keeps_what_was_seen_and_damps_the_completion(scenario, rng):
    from drake_rodservo.config.build import feature_basis
    from drake_rodservo.core.control import ERROR_POINTS, pixel_error, weighted_error

    basis = feature_basis(scenario.features)
    e = rng.normal(0, 5, basis.size)
    np.testing.assert_array_equal(weighted_error(basis, e, np.ones(ERROR_POINTS)), e)
    seen = np.linspace(0, 1, ERROR_POINTS) <= 0.6  # the last 40 % completed, not seen
    w = np.where(seen, 1.0, 0.1)
    ew = weighted_error(basis, e, w)
    zero = np.zeros(basis.size)
    assert pixel_error(basis, ew, zero) < pixel_error(basis, e, zero)
    B = basis.matrix(np.linspace(0, 1, ERROR_POINTS))
    seen_part = lambda x: (B @ x.reshape(-1, 2))[seen]  # noqa: E731
    # on the seen part the weighted error stays close to the error
    assert np.linalg.norm(seen_part(ew) - seen_part(e)) < 0.35 * np.linalg.norm(seen_part(e))


# --- scaling "bound" and the trust criterion ------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.05, 5.0))
def test_bound_gain_is_the_smallest_lambda_whose_step_fits(seed, b):
    J, e, _ = _random_case(seed)
    lam = bound_gain(J, e, [b, b], eps=1e-3)
    assert np.all(np.abs(damped_command(J, e, lam)) <= b * (1 + 1e-9))
    if lam > 1e-3:  # a smaller lambda would not fit: the bound binds
        assert np.max(np.abs(damped_command(J, e, lam * 0.999))) > b


def test_bound_gain_and_rate_are_free_of_the_motion_unit():
    """Scaling the unit by u scales J by u and b by 1/u: the motion in metres is the same."""
    J, e, _ = _random_case(3)
    b, u = 0.3, 0.1
    lam, lam_u = bound_gain(J, e, [b, b], 1e-9), bound_gain(u * J, e, [b / u, b / u], 1e-9)
    assert lam_u == pytest.approx(u**2 * lam, rel=1e-6)
    dr_m = damped_command(J, e, lam)
    assert u * damped_command(u * J, e, lam_u) == pytest.approx(dr_m, rel=1e-5)
    assert bound_rate(u * J, [b / u]) == pytest.approx(u**4 * bound_rate(J, [b]))


def test_scaling_bound_sets_lambda0_and_d_when_the_law_takes_over():
    J, e, _ = _random_case(5)
    bound = (0.2, 0.2)
    adapter = _adapter("ise", scaling="bound", bound=bound, lambda0=1.5, d=0.5)
    x = adapter.initial_state()
    x = adapter.frame(x, J, e, active=False)  # babbling: nothing set
    assert x[1] == 0.0
    x = adapter.frame(x, J, e, active=True)
    lam_b = bound_gain(J, e, bound, adapter.eps)
    d = 0.5 * bound_rate(J, bound)
    assert x[1] == pytest.approx(d)
    assert x[0] == pytest.approx(adapter.step(1.5 * lam_b, J, e, d))  # eq. (33) from 1.5 lambda_b
    assert x[0] < 1.5 * lam_b  # ISE lowers lambda
    lam = x[0]
    x = adapter.frame(x, J, 10 * e, active=True)  # still active: eq. (33) only, no lift
    assert x[0] == pytest.approx(adapter.step(lam, J, 10 * e, d))
    assert x[0] < bound_gain(J, 10 * e, bound, adapter.eps)  # (a lift would exceed this)
    x = adapter.frame(adapter.frame(x, J, e, active=False), J, 10 * e, active=True)
    assert x[0] >= 1.5 * bound_gain(J, 10 * e, bound, adapter.eps) * 0.99  # re-entry lifts


def test_trust_keeps_every_step_inside_the_bound_and_tends_to_gauss_newton():
    J, e, _ = _random_case(8)
    bound = (0.2, 0.2)
    adapter = _adapter("trust", scaling="bound", bound=bound, lambda0=1.0)
    x = adapter.initial_state()
    for scale in (10.0, 1.0, 1e-4):
        x = adapter.frame(x, J, scale * e, active=True)
        dr = damped_command(J, scale * e, x[0])
        assert np.all(np.abs(dr) <= 0.2 * (1 + 1e-9))
    assert x[0] == adapter.eps  # a small error: the undamped step fits
    twice = _adapter("trust", scaling="bound", bound=bound, lambda0=2.0)
    x = twice.frame(twice.initial_state(), J, 10 * e, active=True)
    inside = 0.95 * np.asarray(bound)  # the default margin 0.05
    assert x[0] == pytest.approx(2.0 * bound_gain(J, 10 * e, inside, twice.eps))
    with pytest.raises(GainError, match="scaling"):
        _adapter("trust")
    with pytest.raises(GainError, match="bound"):
        _adapter("ise", scaling="bound")


@pytest.mark.parametrize("seed", range(20))
def test_trusts_margin_keeps_a_jittered_lambda0_clear_of_the_bound(seed):
    """Issue 34.8: lambda0 drawn +-1 % about 1 (the reproduction's jitter). Without a
    margin a lambda0 under 1 gives a step beyond the bound (clipped); with the default
    margin every step stays inside it, and the largest entry is (1 - margin) b to 1 %."""
    J, e, _ = _random_case(seed)
    e = 100 * e  # far from the target: the bound binds
    bound = (0.2, 0.2)
    for lambda0 in (0.99, 1.0, 1.01):
        exact = _adapter("trust", scaling="bound", bound=bound, lambda0=lambda0, margin=0.0)
        kept = _adapter("trust", scaling="bound", bound=bound, lambda0=lambda0)
        step = {}
        for name, adapter in (("exact", exact), ("kept", kept)):
            lam = adapter.frame(adapter.initial_state(), J, e, active=True)[0]
            step[name] = np.max(np.abs(damped_command(J, e, lam)))
        if lambda0 < 1:
            assert step["exact"] > 0.2  # past the bound: a clipped step
        assert step["kept"] < 0.2 * (1 - 0.05 * 0.5)  # clear of it
        assert step["kept"] == pytest.approx(0.95 * 0.2, rel=0.012)


def test_bound_rate_is_the_mean_eigenvalue_over_the_bound_squared():
    J = np.array([[2.0, 0.0], [0.0, 1.0], [0.0, 0.0]])  # J^T J = diag(4, 1)
    assert bound_rate(J, [0.5, 0.8]) == pytest.approx(2.5 / 0.25)
