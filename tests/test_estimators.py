"""Jacobian estimators: the UKF's sigma points, UKF = LKF, convergence on a linear system."""

import numpy as np
import pytest

from drake_rodservo.core.estimators import (
    EstimatorError,
    make_estimator,
    measurement_matrix,
)

P_, Q_ = 18, 2
# Settings of the synthetic problems below (the servo's come from the scenario).
COMMON = dict(initial_covariance=1.0, min_motion=1e-3, deadzone=0.0)
NOISE = {"ukf": dict(a=1.0, U=1e-4, dU=1e-4, W=0.1), "lkf": dict(Q=1e-4, R=0.1),
         "rls": dict(forgetting=0.95, max_covariance=0.0), "broyden": dict(alpha=0.1),
         "window": dict(size=20, min_excitation=0.1)}  # fmt: skip
KINDS = list(NOISE)


def _est(kind, p=P_, q=Q_, **overrides):
    return make_estimator(kind, p, q, **{**COMMON, **NOISE[kind], **overrides})


def _random_spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


def test_weights_sum_to_one_and_match_eq_19():
    ukf = _est("ukf", a=1.7)
    w = ukf.weights()
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    assert w[0] == pytest.approx(1 - 1 / 1.7**2)
    np.testing.assert_allclose(w[1:], 1 / (2 * 36 * 1.7**2))


@pytest.mark.parametrize("a", [0.5, 1.0, 2.0])
def test_unscented_transform_reproduces_mean_and_covariance(rng, a):
    ukf = _est("ukf", a=a, U=0.0, dU=0.0)
    x, P = rng.normal(size=36), _random_spd(rng, 36)
    x_pred, P_pred = ukf.predict(x, P)
    np.testing.assert_allclose(x_pred, x, atol=1e-12)
    np.testing.assert_allclose(P_pred, P, atol=1e-12)


def test_measurement_matrix_is_eq_18(rng):
    J = rng.normal(size=(P_, Q_))
    dr = rng.normal(size=Q_)
    np.testing.assert_allclose(measurement_matrix(dr, P_) @ J.reshape(-1), J @ dr)


def test_ukf_equals_linear_kf_with_process_noise_u_plus_du(rng):
    ukf = _est("ukf", a=1.3, U=2e-3, dU=5e-4, W=0.3, initial_covariance=2.0)
    lkf = _est("lkf", Q=2e-3 + 5e-4, R=0.3, initial_covariance=2.0)
    J0 = rng.normal(size=(P_, Q_))
    su, sl = ukf.initial_state(J0), lkf.initial_state(J0)
    for _ in range(50):
        ds, dr = rng.normal(size=P_), rng.normal(size=Q_)
        su, _ = ukf.update(su, ds, dr)
        sl, _ = lkf.update(sl, ds, dr)
    np.testing.assert_allclose(su, sl, rtol=1e-9, atol=1e-11)
    # With the same U, W but no dU they differ: only the noise settings separate them.
    lkf_u = _est("lkf", Q=2e-3, R=0.3, initial_covariance=2.0)
    s2 = lkf_u.update(lkf_u.initial_state(J0), rng.normal(size=P_), rng.normal(size=Q_))[0]
    s1 = ukf.update(ukf.initial_state(J0), *[rng.normal(size=n) for n in (P_, Q_)])[0]
    assert not np.allclose(s1, s2)


