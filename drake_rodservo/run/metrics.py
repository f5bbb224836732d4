"""Figures of a finished run: end reason, errors, settling, smoothness, eq. (24)."""

from __future__ import annotations

import numpy as np

from drake_rodservo.config.build import command_bound
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.features import FeatureBasis
from drake_rodservo.core.linalg import solve
from drake_rodservo.core.oracle import relative_error
from drake_rodservo.run.history import History


def t1_open_loop(s, dr, J, rho, centerline, basis: FeatureBasis) -> np.ndarray:
    """T1 of eq. (24) per frame: ||B(rho_k) s^_k - c_k|| with s^_k = s^_k-1 + J_k dr_k-1
    integrated open loop from s^_0 = s_0 (J_k: the estimate after the update at k).

    Arrays per frame k: features s (K, p), motion dr (K, q) commanded at k, J (K, p q),
    rho (K, N), centerline (K, 2 N)."""
    p, q = s.shape[1], dr.shape[1]
    t1 = np.zeros(len(s))
    s_hat = s[0].copy()
    for k in range(1, len(s)):
        s_hat = s_hat + J[k].reshape(p, q) @ dr[k - 1]
        c_hat = basis.matrix(rho[k]) @ s_hat.reshape(-1, 2)
        t1[k] = np.linalg.norm(c_hat.reshape(-1) - centerline[k])
    return t1


def theorem1_radius(J: np.ndarray, lam: float, bound) -> float:
    """The radius of eq. (39)'s convergence set Omega with eps_J = 0 (its largest):
    sqrt(eps_r^2 beta(J^T J) / (2 beta(L) + 1)), L = J Phi^-1 J^T, Phi = lambda I + J^T J,
    eps_r = ||bound|| (the largest ||dr||); in the features' units (px)."""
    J = np.asarray(J, dtype=float)
    JtJ = J.T @ J
    L = J @ solve(lam * np.eye(J.shape[1]) + JtJ, J.T, "Phi = lambda I + J^T J")
    eps_r2 = float(np.sum(np.asarray(bound, dtype=float) ** 2))
    return float(
        np.sqrt(eps_r2 * np.linalg.eigvalsh(JtJ)[-1] / (2 * np.linalg.eigvalsh(L)[-1] + 1))
    )


def _nanmean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if len(x) else None


def jacobian_errors(h: History) -> np.ndarray:
    """(K,) relative Frobenius error ||J_k - J*||_F / ||J*||_F of the estimate at the
    frames where a new true Jacobian J* was logged (the oracle evaluates every
    estimator.oracle_every frames; a log at k holds the truth evaluated before frame k's
    update, at most one frame's motion from the pose of J_k); NaN elsewhere and in a run
    without the oracle."""
    K = len(h)
    errors = np.full(K, np.nan)
    if h.true_jacobian is None:
        return errors
    truth = h.true_jacobian
    finite = np.all(np.isfinite(truth), axis=1)
    new = finite & np.r_[True, np.any(truth[1:] != truth[:-1], axis=1)]
    for k in np.nonzero(new)[0]:
        errors[k] = relative_error(h.jacobian[k], truth[k])
    return errors


