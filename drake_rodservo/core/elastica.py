"""The planar elastica with E I(s) and a rest curvature kappa0(s): the continuous truth the
discretised rod (core.rod_statics, sim.rod) is checked against (docs/RODS.md; no pydrake).

With s the arc length from the clamp, theta the tangent's angle, m the bending moment and
(n_x, n_y) the internal force (constant: no load along the rod; gravity is normal to the
plane of motion):

    x' = cos theta,  y' = sin theta,  theta' = kappa0(s) + m / E I(s),
    m' = n_x sin theta - n_y cos theta,

with the clamp's position and angle at s = 0 and the held end's at s = L (six conditions
for four states and the two unknown forces), solved by ``scipy.integrate.solve_bvp`` from
an initial guess (a chain's shape: the branch it is on is the one found).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_bvp

from drake_rodservo.core.rod_statics import profile


class ElasticaError(ValueError):
    """The boundary value problem did not converge (the message says why)."""


@dataclass(frozen=True)
class Elastica:
    s: np.ndarray  # (M,) arc length (m)
    points: np.ndarray  # (M, 2) x, y (m)
    theta: np.ndarray  # (M,) tangent angle (rad)
    moment: np.ndarray  # (M,) bending moment (N m)
    force: np.ndarray  # (2,) the internal force n (N)

    def at(self, s) -> np.ndarray:
        """Points (K, 2) at arc lengths s (m), interpolated."""
        return np.c_[
            np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])
        ]


def solve_elastica(length: float, bending_stiffness: float, p_fixed, base_angle: float, p_held,
                   end_angle: float, guess_s, guess_points, stiffness_profile=(),
                   rest_curvature_profile=(), rest_curvature: float = 0.0,
                   nodes: int = 400, tol: float = 1e-6) -> Elastica:  # fmt: skip
    """The elastica clamped at p_fixed (angle base_angle) and held at p_held (end_angle, on
    the branch of the guess: points (K, 2) at arc lengths guess_s). E I(s) = bending_stiffness
    x stiffness_profile(s / L); kappa0 = rest_curvature_profile(s / L), or rest_curvature."""
    L = float(length)
    stiffness_profile = _ramped(stiffness_profile, STEP_WIDTH)
    rest_curvature_profile = _ramped(rest_curvature_profile, STEP_WIDTH)

    def ei(s):
        return bending_stiffness * (profile(stiffness_profile, s / L) if len(stiffness_profile)
                                    else np.ones_like(s))  # fmt: skip

    def kappa0(s):
        if len(rest_curvature_profile):
            return profile(rest_curvature_profile, s / L)
        return np.full_like(s, rest_curvature)

    s = np.linspace(0.0, L, nodes)
    gs, gp = np.asarray(guess_s, dtype=float), np.asarray(guess_points, dtype=float)
    x0 = np.interp(s, gs, gp[:, 0])
    y0 = np.interp(s, gs, gp[:, 1])
    heading = np.unwrap(np.arctan2(np.diff(gp[:, 1]), np.diff(gp[:, 0])))
    mid = 0.5 * (gs[1:] + gs[:-1])
    th0 = np.interp(s, mid, heading)
    th0 += base_angle - th0[0]  # the guess' branch, from the clamp's angle
    m0 = ei(s) * (np.gradient(th0, s) - kappa0(s))

    def rhs(s, y, p):
        th, m = y[2], y[3]
        return np.vstack([np.cos(th), np.sin(th), kappa0(s) + m / ei(s),
                          p[0] * np.sin(th) - p[1] * np.cos(th)])  # fmt: skip

    turn = th0[-1]  # the held end's angle on the guess' branch (end_angle + 2 pi k)
    target_end = end_angle + 2 * np.pi * np.round((turn - end_angle) / (2 * np.pi))

    def bc(ya, yb, p):
        return np.array([ya[0] - p_fixed[0], ya[1] - p_fixed[1], ya[2] - base_angle,
                         yb[0] - p_held[0], yb[1] - p_held[1], yb[2] - target_end])  # fmt: skip

    sol = solve_bvp(rhs, bc, s, np.vstack([x0, y0, th0, m0]), p=np.zeros(2), tol=tol,
                    max_nodes=200000)  # fmt: skip
    if not sol.success:
        raise ElasticaError(f"the elastica did not converge: {sol.message}")
    fine = np.linspace(0.0, L, 2001)
    y = sol.sol(fine)
    return Elastica(fine, y[:2].T, y[2], y[3], np.asarray(sol.p))


STEP_WIDTH = 0.004  # a profile's step (two knots at one s / L) is a ramp this wide here:
# collocation does not converge on a jump of theta'; the ramp moves the shape by far less
# than the chain's own discretisation (0.004 L of a 4x step)


def _ramped(knots, width: float) -> list:
    """Knots with each step (two at one s) turned into a ramp of `width` (s / L) about it."""
    out = [list(k) for k in knots]
    for i in range(len(out) - 1):
        if out[i][0] == out[i + 1][0]:
            out[i][0] = max(out[i][0] - width / 2, 0.0)
            out[i + 1][0] = min(out[i + 1][0] + width / 2, 1.0)
    return out


def chain_arc_lengths(link_lengths) -> np.ndarray:
    """Arc lengths (N + 2,) of a chain's points (core.rod_statics.chain_points)."""
    return np.r_[0.0, np.cumsum(link_lengths)]
