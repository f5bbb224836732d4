"""A camera as a LeafSystem, on OpenCV's VideoCapture: the newest frame at each period.

A grabbing thread reads the source as fast as it delivers (a device's buffer drained, so
the servo never sees the past; CAP_PROP_BUFFERSIZE 1) or, for a video file, at the file's
own frame rate, so that a recorded run stands in for the camera. A device (an index or
/dev/video*) is opened through V4L2 with MJPG at the scenario's size and rate asked for
(OpenCV's V4L2 tries YUYV first, and many USB cameras give 30 fps at 640x480 only in
MJPG); what it delivered (size, FOURCC, rate, and the rate measured over the first
second) is in ``report()``. After ``settle_s`` its auto exposure and white balance are
locked (the colour thresholds were learned under fixed light). A failed read does not end
the thread: it is counted and retried, and the camera is lost only when no frame came for
timeout_s. Each frame keeps the time it was grabbed; ``color_image`` serves the newest,
waiting up to one camera period for a frame newer than the one it served last (a repeated
frame would show the servo a rod that did not move); ``frame_age`` is its age (s) at the
instant served. ``fault`` names a camera that stopped delivering or delivers frames of
another size than the scenario's.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.core.rig import RigError
from drake_rodservo.hw.recording import OPEN_TIMEOUT_MS

READ_TIMEOUT_MS = 1000  # a device's read that delivers nothing for this long fails
RETRY_S = 0.01  # the pause after a failed read


def is_device(source: str) -> bool:
    return str(source).isdigit() or str(source).startswith("/dev/video")


class VideoCamera(LeafSystem):
    """A camera device, a video file or a URL -> ``color_image`` (ImageRgba8U) and
    ``frame_age`` (s).

    .. pydrake_system::

        name: camera
        output_ports:
        - color_image
        - frame_age
    """

    def __init__(self, source: str, width: int, height: int, timeout_s: float = 2.0,
                 fps: float = 30.0, settle_s: float = 1.0, lock_exposure: bool = True,
                 capture=None, device: bool | None = None):  # fmt: skip
        """`fps`: the rate asked of a device (the camera's, rate_hz) and the longest wait
        for a new frame (one period); `settle_s`, `lock_exposure`: lock a device's auto
        exposure and white balance that long after it opened; `capture`, `device`: a
        VideoCapture of one's own and whether it is a device (tests)."""
        super().__init__()
        self.set_name("camera")
        self.source, self.size, self.timeout_s = source, (width, height), timeout_s
        self.period = 1.0 / fps
        index = int(source) if str(source).isdigit() else None
        self._device = is_device(source) if device is None else device
        self._file = index is None and Path(source).is_file()
        self._capture = self._open(source, index, fps) if capture is None else capture
        if not self._capture.isOpened():
            raise RigError(f"hardware.camera {source}: no camera or video OpenCV can open")
        self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        file_fps = self._capture.get(cv2.CAP_PROP_FPS)
        self._frame_period = 1.0 / file_fps if self._file and file_fps and file_fps > 0 else 0.0
        self.delivered = self._delivered()
        self._lock = threading.Lock()
        self._new = threading.Condition(self._lock)
        self._frame, self._stamp, self.frames = None, None, 0
        self._served = 0  # the count of the frame served last
        self.read_failures = self.repeated_frames = 0
        self._first_stamps: list[float] = []
        self._served_ages: list[float] = []  # s: each served frame's age since its grab
        self._settle_s = settle_s
        self._lock_pending = lock_exposure and self._device  # until settle_s has passed
        self.exposure_locked = False
        self.fault_message = ""
        self._done = threading.Event()
        self._opened = time.perf_counter()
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
        self.DeclareVectorOutputPort("frame_age", BasicVector(1), self._calc_age)

    def _open(self, source, index, fps: float):
        """A device through V4L2 with MJPG at the scenario's size and rate; else any."""
        opened = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS,
                  cv2.CAP_PROP_READ_TIMEOUT_MSEC, READ_TIMEOUT_MS]  # fmt: skip
        target = index if index is not None else str(source)
        if not self._device:
            return cv2.VideoCapture(target, cv2.CAP_ANY, opened)
        w, h = self.size
        asked = [cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"),
                 cv2.CAP_PROP_FRAME_WIDTH, w, cv2.CAP_PROP_FRAME_HEIGHT, h,
                 cv2.CAP_PROP_FPS, fps]  # fmt: skip
        capture = cv2.VideoCapture(target, cv2.CAP_V4L2, opened + asked)
        return capture if capture.isOpened() else cv2.VideoCapture(target, cv2.CAP_ANY, opened)

    def _delivered(self) -> dict:
        """What the source says it delivers: size, FOURCC, frame rate."""
        c = self._capture
        code = int(c.get(cv2.CAP_PROP_FOURCC) or 0)
        fourcc = "".join(chr((code >> 8 * i) & 0xFF) for i in range(4)).strip("\x00") or None
        return {"width": int(c.get(cv2.CAP_PROP_FRAME_WIDTH) or 0),
                "height": int(c.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0),
                "fourcc": fourcc, "fps": float(c.get(cv2.CAP_PROP_FPS) or 0.0)}  # fmt: skip

    def report(self) -> dict:
        """What the camera delivered, for the run's metrics."""
        stamps = self._first_stamps
        measured = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 2 else None
        ages = np.array(self._served_ages)
        age = None if not len(ages) else {
            "median_s": float(np.median(ages)), "p90_s": float(np.percentile(ages, 90)),
            "median_periods": float(np.median(ages) / self.period)}  # fmt: skip
        return {"source": str(self.source), "delivered": self.delivered,
                "measured_fps_first_second": measured, "frames": self.frames,
                "read_failures": self.read_failures, "repeated_frames": self.repeated_frames,
                "exposure_locked": self.exposure_locked,
                # since the grab returned: the camera's own exposure, USB and driver
                # buffering come on top (controller.frame_age is the whole age, in periods)
                "served_frame_age": age}  # fmt: skip

    def _lock_exposure(self) -> None:
        """Lock a device's auto exposure and white balance where it settled (V4L2: 1 is
        manual exposure); what the driver refuses is left as it is."""
        c = self._capture
        ok = c.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)
        ok = c.set(cv2.CAP_PROP_AUTO_WB, 0) and ok
        self.exposure_locked = bool(ok)

    def _grab(self) -> None:
        next_time = time.perf_counter()
        while not self._done.is_set():
            if self._lock_pending and time.perf_counter() - self._opened > self._settle_s:
                self._lock_exposure()
                self._lock_pending = False
            ok, bgr = self._capture.read()
            if not ok or bgr is None:
                if self._file:
                    return  # the recording ended: the fault comes from the timeout
                self.read_failures += 1  # a device's hiccup: said, retried; lost only
                time.sleep(RETRY_S)  # when no frame came for timeout_s
                continue
            h, w = bgr.shape[:2]
            if (w, h) != self.size:
                self.fault_message = (f"frames of {w} x {h} px, the scenario's camera is "
                                      f"{self.size[0]} x {self.size[1]}")  # fmt: skip
                return
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            now = time.perf_counter()
            with self._new:
                self._frame, self._stamp = rgb, now
                self.frames += 1
                if now - self._opened < 1.0:
                    self._first_stamps.append(now)
                self._new.notify_all()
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

    def _next_frame(self) -> tuple[np.ndarray, float]:
        """A frame newer than the one served last, waiting up to one period for it (else
        the newest again, counted); and its grab time."""
        with self._new:
            if self.frames == self._served:
                self._new.wait_for(lambda: self.frames != self._served, timeout=self.period)
            if self.frames == self._served:
                self.repeated_frames += 1
            self._served = self.frames
            if self._stamp is not None:  # how old each served frame was since its grab
                self._served_ages.append(time.perf_counter() - self._stamp)
            return self._frame, self._stamp

    def _calc_image(self, context, output):
        rgb, _ = self._next_frame()
        image = output.get_mutable_value()
        data = image.mutable_data
        data[:, :, :3] = rgb
        data[:, :, 3] = 255

    def _calc_age(self, context, output):
        with self._lock:
            stamp = self._stamp
        output.SetAtIndex(0, time.perf_counter() - stamp if stamp is not None else np.inf)

    def stop(self) -> None:
        self._done.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._capture.release()
