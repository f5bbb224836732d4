"""A recorded run as a station: its camera frames and what its station reported, frame by frame.

``build_replay_station`` returns a station (``servo.station``) with the scene's port names (input
``command``, ignored; outputs ``color_image``: frame k at k T; ``command_clipped`` and
``gripper_pose``: the run's record at frame k) so that the five servo systems re-run on a
run's own images (``run.replay``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.servo.station import Station


class RecordedFrames(LeafSystem):
    """Frame k of a recording (and its record) at times [k T, (k + 1) T).

    .. pydrake_system::

        name: recorded_frames
        input_ports:
        - command
        output_ports:
        - color_image
        - command_clipped
        - gripper_pose
    """

    def __init__(self, frames: list, clipped: np.ndarray, poses: np.ndarray, q: int,
                 period: float):  # fmt: skip
        super().__init__()
        self.set_name("recorded_frames")
        self._frames, self._period = frames, period
        self._clipped, self._poses = np.asarray(clipped, float), np.asarray(poses, float)
        h, w = frames[0].shape[:2]
        self.DeclareVectorInputPort("command", BasicVector(np.zeros(q)))
        self.DeclareAbstractOutputPort("color_image", lambda: AbstractValue.Make(
            ImageRgba8U(w, h)), self._calc_image)  # fmt: skip
        self.DeclareVectorOutputPort("command_clipped", 1, lambda c, o: o.SetFromVector(
            [self._clipped[self.index(c)]]))  # fmt: skip
        self.DeclareVectorOutputPort("gripper_pose", 3, lambda c, o: o.SetFromVector(
            self._poses[self.index(c)]))  # fmt: skip

    def index(self, context) -> int:
        k = int(np.floor(context.get_time() / self._period + 1e-6))
        return min(max(k, 0), len(self._frames) - 1)

    def _calc_image(self, context, output):
        data = output.get_mutable_value().mutable_data
        data[:, :, :3] = self._frames[self.index(context)]
        data[:, :, 3] = 255


def build_replay_station(frames, clipped, poses, q: int, period: float):
    builder = DiagramBuilder()
    recorded = builder.AddSystem(RecordedFrames(frames, clipped, poses, q, period))
    builder.ExportInput(recorded.GetInputPort("command"), "command")
    for name in ("color_image", "command_clipped", "gripper_pose"):
        builder.ExportOutput(recorded.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("rodservo_station")
    return Station(diagram)
