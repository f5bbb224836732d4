"""Output paths, checked before any work: writable, never an input, never a stranger's folder.

An output is compared with the inputs by identity of the file (device and inode: hard
links and symlinks included), not by name. A results folder is locked while a command
writes it (a second command into it is refused, naming the first). Every file is written
atomically (a temporary file, then a rename) and every write is checked.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import sys
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

RUN_MARKER = ".rodservo-run"  # written into every results folder a run fills
# A run's (or a benchmark's) own files: what a replay, a report and a reader of the folder
# rely on; no other command's --out may name one of them in such a folder.
RUN_FILES = ("scenario.yaml", "history.npz", "metrics.json", "camera.mkv", "summary.json",
             "tasks.json", "benchmark.md", "comparison.json", "comparison.md")  # fmt: skip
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


def same_file(a, b) -> bool:
    """a and b are one file: the same inode (through links), or the same resolved path."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one does not exist (or cannot be read): compare the paths
        try:
            return Path(a).resolve() == Path(b).resolve()
        except (OSError, RuntimeError):  # a symlink loop
            return False


def _resolved(path: Path, flag: str) -> Path:
    try:
        return path.resolve(strict=False)
    except (OSError, RuntimeError) as e:  # a symlink loop
        raise OutputError(f"{flag} {path}: cannot be resolved ({e})") from e


WRITTEN_BY = "written_by"  # the key of the marker of a standalone JSON output (``marked``)


