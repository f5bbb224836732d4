"""Replay a run: the servo systems re-run on the run's own camera frames.

A run folder (``rodservo run --save-video``, every ``--hardware`` run) holds
``scenario.yaml``, ``history.npz`` (with s*) and ``camera.mkv`` (every frame the servo saw,
lossless; or ``frames/``). ``replay`` re-runs the closed loop on those frames, with the
run's scenario or with settings changed, and compares the commands: equal to round-off
when nothing changed, and where and by how much they part when a setting did.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import yaml
from pydrake.systems.analysis import Simulator

from drake_rodservo.config.build import camera_period, feature_basis, load_scenario
from drake_rodservo.core.perception import PerceptionError
from drake_rodservo.hw.recording import frames
from drake_rodservo.hw.replay import build_replay_station
from drake_rodservo.io.outputs import manifest_files
from drake_rodservo.run.frames import SystemsFactory, frame_history, servo_systems
from drake_rodservo.run.history import History
from drake_rodservo.servo.loop import build_closed_loop


class ReplayError(ValueError):
    """A run folder that cannot be replayed; the message names what is missing."""


def _frames(run_dir: Path) -> list:
    """The run's frames: its camera.mkv or frames/, those its folder's manifest lists as
    this run's (a file of an earlier run in the folder is never taken for this run's)."""
    listed = manifest_files(run_dir)
    for source in (run_dir / "camera.mkv", run_dir / "frames"):
        ours = listed is None or source.name in listed or any(
            name.startswith(f"{source.name}/") for name in listed)  # fmt: skip
        if source.exists() and ours:
            try:
                return [rgb for _, rgb in frames(source)]
            except PerceptionError as e:
                raise ReplayError(f"replay {run_dir}: {e}") from e
    raise ReplayError(f"replay {run_dir}: no camera.mkv nor frames/ (run with --save-video "
                      "or --save-frames, or on the rig)")  # fmt: skip


def _recorded_end(run_dir: Path) -> str | None:
    import json

    try:
        return json.loads((run_dir / "metrics.json").read_text()).get("end_reason")
    except (OSError, ValueError, AttributeError):
        return None


# What a replay can change: the servo's own settings. The rest made the recorded frames
# (the camera, the rod, the plant, the twin, occluders, the task's target), or shapes the
# recorded commands and s* (robot, features), or needs what a recording has not (the
# oracle estimator needs the simulator's true rod).
REPLAYABLE = ("perception", "estimator", "gain", "controller", "babbling", "recovery")


def check_changes(changes: dict | None) -> None:
    """Refuse, by name, a change a replay cannot apply to recorded frames."""
    for section, values in (changes or {}).items():
        if section not in REPLAYABLE:
            keys = ", ".join(f"{section}.{key}" for key in values) or f"{section}.*"
            raise ReplayError(f"replay --set {keys}: the recorded frames were made with the "
                              f"run's {section}; a replay changes only "
                              f"{', '.join(REPLAYABLE)}")  # fmt: skip
        if section == "estimator" and values.get("kind") == "oracle":
            raise ReplayError(
                "replay --set estimator.kind=oracle: the oracle needs the "
                "simulated rod's truth, which a recording does not hold"
            )


def _scenario_data(run_dir: Path) -> dict:
    """The run's scenario.yaml as a mapping, or ReplayError naming what is wrong."""
    path = run_dir / "scenario.yaml"
    try:
        text = path.read_bytes().decode("utf-8")
        data = yaml.safe_load(text)
    except UnicodeDecodeError as e:
        raise ReplayError(f"replay {path}: not a UTF-8 text file") from e
    except (yaml.YAMLError, ValueError, RecursionError) as e:  # a 5000-digit number, too
        raise ReplayError(f"replay {path}: not a scenario YAML ({str(e)[:200]})") from e
    except OSError as e:
        raise ReplayError(f"replay {path}: cannot be read ({e.strerror})") from e
    if not isinstance(data, dict) or not data:
        raise ReplayError(f"replay {path}: holds no scenario (a run writes every section; "
                          f"found {type(data).__name__})")  # fmt: skip
    return data


