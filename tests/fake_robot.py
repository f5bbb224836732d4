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

    def branch(self, r, snapped: bool) -> bool:
        """The branch the rod takes at r after `snapped` (one branch: never)."""
        return False

    def features_on(self, r, snapped: bool) -> np.ndarray:
        return self.features(r)


class SnappingRod(LinearRod):
    """A rod with two branches: it snaps to the second once the grip passes x0 + 5 mm and
    back below x0 + 1 mm; the second branch's shapes are the first's moved by `offset`."""

    def __init__(self, params, rng, offset):
        super().__init__(params, rng)
        self.offset, self.snapped = offset, False

    def branch(self, r, snapped: bool) -> bool:
        dx = r[0] - self.r0[0]
        return bool(dx > 0.005 or (snapped and dx > 0.001))

    def features_on(self, r, snapped: bool) -> np.ndarray:
        return super().features(r) + (self.offset if snapped else 0.0)

    def features(self, r) -> np.ndarray:
        """The features at r, the branch taken by continuity from the last call."""
        self.snapped = self.branch(r, self.snapped)
        return self.features_on(r, self.snapped)
