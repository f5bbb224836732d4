"""The true deformation Jacobian of the discretised rod, by central differences (no pydrake).

What only a simulator can give: J = d s / d r at the present grip pose, where s are the
features of the rod's static shape seen by the camera. The rod's shape at a grip pose is
its static equilibrium (core.rod_statics, the same chain as the simulated rod, continued
from the present shape so the branch is the present one); the camera is the scenario's
pinhole (its true intrinsics, which no estimator reads); the features are the scenario's
regression (eq. 7) of the projected centerline resampled at `num_points` equal arc lengths
from the held end (rho = 0) to the clamp (rho = 1), as the perception orders it.

Column i of J is [s(r + h u_i e_i) - s(r - h u_i e_i)] / (2 h): h in controller motion
units (``estimator.oracle_step``), u_i the metres (or radians) per unit of coordinate i, so
J is in pixels per controller unit like every estimate. A motion of the x, y servo (q = 2)
keeps the held end's heading; the third coordinate (q = 3) turns it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drake_rodservo.core.features import FeatureBasis, fit
from drake_rodservo.core.rod_statics import RodGeometry, chain_points, static_equilibrium


@dataclass(frozen=True)
class OracleParams:
    """What the true Jacobian needs: the rod, the camera's projection, the features."""

    geometry: RodGeometry
    project: Callable[[np.ndarray], np.ndarray]  # world x, y (M, 2) -> pixels (M, 2)
    basis: FeatureBasis
    num_points: int
    motion_units: np.ndarray  # (q,) metres (radians) per controller unit
    step: float = 1.0  # central-difference step, controller units
    every: int = 1  # frames between evaluations
    period: float = 1.0 / 30.0  # s, the camera period


class OracleError(ValueError):
    """The true Jacobian cannot be computed here (no shape reaches a perturbed pose)."""


def chain_angles(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(joint angles, base heading) of a chain's points (N + 2, 2), fixed end first."""
    d = np.diff(np.asarray(points, dtype=float), axis=0)
    headings = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return np.diff(headings), float(headings[0])


def resample(points: np.ndarray, num_points: int) -> np.ndarray:
    """num_points points at equal arc lengths along a polyline (M, 2), ends included."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.r_[0.0, np.cumsum(seg)]
    at = np.linspace(0.0, arc[-1], num_points)
    return np.c_[np.interp(at, arc, points[:, 0]), np.interp(at, arc, points[:, 1])]


def shape_features(
    points_W: np.ndarray,
    project: Callable[[np.ndarray], np.ndarray],
    basis: FeatureBasis,
    num_points: int,
) -> np.ndarray:
    """Features of a chain's points (fixed end first, world x, y) as the camera sees them:
    projected, reversed to start at the held end, resampled, fitted (eq. 7)."""
    uv = resample(project(points_W)[::-1], num_points)
    return fit(uv, np.linspace(0.0, 1.0, num_points), basis).features


def true_jacobian(
    geometry: RodGeometry,
    points_W: np.ndarray,
    project: Callable[[np.ndarray], np.ndarray],
    basis: FeatureBasis,
    num_points: int,
    motion_units: np.ndarray,
    step: float = 1.0,
) -> np.ndarray:
    """J (p, q) at the shape `points_W` (N + 2 chain points, fixed end first, world x, y: the
    present rod), q = len(motion_units): x, y (and the held end's heading)."""
    points_W = np.asarray(points_W, dtype=float)
    theta, base_angle = chain_angles(points_W)
    d_end = points_W[-1] - points_W[-2]
    pose = np.r_[points_W[-1], np.arctan2(d_end[1], d_end[0])]
    units = np.asarray(motion_units, dtype=float)
    columns = []
    for i in range(len(units)):
        sides = []
        for sign in (1.0, -1.0):
            moved = pose.copy()
            moved[i] += sign * step * units[i]
            try:
                th = static_equilibrium(
                    geometry, points_W[0], base_angle, moved[:2], moved[2], initial=theta
                )
            except ValueError as e:
                what = f"coordinate {i} moved by {sign * step} units"
                raise OracleError(f"true Jacobian: {what}: {e}") from e
            pts = chain_points(geometry, th, points_W[0], base_angle)
            sides.append(shape_features(pts, project, basis, num_points))
        columns.append((sides[0] - sides[1]) / (2.0 * step))
    return np.column_stack(columns)


def relative_error(J_estimate: np.ndarray, J_true: np.ndarray) -> float:
    """||J_estimate - J_true||_F / ||J_true||_F (NaN where the truth is not finite)."""
    J_estimate, J_true = np.asarray(J_estimate, float), np.asarray(J_true, float)
    if not (np.isfinite(J_true).all() and np.isfinite(J_estimate).all()):
        return float("nan")
    return float(np.linalg.norm(J_estimate - J_true) / max(np.linalg.norm(J_true), 1e-300))
