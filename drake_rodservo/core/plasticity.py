"""Plastic bending of the rod's joints: a 1D elastoplastic law with linear hardening (no
pydrake; the Drake system is sim.plastic.PlasticRod, docs/RODS.md).

Joint j carries the elastic moment m = k_j (theta - theta_p) about its plastic rest angle
theta_p (the rest angle the PD stiffness pulls toward). It yields when |m| exceeds the
yield moment M_y + H alpha (isotropic hardening: alpha is the plastic rotation
accumulated, H = hardening x k_j); the return mapping then moves theta_p toward theta by

    dgamma = (|m| - (M_y + H alpha)) / (k_j + H),  theta_p += dgamma sign(m),  alpha += dgamma,

so that |m| ends on the grown yield moment. Below it nothing changes. Loaded monotonically
to a joint angle theta from theta_p0 (theta_p0 + M_y / k past the elastic limit) and
released, a joint keeps the residual bend

    theta_p - theta_p0 = (k (theta - theta_p0) - M_y) / (k + H),

which is what tests/test_rod_kinds.py checks. For a round rod M_y = sigma_y I / c with
I = pi d^4 / 64 and c = d / 2 (``yield_moment``).
"""

from __future__ import annotations

import math

import numpy as np


def yield_moment(yield_stress: float, diameter: float) -> float:
    """M_y = sigma_y I / c of a round rod (N m): its outer fibre reaches sigma_y (Pa)."""
    return yield_stress * (math.pi * diameter**4 / 64) / (diameter / 2)


def plastic_step(theta, theta_p, alpha, stiffness, yield_moment: float, hardening: float):
    """(theta_p, alpha) after the return mapping at joint angles theta (arrays (N,))."""
    theta, theta_p, alpha = (np.asarray(x, dtype=float) for x in (theta, theta_p, alpha))
    k = np.broadcast_to(np.asarray(stiffness, dtype=float), theta.shape)
    h = hardening * k
    m = k * (theta - theta_p)
    excess = np.abs(m) - (yield_moment + h * alpha)
    dgamma = np.where(excess > 0, excess / (k + h), 0.0)
    return theta_p + dgamma * np.sign(m), alpha + dgamma


def residual_bend(theta, theta_p0, stiffness: float, yield_moment: float, hardening: float):
    """The closed form above: the bend kept after a monotonic load to theta, released."""
    m = stiffness * (np.asarray(theta, dtype=float) - theta_p0)
    excess = np.maximum(np.abs(m) - yield_moment, 0.0)
    return np.sign(m) * excess / (stiffness * (1.0 + hardening))
