"""Online estimators of the deformation Jacobian J (ds = J dr, eq. 15-18), no pydrake.

State x = vec of J's rows (eq. 17): x = [ds_1/dr, ..., ds_p/dr] in R^{pq}; the measurement
is y_k = ds_k = M_k x_k with M_k = diag(dr_k^T, ..., dr_k^T) (eq. 18). Every estimator is a
pure function on a flat state vector (what a Drake LeafSystem keeps as discrete state):
``initial_state(J0)``, ``update(state, ds, dr) -> (state, updated)``, ``jacobian(state)``.

- ``UKF``: the paper's unscented Kalman filter, eq. (31), (19), (21), with scaling a,
  process noise U, stabilising term dU and measurement noise W. With an identity process
  model and a linear measurement its sigma points reproduce P exactly, so it equals a
  linear Kalman filter with process noise U + dU (tests/test_estimators.py shows it).
- ``LinearKF``: Qian and Su (2002), the same state-space model with process noise Q and
  measurement noise R.
- ``RLS``: Hosoda and Asada (1994), exponentially weighted recursive least squares on the
  rows of J with forgetting factor rho (a q x q covariance shared by all rows).
- ``Broyden``: the rank-one secant update (Broyden 1965; the DLO field's model-free
  default), gain alpha.
- ``Window``: least squares over the last N motions (after Lagneau et al. 2020), keeping
  the previous J in directions the window does not excite.

An update is skipped (``updated`` False) when ||dr|| < min_motion: such a motion carries
no information about J; and, when ``deadzone`` > 0, when the prediction error
||ds - J dr|| is below it (pixels): a dead-zone modification, not in the paper, that keeps
feature noise from driving the estimate once the rod barely moves. NaN or infinite input
raises EstimatorError.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from drake_rodservo.core.linalg import solve


class EstimatorError(ValueError):
    """Bad input to an estimator (NaN, wrong size); the message names it."""


def measurement_matrix(dr: np.ndarray, p: int) -> np.ndarray:
    """M_k = diag(dr^T, ..., dr^T) of eq. (18), shape (p, p q)."""
    return np.kron(np.eye(p), np.asarray(dr, dtype=float)[None, :])


def _symmetric_pd(P: np.ndarray, floor: float) -> np.ndarray:
    """P symmetrised; if round-off took an eigenvalue below `floor`, the eigenvalues raised
    to `floor`. The test is on the eigenvalues, not on whether a Cholesky factorisation
    happens to succeed (which differs between BLAS kernels near singularity)."""
    P = 0.5 * (P + P.T)
    if np.linalg.eigvalsh(P)[0] >= floor:
        return P
    w, V = np.linalg.eigh(P)
    return (V * np.maximum(w, floor)) @ V.T


@dataclass(frozen=True, kw_only=True)
class EstimatorBase:
    """Settings common to every estimator (the scenario's ``estimator`` section), and the
    flat-state machinery. An estimator of one's own subclasses it (a frozen, keyword-only
    dataclass) and defines ``_step(x, P, ds, dr, weight) -> (x, P)``: x = vec J's rows, P
    its covariance_size x covariance_size matrix; ``servo.systems.JacobianEstimator``
    then runs it in the loop (examples/own_estimator.py)."""

    p: int  # features
    q: int  # motion coordinates
    initial_covariance: float = 1.0  # P0 = initial_covariance I
    min_motion: float = 0.02  # no update from a smaller ||dr|| (controller units)
    deadzone: float = 0.0  # px; 0: none
    covariance_floor: float = 1e-9
    """Numerical floor of P's eigenvalues (not a tuning knob)."""

    SETTING_RANGES: ClassVar[dict] = {}
    """A kind's own settings (``kind_settings``): name -> (lowest, highest) allowed."""

    @property
    def n(self) -> int:
        return self.p * self.q

    @property
    def covariance_size(self) -> int:
        """Side of the covariance matrix kept in the state (p q for the Kalman filters)."""
        return self.n

    @property
    def state_size(self) -> int:
        return self.n + self.covariance_size**2

    def initial_state(self, J0: np.ndarray) -> np.ndarray:
        J0 = np.asarray(J0, dtype=float)
        if J0.shape != (self.p, self.q):
            raise EstimatorError(f"J0: expected shape ({self.p}, {self.q}), got {J0.shape}")
        P0 = self.initial_covariance * np.eye(self.covariance_size)
        return np.concatenate([J0.reshape(-1), P0.ravel()])

    def unpack(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.covariance_size
        return state[: self.n], state[self.n :].reshape(m, m)

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        return np.asarray(state[: self.n]).reshape(self.p, self.q)

    def covariance(self, state: np.ndarray) -> np.ndarray:
        return self.unpack(np.asarray(state))[1]

    def inflate(self, state: np.ndarray, factor: float) -> np.ndarray:
        """The state with its covariance made large again, factor P + P0 (the estimate made
        less sure, at least as unsure as at the start: new measurements move it quickly)."""
        x, P = self.unpack(np.asarray(state, dtype=float))
        return self._pack(x, factor * P + self.initial_covariance * np.eye(len(P)))

    def _check(self, ds, dr):
        ds, dr = np.asarray(ds, dtype=float), np.asarray(dr, dtype=float)
        if ds.shape != (self.p,):
            raise EstimatorError(f"ds: expected shape ({self.p},), got {ds.shape}")
        if dr.shape != (self.q,):
            raise EstimatorError(f"dr: expected shape ({self.q},), got {dr.shape}")
        if not np.isfinite(ds).all():
            raise EstimatorError(f"ds: feature change is not finite: {ds}")
        if not np.isfinite(dr).all():
            raise EstimatorError(f"dr: motion is not finite: {dr}")
        return ds, dr

    def update(self, state, ds, dr, weight: float = 1.0) -> tuple[np.ndarray, bool]:
        """One estimation step from the feature change ds caused by the motion dr.

        `weight` in (0, 1] scales the measurement's information (its noise is divided by
        it): less than 1 for features partly completed from a prior (an occluded view).
        Returns the new state and whether it was updated (see the module docstring).
        """
        ds, dr = self._check(ds, dr)
        if not 0 < weight <= 1:
            raise EstimatorError(f"weight: must lie in (0, 1], got {weight}")
        state = np.asarray(state, dtype=float)
        x, P = self.unpack(state)
        if self._skip(x, ds, dr):
            return state, False
        return self._pack(*self._step(x, P, ds, dr, weight)), True

    def _step(self, x, P, ds, dr, weight) -> tuple[np.ndarray, np.ndarray]:
        """The estimator's own update of (x, P); defined by each estimator."""
        raise NotImplementedError

    def _skip(self, x: np.ndarray, ds: np.ndarray, dr: np.ndarray) -> bool:
        """No information in this step: too small a motion, or an error inside the dead zone."""
        if np.linalg.norm(dr) < self.min_motion:
            return True
        return (
            self.deadzone > 0
            and np.linalg.norm(ds - x.reshape(self.p, self.q) @ dr) < self.deadzone
        )

    def _kalman_update(self, x, P_pred, ds, dr, W):
        """Measurement update of eq. (21) with the block structure of M_k (eq. 18)."""
        p, q = self.p, self.q
        # P M^T (pq x p) and M P M^T (p x p) without forming M: M x = J dr row by row.
        PMt = P_pred.reshape(self.n, p, q) @ dr
        Pyy = dr @ PMt.reshape(p, q, p)  # [i, j] = sum_b dr_b (P M^T)[(i, b), j]
        Pyy.flat[:: p + 1] += W
        y_hat = x.reshape(p, q) @ dr
        K = solve(Pyy, PMt.T, "the innovation covariance P_yy").T  # Kalman gain P_xy P_yy^-1
        x_new = x + K @ (ds - y_hat)
        P_new = P_pred - K @ Pyy @ K.T
        return x_new, _symmetric_pd(P_new, self.covariance_floor)

    def _pack(self, x, P):
        return np.concatenate([x, P.ravel()])


@dataclass(frozen=True, kw_only=True)
class UKF(EstimatorBase):
    """The paper's UKF, eq. (31), (19), (21)."""

    a: float = 1.0
    """Sigma-point scaling a of eq. (31) and the weights of eq. (19)."""
    U: float = 1e-4
    """Process noise U of eq. (19)."""
    dU: float = 1e-4
    """Stabilising term dU added to U (eq. 19): the UKF equals a linear KF with Q = U + dU."""
    W: float = 0.0714
    """Measurement noise variance (px^2) of ds, set by ``rodservo noise`` (the procedure is
    in app.experiments.feature_noise): 0.0714 for the default B-spline n = 8 features with
    the arm drawn (measured 2026-12-15), 20.7 for the paper's NURBS n = 8
    (models/paper.scenarios.yaml)."""

    SETTING_RANGES = {"a": (1e-3, 10.0), "U": (0.0, 1e3), "dU": (0.0, 1e3), "W": (1e-9, 1e6)}

    def weights(self) -> np.ndarray:
        """Sigma-point weights of eq. (19): w_0 = 1 - 1/a^2, w_i = 1 / (2 p q a^2)."""
        n, a = self.n, self.a
        return np.r_[1.0 - 1.0 / a**2, np.full(2 * n, 1.0 / (2 * n * a**2))]

    def sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Eq. (31): x and x +- the columns of a chol(p q P); shape (2 p q + 1, p q)."""
        n = self.n
        L_T = self.a * np.linalg.cholesky(n * P).T
        chi = np.empty((2 * n + 1, n))
        chi[0] = x
        np.add(x, L_T, out=chi[1 : n + 1])
        np.subtract(x, L_T, out=chi[n + 1 :])
        return chi

    def predict(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (19): identity process model through the unscented transform, plus U + dU."""
        chi = self.sigma_points(x, P)  # chi_{k|k-1} = chi_{k-1}
        w = self.weights()
        x_pred = w @ chi
        d = chi - x_pred
        P_pred = (d.T * w) @ d
        P_pred.flat[:: self.n + 1] += self.U + self.dU
        return x_pred, P_pred

    def _step(self, x, P, ds, dr, weight):
        x_pred, P_pred = self.predict(x, P)
        return self._kalman_update(x_pred, P_pred, ds, dr, self.W / weight)


@dataclass(frozen=True, kw_only=True)
class LinearKF(EstimatorBase):
    """Qian and Su (2002): x_k = x_k-1 + eta (cov Q), y_k = M_k x_k + nu (cov R)."""

    Q: float = 1e-4
    """Process noise Q of the linear KF."""
    R: float = 0.0714
    """Measurement noise variance (px^2) of ds, as the UKF's W."""

    SETTING_RANGES = {"Q": (0.0, 1e3), "R": (1e-9, 1e6)}

    def _step(self, x, P, ds, dr, weight):
        P_pred = P.copy()
        P_pred.flat[:: self.n + 1] += self.Q
        return self._kalman_update(x, P_pred, ds, dr, self.R / weight)


@dataclass(frozen=True, kw_only=True)
class RLS(EstimatorBase):
    """Hosoda and Asada (1994): exponentially weighted RLS, forgetting factor `forgetting`.

    With forgetting < 1 the covariance winds up along directions the motion does not
    excite (long saturated motion in one direction: largest eigenvalue 0.87 -> 146 in 120
    steps, measured); ``max_covariance`` (0 = unbounded, as the paper) caps its
    eigenvalues after each update.
    """

    forgetting: float = 0.95
    """Forgetting factor of RLS, in (0, 1]."""
    max_covariance: float = 10.0
    """Cap on the eigenvalues of RLS's covariance (0 = none, as Hosoda and Asada): with
    forgetting < 1 it winds up during long motion in one direction (0.87 -> 146 measured)."""

    SETTING_RANGES = {"forgetting": (1e-3, 1.0), "max_covariance": (0.0, 1e6)}

    @property
    def covariance_size(self) -> int:
        return self.q  # one q x q covariance shared by the rows of J

    def _step(self, x, P, ds, dr, weight):
        J = x.reshape(self.p, self.q)
        Pdr = P @ dr
        denom = self.forgetting / weight + dr @ Pdr  # weighted RLS: this step's cost x weight
        J = J + np.outer(ds - J @ dr, Pdr) / denom
        P = (P - np.outer(Pdr, Pdr) / denom) / self.forgetting
        P = _symmetric_pd(P, self.covariance_floor)
        if self.max_covariance > 0:
            w, V = np.linalg.eigh(P)
            if w[-1] > self.max_covariance:
                P = (V * np.minimum(w, self.max_covariance)) @ V.T
        return J.reshape(-1), P


@dataclass(frozen=True, kw_only=True)
class Broyden(EstimatorBase):
    """Broyden's rank-one secant update, the field's model-free default (Broyden 1965;
    Jagersand et al., ICRA 1997; Navarro-Alarcon et al., T-RO 2016):
    J_k = J_k-1 + alpha (ds - J_k-1 dr) dr^T / (dr^T dr).

    alpha in (0, 1] (1: the secant condition J_k dr = ds holds exactly; smaller values
    average the feature noise over several steps; 0.1 by default, a common damped choice,
    not tuned on this project's tasks); a measurement's `weight` scales alpha. No
    covariance: ``inflate`` (a recovery) changes nothing.
    """

    alpha: float = 0.1
    """Gain alpha in (0, 1] of the Broyden update (1: the secant condition exactly)."""

    SETTING_RANGES = {"alpha": (1e-6, 1.0)}

    def __post_init__(self):
        if not 0 < self.alpha <= 1:
            raise EstimatorError(f"broyden.alpha: must lie in (0, 1], got {self.alpha}")

    @property
    def covariance_size(self) -> int:
        return 0

    def _step(self, x, P, ds, dr, weight):
        J = x.reshape(self.p, self.q)
        J = J + (self.alpha * weight) * np.outer(ds - J @ dr, dr) / (dr @ dr)
        return J.reshape(-1), P


@dataclass(frozen=True, kw_only=True)
class Window(EstimatorBase):
    """Least squares of J over the last `size` motions (after Lagneau et al., RA-L 2020).

    With DR (q x m) and DS (p x m) the window's motions and feature changes as columns
    (each scaled by the square root of its weight), J = J_prev + (DS - J_prev DR) pinv(DR):
    where the window excites every motion direction (DR of rank q) this is the
    least-squares J = DS DR^T (DR DR^T)^-1, whatever J_prev; in directions the window does
    not excite (singular values of DR below `min_excitation`, controller units: a window
    not yet full, or long motion along one axis) J keeps its previous value there, the
    minimum-change (generalised Broyden) fallback. The cutoff is absolute because the
    noise is: a direction excited by sigma units is fitted with errors of about
    sqrt(W) / sigma px per unit, so the default 1 unit keeps them at the feature noise
    (sqrt(0.0714) = 0.27 px per unit, about 40 % of a typical entry of the default J).
    ``inflate`` (a recovery) empties the window, so the estimate is rebuilt from the motions
    that follow.

    State: vec J, then the window's dr (size x q), ds (size x p) and weights (size), newest
    first; an empty slot has weight 0.
    """

    size: int = 20
    """Motions in the window's least squares."""
    min_excitation: float = 1.0
    """Directions of the window's motions whose singular value is below this (controller
    units) are not fitted: J keeps its previous value there."""

    SETTING_RANGES = {"size": (1, 10000), "min_excitation": (1e-9, 1e6)}

    def __post_init__(self):
        if self.size < 1:
            raise EstimatorError(f"window.size: must be >= 1, got {self.size}")
        if not self.min_excitation > 0:
            raise EstimatorError(f"window.min_excitation: must be > 0, got {self.min_excitation}")

    @property
    def covariance_size(self) -> int:
        return 0

    @property
    def state_size(self) -> int:
        return self.n + self.size * (self.q + self.p + 1)

    def initial_state(self, J0: np.ndarray) -> np.ndarray:
        x = super().initial_state(J0)
        return np.concatenate([x, np.zeros(self.size * (self.q + self.p + 1))])

    def unpack(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(vec J, the window as one (size, q + p + 1) array: dr, ds, weight per row)."""
        state = np.asarray(state)
        return state[: self.n], state[self.n :].reshape(self.size, self.q + self.p + 1)

    def covariance(self, state: np.ndarray) -> np.ndarray:
        return np.zeros((0, 0))

    def inflate(self, state: np.ndarray, factor: float) -> np.ndarray:
        x, _ = self.unpack(np.asarray(state, dtype=float))
        return self._pack(x, np.zeros((self.size, self.q + self.p + 1)))

    def _step(self, x, window, ds, dr, weight):
        window = np.vstack([np.r_[dr, ds, weight], window[:-1]])  # newest first
        root = np.sqrt(window[:, -1])
        DR = (window[:, : self.q] * root[:, None]).T  # (q, m)
        DS = (window[:, self.q : self.q + self.p] * root[:, None]).T  # (p, m)
        U, sigma, Vt = np.linalg.svd(DR, full_matrices=False)
        keep = sigma >= self.min_excitation  # the directions the window excites
        pinv = (Vt[keep].T / sigma[keep]) @ U[:, keep].T  # (m, q): pinv(DR) on them
        J = x.reshape(self.p, self.q)
        J = J + (DS - J @ DR) @ pinv
        return J.reshape(-1), window


@dataclass(frozen=True, kw_only=True)
class Oracle(EstimatorBase):
    """No estimate: J is the true Jacobian handed in by the simulator (sim.oracle), the
    ceiling of a Jacobian-based servo. ``update`` learns nothing from ds; estimate_frame
    puts the true J in the state whenever one is given."""

    uses_truth = True

    @property
    def covariance_size(self) -> int:
        return 0

    def _step(self, x, P, ds, dr, weight):
        return x, P


def kind_settings(cls) -> list:
    """The dataclass fields an estimator class adds to EstimatorBase's: a kind's own
    settings (the scenario's ``estimator.KIND`` section; their allowed ranges are the
    class's ``SETTING_RANGES``)."""
    common = {f.name for f in fields(EstimatorBase)}
    return [f for f in fields(cls) if f.name not in common]


ESTIMATORS = {
    "ukf": UKF,
    "lkf": LinearKF,
    "rls": RLS,
    "broyden": Broyden,
    "window": Window,
    "oracle": Oracle,
}
"""The estimators by kind (the scenario's estimator.kind)."""


def make_estimator(kind: str, p: int, q: int, **settings):
    """An estimator by name (a key of ESTIMATORS), for p features and q motion coordinates;
    `settings` override the defaults of its class (those of the default scenario)."""
    if kind not in ESTIMATORS:
        raise EstimatorError(
            f"kind: unknown estimator {kind!r}; choose one of {', '.join(ESTIMATORS)}"
        )
    return ESTIMATORS[kind](p=p, q=q, **settings)


@dataclass(frozen=True)
class FrameEstimate:
    """One frame of an estimator in the servo loop (``estimate_frame``)."""

    state: np.ndarray  # the estimator's state after this frame's update (and inflation)
    jacobian: np.ndarray  # (p, q) J_k
    updated: bool  # the estimate was updated from this frame's ds
    prediction_error: float  # a priori T2 of eq. (24): ||ds - J_k-1 dr||, NaN without ds
    posterior_error: float  # a posteriori T2 (the paper's literal formula): ||ds - J_k dr||


def estimate_frame(
    estimator,
    state: np.ndarray,
    s_prev: np.ndarray | None,
    dr_since_prev: np.ndarray,
    s_k: np.ndarray | None,
    visible: float = 1.0,
    min_visible_fraction: float = 0.0,
    skip: bool = False,
    inflation: float = 0.0,
    true_jacobian: np.ndarray | None = None,
) -> FrameEstimate:
    """J_k from frame k's features s_k (None: no usable rod), eq. (15)-(21).

    The measurement is ds = s_k - s_prev (the last valid frame's features) caused by
    dr_since_prev, the motion commanded since s_prev was seen. `visible`: the fraction of
    the rod the frame showed; below `min_visible_fraction` the features are mostly the
    prior and no update is made, above it the measurement noise is divided by it. `skip`:
    no update from this frame's jump (a probe reached another branch); `inflation` > 0:
    the covariance is inflated by it after the update (a recovery starts). A NaN upstream
    keeps the last estimate. `true_jacobian` (p q, finite): the oracle's J (sim.oracle),
    taken as the estimate by an estimator that ``uses_truth`` and ignored by the others.
    """
    x, J_prior = state, estimator.jacobian(state)
    t2_prior = t2_post = float("nan")
    updated = False
    truth = None if true_jacobian is None else np.asarray(true_jacobian, dtype=float)
    if getattr(estimator, "uses_truth", False) and truth is not None and np.isfinite(truth).all():
        x = np.array(state, dtype=float)
        x[: estimator.n] = truth.reshape(-1)
        updated = True
    if s_k is not None and s_prev is not None and not skip:
        ds = s_k - s_prev
        weight = min(visible, 1.0) if visible >= min_visible_fraction else 0.0
        try:
            x, updated = estimator.update(x, ds, dr_since_prev, weight) if weight > 0 else (
                x, False)  # fmt: skip
        except EstimatorError:
            updated = False
        J = estimator.jacobian(x)
        t2_prior = float(np.linalg.norm(ds - J_prior @ dr_since_prev))  # eq. (24), a priori
        t2_post = float(np.linalg.norm(ds - J @ dr_since_prev))  # eq. (24), a posteriori
    if inflation > 0:
        x = estimator.inflate(x, inflation)
    return FrameEstimate(x, estimator.jacobian(x), updated, t2_prior, t2_post)


def predicted_features(estimator, state, s_prev, dr_since_prev) -> np.ndarray | None:
    """The features the next frame should show: the last valid frame's moved by the motion
    commanded since, through the current estimate (s_prev + J dr); None before any (the
    prior of a partial view, core.servo.observe)."""
    if s_prev is None:
        return None
    return np.asarray(s_prev) + estimator.jacobian(state) @ np.asarray(dr_since_prev)


def latch_motion(s_prev, dr_since_prev, s_k, dr) -> tuple[np.ndarray | None, np.ndarray]:
    """What the estimator keeps for the next frame: the last valid features, and the motion
    commanded since they were seen (dr_k on a valid frame; accumulated on a frame without)."""
    if s_k is not None:
        return np.array(s_k, dtype=float), np.asarray(dr, dtype=float)
    return s_prev, np.asarray(dr_since_prev) + dr