def _recording(run_dir: Path) -> tuple[History, np.ndarray]:
    """The run's logged history and s*, or ReplayError naming the part missing."""
    path = run_dir / "history.npz"
    try:
        with np.load(path) as arrays:
            names = set(arrays.files)
            target = np.array(arrays["target_features"]) if "target_features" in names else None
        recorded = History.load(path)
    except (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile) as e:
        raise ReplayError(f"replay {path}: cannot be read as a run's history "
                          f"({type(e).__name__}: {str(e)[:160]})") from e  # fmt: skip
    if target is None:
        raise ReplayError(f"replay {path}: no target_features (s*): not a servo run's history")
    missing = [n for n in ("command", "dr", "command_clipped", "gripper_pose") if n not in names]
    if missing:
        raise ReplayError(f"replay {path}: no {', '.join(missing)} (written by an older "
                          "version? rerun the run to replay it)")  # fmt: skip
    return recorded, target


def replay(run_dir: Path, changes: dict | None = None,
           systems: SystemsFactory | None = None) -> dict:  # fmt: skip
    """Re-run the servo systems on a run's frames (`changes`: {section: {key: value}} over
    its scenario, of the sections in REPLAYABLE; `systems(s)`: systems of one's own, default
    the scenario's); the commands compared with the recorded ones, frame by frame, on the
    frames both the video and the log hold (``frames_compared``; the counts of each are
    given, and a shorter part is named in ``shortfall``)."""
    run_dir = Path(run_dir)
    for name in ("scenario.yaml", "history.npz"):
        if not (run_dir / name).is_file():
            raise ReplayError(f"replay {run_dir}: no {name} (not a run folder of rodservo)")
    check_changes(changes)
    data = _scenario_data(run_dir)
    for section, values in (changes or {}).items():
        for key, value in values.items():  # a key may name a kind's section: ukf.W
            node = data.setdefault(section, {})
            *path, last = key.split(".")
            for part in path:
                node = node.setdefault(part, {})
            node[last] = value
    s = load_scenario(text=yaml.safe_dump(data))
    recorded, target = _recording(run_dir)
    p = feature_basis(s.features).size
    if target.shape != (p,) or recorded.features.shape[1:] != (p,):
        raise ReplayError(f"replay {run_dir}: s* holds {target.size} features and the log "
                          f"{recorded.features.shape[1:]}, the scenario's features {p}: not "
                          "this run's recording")  # fmt: skip
    frames = _frames(run_dir)
    size = (s.camera.height, s.camera.width)
    for k, rgb in enumerate(frames):
        if rgb.shape[:2] != size:
            raise ReplayError(f"replay {run_dir}: frame {k} is {rgb.shape[1]}x{rgb.shape[0]}, "
                              f"the run's camera {size[1]}x{size[0]}")  # fmt: skip
    count = min(len(frames), len(recorded))
    if count == 0:
        raise ReplayError(f"replay {run_dir}: no frame to replay (video {len(frames)}, log "
                          f"{len(recorded)})")  # fmt: skip
    station = build_replay_station(frames[:count], recorded.command_clipped[:count],
                                   recorded.gripper_pose[:count], s.robot.num_commands,
                                   camera_period(s))  # fmt: skip
    loop = build_closed_loop(s, station, servo_systems(s, systems))
    context = loop.diagram.CreateDefaultContext()
    loop.diagram.GetInputPort("target").FixValue(context, target)
    simulator = Simulator(loop.diagram, context)
    simulator.Initialize()
    end = loop.end_rules
    while end.frames(context) < count and end.end_reason(context) is None:
        simulator.AdvanceTo((end.frames(context) + 1) * loop.period)
    again = frame_history(loop, context)
    n = min(len(again), count)
    d_command = np.abs(again.command[:n] - recorded.command[:n]).max(axis=1)
    d_dr = np.abs(again.dr[:n] - recorded.dr[:n]).max(axis=1)
    parted = np.nonzero((d_command > 1e-9) | (d_dr > 1e-9))[0]
    shortfall = None
    if len(frames) < len(recorded):
        shortfall = f"the video holds {len(frames)} frames, the log {len(recorded)}"
    elif len(frames) > len(recorded):
        shortfall = f"the log holds {len(recorded)} frames, the video {len(frames)}"
    return {
        "frames_logged": int(len(recorded)),
        "frames_in_video": int(len(frames)),
        "frames_recorded": int(count),
        "frames_replayed": int(len(again)),
        "frames_compared": int(n),
        "shortfall": shortfall,
        "max_command_difference_m": float(d_command.max()) if n else 0.0,
        "max_dr_difference": float(d_dr.max()) if n else 0.0,
        "first_different_frame": int(parted[0]) if len(parted) else None,
        "end_reason": end.end_reason(context),
        "recorded_end_reason": _recorded_end(run_dir),
        "changes": changes or {},
    }
