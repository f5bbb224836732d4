"""Perception on a camera's stream: a video file or a folder of frames, frame by frame.

``extract_stream`` runs ``core.servo.observe`` on every frame with the previous valid
frame's features as the prior (as the servo does), writes one JSON line per frame (its
features, centerline, or why the frame holds no rod) and, optionally, an overlay video.
Frames without a rod are reported and skipped, never a stop; a file that is no video, a
stream without a frame, or frames of changing size get a clear message.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from drake_rodservo.core.features import reconstruct
from drake_rodservo.core.perception import PerceptionError, view_check
from drake_rodservo.core.servo import observe
from drake_rodservo.hw.recording import (  # noqa: F401 (the stream's names, re-exported)
    FRAME_SUFFIXES,
    VIDEO_SUFFIXES,
    check_source,
    frames,
    is_stream,
)
from drake_rodservo.io.outputs import atomic_path, marked


def extract_stream(  # noqa: C901 (one loop over frames, its checks inline)
    path: Path,
    params,
    basis,
    out: Path,
    overlay: Path | None = None,
    start=None,
    length_px: float | None = None,
    fps: float = 30.0,
    prior: np.ndarray | None = None,
) -> dict:
    """Perception on every frame of a stream (see the module docstring); returns counts.
    `prior`: the features the first frame is completed with (then each frame's own)."""
    from drake_rodservo.io.progress import Progress

    size, writer, counts = None, None, {"frames": 0, "valid": 0}
    bar = Progress(None, "extract", "frame")
    shown_tmp = (
        None if overlay is None else overlay.with_name(f".{overlay.stem}.tmp{overlay.suffix}")
    )
    with atomic_path(out) as tmp, open(tmp, "w") as lines:
        try:
            for k, rgb in frames(path):
                if size is None:
                    size = rgb.shape[:2]
                    if overlay is not None:  # written beside, in place only on success
                        writer = _writer(shown_tmp, fps, size, overlay)
                elif rgb.shape[:2] != size:
                    raise PerceptionError(
                        f"video {path}: frame {k} is {rgb.shape[1]} x {rgb.shape[0]}, the first "
                        f"{size[1]} x {size[0]}: frames of changing size"
                    )
                held = start if prior is None else None  # then the previous shape's end
                obs = observe(rgb, params, basis, prior, length_px, start=held)
                record = {"frame": k, "valid": obs.valid, "message": obs.message}
                if obs.valid:
                    prior = obs.features
                    counts["valid"] += 1
                    check = view_check(rgb, params, obs.extraction.path)
                    fraction = obs.visible_fraction if obs.extraction.coverage_known else None
                    if not check.complete and fraction is not None and fraction >= 1.0:
                        fraction = None  # cut by the edge or crossing itself: not all there
                    whole = check.complete and not obs.extraction.partial
                    record.update(features=obs.features.tolist(),
                                  centerline=obs.centerline.tolist(),
                                  visible_fraction=fraction, complete=whole)  # fmt: skip
                    if check.notes():
                        record["message"] = "; ".join([m for m in (obs.message, *check.notes())
                                                       if m])  # fmt: skip
                lines.write(json.dumps(marked(record)) + "\n")
                counts["frames"] += 1
                if writer is not None:
                    shown = rgb
                    if obs.valid:
                        curve = reconstruct(obs.features, np.linspace(0, 1, 200), basis)
                        shown = draw_overlay(rgb, obs, curve)
                    writer.write(cv2.cvtColor(shown, cv2.COLOR_RGB2BGR))
                bar.update(1)
        except BaseException:
            bar.close(summary=False)  # the error says what happened, not a count
            if shown_tmp is not None:
                if writer is not None:
                    writer.release()
                    writer = None
                shown_tmp.unlink(missing_ok=True)  # the overlay that was there is kept
            raise
        finally:
            bar.close()
            if writer is not None:
                writer.release()
    if shown_tmp is not None and shown_tmp.exists():
        shown_tmp.replace(overlay)
    return counts


def draw_overlay(rgb: np.ndarray, obs, curve: np.ndarray) -> np.ndarray:
    """The image with the skeleton path (yellow), the points seen (green), the first point
    (magenta ring), the marker (cyan cross) and the fitted curve B s over the whole rod
    (red: of a partial view, the completed curve, hidden part included)."""
    c = obs.extraction
    out = np.ascontiguousarray(rgb.copy())
    cv2.polylines(out, [np.round(c.path).astype(np.int32)], False, (255, 220, 0), 1)
    cv2.polylines(out, [np.round(curve).astype(np.int32)], False, (255, 0, 0), 1)
    for u, v in np.round(c.points if obs.seen is None else obs.seen).astype(int):
        cv2.circle(out, (int(u), int(v)), 2, (0, 200, 0), -1)
    u0, v0 = np.round(curve[0]).astype(int)
    cv2.circle(out, (int(u0), int(v0)), 6, (255, 0, 255), 2)
    if c.marker is not None:
        mu, mv = np.round(c.marker).astype(int)
        cv2.drawMarker(out, (int(mu), int(mv)), (0, 255, 255), cv2.MARKER_CROSS, 12, 2)
    if c.partial:
        seen = f"{100 * obs.visible_fraction:.0f} % visible" if c.coverage_known else "in pieces"
        note = seen + ("" if obs.guided else ", unguided")
        cv2.putText(out, note, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 0, 0), 1)
    return out


def _writer(path: Path, fps: float, size, named: Path) -> cv2.VideoWriter:
    codec = "MJPG" if Path(path).suffix.lower() == ".avi" else "mp4v"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), fps, (size[1], size[0]))
    if not writer.isOpened():
        raise PerceptionError(f"--overlay {named}: OpenCV cannot write this video format")
    return writer


class VideoSink:
    """Frames written to a video file as they come (``run --save-video``): FFV1, lossless,
    in a .mkv or .avi (so ``extract`` on it sees the servo's very frames), mp4v in a .mp4
    (lossy). Written beside the file and renamed to it by ``close``; ``discard`` removes it."""

    CODECS = {".mkv": "FFV1", ".avi": "FFV1", ".mp4": "mp4v"}

    def __init__(self, path: Path, fps: float):
        self.path, self.fps = Path(path), fps
        if self.path.suffix.lower() not in self.CODECS:
            raise PerceptionError(f"video {path}: give a .mkv, .avi (lossless) or .mp4 file")
        self.tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self.writer = None

    def __call__(self, k: int, rgb: np.ndarray) -> None:
        if self.writer is None:
            codec = cv2.VideoWriter_fourcc(*self.CODECS[self.path.suffix.lower()])
            h, w = rgb.shape[:2]
            self.writer = cv2.VideoWriter(str(self.tmp), codec, self.fps, (w, h))
            if not self.writer.isOpened():
                raise PerceptionError(f"video {self.path}: OpenCV cannot write it")
        self.writer.write(cv2.cvtColor(np.ascontiguousarray(rgb[..., :3]), cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
            self.tmp.replace(self.path)
            self.writer = None

    def discard(self) -> None:
        if self.writer is not None:
            self.writer.release()
            self.writer = None
        self.tmp.unlink(missing_ok=True)
