"""The rig's latency in the simulated station (``benchmark --twin``): old frames, a lagging arm.

Two systems the scene puts in its chain when ``twin.enabled``:

- ``FrameDelay``: the camera delivers frames 1-3 periods old (twin.frame_delay, drawn per
  frame from twin.seed), never older than the last one delivered (a webcam's buffer
  through OpenCV: the frames age, they do not run backwards);
- ``CommandLag``: the arm follows the commanded grip pose with a first-order lag of
  twin.command_lag_s, updated at the robot's command rate twin.command_rate_hz (a UR's
  servoL with its lookahead).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageRgba8U


class FrameDelay(LeafSystem):
    """color_image -> the same camera's frame of 1-3 periods before.

    .. pydrake_system::

        name: frame_delay
        input_ports:
        - color_image
        output_ports:
        - color_image
    """

    def __init__(self, period: float, delays: tuple[int, int], seed: int, width: int,
                 height: int):  # fmt: skip
        super().__init__()
        self.set_name("frame_delay")
        self._period, self._delays, self._seed = period, delays, seed
        self.image_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(width, height)))  # fmt: skip
        # the frames seen (index -> image) and the index last delivered
        self._ring = self.DeclareAbstractState(AbstractValue.Make({"frames": {}, "shown": -1}))
        self.DeclareAbstractOutputPort("color_image", lambda: AbstractValue.Make(
            ImageRgba8U(width, height)), self._calc)  # fmt: skip
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareForcedUnrestrictedUpdateEvent(self._update)  # the same, on request (tests)

    def delay(self, k: int) -> int:
        """The age (periods) of the frame frame k is given, seeded by (seed, k)."""
        rng = np.random.default_rng([self._seed, k])
        return int(rng.integers(self._delays[0], self._delays[1] + 1))

    def _index(self, context) -> int:
        return int(math.floor(context.get_time() / self._period + 1e-6))

    def _calc(self, context, output):
        ring = context.get_abstract_state(int(self._ring)).get_value()
        if not ring["frames"]:  # the first frame: nothing older exists yet
            output.set_value(self.image_port.Eval(context))
            return
        k = self._index(context)
        want = max(ring["shown"], k - self.delay(k), min(ring["frames"]))
        output.get_mutable_value().mutable_data[:] = ring["frames"][min(want, max(ring["frames"]))]

    def _update(self, context, state):
        ring = context.get_abstract_state(int(self._ring)).get_value()
        k = self._index(context)
        frames = dict(ring["frames"])
        shown = ring["shown"]
        if frames:
            shown = max(shown, k - self.delay(k), min(frames))
        frames[k] = np.array(self.image_port.Eval(context).data)  # this instant's frame
        frames = {i: f for i, f in frames.items() if i >= k - self._delays[1] - 1}
        state.get_mutable_abstract_state(int(self._ring)).set_value(
            {"frames": frames, "shown": shown})  # fmt: skip


class CommandLag(LeafSystem):
    """command -> the command followed with a first-order lag, at the robot's rate.

    .. pydrake_system::

        name: command_lag
        input_ports:
        - command
        output_ports:
        - command
    """

    def __init__(self, r0: np.ndarray, lag_s: float, rate_hz: float):
        super().__init__()
        self.set_name("command_lag")
        dt = 1.0 / rate_hz
        self._keep = math.exp(-dt / lag_s) if lag_s > 0 else 0.0
        r0 = np.asarray(r0, dtype=float)
        self.command_port = self.DeclareVectorInputPort("command", BasicVector(r0))
        self._x = self.DeclareDiscreteState(r0)
        self.DeclareStateOutputPort("command", self._x)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self._update)

    def _update(self, context, state):
        u = self.command_port.Eval(context)
        x = context.get_discrete_state(self._x).get_value()
        state.get_mutable_vector(self._x).SetFromVector(u + self._keep * (x - u))
