"""Regression features (Section III-A): bases, fits, properties of the math."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import comb

from drake_rodservo.core.features import (
    BASES,
    FeatureBasis,
    FeatureError,
    fit,
    fit_batch,
    reconstruct,
)

RHO = np.linspace(0.0, 1.0, 50)


@pytest.mark.parametrize("name", BASES)
def test_curve_in_the_span_is_recovered_to_round_off(name, rng):
    basis = FeatureBasis(name, 6, frequency_scale=np.pi if name == "sinusoidal" else 1.0)
    s_true = rng.normal(0, 100, basis.size)
    points = reconstruct(s_true, RHO, basis)
    result = fit(points, RHO, basis)
    assert result.residual < 1e-9
    np.testing.assert_allclose(result.features, s_true, rtol=1e-6, atol=1e-6)


def test_polynomial_bezier_and_paper_nurbs_give_the_same_reconstruction(rng):
    points = np.c_[300 * RHO, 50 * np.sin(5 * RHO) + 20 * np.cos(11 * RHO)] + rng.normal(
        0, 1, (50, 2)
    )
    fits = [fit(points, RHO, FeatureBasis(name, 8)) for name in ("polynomial", "bezier", "nurbs")]
    for other in fits[1:]:
        np.testing.assert_allclose(other.reconstruction, fits[0].reconstruction, atol=1e-6)
    # Only the coordinates of s differ.
    assert not np.allclose(fits[0].features, fits[1].features)
    # The paper's equal weights (0.327) cancel: NURBS equals Bezier to round-off.
    nurbs = fit(points, RHO, FeatureBasis("nurbs", 8, weights=(0.327,) * 9))
    np.testing.assert_allclose(nurbs.features, fits[1].features, atol=1e-9)
    # Unequal weights make it rational: a different space, a different fit.
    rational = fit(points, RHO, FeatureBasis("nurbs", 8, weights=tuple(np.linspace(0.5, 2, 9))))
    assert not np.allclose(rational.reconstruction, fits[1].reconstruction, atol=1e-3)


def test_bspline_has_local_support():
    basis = FeatureBasis("bspline", 10, degree=3)
    points = np.c_[400 * RHO, 30 * np.sin(6 * RHO)]
    base = fit(points, RHO, basis).features.reshape(-1, 2)
    moved = points.copy()
    moved[5] += [0.0, 10.0]  # move one point near rho = 0.1
    changed = np.abs(fit(moved, RHO, basis).features.reshape(-1, 2) - base)[:, 1]
    assert changed[:5].max() > 0.1
    # Each basis function is zero outside its degree + 1 knot spans ...
    b = basis.matrix(RHO)
    support = [np.nonzero(b[:, j])[0] for j in range(11)]
    assert all(len(sup) <= 4 * 50 / 8 + 2 for sup in support)
    assert b[5, 6:].max() == 0.0
    # ... so a change at rho = 0.1 reaches far control points only through the decaying
    # coupling of the least-squares fit.
    assert changed[8:].max() < 0.05 * changed.max()
    # A Bezier fit of the same order moves far control points far more (global support).
    bez = FeatureBasis("bezier", 10)
    bchanged = np.abs(fit(moved, RHO, bez).features - fit(points, RHO, bez).features)[1::2]
    assert bchanged[8:].max() > 10 * changed[8:].max()


def test_bspline_partition_of_unity_and_knots():
    basis = FeatureBasis("bspline", 8, degree=3)
    np.testing.assert_allclose(basis.matrix(RHO).sum(axis=1), 1.0, atol=1e-12)
    assert basis.knots[0] == 0 and basis.knots[-1] == 1 and len(basis.knots) == 8 + 3 + 2


def test_sinusoidal_follows_eq_6_as_printed():
    basis = FeatureBasis("sinusoidal", 6)
    rho = np.array([0.0, 0.3, 0.77, 1.0])
    expected = np.c_[
        np.ones(4),
        np.cos(1 * rho),  # j = 1: cos((1 + 1) / 2 rho)
        np.sin(1 * rho),  # j = 2: sin(2 / 2 rho)
        np.cos(2 * rho),  # j = 3
        np.sin(2 * rho),  # j = 4
        np.cos(3 * rho),  # j = 5
        np.sin(3 * rho),  # j = 6
    ]
    np.testing.assert_array_equal(basis.matrix(rho), expected)
    scaled = FeatureBasis("sinusoidal", 6, frequency_scale=np.pi)
    np.testing.assert_allclose(scaled.matrix(rho)[:, 3], np.cos(2 * np.pi * rho))


def test_bezier_matches_eq_4():
    basis = FeatureBasis("bezier", 5)
    rho = np.array([0.2, 0.9])
    expected = [[comb(5, j) * (1 - r) ** (5 - j) * r**j for j in range(6)] for r in rho]
    np.testing.assert_allclose(basis.matrix(rho), expected, rtol=1e-14)


def test_full_matrix_is_the_kronecker_form_of_eq_6_5(rng):
    basis = FeatureBasis("bezier", 4)
    s = rng.normal(size=basis.size)
    np.testing.assert_allclose(basis.full_matrix(RHO) @ s, reconstruct(s, RHO, basis).reshape(-1))


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(BASES), st.integers(2, 9), st.integers(0, 2**31))
def test_batch_equals_single_fits(name, order, seed):
    basis = FeatureBasis(name, order, degree=min(3, order - 1), frequency_scale=np.pi)
    rng = np.random.default_rng(seed)
    rho = np.sort(rng.uniform(0, 1, (4, 40)), axis=1)
    rho[:, 0], rho[:, -1] = 0.0, 1.0
    points = rng.normal(0, 50, (4, 40, 2))
    s, residuals = fit_batch(points, rho, basis)
    for k in range(4):
        one = fit(points[k], rho[k], basis)
        np.testing.assert_allclose(s[k], one.features, rtol=1e-7, atol=1e-7)
        assert residuals[k] == pytest.approx(one.residual, rel=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31))
def test_fit_is_the_least_squares_optimum(seed):
    """Perturbing s never lowers the squared reconstruction error (normal equations hold)."""
    rng = np.random.default_rng(seed)
    basis = FeatureBasis("nurbs", 8)
    points = rng.normal(0, 50, (50, 2))
    result = fit(points, RHO, basis)
    b = basis.matrix(RHO)
    grad = b.T @ (b @ result.features.reshape(-1, 2) - points)
    assert np.abs(grad).max() < 1e-8 * np.abs(b.T @ points).max()


def test_bad_inputs_are_named():
    basis = FeatureBasis("nurbs", 8)
    with pytest.raises(FeatureError, match="order"):
        fit(np.zeros((9, 2)), np.linspace(0, 1, 9), basis)
    with pytest.raises(FeatureError, match="centerline"):
        fit(np.zeros((50, 3)), RHO, basis)
    with pytest.raises(FeatureError, match="rho"):
        fit(np.zeros((50, 2)), RHO[:40], basis)
    bad = np.zeros((50, 2))
    bad[3, 1] = np.nan
    with pytest.raises(FeatureError, match="NaN"):
        fit(bad, RHO, basis)
    with pytest.raises(FeatureError, match="rank deficient"):
        fit(np.zeros((50, 2)), np.zeros(50), basis)
    with pytest.raises(FeatureError, match="unknown basis"):
        FeatureBasis("fourier", 4)
    with pytest.raises(FeatureError, match="weights"):
        FeatureBasis("nurbs", 4, weights=(1.0, 2.0))
    with pytest.raises(FeatureError, match="degree"):
        FeatureBasis("bspline", 3, degree=3)
    with pytest.raises(FeatureError, match="features"):
        reconstruct(np.zeros(5), RHO, basis)


def test_eq7_literal_equals_qr_when_well_conditioned_and_degrades_when_not():
    from drake_rodservo.core.features import fit_batch_normal_equations

    rng = np.random.default_rng(0)
    rho = np.tile(np.linspace(0, 1, 50), (4, 1))
    t = rho[..., None]
    points = np.concatenate([300 * t, 80 * np.sin(3 * t)], axis=-1) + rng.normal(0, 0.3, (4, 50, 2))
    good = FeatureBasis("bspline", 8, degree=3)
    _, qr = fit_batch(points, rho, good)
    _, literal = fit_batch_normal_equations(points, rho, good)
    np.testing.assert_allclose(literal, qr, rtol=1e-6)
    bad = FeatureBasis("polynomial", 10)  # cond(B^T B) about 4e14: a few digits left
    _, qr = fit_batch(points, rho, bad)
    _, literal = fit_batch_normal_equations(points, rho, bad)
    assert np.all(literal >= qr * (1 - 1e-9))  # QR is the least-squares optimum


def test_eq7_literal_on_a_singular_normal_matrix_is_the_projects_error_on_every_blas():
    """cond(B^T B) beyond 1 / eps (polynomial order 12: about 4e17), or a degenerate
    sample (every point at one rho, B^T B of rank 1), is a FeatureError that names the
    normal matrix, never a bare LinAlgError or a meaningless inverse (which of the two
    np.linalg.inv gives depends on the BLAS kernel)."""
    from drake_rodservo.core.features import fit_batch_normal_equations

    rng = np.random.default_rng(1)
    points = rng.normal(100, 10, (3, 50, 2))
    with pytest.raises(FeatureError, match=r"normal matrix B\^T B \(polynomial, order 12\)"):
        fit_batch_normal_equations(
            points, np.tile(np.linspace(0, 1, 50), (3, 1)), FeatureBasis("polynomial", 12)
        )
    for name in ("polynomial", "bezier", "bspline"):
        with pytest.raises(FeatureError, match="condition number"):
            fit_batch_normal_equations(points, np.full((3, 50), 0.4), FeatureBasis(name, 6))
