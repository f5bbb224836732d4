"""Workspace guard: keeps a planar grip command inside the set the rod allows (no pydrake).

The grasped rod is inextensible, so the grip point may never be farther from the clamp
than the rod length (less a margin), and it must keep clear of the clamp fixture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WorkspaceGuard:
    clamp_xy: np.ndarray
    max_distance: float  # rod length less the stretch margin (m)
    min_distance: float  # clearance from the clamp (m)

    def clip(self, r: np.ndarray) -> tuple[np.ndarray, bool]:
        """Return (r with its x, y moved into the allowed annulus, whether it moved)."""
        r = np.array(r, dtype=float)
        if not np.isfinite(r).all():
            raise ValueError(f"motion command is not finite: {r}")
        offset = r[:2] - self.clamp_xy
        dist = float(np.hypot(*offset))
        target = min(max(dist, self.min_distance), self.max_distance)
        if target == dist:
            return r, False
        direction = offset / dist if dist > 1e-12 else np.array([1.0, 0.0])
        r[:2] = self.clamp_xy + target * direction
        return r, True

    def allows(self, r: np.ndarray) -> bool:
        return not self.clip(r)[1]