def test_kalman_update_equals_the_textbook_form(rng):
    """The block-structured update equals eq. (21) written with the full M_k."""
    lkf = _est("lkf", 4, 2, Q=1e-2, R=0.5)
    state = lkf.initial_state(rng.normal(size=(4, 2)))
    x, P = lkf.unpack(state)
    ds, dr = rng.normal(size=4), rng.normal(size=2)
    M = measurement_matrix(dr, 4)
    Pp = P + 1e-2 * np.eye(8)
    S = M @ Pp @ M.T + 0.5 * np.eye(4)
    K = Pp @ M.T @ np.linalg.inv(S)
    x_ref, P_ref = x + K @ (ds - M @ x), Pp - K @ S @ K.T
    x_new, P_new = lkf.unpack(lkf.update(state, ds, dr)[0])
    np.testing.assert_allclose(x_new, x_ref, atol=1e-12)
    np.testing.assert_allclose(P_new, P_ref, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_each_estimator_recovers_a_constant_jacobian(kind, rng):
    J_true = rng.normal(0, 2, size=(P_, Q_))
    est = _est(kind)
    state = est.initial_state(np.zeros((P_, Q_)))
    for k in range(300):
        dr = 0.3 * np.array([np.cos(0.7 * k), np.sin(1.3 * k)])  # persistently exciting
        ds = J_true @ dr + rng.normal(0, 0.01, P_)
        state, updated = est.update(state, ds, dr)
        assert updated
    err = np.linalg.norm(est.jacobian(state) - J_true) / np.linalg.norm(J_true)
    assert err < 0.02
    P = est.covariance(state)
    np.testing.assert_allclose(P, P.T)
    assert P.size == 0 or np.linalg.eigvalsh(P).min() > 0  # Broyden and window keep none


@pytest.mark.parametrize("kind", KINDS)
def test_tiny_motions_are_skipped_and_nan_refused(kind):
    est = _est(kind, 3, 2)
    state = est.initial_state(np.ones((3, 2)))
    new, updated = est.update(state, np.ones(3), np.array([1e-5, 0.0]))
    assert not updated and np.array_equal(new, state)
    with pytest.raises(EstimatorError, match="ds"):
        est.update(state, np.array([np.nan, 0, 0]), np.ones(2))
    with pytest.raises(EstimatorError, match="dr"):
        est.update(state, np.zeros(3), np.array([np.inf, 0]))
    with pytest.raises(EstimatorError, match="ds"):
        est.update(state, np.zeros(4), np.ones(2))


def test_covariance_stays_positive_definite_over_long_runs(rng):
    ukf = _est("ukf")
    state = ukf.initial_state(np.zeros((P_, Q_)))
    for _ in range(2000):  # nearly collinear motions drain the covariance in one direction
        state, _ = ukf.update(state, rng.normal(size=P_), np.array([1.0, 1e-6 * rng.normal()]))
    assert np.linalg.eigvalsh(ukf.covariance(state)).min() > 0


def test_unknown_estimator_and_bad_j0():
    with pytest.raises(EstimatorError, match="kind"):
        make_estimator("ekf", 2, 2)
    with pytest.raises(EstimatorError, match="J0"):
        _est("rls", 2, 2).initial_state(np.zeros(3))


@pytest.mark.parametrize("kind", KINDS)
def test_deadzone_skips_small_prediction_errors(kind, rng):
    est = _est(kind, 3, 2, deadzone=0.5)
    J0 = rng.normal(size=(3, 2))
    state = est.initial_state(J0)
    dr = np.array([1.0, 0.0])
    _, updated = est.update(state, J0 @ dr + 0.1, dr)  # ||error|| = 0.17 < 0.5
    assert not updated
    new, updated = est.update(state, J0 @ dr + 1.0, dr)  # 1.7 > 0.5
    assert updated and not np.array_equal(new, state)


def test_rls_covariance_winds_up_without_a_bound_and_not_with_one():
    """Long motion in one direction (a saturated servo) winds RLS's covariance up."""
    free, capped = _est("rls"), _est("rls", max_covariance=5.0)
    states = [e.initial_state(np.zeros((P_, Q_))) for e in (free, capped)]
    dr = np.array([0.33, 0.0])
    for _ in range(120):
        states = [
            e.update(x, np.ones(P_), dr)[0] for e, x in zip((free, capped), states, strict=True)
        ]
    assert np.linalg.eigvalsh(free.covariance(states[0])).max() > 100
    assert np.linalg.eigvalsh(capped.covariance(states[1])).max() <= 5.0 + 1e-9


def test_broyden_meets_the_secant_condition_and_leaves_other_directions(rng):
    """alpha = 1: J_k dr = ds exactly (Broyden 1965); J_k - J_k-1 is rank one along dr, so
    J_k v = J_k-1 v for every v orthogonal to dr; alpha scales the correction."""
    J0, ds, dr = rng.normal(size=(5, 3)), rng.normal(size=5), rng.normal(size=3)
    full = _est("broyden", 5, 3, alpha=1.0)
    J1 = full.jacobian(full.update(full.initial_state(J0), ds, dr)[0])
    np.testing.assert_allclose(J1 @ dr, ds, atol=1e-12)
    v = np.cross(dr, rng.normal(size=3))
    np.testing.assert_allclose(J1 @ v, J0 @ v, atol=1e-12)
    half = _est("broyden", 5, 3, alpha=0.5)
    J_half = half.jacobian(half.update(half.initial_state(J0), ds, dr)[0])
    np.testing.assert_allclose(J_half - J0, 0.5 * (J1 - J0), atol=1e-12)
    with pytest.raises(EstimatorError, match="broyden.alpha"):
        _est("broyden", alpha=0.0)


def test_window_is_least_squares_over_its_motions_and_keeps_unexcited_directions(rng):
    J_true = rng.normal(size=(4, 2))
    est = _est("window", 4, 2, size=5)
    J0 = rng.normal(size=(4, 2))
    state = est.initial_state(J0)
    along_x = np.array([0.5, 0.0])
    state, _ = est.update(state, J_true @ along_x, along_x)  # one axis excited
    J = est.jacobian(state)
    np.testing.assert_allclose(J[:, 0], J_true[:, 0], atol=1e-12)  # fitted where excited
    np.testing.assert_allclose(J[:, 1], J0[:, 1], atol=1e-12)  # kept where not
    motions = rng.normal(size=(5, 2))
    noisy = [J_true @ dr + rng.normal(0, 0.1, 4) for dr in motions]
    for dr, ds in zip(motions, noisy, strict=True):
        state, _ = est.update(state, ds, dr)
    ls = np.linalg.lstsq(motions, np.array(noisy), rcond=None)[0].T  # the last 5 only
    np.testing.assert_allclose(est.jacobian(state), ls, atol=1e-10)
    emptied = est.inflate(state, 10.0)  # a recovery: the window restarts from J
    np.testing.assert_array_equal(est.jacobian(emptied), est.jacobian(state))
    assert not np.any(est.unpack(emptied)[1])
    with pytest.raises(EstimatorError, match="window.size"):
        _est("window", size=0)


def test_window_follows_a_changed_jacobian_within_its_length(rng):
    """After N motions on a new J, nothing of the old one is left (a sliding window)."""
    est = _est("window", 3, 2, size=6)
    J_old, J_new = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    state = est.initial_state(np.zeros((3, 2)))
    for J in (J_old, J_new):
        for _ in range(6):
            dr = rng.normal(size=2)
            state, _ = est.update(state, J @ dr, dr)
    np.testing.assert_allclose(est.jacobian(state), J_new, atol=1e-10)
