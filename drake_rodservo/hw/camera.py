"""A camera as a LeafSystem, on OpenCV's VideoCapture: the newest frame at each period.

A grabbing thread reads the source as fast as it delivers (a device's buffer drained, so
the servo never sees the past; CAP_PROP_BUFFERSIZE 1) or, for a video file, at the file's
own frame rate, so that a recorded run stands in for the camera. ``color_image`` is the
newest frame; ``fault`` names a camera that stopped delivering (no frame for timeout_s)
or delivers frames of another size than the scenario's camera.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.core.rig import RigError
from drake_rodservo.hw.recording import OPEN_TIMEOUT_MS


class VideoCamera(LeafSystem):
    """A camera device, a video file or a URL -> ``color_image`` (ImageRgba8U).

    .. pydrake_system::

        name: camera
        output_ports:
        - color_image
    """

    def __init__(self, source: str, width: int, height: int, timeout_s: float = 2.0):
        super().__init__()
        self.set_name("camera")
        self.source, self.size, self.timeout_s = source, (width, height), timeout_s
        index = int(source) if str(source).isdigit() else None
        self._file = index is None and Path(source).is_file()
        timeouts = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS]
        self._capture = cv2.VideoCapture(index if index is not None else str(source),
                                         cv2.CAP_ANY, timeouts)  # fmt: skip
        if not self._capture.isOpened():
            raise RigError(f"hardware.camera {source}: no camera or video OpenCV can open")
        self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        fps = self._capture.get(cv2.CAP_PROP_FPS)
        self._frame_period = 1.0 / fps if self._file and fps and fps > 0 else 0.0
        self._lock = threading.Lock()
        self._frame, self._stamp, self.frames = None, None, 0
        self.fault_message = ""
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._grab, name="camera", daemon=True)
        self._thread.start()
        deadline = time.perf_counter() + timeout_s
        while self._frame is None and time.perf_counter() < deadline and not self.fault_message:
            time.sleep(0.01)
        if self._frame is None:
            self.stop()
            raise RigError(f"hardware.camera {source}: no frame within {timeout_s} s "
                          f"{self.fault_message}".rstrip())  # fmt: skip
        self.DeclareAbstractOutputPort("color_image", lambda: AbstractValue.Make(
            ImageRgba8U(width, height)), self._calc_image)  # fmt: skip

    def _grab(self) -> None:
        next_time = time.perf_counter()
        while not self._done.is_set():
            ok, bgr = self._capture.read()
            if not ok:
                return  # the stream ended: the fault comes from the timeout
            h, w = bgr.shape[:2]
            if (w, h) != self.size:
                self.fault_message = (f"frames of {w} x {h} px, the scenario's camera is "
                                      f"{self.size[0]} x {self.size[1]}")  # fmt: skip
                return
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            with self._lock:
                self._frame, self._stamp = rgb, time.perf_counter()
                self.frames += 1
            if self._frame_period:  # a file plays at its own rate
                next_time += self._frame_period
                time.sleep(max(0.0, next_time - time.perf_counter()))

    @property
    def fault(self) -> str:
        """'camera_lost' when no frame came for timeout_s (or a frame of another size)."""
        with self._lock:
            stamp = self._stamp
        if self.fault_message or stamp is None or time.perf_counter() - stamp > self.timeout_s:
            return "camera_lost"
        return "none"

    def newest(self) -> np.ndarray:
        with self._lock:
            return self._frame

    def _calc_image(self, context, output):
        rgb = self.newest()
        image = output.get_mutable_value()
        data = image.mutable_data
        data[:, :, :3] = rgb
        data[:, :, 3] = 255

    def stop(self) -> None:
        self._done.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._capture.release()
