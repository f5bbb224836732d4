"""Real-time factor of the scene for 10 s of simulated time, without and with the camera.

The camera image is pulled at camera.rate_hz (30 Hz) by a periodic publish event, as the
perception system will. Run: .venv/bin/python benchmarks/bench_scene.py
"""

from __future__ import annotations

import os
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.config.build import validate
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.sim.motion import SceneRun
from drake_rodservo.sim.scene import build_scene

SIM_SECONDS = 10.0


class ImagePuller(LeafSystem):
    def __init__(self, rate_hz: float):
        super().__init__()
        self.port = self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageRgba8U()))
        self.DeclarePeriodicPublishEvent(1.0 / rate_hz, 0.0, self._pull)
        self.count = 0

    def _pull(self, context):
        self.port.Eval(context)
        self.count += 1


def measure(width: int | None, renderer: str = "vtk") -> float:
    s = Scenario()
    if width is not None:
        s.camera.width, s.camera.height, s.camera.renderer = width, width * 3 // 4, renderer
    validate(s)
    scene = build_scene(s, with_camera=width is not None)
    if width is not None:
        # Wrap the scene so that a puller reads its image at the camera rate.
        builder = DiagramBuilder()
        inner = builder.AddSystem(scene.diagram)
        puller = builder.AddSystem(ImagePuller(s.camera.rate_hz))
        builder.Connect(inner.GetOutputPort("color_image"), puller.port)
        builder.ExportInput(inner.GetInputPort("command"), "command")
        for name in ("true_centerline", "gripper_pose"):
            builder.ExportOutput(inner.GetOutputPort(name), name)
        scene.diagram = builder.Build()
        run = SceneRun.start(scene)
    else:
        run = SceneRun.start(scene)
    # A slow circle of the gripper, so that the rod keeps moving.
    r0 = run.command.copy()
    t0 = time.perf_counter()
    steps = int(SIM_SECONDS / 0.1)
    for k in range(steps):
        phase = 2 * np.pi * k / steps
        run.set_command(r0 + 0.04 * np.array([np.cos(phase) - 1, np.sin(phase)]))
        run.advance(0.1)
    return SIM_SECONDS / (time.perf_counter() - t0)


def main() -> None:
    print("scene real-time factor, 10 s simulated (goal: >= 4x no camera, >= 1.5x 640x480@30Hz)")
    print(f"  no camera            : {measure(None):5.2f} x real time")
    for w in (320, 640):
        print(f"  vtk {w}x{w * 3 // 4} @ 30 Hz  : {measure(w):5.2f} x real time")
    if os.environ.get("DISPLAY"):
        for w in (320, 640):
            print(f"  gl  {w}x{w * 3 // 4} @ 30 Hz  : {measure(w, 'gl'):5.2f} x real time")
    else:
        print("  gl renderer: skipped (no DISPLAY; run under Xvfb to measure it)")


if __name__ == "__main__":
    main()
