"""A linear stand-in for the rod and camera: features s = s0 + A (r - r0) / motion_units."""

import numpy as np


class LinearRod:
    """Features that move linearly with the grip command (pixels per motion unit: A)."""

    def __init__(self, params, rng, scale: float = 2.0):
        self.A = rng.normal(0.0, scale, (params.p, params.q))
        self.s0 = rng.normal(200.0, 50.0, params.p)
        self.r0 = np.asarray(params.r0, float)
        self.unit = params.motion_units

    def features(self, r) -> np.ndarray:
        return self.s0 + self.A @ ((np.asarray(r) - self.r0) / self.unit)
