"""Shape features by parameterised regression of a centerline (Section III-A, no pydrake).

A centerline c = [u_1, v_1, ..., u_N, v_N] (pixels) sampled at normalised arc lengths
rho_i in [0, 1] is written c = B s (eq. 6.5) with B = [b(rho_1); ...; b(rho_N)] kron I_2,
b(rho) = [B_0,n(rho), ..., B_n,n(rho)] one of the bases below, and s = [p_0; ...; p_n]
(2 (n + 1) features, control points p_j in pixels). s is the least-squares solution
(eq. 7), computed by QR, never by inverting B^T B.

Bases (``basis`` names):

- ``polynomial``: rho^j (eq. 3);
- ``bezier``: Bernstein C(n, j) (1 - rho)^(n - j) rho^j (eq. 4);
- ``nurbs``: the paper's NURBS, eq. (5) with m = n, i.e. Bernstein functions times
  weights w_j, divided by their weighted sum. With equal weights (the paper's
  w_j = 0.327) the weights cancel and it equals ``bezier`` exactly; polynomial, Bezier and
  this NURBS of one degree span the same space and give the same reconstruction;
- ``sinusoidal``: eq. (6) exactly as printed: 1, cos((j + 1) / 2 rho) for odd j,
  sin(j / 2 rho) for even j > 0. On rho in [0, 1] these frequencies are low and the basis
  is badly conditioned; ``frequency_scale`` w (default 1, as printed) multiplies every
  argument (w = pi gives the half-range Fourier basis);
- ``bspline``: a true B-spline / NURBS of degree ``degree`` < n with a clamped uniform knot
  vector and n + 1 control points (local support), optionally rational with ``weights``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import lapack
from scipy.special import comb

from drake_rodservo.core.linalg import MACHINE_RCOND, SingularMatrixError, inverse, solve

BASES = ("polynomial", "bezier", "nurbs", "sinusoidal", "bspline")


class FeatureError(ValueError):
    """A basis, order or centerline that cannot give features; the message says which."""


@dataclass(frozen=True)
class FeatureBasis:
    """One regression basis b(rho) of order n (n + 1 functions)."""

    name: str
    order: int
    weights: tuple[float, ...] | None = None
    """NURBS weights w_0..w_n (nurbs, bspline); None means all equal (paper: 0.327)."""
    degree: int = 3
    """Degree m of the true B-spline (bspline only); must be < order."""
    frequency_scale: float = 1.0
    """Multiplier of the sinusoidal arguments (1 = eq. 6 as printed)."""
    _knots: np.ndarray | None = field(default=None, repr=False, compare=False)
    _binomials: np.ndarray | None = field(default=None, repr=False, compare=False)
    _exponents: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if self.name not in BASES:
            raise FeatureError(f"basis: unknown basis {self.name!r}; choose one of {BASES}")
        if not isinstance(self.order, int) or self.order < 1:
            raise FeatureError(f"order: must be an integer >= 1, got {self.order!r}")
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape != (self.order + 1,) or not np.all(w > 0):
                raise FeatureError(
                    f"weights: need {self.order + 1} positive weights, got {self.weights!r}"
                )
        object.__setattr__(self, "_exponents", np.arange(self.order + 1.0))
        object.__setattr__(self, "_binomials", comb(self.order, self._exponents))
        if self.name == "bspline":
            if not 1 <= self.degree < self.order:
                raise FeatureError(
                    f"degree: a B-spline needs 1 <= degree < order, got {self.degree}"
                )
            interior = np.linspace(0, 1, self.order - self.degree + 2)
            knots = np.r_[np.zeros(self.degree), interior, np.ones(self.degree)]
            object.__setattr__(self, "_knots", knots)

    @property
    def size(self) -> int:
        """p = 2 (n + 1), the number of features."""
        return 2 * (self.order + 1)

    @property
    def knots(self) -> np.ndarray | None:
        return self._knots

    def matrix(self, rho: np.ndarray) -> np.ndarray:
        """Scalar design matrix b(rho) of shape (..., N, n + 1) for rho of shape (..., N)."""
        rho = np.asarray(rho, dtype=float)
        n, x = self.order, rho[..., None]
        j = self._exponents
        if self.name == "polynomial":
            return _powers(x, j)  # eq. (3)
        if self.name in ("bezier", "nurbs"):
            bern = self._binomials * _powers(1 - x, j)[..., ::-1] * _powers(x, j)  # eq. (4)
            if self.name == "bezier" or self.weights is None:
                return bern  # eq. (5) with equal weights: they cancel (Bernstein sum to 1)
            return _rational(bern, self.weights)  # eq. (5), m = n
        if self.name == "sinusoidal":
            w = self.frequency_scale
            out = np.empty(rho.shape + (n + 1,))
            out[..., 0] = 1.0  # eq. (6)
            odd, even = self._exponents[1::2], self._exponents[2::2]
            out[..., 1::2] = np.cos((odd + 1) / 2 * w * x)
            out[..., 2::2] = np.sin(even / 2 * w * x)
            return out
        if rho.ndim == 1:  # one centerline: its rho repeats frame after frame (uniform)
            return _bspline_matrix(self, rho.tobytes()).copy()
        return self._bspline(rho)

    def _bspline(self, rho: np.ndarray) -> np.ndarray:
        flat = np.clip(rho.reshape(-1), 0.0, 1.0)
        dense = BSpline.design_matrix(flat, self._knots, self.degree).toarray()
        return _rational(dense, self.weights).reshape(rho.shape + (self.order + 1,))

    def full_matrix(self, rho: np.ndarray) -> np.ndarray:
        """B of eq. (6.5): shape (2N, 2 (n + 1)) for interleaved [u_1, v_1, ...]."""
        return np.kron(self.matrix(rho), np.eye(2))


def _powers(x: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """[x^0, ..., x^n] along the last axis of x (..., 1), by repeated multiplication."""
    if x.size < 4096:
        return x**exponents  # fewer calls: faster for one centerline
    n = len(exponents) - 1
    out = np.empty(x.shape[:-1] + (n + 1,))
    out[..., 0] = 1.0
    for k in range(1, n + 1):
        np.multiply(out[..., k - 1], x[..., 0], out=out[..., k])
    return out


def _rational(basis: np.ndarray, weights) -> np.ndarray:
    if weights is None:
        return basis / basis.sum(axis=-1, keepdims=True)
    wb = basis * np.asarray(weights, dtype=float)
    return wb / wb.sum(axis=-1, keepdims=True)


@dataclass(frozen=True)
class Fit:
    features: np.ndarray  # s, (2 (n + 1),) interleaved [p_0x, p_0y, p_1x, ...]
    reconstruction: np.ndarray  # B s, (N, 2) pixels
    residual: float  # mean over points of || c_i - (B s)_i || (pixels), Section IV-B


def _check_centerline(points: np.ndarray, rho: np.ndarray, basis: FeatureBasis):
    points = np.asarray(points, dtype=float)
    rho = np.asarray(rho, dtype=float)
    if points.ndim < 2 or points.shape[-1] != 2:
        raise FeatureError(f"centerline: expected shape (..., N, 2), got {points.shape}")
    if rho.shape != points.shape[:-1]:
        raise FeatureError(f"rho: shape {rho.shape} does not match centerline {points.shape}")
    if points.shape[-2] <= basis.order + 1:
        raise FeatureError(
            f"order: {basis.name} of order {basis.order} needs more than {basis.order + 1} "
            f"points (2N > 2(n + 1)), got N = {points.shape[-2]}"
        )
    if not np.isfinite(points.sum() + rho.sum()):  # any NaN or inf makes the sum non-finite
        raise FeatureError("centerline: contains NaN or infinite values")
    return points, rho


def _solve(b: np.ndarray, points: np.ndarray, basis: FeatureBasis) -> np.ndarray:
    """Least-squares control points (n + 1, 2) by LAPACK's QR solver (dgels)."""
    qr, x, info = lapack.dgels(b, points)
    r_diag = np.abs(qr.diagonal())
    if info != 0 or r_diag.min() < 1e-12 * r_diag.max():
        raise FeatureError(f"rho: the {basis.name} design matrix is rank deficient here")
    return x[: basis.order + 1]


