"""The discretised elastic rod's geometry and static equilibrium (no pydrake).

The rod of length L is cut into N links of length l = L / N; the joints sit at the links'
midpoints, so the chain is a half-length link at each end with N - 1 full links between
(N + 1 bodies, N revolute joints about world z). A joint of stiffness k = E I / l then
reproduces the cantilever deflection P L^3 / (3 E I) to O(1 / (4 N^2)) (midpoint rule).

A rod need not be uniform (docs/RODS.md): E I(s) = E I f(s) with f a profile of (s / L,
factor) knots, linear between them, and a rest curvature kappa0(s) likewise. Joint j
stands for the span of length l about it, [s_j - l / 2, s_j + l / 2]: its stiffness is
that span's bending compliance inverted, k_j = 1 / int ds / E I(s) (exact for a moment
constant over the span, so a step of E I between joints is kept where it is), and its
rest angle the span's rest turn, int kappa0(s) ds.
The stiffness is an in-plant PD actuator per joint (implicit in SAP, stable at large time
steps) whose target is the rest angle (``sim.rod``). Body j's frame sits at its proximal
end with x along the rod and z along world z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize


@dataclass(frozen=True)
class RodGeometry:
    """Lengths and stiffness of the discretised rod (no pydrake)."""

    link_lengths: np.ndarray  # (N + 1,) lengths of the bodies, half links at both ends
    stiffness: np.ndarray  # (N,) k_j = 1 / int_span ds / E I(s) (N m / rad); E I / l uniform
    rest_angles: np.ndarray  # (N,) joint angles of the unloaded rod
    link_masses: np.ndarray  # (N + 1,)

    @staticmethod
    def make(
        *,
        length: float,
        diameter: float,
        youngs_modulus: float,
        density: float,
        num_links: int,
        rest_curvature: float,
        stiffness_profile=(),
        rest_curvature_profile=(),
    ) -> RodGeometry:
        """The chain of a round rod cut into num_links links (half links at both ends).
        `stiffness_profile`: (s / L, factor of E I) knots, `rest_curvature_profile`: (s / L,
        kappa0 in 1/m) knots, both linear between knots (``profile``); empty: uniform (E I,
        rest_curvature)."""
        n = num_links
        seg = length / n
        lengths = np.full(n + 1, seg)
        lengths[0] = lengths[-1] = seg / 2
        area = np.pi * diameter**2 / 4
        second_moment = np.pi * diameter**4 / 64
        stiffness = np.full(n, youngs_modulus * second_moment / seg)
        rest = np.full(n, rest_curvature * seg)
        if len(stiffness_profile):
            compliance = span_integrals(lambda s: 1.0 / profile(stiffness_profile, s), n)
            stiffness = youngs_modulus * second_moment / (length * compliance)  # 1 / int ds/EI
        if len(rest_curvature_profile):
            rest = length * span_integrals(lambda s: profile(rest_curvature_profile, s), n)
        return RodGeometry(
            link_lengths=lengths,
            stiffness=stiffness,
            rest_angles=rest,
            link_masses=density * area * lengths,
        )

    @property
    def num_joints(self) -> int:
        return len(self.rest_angles)


def profile(knots, s) -> np.ndarray:
    """A profile's value at s / L (knots (s / L, value), sorted; linear between them,
    constant past the ends; two knots at one s make a step)."""
    knots = np.asarray(knots, dtype=float).reshape(-1, 2)
    return np.interp(s, knots[:, 0], knots[:, 1])


SPAN_SAMPLES = 64  # quadrature points per joint span (midpoint rule)


def span_integrals(f, n: int) -> np.ndarray:
    """(n,) the mean of f(s / L) over each joint's span [(j - 1) / n, j / n] (j = 1..n):
    times the span's length, its integral."""
    u = (np.arange(SPAN_SAMPLES) + 0.5) / SPAN_SAMPLES
    s = (np.arange(n)[:, None] + u[None, :]) / n
    return f(s).mean(axis=1) / n


def chain_points(
    geometry: RodGeometry, angles: np.ndarray, p_W_fixed: np.ndarray, base_angle: float
) -> np.ndarray:
    """Points (N + 2, 2) of the chain: fixed end, every joint, held end (world x, y)."""
    headings = base_angle + np.concatenate([[0.0], np.cumsum(angles)])
    steps = geometry.link_lengths[:, None] * np.c_[np.cos(headings), np.sin(headings)]
    return np.vstack([p_W_fixed, p_W_fixed + np.cumsum(steps, axis=0)])


