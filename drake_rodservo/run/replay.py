"""Replay a run: the servo systems re-run on the run's own camera frames.

A run folder (``rodservo run --save-video``, every ``--hardware`` run) holds
``scenario.yaml``, ``history.npz`` (with s*) and ``camera.mkv`` (every frame the servo saw,
lossless; or ``frames/``). ``replay`` re-runs the closed loop on those frames, with the
run's scenario or with settings changed, and compares the commands: equal to round-off
when nothing changed, and where and by how much they part when a setting did.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from pydrake.systems.analysis import Simulator

from drake_rodservo.config.build import camera_period, load_scenario
from drake_rodservo.core.perception import PerceptionError
from drake_rodservo.hw.recording import frames
from drake_rodservo.hw.replay import build_replay_station
from drake_rodservo.run.frames import SystemsFactory, frame_history
from drake_rodservo.run.history import History
from drake_rodservo.servo.loop import ServoSystems, build_closed_loop


class ReplayError(ValueError):
    """A run folder that cannot be replayed; the message names what is missing."""


def _frames(run_dir: Path) -> list:
    for source in (run_dir / "camera.mkv", run_dir / "frames"):
        if source.exists():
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


def replay(run_dir: Path, changes: dict | None = None,
           systems: SystemsFactory | None = None) -> dict:  # fmt: skip
    """Re-run the servo systems on a run's frames (`changes`: {section: {key: value}} over
    its scenario; `systems(s)`: systems of one's own, default the scenario's); the
    commands compared with the recorded ones."""
    run_dir = Path(run_dir)
    for name in ("scenario.yaml", "history.npz"):
        if not (run_dir / name).is_file():
            raise ReplayError(f"replay {run_dir}: no {name} (not a run folder of rodservo)")
    data = yaml.safe_load((run_dir / "scenario.yaml").read_text())
    for section, values in (changes or {}).items():
        for key, value in values.items():  # a key may name a kind's section: ukf.W
            node = data.setdefault(section, {})
            *path, last = key.split(".")
            for part in path:
                node = node.setdefault(part, {})
            node[last] = value
    s = load_scenario(text=yaml.safe_dump(data))
    recorded = History.load(run_dir / "history.npz")
    with np.load(run_dir / "history.npz") as arrays:
        target = np.array(arrays["target_features"])
    frames = _frames(run_dir)
    count = min(len(frames), len(recorded))
    if count == 0:
        raise ReplayError(f"replay {run_dir}: no frame to replay")
    station = build_replay_station(frames[:count], recorded.command_clipped[:count],
                                   recorded.gripper_pose[:count], s.robot.num_commands,
                                   camera_period(s))  # fmt: skip
    make = ServoSystems.from_scenario if systems is None else systems
    loop = build_closed_loop(s, station, make(s))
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
    return {
        "frames_recorded": int(count),
        "frames_replayed": int(len(again)),
        "max_command_difference_m": float(d_command.max()) if n else 0.0,
        "max_dr_difference": float(d_dr.max()) if n else 0.0,
        "first_different_frame": int(parted[0]) if len(parted) else None,
        "end_reason": end.end_reason(context),
        "recorded_end_reason": _recorded_end(run_dir),
        "changes": changes or {},
    }
