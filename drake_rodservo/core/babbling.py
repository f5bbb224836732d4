"""The babbling motions that initialise the Jacobian estimate (Remark 2), no pydrake."""

from __future__ import annotations

import numpy as np


def babbling_offsets(steps: int, amplitude: float, yaw_amplitude: float, q: int) -> np.ndarray:
    """Offsets (steps + 1, q) from the start pose along a closed babbling loop.

    The grip point runs once around a circle of radius `amplitude` through the start pose;
    with q = 3 the yaw swings by +-yaw_amplitude twice. The loop ends where it began.
    Units are the caller's (the servo uses controller motion units).
    """
    if q not in (2, 3):
        raise ValueError(f"q: babbling moves 2 or 3 coordinates, got {q}")
    theta = 2 * np.pi * np.arange(steps + 1) / max(steps, 1)
    offsets = np.c_[amplitude * (np.cos(theta) - 1), amplitude * np.sin(theta)]
    if q == 3:
        offsets = np.c_[offsets, yaw_amplitude * np.sin(2 * theta)]
    return offsets


def babbling_increments(steps: int, amplitude: float, yaw_amplitude: float, q: int) -> np.ndarray:
    """The per-step motions (steps, q) that walk the babbling loop of babbling_offsets."""
    return np.diff(babbling_offsets(steps, amplitude, yaw_amplitude, q), axis=0)
