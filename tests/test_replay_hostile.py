"""Replay claims only what it compared, refuses what it cannot apply, and never writes over a
run's own files (issue 48's probes of replay, rerun with other values)."""

import hashlib
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from drake_rodservo.app.cli import main
from drake_rodservo.run.replay import ReplayError, replay

SCENARIO = (
    "camera: {render_robot: false}\nbabbling: {steps: 6}\n"
    "task: {target: [0.49, 0.07, 90.0]}\n"
    "controller: {max_steps: 20, hold_steps: 2, settle_steps: 2}\n"
)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A short simulated run with its frames as images (frames/: each one cuttable)."""
    folder = tmp_path_factory.mktemp("recorded")
    scenario = folder / "s.yaml"
    scenario.write_text(SCENARIO)
    run = folder / "run"
    assert main(["run", str(scenario), "--save-frames", "--out", str(run)]) == 0
    assert (run / "frames").is_dir() and not (run / "camera.mkv").exists()
    return run


@pytest.fixture
def run(recorded, tmp_path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(recorded, copy)
    return copy


def _digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()
            if p.is_file()}  # fmt: skip


def test_an_untouched_recording_replays_every_frame_to_the_same_commands(run):
    r = replay(run)
    assert r["frames_compared"] == r["frames_logged"] == r["frames_in_video"] > 10
    assert r["shortfall"] is None and r["first_different_frame"] is None


def test_a_shorter_video_compares_only_its_frames_and_says_so(run, capsys):
    frames = sorted((run / "frames").iterdir())
    for extra in frames[len(frames) // 2 :]:
        extra.unlink()
    r = replay(run)
    assert r["frames_compared"] == len(frames) // 2 < r["frames_logged"]
    assert r["shortfall"] == f"the video holds {len(frames) // 2} frames, the log {len(frames)}"
    assert main(["replay", str(run)]) == 0
    assert f"only {len(frames) // 2} compared" in capsys.readouterr().out


def test_a_frame_of_another_size_is_refused_by_its_index(run):
    frames = sorted((run / "frames").iterdir())
    cv2.imwrite(str(frames[3]), np.zeros((1, 1, 3), np.uint8))
    with pytest.raises(ReplayError, match="frame 3 is 1x1, the run's camera 640x480"):
        replay(run)


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"", "holds no scenario"), (b"- a\n- b\n", "holds no scenario"),
     (b"\xff\xfe\x00bad", "not a UTF-8 text file"), (b"rod: [unclosed", "not a scenario YAML"),
     (b"rod: {length: " + b"9" * 5000 + b"}", "not a scenario YAML")],
    ids=["empty", "a list", "not UTF-8", "not YAML", "5000 digits"],
)  # fmt: skip
def test_a_damaged_scenario_is_named(run, content, match):
    (run / "scenario.yaml").write_bytes(content)
    with pytest.raises(ReplayError, match=match):
        replay(run)


@pytest.mark.parametrize(
    ("damage", "match"),
    [("truncate", "cannot be read as a run's history"), ("random", "cannot be read"),
     ("empty", "cannot be read"), ("no target", "no target_features")],
)  # fmt: skip
def test_a_damaged_history_is_named(run, damage, match):
    path = run / "history.npz"
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[:300])
    elif damage == "random":
        path.write_bytes(np.random.default_rng(1).bytes(4000))
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        with np.load(path) as data:
            kept = {k: data[k] for k in data.files if k != "target_features"}
        np.savez(path, **kept)
    with pytest.raises(ReplayError, match=match):
        replay(run)


@pytest.mark.parametrize(
    "setting",
    ["camera.width=640", "twin.enabled=true", "robot.num_commands=3", "rod.length=0.4",
     "features.order=6", "estimator.kind=oracle"],
)  # fmt: skip
def test_a_setting_a_recording_cannot_apply_is_refused_before_any_work(run, setting, capsys):
    before = _digest(run)
    assert main(["replay", str(run), "--set", setting]) == 2
    err = capsys.readouterr().err
    assert setting.split("=")[0] in err and "Traceback" not in err  # the key itself
    assert _digest(run) == before


@pytest.mark.parametrize("name", ["scenario.yaml", "history.npz", "metrics.json"])
def test_replay_and_shape_never_write_over_a_runs_own_files(run, name, capsys):
    before = _digest(run)
    assert main(["replay", str(run), "--out", str(run / name), "--force"]) == 2
    assert "is an input of this command; it would be lost" in capsys.readouterr().err
    assert main(["shape", "--grip", "0.5", "0.06", "--out", str(run / name), "--force"]) == 2
    assert f"is {name} of the results in" in capsys.readouterr().err
    assert _digest(run) == before


def test_replay_refuses_a_users_file_as_out_before_the_replay(run, tmp_path, capsys):
    mine = tmp_path / "notes.json"
    mine.write_text('{"mine": true}')
    assert main(["replay", str(run), "--out", str(mine)]) == 2
    assert "not an output of rodservo" in capsys.readouterr().err
    assert mine.read_text() == '{"mine": true}'


def test_a_new_run_in_a_used_folder_clears_the_earlier_runs_files_and_says_which(
    recorded, tmp_path, capsys
):
    """One run, one folder: a run without --save-frames into the folder of one with them
    removes the earlier frames (the manifest listed them); a replay then finds no frames
    of this run instead of comparing the earlier run's."""
    import json

    from drake_rodservo.io.outputs import RUN_MARKER

    folder = tmp_path / "run"
    shutil.copytree(recorded, folder)
    manifest = json.loads((folder / RUN_MARKER).read_text())
    assert manifest["complete"] and "metrics.json" in manifest["files"]
    assert any(name.startswith("frames/") for name in manifest["files"])
    scenario = tmp_path / "s.yaml"
    scenario.write_text(SCENARIO)
    capsys.readouterr()
    assert main(["run", str(scenario), "--out", str(folder)]) == 0
    assert "files of the earlier run there" in capsys.readouterr().err
    assert not (folder / "frames").exists()  # its files and the folder they emptied
    again = json.loads((folder / RUN_MARKER).read_text())
    assert again["run_id"] != manifest["run_id"] and again["complete"]
    assert not any(name.startswith("frames/") for name in again["files"])
    with pytest.raises(ReplayError, match="no camera.mkv nor frames"):
        replay(folder)


def test_an_interrupted_runs_manifest_says_so_and_its_files_go_with_the_next_run(tmp_path):
    """The manifest of an interrupted run lists what it wrote; the next run into the folder
    clears those and keeps a file of the user's (never listed) and the sweep's cache."""
    import json

    from drake_rodservo.io.outputs import RUN_MARKER, finish_run_folders, prepare_run_folder

    folder = prepare_run_folder(tmp_path / "out")
    (folder / "summary.json").write_text("{}")
    (folder / "cache").mkdir()
    (folder / "cache" / "abc.json").write_text("{}")
    finish_run_folders(interrupted=True)
    manifest = json.loads((folder / RUN_MARKER).read_text())
    assert manifest["interrupted"] and not manifest["complete"]
    assert manifest["files"] == ["summary.json"]  # the cache is kept on purpose
    (folder / "mine.txt").write_text("my notes")
    prepare_run_folder(folder, force=True)
    finish_run_folders()
    assert not (folder / "summary.json").exists()
    assert (folder / "mine.txt").read_text() == "my notes" and (folder / "cache/abc.json").exists()