def wrap_angle(a: float) -> float:
    """Angle wrapped into (-pi, pi]."""
    return float(np.pi - np.mod(np.pi - a, 2 * np.pi))


def static_equilibrium(
    geometry: RodGeometry,
    p_W_fixed: np.ndarray,
    base_angle: float,
    p_W_held: np.ndarray,
    end_angle: float,
    initial: np.ndarray | None = None,
    bow: int = 1,
) -> np.ndarray:
    """Joint angles of a least-bending-energy shape with both ends held (discrete elastica).

    Minimises sum k_j / 2 (theta_j - theta_rest_j)^2 subject to the held end's position and
    tangent angle; the total turn is taken on the branch nearest the rest shape.

    Many held poses have two stable shapes that are nearly mirror images (a rod shortened
    between two clamps buckles to either side with equal energy to leading order), so a
    least-energy choice is decided by round-off. The choice here is by a rule instead:
    among the local minima found, those bowing to the side `bow` (+1: left of the chord
    from the fixed to the held end, -1: right; see ``bow_side``) win, the least energy among
    them; the other side only where no shape bows to `bow`. Nearby poses thus give nearby
    shapes. With `initial`, the one local minimum nearest it is returned (continuation).
    Raises ValueError when no chain of this length reaches the held pose.
    """
    p_W_fixed, p_W_held = np.asarray(p_W_fixed, float), np.asarray(p_W_held, float)
    rest = geometry.rest_angles
    stiffness = np.broadcast_to(np.asarray(geometry.stiffness, dtype=float), rest.shape)
    weight = stiffness / stiffness.max()  # k_j relative: all 1.0 for a uniform rod
    turn = rest.sum() + wrap_angle(end_angle - base_angle - rest.sum())

    def end_error(theta):
        return chain_points(geometry, theta, p_W_fixed, base_angle)[-1] - p_W_held

    def end_jacobian(theta):
        # Turning joint i (at chain point i + 1) swings the end about it: z x (end - joint).
        pts = chain_points(geometry, theta, p_W_fixed, base_angle)
        lever = pts[-1] - pts[1:-1]
        return np.vstack([-lever[:, 1], lever[:, 0]])

    def solve(x0):
        return minimize(
            lambda th: 0.5 * np.sum(weight * (th - rest) ** 2),
            x0,
            jac=lambda th: weight * (th - rest),
            constraints=[
                {"type": "eq", "fun": end_error, "jac": end_jacobian},
                {
                    "type": "eq",
                    "fun": lambda th: np.array([th.sum() - turn]),
                    "jac": lambda th: np.ones((1, len(th))),
                },
            ],
            method="SLSQP",
            options={"maxiter": 500, "ftol": 1e-14},
        )

    n = geometry.num_joints
    if initial is not None:
        guesses = [np.asarray(initial, float)]
    else:
        # A straight chain cannot shorten to first order, so start from bent shapes: the
        # first two bending modes, both signs, on top of a uniform turn.
        s_mode = np.linspace(0, 1, n)
        guesses = [
            np.full(n, turn / n) + a * np.sin(w * np.pi * s_mode) / n
            for w in (1.0, 2.0)
            for a in (2.0, -2.0)
        ]
    results = [solve(x0) for x0 in guesses]
    feasible = [r for r in results if np.linalg.norm(end_error(r.x)) < 1e-7]
    preferred = [
        r for r in feasible if bow_side(chain_points(geometry, r.x, p_W_fixed, base_angle)) == bow
    ]
    result = min(preferred or feasible or results, key=lambda r: r.fun)
    gap = np.linalg.norm(end_error(result.x))
    if gap > 1e-6:
        raise ValueError(
            f"no rod shape reaches the grip pose {p_W_held} at {np.degrees(end_angle):.1f} deg "
            f"(closest end {gap * 1e3:.2f} mm away)"
        )
    return result.x


def bow_side(points: np.ndarray) -> int:
    """+1 when the chain bows to the left of its chord (fixed end to held end), else -1.

    The side is the sign of the area between the chain and the chord (points (M, 2),
    fixed end first), a continuous function of the shape.
    """
    chord = points[-1] - points[0]
    rel = points - points[0]
    lateral = chord[0] * rel[:, 1] - chord[1] * rel[:, 0]  # z component of chord x rel
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    area = np.sum(0.5 * (lateral[1:] + lateral[:-1]) * np.diff(arc))
    return 1 if area >= 0 else -1
