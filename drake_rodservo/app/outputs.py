"""Output paths, checked before any work: writable, never an input, never a stranger's folder."""

from __future__ import annotations

import os
from pathlib import Path

RUN_MARKER = ".rodservo-run"  # written into every results folder a run fills
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


class OutputError(ValueError):
    """An output path that cannot or must not be written; the message names it."""


def _writable_parent(path: Path, flag: str) -> None:
    parent = path.parent
    probe = parent
    while not probe.exists():  # the nearest existing ancestor decides
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{flag} {path}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{flag} {path}: cannot write in {probe} (permission denied)")


def check_output_file(path: Path, flag: str, inputs=(), image: bool = False) -> Path:
    """A file we may write: not a folder, not one of `inputs`, in a writable place; with
    `image`, of a format OpenCV can write."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{flag} {path}: is a folder; give a file name")
    for other in inputs:
        if other is not None and path.resolve() == Path(other).resolve():
            raise OutputError(f"{flag} {path}: is an input of this command; it would be lost")
    if image:
        import cv2

        if path.suffix.lower() not in IMAGE_SUFFIXES or not cv2.haveImageWriter(str(path)):
            raise OutputError(
                f"{flag} {path}: unknown image format {path.suffix or '(none)'}; use one of "
                f"{', '.join(IMAGE_SUFFIXES)}"
            )
    _writable_parent(path, flag)
    return path


def prepare_run_folder(path: Path, flag: str = "--out", force: bool = False) -> Path:
    """A results folder: new, empty, or one a previous run wrote (it holds RUN_MARKER).

    A folder holding files of someone else's is refused unless `force`; the folder is
    created and marked before the run starts, so a bad path fails before any work.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{flag} {path}: is a file, not a folder")
    if path.is_dir() and any(path.iterdir()) and not (path / RUN_MARKER).exists() and not force:
        names = sorted(p.name for p in path.iterdir())[:5]
        raise OutputError(
            f"{flag} {path}: holds files this tool did not write ({', '.join(names)}); choose "
            "a new folder or pass --force to write into it"
        )
    _writable_parent(path / "x", flag)
    try:
        path.mkdir(parents=True, exist_ok=True)
        (path / RUN_MARKER).write_text("results of rodservo; safe to overwrite by rodservo\n")
    except OSError as e:
        raise OutputError(f"{flag} {path}: cannot write there: {e.strerror}") from e
    return path
