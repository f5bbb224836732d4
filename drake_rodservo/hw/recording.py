"""A camera's recorded stream: a video file or a folder of frames, read frame by frame.

What a run recorded (``--save-video``, ``--save-frames``, every rig run) and what
``extract`` reads; the sources are checked so that a read cannot hang (a FIFO or socket
is refused; a device opens and reads with timeouts).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from drake_rodservo.core.perception import PerceptionError

VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def is_stream(path: Path) -> bool:
    """A folder of frames or a video file (by its suffix)."""
    path = Path(path)
    return path.is_dir() or path.suffix.lower() in VIDEO_SUFFIXES


OPEN_TIMEOUT_MS = 5000  # a video source that opens or delivers nothing in this time fails
READ_TIMEOUT_MS = 5000


def check_source(path: Path) -> None:
    """A video source we can read without hanging: a folder, a regular file or a camera
    device (opened with timeouts); a FIFO or socket (a read may block for ever, and
    ignore SIGTERM inside OpenCV) is refused by name."""
    import stat

    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise PerceptionError(f"video {path}: no such file") from None
    except OSError as e:
        raise PerceptionError(f"video {path}: cannot be read ({e.strerror})") from e
    if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
        kind = "a pipe (FIFO)" if stat.S_ISFIFO(mode) else "a socket"
        raise PerceptionError(f"video {path}: is {kind}; give a video file, a folder of "
                              "frames or a camera device")  # fmt: skip


def frames(path: Path) -> Iterator[tuple[int, np.ndarray]]:
    """(index, RGB frame) of a video file or of the image files of a folder (by name)."""
    path = Path(path)
    check_source(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in FRAME_SUFFIXES)
        if not files:
            raise PerceptionError(f"video {path}: a folder without image files")
        for k, file in enumerate(files):
            bgr = cv2.imread(str(file), cv2.IMREAD_COLOR)
            if bgr is None:
                raise PerceptionError(f"video {path}: frame {file.name} is not an image")
            yield k, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        return
    timeouts = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS,
                cv2.CAP_PROP_READ_TIMEOUT_MSEC, READ_TIMEOUT_MS]  # fmt: skip
    capture = cv2.VideoCapture(str(path), cv2.CAP_ANY, timeouts)
    try:
        if not capture.isOpened():
            raise PerceptionError(f"video {path}: not a video OpenCV can read (or it opened "
                                  f"nothing within {OPEN_TIMEOUT_MS / 1000:g} s)")  # fmt: skip
        k = 0
        while True:
            ok, bgr = capture.read()
            if not ok:
                break
            yield k, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            k += 1
        if k == 0:
            raise PerceptionError(f"video {path}: holds no frame OpenCV can read")
    finally:
        capture.release()