def fit(points: np.ndarray, rho: np.ndarray, basis: FeatureBasis) -> Fit:
    """Features s = pinv(B) c of one centerline (eq. 7), by QR least squares."""
    points, rho = _check_centerline(points, rho, basis)
    b = basis.matrix(rho)
    control = _solve(b, points, basis)  # (n + 1, 2) control points p_j
    recon = b @ control
    residual = float(np.sqrt(np.square(points - recon).sum(axis=1)).mean())
    return Fit(control.reshape(-1), recon, residual)


def fit_partial(
    points: np.ndarray,
    rho: np.ndarray,
    basis: FeatureBasis,
    weights: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    prior_std: float = 3.0,
    point_std: float = 0.5,
    prior_points: int = 50,
) -> Fit:
    """Features of a partial view: a Kalman measurement update in information form.

    The visible points (rho only where seen; `weights` scale their information, e.g. low
    for bridged points) are the measurement, each with standard deviation point_std (px);
    `prior` (features, e.g. the previous frame's moved by J dr) is the prediction, as its
    curve at prior_points equally spaced rho with standard deviation prior_std (px). So
    the hidden part follows the prediction and the seen part the image:
    s = argmin sum_i w_i |B_i s - c_i|^2 / point_std^2 + sum_j |G_j (s - prior)|^2 / prior_std^2.
    Without a prior it is weighted least squares (refused if the visible rho leave the
    design matrix rank deficient).
    """
    points, rho = _check_centerline(points, rho, basis)
    w = np.ones(len(rho)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != rho.shape or not np.isfinite(w).all() or np.any(w < 0):
        raise FeatureError(f"weights: expected {rho.shape} finite non-negative values")
    b = basis.matrix(rho)
    if prior is None:
        root = np.sqrt(w)[:, None]
        control = _solve(b * root, points * root, basis)
    else:
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (basis.size,) or not np.isfinite(prior).all():
            raise FeatureError(f"prior: expected {basis.size} finite features, got {prior.shape}")
        g = basis.matrix(np.linspace(0.0, 1.0, prior_points))
        info_prior = g.T @ g / prior_std**2
        info = (b.T * w) @ b / point_std**2 + info_prior
        rhs = (b.T * w) @ points / point_std**2 + info_prior @ prior.reshape(-1, 2)
        control = _solve_or_refuse(info, rhs, "the partial view's information matrix")
    recon = b @ control
    seen = w > 0
    residual = float(np.linalg.norm(points[seen] - recon[seen], axis=1).mean())
    return Fit(control.reshape(-1), recon, residual)


def fit_batch(points: np.ndarray, rho: np.ndarray, basis: FeatureBasis):
    """Features of K centerlines at once: (K, N, 2), (K, N) -> s (K, p), residuals (K,)."""
    points, rho = _check_centerline(points, rho, basis)
    b = basis.matrix(rho)
    q, r = np.linalg.qr(b)  # batched Householder QR
    r_diag = np.abs(np.diagonal(r, axis1=-2, axis2=-1))
    if np.any(r_diag.min(axis=-1) < 1e-12 * r_diag.max(axis=-1)):
        raise FeatureError(f"rho: the {basis.name} design matrix is rank deficient for some rows")
    control = np.linalg.solve(r, np.swapaxes(q, -1, -2) @ points)  # R's rank checked above
    recon = b @ control
    residuals = np.mean(np.linalg.norm(points - recon, axis=-1), axis=-1)
    return control.reshape(control.shape[0], -1), residuals


def fit_batch_normal_equations(points: np.ndarray, rho: np.ndarray, basis: FeatureBasis):
    """Eq. (7) taken literally, s = (B^T B)^-1 B^T c, through the explicit inverse (for the
    comparison with fit_batch's QR; its error grows with cond(B)^2): -> s (K, p),
    residuals (K,)."""
    points, rho = _check_centerline(points, rho, basis)
    b = basis.matrix(rho)
    bt = np.swapaxes(b, -1, -2)
    what = f"eq. (7)'s normal matrix B^T B ({basis.name}, order {basis.order})"
    # eq. (7): refused only where the explicit inverse carries no digit (cond > 1 / eps)
    control = _inverse_or_refuse(bt @ b, what) @ bt @ points
    residuals = np.mean(np.linalg.norm(points - b @ control, axis=-1), axis=-1)
    return control.reshape(control.shape[0], -1), residuals


def _solve_or_refuse(a, b, what):
    try:
        return solve(a, b, what)
    except SingularMatrixError as err:
        raise FeatureError(str(err)) from err


def _inverse_or_refuse(a, what):
    try:
        return inverse(a, what, rcond=MACHINE_RCOND)
    except SingularMatrixError as err:
        raise FeatureError(str(err)) from err


def reconstruct(features: np.ndarray, rho: np.ndarray, basis: FeatureBasis) -> np.ndarray:
    """Centerline points B s, shape (N, 2), of features s at arc lengths rho."""
    features = np.asarray(features, dtype=float)
    if features.shape != (basis.size,):
        raise FeatureError(f"features: expected shape ({basis.size},), got {features.shape}")
    return basis.matrix(rho) @ features.reshape(-1, 2)


@lru_cache(maxsize=64)
def _bspline_matrix(basis: FeatureBasis, rho_bytes: bytes) -> np.ndarray:
    """The B-spline design matrix of one rho vector (cached: SciPy's design_matrix costs
    about 50 us, and uniform sampling gives the same rho every frame)."""
    return basis._bspline(np.frombuffer(rho_bytes, dtype=float))
