"""The servo's model of a rig's latency: which grip pose a late frame shows (issue 46).

On a rig the frame the servo gets at t_k = k T shows the rod as it was ``frame_age``
camera periods before (a webcam's buffer: 1-3 periods), and the arm follows the command
with a lag (servoL's lookahead: a first-order lag of time constant ``lag_s``). Without a
model of this, two things go wrong as the speed rises:

- the estimator pairs the features' change ds_k with the motion commanded one frame
  before, while the frames show a motion commanded several frames before (its J turns
  wrong: measured, a J error of 0.88 against the ideal station's 0.38 at 0.05 m/s);
- the control law sees an error the commands already sent will remove, and overshoots.

``ArmModel`` predicts, from the commands alone (no calibration, no measured pose), the
grip pose y(t) the arm reaches (the first-order lag of the piecewise constant command:
y_k = a y_k-1 + (1 - a) r_k-1, a = exp(-T / lag_s)) and the pose the frame at t_k shows,
y(t_k - frame_age T) (between frame times: linear). Then

- ``in_flight`` = r_k-1 - seen_k: the motion commanded and not yet in the frame; the
  controller adds J in_flight to the error (a Smith predictor: e_pred = e_k + J in_flight),
  so it servoes the shape its commands will give, not the one the frame shows;
- ``seen_motion`` = seen_k+1 - seen_k: the motion frame k+1 will show against frame k,
  which the estimator pairs with ds_k+1 in place of dr_k.

With ``frame_age`` 0 and ``lag_s`` 0 (the default: the ideal station, the paper) the
model is off: seen_k = r_k-1, no motion is in flight and seen_motion is dr_k itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ArmModel:
    """The latency the servo assumes (controller.frame_age, controller.arm_lag_s)."""

    frame_age: float = 0.0  # camera periods: the frame at t_k shows the rod at t_k - age T
    lag_s: float = 0.0  # s: the arm's first-order lag behind the command
    period: float = 1.0 / 30.0  # T, s

    def __post_init__(self):
        for name in ("frame_age", "lag_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ArmModel.{name}: must be finite and >= 0, got {value!r}")

    @property
    def off(self) -> bool:
        return self.frame_age == 0.0 and self.lag_s == 0.0

    @property
    def keep(self) -> float:
        """a = exp(-T / lag_s): the share of the last pose the arm keeps over a period."""
        return math.exp(-self.period / self.lag_s) if self.lag_s > 0 else 0.0

    @property
    def depth(self) -> int:
        """Frame times of modelled poses kept: enough to look frame_age back from t_k+1."""
        return int(math.ceil(self.frame_age)) + 2

    def initial(self, r0) -> np.ndarray:
        """The state at rest at r0: the modelled pose at the last `depth` frame times,
        newest first, flattened."""
        return np.tile(np.asarray(r0, dtype=float), self.depth)

    def _poses(self, state, q: int) -> np.ndarray:
        return np.asarray(state, dtype=float).reshape(self.depth, q)

    def _seen(self, poses: np.ndarray) -> np.ndarray:
        """The pose frame_age periods before poses[0] (linear between frame times)."""
        i = int(math.floor(self.frame_age))
        f = self.frame_age - i
        return poses[i] if f == 0.0 else (1.0 - f) * poses[i] + f * poses[i + 1]

    def frame(self, state, r_prev) -> tuple[np.ndarray, np.ndarray]:
        """(poses, seen_k) at frame k from the state (poses up to t_k-1) and the command
        r_k-1 held since: poses[0] = y_k, newest first."""
        r_prev = np.asarray(r_prev, dtype=float)
        old = self._poses(state, len(r_prev))
        y_k = self.keep * old[0] + (1.0 - self.keep) * r_prev
        poses = np.vstack([y_k, old[:-1]])
        return poses, self._seen(poses)

    def in_flight(self, state, r_prev) -> np.ndarray:
        """r_k-1 - seen_k (metres, radians): commanded, not yet in the frame."""
        return np.asarray(r_prev, dtype=float) - self.frame(state, r_prev)[1]

    def step(self, state, r_prev, r_k) -> tuple[np.ndarray, np.ndarray]:
        """(the state after frame k, seen_k+1 - seen_k): the motion frame k+1 will show
        against frame k once r_k is commanded (metres, radians)."""
        poses, seen_k = self.frame(state, r_prev)
        y_next = self.keep * poses[0] + (1.0 - self.keep) * np.asarray(r_k, dtype=float)
        seen_next = self._seen(np.vstack([y_next, poses[:-1]]))
        return poses.reshape(-1), seen_next - seen_k