@functools.cache
def _marker() -> str:
    """'rodservo VERSION', read from the installed package's metadata once a process."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"rodservo {version('drake_rodservo')}"
    except PackageNotFoundError:
        return "rodservo unknown"


def marked(record: dict) -> dict:
    """`record` with the marker that says this tool wrote it (its first key: a JSON lines
    file's first line says it too), which ``written_by_rodservo`` reads."""
    return {WRITTEN_BY: _marker(), **record}


def written_by_rodservo(path: Path) -> bool:
    """path is an output of this tool: listed by its results folder's manifest, or a JSON
    (or JSON lines) file whose first object carries the marker of ``marked`` (what
    ``extract``, ``shape`` and ``replay --out`` write). A file that merely looks like one
    (a ``features`` key, say) is not: it is replaced only with --force."""
    try:
        if not path.is_file() or path.stat().st_size > 50_000_000:
            return False
        with open(path, "rb") as f:
            first = f.readline()
            try:  # JSON lines: the first line is a record
                data = json.loads(first)
            except ValueError:  # an indented JSON document
                data = json.loads(first + f.read())
    except (OSError, ValueError):
        return False
    listed = manifest_files(path.parent)  # a file of a results folder: as its manifest says
    if listed is not None and path.name in listed:
        return True
    mark = data.get(WRITTEN_BY) if isinstance(data, dict) else None
    return isinstance(mark, str) and mark.startswith("rodservo ")


def check_output_file(path: Path, flag: str, inputs=(), image: bool = False,
                      force: bool = False) -> Path:  # fmt: skip
    """A file we may write: not a folder, not one of `inputs` (by identity), in a writable
    place; with `image`, of a format OpenCV can write. An existing file is replaced only
    with `force`, or when it is an output of this tool (``written_by_rodservo``)."""
    path = Path(path)
    _resolved(path, flag)
    if path.is_symlink() and not path.exists():
        raise OutputError(f"{flag} {path}: is a dangling symbolic link")
    if path.is_dir():
        raise OutputError(f"{flag} {path}: is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise OutputError(f"{flag} {path}: is not a regular file (a device?)")
    for other in inputs:
        if other is not None and same_file(path, other):
            raise OutputError(f"{flag} {path}: is an input of this command; it would be lost")
    if path.name in RUN_FILES and (path.parent / RUN_MARKER).exists():
        raise OutputError(f"{flag} {path}: is {path.name} of the results in {path.parent}; "
                          "another command never replaces a run's own files (--force "
                          "neither): choose another name")  # fmt: skip
    if path.exists() and not force and not written_by_rodservo(path):
        raise OutputError(f"{flag} {path}: exists and is not an output of rodservo; pass "
                          "--force to replace it")  # fmt: skip
    if image:
        import cv2

        if path.suffix.lower() not in IMAGE_SUFFIXES or not cv2.haveImageWriter(str(path)):
            raise OutputError(
                f"{flag} {path}: unknown image format {path.suffix or '(none)'}; use one of "
                f"{', '.join(IMAGE_SUFFIXES)}"
            )
    _writable_parent(path, flag)
    return path


def prepare_run_folder(path: Path, flag: str = "--out", force: bool = False, inputs=()) -> Path:
    """A results folder: new, empty, or one a previous run wrote (it holds RUN_MARKER).

    A folder holding files of someone else's is refused unless `force`, one holding an
    input of the command (`inputs`, by identity) always; the folder is created, marked and
    locked (``lock_folder``) before the run starts, so a bad path fails before any work.
    """
    path = Path(path)
    _resolved(path, flag)
    if path.is_symlink() and not path.exists():
        raise OutputError(f"{flag} {path}: is a dangling symbolic link")
    for other in inputs:
        if other is not None and Path(other).exists() and _inside(Path(other), path):
            raise OutputError(
                f"{flag} {path}: holds {other}, an input of this command, which its results "
                "would overwrite; choose another folder"
            )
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
        lock_folder(path, flag)
        cleared = _clear_earlier_run(path)
        if cleared:
            shown = ", ".join(cleared[:6]) + (" ..." if len(cleared) > 6 else "")
            print(f"{flag} {path}: cleared {len(cleared)} files of the earlier run there "
                  f"({shown})", file=sys.stderr)  # fmt: skip
        _write_manifest(path, {"tool": "rodservo", "run_id": uuid.uuid4().hex[:12],
                               "command": " ".join(sys.argv[1:])[:500], "started": time.time(),
                               "complete": False, "files": []})  # fmt: skip
        _prepared.append(path)
    except OSError as e:
        raise OutputError(f"{flag} {path}: cannot write there: {e.strerror}") from e
    return path


# -- One run, one folder: the manifest ---------------------------------------------------
# RUN_MARKER holds a JSON manifest: the run's id, its command, when it started, whether it
# completed (or was interrupted) and the files it wrote there (but its cache/, which the
# next run of the same sweep resumes from). A new run into the folder first removes the
# files the manifest lists (of an unfinished run without a list: those written since it
# started), so that no file of the earlier run lies beside the new one's.
KEPT_DIRS = ("cache",)  # a sweep's cache is kept on purpose (its keys hold the code's version)
_prepared: list[Path] = []  # run folders this process prepared, finished by the CLI


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a results folder, None where there is none (or an older marker)."""
    try:
        data = json.loads((Path(folder) / RUN_MARKER).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("tool") == "rodservo" else None


def _write_manifest(folder: Path, manifest: dict) -> None:
    write_text(folder / RUN_MARKER, json.dumps(manifest, indent=1) + "\n")


def _run_files(folder: Path, since: float) -> list[str]:
    """The files under folder written since `since` (relative names), but the marker, the
    lock and the kept folders."""
    names = []
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if (not path.is_file() or any(part in KEPT_DIRS for part in rel.parts[:-1])
                or rel.name in (RUN_MARKER, LOCK_NAME)):  # fmt: skip
            continue
        try:
            if path.stat().st_mtime >= since:
                names.append(rel.as_posix())
        except OSError:
            continue
    return names


def _clear_earlier_run(folder: Path) -> list[str]:
    """Remove the files of the run the folder's manifest describes; their names."""
    manifest = read_manifest(folder)
    if manifest is None:
        return []
    listed = manifest.get("files") or (
        _run_files(folder, float(manifest.get("started", 0.0))) if not manifest.get("complete")
        else [])  # fmt: skip
    cleared = []
    for name in listed:
        path = folder / name
        parts = Path(name).parts
        if ".." in parts or Path(name).is_absolute() or any(p in KEPT_DIRS for p in parts[:-1]):
            continue
        if path.is_file():
            path.unlink()
            cleared.append(name)
    # the folders it emptied go too (an empty frames/ would read as a recording of none),
    # deepest first, up to the results folder itself
    for sub in sorted({(folder / n).parent for n in cleared}, key=lambda p: -len(p.parts)):
        while sub != folder:
            try:
                sub.rmdir()
            except OSError:  # not empty: files of the user's, or another's
                break
            sub = sub.parent
    return cleared


def finish_run_folders(interrupted: bool = False) -> None:
    """Record in each run folder this process prepared the files its run wrote, and
    whether the run completed or was interrupted (the CLI calls it on every way out)."""
    while _prepared:
        folder = _prepared.pop()
        manifest = read_manifest(folder)
        if manifest is None:
            continue
        manifest["files"] = _run_files(folder, float(manifest["started"]))
        manifest["complete"], manifest["interrupted"] = not interrupted, interrupted
        try:
            _write_manifest(folder, manifest)
        except OSError:
            pass


def manifest_files(folder: Path) -> set[str] | None:
    """The files a folder's manifest says its last run wrote (None: no manifest)."""
    manifest = read_manifest(folder)
    return None if manifest is None else set(manifest.get("files") or [])


def _inside(file: Path, folder: Path) -> bool:
    """file lies in folder (at any depth), by identity of the folders on its path."""
    if not folder.is_dir():
        return False
    return any(same_file(parent, folder) for parent in file.resolve().parents)


LOCK_NAME = ".rodservo-lock"
_held_locks: dict[str, int] = {}  # folder -> file descriptor, held until the process ends


def lock_folder(folder: Path, flag: str = "--out") -> None:
    """Hold an exclusive lock on folder for this process (released when it exits, however
    it exits); refuse if another process holds it, naming that process."""
    key = str(folder.resolve())
    if key in _held_locks:
        return
    fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 300, 0).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise OutputError(
            f"{flag} {folder}: is being written by {holder}; wait for it or choose another folder"
        ) from None
    import sys

    os.ftruncate(fd, 0)
    os.pwrite(fd, f"process {os.getpid()} ({' '.join(sys.argv)[:200]})\n".encode(), 0)
    _held_locks[key] = fd


@contextmanager
def atomic_path(path: Path):
    """A temporary path beside `path` (same suffix) to write to; renamed to `path` when the
    block ends without an error, removed otherwise."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"could not write {path}: {e.strerror or e}") from e
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically; a failure (a full disk) is an OutputError."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_image(path: Path, rgb) -> None:
    """Write an RGB uint8 image atomically through OpenCV; a failed write is an error."""
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OutputError(f"could not write image {path} (a full disk?)")