def run_metrics(
    s: Scenario,
    history: History,
    end_reason: str,
    message: str,
    target_true_centerline: np.ndarray | None,
    wall: float,
    basis: FeatureBasis,
) -> dict:
    """The metrics.json of a run (every length in metres, errors in pixels unless named)."""
    h = history
    servo = h.servo
    err_px = h.pixel_error[servo]
    dr_m = h.dr[servo][:, :2] * s.controller.motion_unit  # x, y motion (m)
    tol = s.controller.tolerance_px
    above = np.nonzero(err_px >= tol)[0]
    settling = None
    if len(err_px) and err_px[-1] < tol:
        settling = int(above[-1] + 1) if len(above) else 0
    below = np.r_[err_px < tol, False].astype(int)  # runs of frames below the tolerance
    run_lengths = np.diff(np.nonzero(np.diff(np.r_[0, below]))[0])[::2] if below.any() else []
    longest_below = int(max(run_lengths)) if len(run_lengths) else 0  # frames in a row
    reached_tolerance = longest_below >= s.controller.settle_steps
    reached = np.nonzero(err_px < tol)[0]
    approach = int(reached[0]) if len(reached) else len(err_px)  # servo steps before tol
    approach_saturated = h.saturated[servo][:approach]
    approach_gain = h.gain[servo][:approach]
    holds = np.diff(np.r_[0, h.holding.astype(int)])  # +1 where a hold starts, -1 ends
    start = int(np.nonzero(holds == 1)[0][-1]) if np.any(holds == 1) else len(h)
    hold = h.pixel_error[start:][h.holding[start:]]  # the last hold's errors
    q = h.dr.shape[1]
    omega = theorem1_radius(h.jacobian[-1].reshape(-1, q), float(h.gain[-1]), command_bound(s))
    # lambda's change per servo step where ||e|| <= 1 and where it is larger (IAE vs ISE)
    e_norm = np.linalg.norm(h.error, axis=1)[servo]
    dlam = np.abs(np.diff(np.r_[h.gain[servo][:1], h.gain[servo]]))
    small = e_norm <= 1.0
    h.T1 = t1_open_loop(h.features, h.dr, h.jacobian, h.rho, h.centerline, basis)
    true_final = h.true_centerline[-1].reshape(-1, 2)
    sim_time = float(h.time[-1]) if len(h) else 0.0
    j_err = jacobian_errors(h)
    j_servo = j_err[servo][np.isfinite(j_err[servo])]
    rate = s.camera.rate_hz
    return {
        "end_reason": end_reason,
        "message": message,
        "estimator": s.estimator.kind,
        "gain": s.gain.criterion,
        "features": s.features.basis,
        "steps": len(h),
        "babbling_steps": int(np.sum(h.babbling)),
        "servo_steps": int(np.sum(servo)),
        "final_error_features": float(np.linalg.norm(h.error[-1])),
        "final_error_px": float(h.pixel_error[-1]),
        "initial_error_px": float(err_px[0]) if len(err_px) else None,
        "settling_step": settling,
        "max_abs_dr_m": float(np.abs(dr_m).max()) if len(dr_m) else 0.0,
        "saturated_fraction": float(np.mean(h.saturated[servo])) if servo.any() else 0.0,
        "smoothness_m": float(np.mean(np.linalg.norm(np.diff(dr_m, axis=0), axis=1)))
        if len(dr_m) > 1
        else 0.0,
        "final_gain": float(h.gain[-1]),
        # below the tolerance for settle_steps frames (the paper's "reached"; converged
        # also needs hold_steps more)
        "reached_tolerance": reached_tolerance,
        # Theorem 1: eq. (39)'s radius (eps_J = 0) at the last frame against ||e||
        "theorem1_radius": omega,
        "gain_rate_small_error": float(np.mean(dlam[small])) if small.any() else None,
        "gain_rate_large_error": float(np.mean(dlam[~small])) if (~small).any() else None,
        # the approach: the servo steps before the error first fell below the tolerance
        "approach_steps": approach,
        "approach_saturated_fraction": float(np.mean(approach_saturated)) if approach else 0.0,
        "approach_gain_first": float(approach_gain[0]) if approach else None,
        "approach_gain_last": float(approach_gain[-1]) if approach else None,
        # the last hold (an earlier one the error left resumed the servo: hold_resumes)
        "holds_resumed": int(np.sum(holds == -1)),
        "holding_steps": int(len(hold)),
        "holding_error_max_px": float(hold.max()) if len(hold) else None,
        "holding_error_mean_px": float(hold.mean()) if len(hold) else None,
        "recoveries": int(np.sum(np.diff(np.r_[0, h.recovering.astype(int)]) == 1)),
        "probe_steps": int(np.sum(h.probing)),  # frames of a stall's compass probe
        # occlusion: how much of the rod the valid frames showed, and how often a part hid
        "min_visible_fraction": float(h.visible_fraction[h.valid].min()) if h.valid.any() else 0.0,
        "partial_view_fraction": float(np.mean(h.visible_fraction[h.valid] < 1.0))
        if h.valid.any()
        else 0.0,
        "lost_frames": int(np.sum(~h.valid)),
        # None for a target from an image (task.target_image: its true shape is unknown)
        "true_shape_error_m": None
        if target_true_centerline is None
        else float(np.sqrt(np.mean(np.sum((true_final - target_true_centerline) ** 2, axis=1)))),
        "T1_final_px": float(h.T1[-1]),
        "T2_prior_mean_px": _nanmean(h.prediction_error),
        "T2_posterior_mean_px": _nanmean(h.posterior_error),
        # the field's protocol (Yu et al., T-RO 2023): success = below the tolerance held
        # for 1 s; time to the tolerance; and the estimate's error against the true J
        "held_1s": longest_below >= int(round(rate)),
        "time_to_threshold_s": approach / rate if len(reached) else None,
        "jacobian_error_median": float(np.median(j_servo)) if len(j_servo) else None,
        "jacobian_error_final": float(j_servo[-1]) if len(j_servo) else None,
        "jacobian_error_evaluations": int(np.sum(np.isfinite(j_err))),
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
    }
