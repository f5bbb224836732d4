"""Hostile input on the newer surfaces: atlas files, videos, overlays, caches, YAML 1.1.

Each kind ends in a clear error that names the culprit (exit 2 on the command line), never
a traceback, a hang, a lost file or a silently wrong result.
"""

import json

import numpy as np
import pytest
from test_atlas import _atlas

from drake_rodservo.core.atlas import FORMAT, AtlasError, load_atlas


def _saved_atlas(tmp_path):
    atlas, _ = _atlas()
    atlas.header["hashes"] = {"rod": "aa"}
    path = tmp_path / "a.npz"
    atlas.save(path)
    with np.load(path) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    return path, arrays


def _write(path, arrays, **changes):
    arrays = {**arrays, **changes}
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def _header(arrays, **changes):
    header = json.loads(str(arrays["header"]))
    header.update(changes)
    for k, v in list(header.items()):
        if v is None:
            del header[k]
    return json.dumps(header)


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (lambda a: {"poses": a["poses"][:, :2]}, r"poses has shape \(\d+, 2\), expected"),
        (lambda a: {"header": _header(a, spacing=None)}, "its header has no 'spacing'"),
        (lambda a: {"header": _header(a, hashes=None)}, "its header has no 'hashes'"),
        (lambda a: {"header": "42"}, "its header is int, not a JSON object"),
        (lambda a: {"header": "[1, 2]"}, "its header is list"),
        (lambda a: {"header": _header(a, spacing="wide")}, "header 'spacing' is 'wide'"),
        (lambda a: {"header": _header(a, spacing=-0.02)}, "expected a step > 0"),
        (lambda a: {"header": _header(a, format="drake_rodservo atlas 0")},
         r"this program reads .*: rebuild it with `rodservo explore"),
        (lambda a: {"header": _header(a, format="something else")}, "format 'something else'"),
        (lambda a: {"segments": a["segments"][:-3]}, r"segments has shape \(\d+,\), expected"),
        (lambda a: {"segments": a["segments"] + 0.5}, "not whole numbers"),
        (lambda a: {"curves": a["curves"][:, :0]}, "curves has shape"),
        (lambda a: {"curves": a["curves"][:5]}, "curves has shape"),
        (lambda a: {"features": a["features"][:, :1]}, "features has 1 columns"),
        (lambda a: {"features": a["features"].astype(str)}, "features has shape .* numbers"),
        (lambda a: {"motion_units": np.array([1e-3, -1.0])}, "motion_units is"),
        (lambda a: {"poses": a["poses"][:0], "features": a["features"][:0],
                    "curves": a["curves"][:0], "segments": a["segments"][:0]}, "no entry"),
    ],
)  # fmt: skip
def test_a_malformed_atlas_names_the_file_and_the_first_thing_wrong(tmp_path, change, says):
    path, arrays = _saved_atlas(tmp_path)
    load_atlas(path)  # the original is good
    bad = _write(tmp_path / "bad.npz", arrays, **change(arrays))
    with pytest.raises(AtlasError, match=says) as e:
        load_atlas(bad)
    assert str(bad) in str(e.value)
    assert FORMAT == "drake_rodservo atlas 1"


def test_the_benchmark_cache_is_keyed_on_the_atlas_content_not_its_path(tmp_path):
    from drake_rodservo.app.benchmark import atlas_job
    from drake_rodservo.app.executor import task_key

    path, arrays = _saved_atlas(tmp_path)
    job = {"scenario": "x", "task": {"index": 0}}
    first = task_key({**job, **atlas_job(path)})
    assert task_key({**job, **atlas_job(path)}) == first  # the same file: the same key
    _write(path, arrays, poses=arrays["poses"] + 0.001)  # replaced under the same name
    assert task_key({**job, **atlas_job(path)}) != first
    assert atlas_job(None) == {}


def test_an_atlas_whose_features_do_not_fit_the_scenario_is_refused(tmp_path, scenario):
    from drake_rodservo.run.atlas import open_atlas, scene_hashes

    path, arrays = _saved_atlas(tmp_path)
    header = _header(arrays, hashes=scene_hashes(scenario))
    _write(path, arrays, header=header)
    open_atlas(scenario, path)  # made for it: 18 features, as the scenario's
    _write(path, arrays, header=header, features=arrays["features"][:, :16])
    with pytest.raises(AtlasError, match=r"16 features per entry, this scenario's bspline n = 8"):
        open_atlas(scenario, path)


# --- YAML 1.1 surprises ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("controller: {max_steps: 1:30}", "controller.max_steps: expected an integer, got '1:30'"),
        ("controller: {max_steps: 1_000}", "controller.max_steps: expected an integer"),
        ("controller: {stop_on_clip: yes}", "controller.stop_on_clip: expected true or false"),
        ("controller: {stop_on_clip: off}", "controller.stop_on_clip: expected true or false"),
        ("camera: {render_robot: n}", "camera.render_robot: expected true or false"),
    ],
)
def test_yaml_1_1_surprises_are_errors_that_name_the_key(text, says):
    from drake_rodservo.config.build import load_scenario
    from drake_rodservo.config.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=says):
        load_scenario(text=text)


def test_yaml_numbers_are_read_as_yaml_1_2_reads_them():
    from drake_rodservo.config.build import load_scenario

    s = load_scenario(text="controller: {max_steps: 0777, hold_steps: 0x10, stop_on_clip: "
                      "false}\nestimator: {min_motion: .5e-1}\ntask: {name: yes}")  # fmt: skip
    assert s.controller.max_steps == 777  # decimal, not octal 511
    assert s.controller.hold_steps == 16 and s.controller.stop_on_clip is False
    assert s.estimator.min_motion == 0.05 and s.task.name == "yes"


# --- inputs that cannot hang, outputs that lose nothing ----------------------------------


def _image(tmp_path, name="frame.png"):
    import cv2
    from synthetic import draw_rod

    path = tmp_path / name
    cv2.imwrite(str(path), cv2.cvtColor(draw_rod(thickness=5)[0], cv2.COLOR_RGB2BGR))
    return path


def test_a_fifo_as_a_video_is_refused_at_once(tmp_path, capsys):
    import os
    import time

    from drake_rodservo.app.cli import main

    fifo = tmp_path / "camera.mp4"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    assert main(["extract", str(fifo), "--out", str(tmp_path / "f.jsonl")]) == 2
    assert time.perf_counter() - t0 < 5.0
    assert "is a pipe (FIFO)" in capsys.readouterr().err


def test_a_missing_prior_is_an_error_before_any_work(tmp_path, capsys):
    from drake_rodservo.app.cli import main

    frames = tmp_path / "frames"
    frames.mkdir()
    _image(frames, "000.png")
    out = tmp_path / "f.jsonl"
    assert main(["extract", str(frames), "--prior", str(tmp_path / "none.json"),
                 "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--prior" in err and "no such file" in err
    assert not out.exists()


def test_outputs_never_replace_an_unrelated_file_without_force(tmp_path, capsys):
    from drake_rodservo.app.cli import main

    image, out, overlay = _image(tmp_path), tmp_path / "notes.json", tmp_path / "o.png"
    out.write_text('{"my": "notes"}')
    assert main(["extract", str(image), "--out", str(out)]) == 2
    assert "exists and is not an output of rodservo; pass --force" in capsys.readouterr().err
    assert out.read_text() == '{"my": "notes"}'
    assert main(["extract", str(image), "--out", str(out), "--force"]) == 0
    assert "features" in json.loads(out.read_text())
    assert main(["extract", str(image), "--out", str(out)]) == 0  # its own output: replaced
    assert json.loads(out.read_text())["written_by"].startswith("rodservo ")  # the marker
    lookalike = tmp_path / "mine.json"  # a features key is not rodservo's mark
    lookalike.write_text('{"features": [1, 2, 3], "mine": true}')
    assert main(["extract", str(image), "--out", str(lookalike)]) == 2
    assert "is not an output of rodservo" in capsys.readouterr().err
    assert json.loads(lookalike.read_text())["mine"] is True
    overlay.write_bytes(b"a picture of mine")
    assert main(["extract", str(image), "--out", str(out), "--overlay", str(overlay)]) == 2
    assert overlay.read_bytes() == b"a picture of mine"


def test_a_failed_video_extraction_keeps_the_overlay_that_was_there(tmp_path):
    import cv2

    from drake_rodservo.app.cli import main

    frames = tmp_path / "frames"
    frames.mkdir()
    _image(frames, "000.png")
    small = cv2.imread(str(frames / "000.png"))[:100, :100]
    cv2.imwrite(str(frames / "001.png"), small)  # frames of changing size: the run fails
    overlay = tmp_path / "o.avi"
    overlay.write_bytes(b"last week's overlay")
    argv = ["extract", str(frames), "--out", str(tmp_path / "f.jsonl"), "--overlay",
            str(overlay), "--force"]  # fmt: skip
    assert main(argv) == 2
    assert overlay.read_bytes() == b"last week's overlay"
    assert not list(tmp_path.glob(".o.tmp*")) and not (tmp_path / "f.jsonl").exists()


def test_explore_to_an_unwritable_out_fails_before_the_work(tmp_path, capsys):
    """(As root every folder is writable: a file in the way stands for it.)"""
    import time

    from drake_rodservo.app.cli import main

    blocker = tmp_path / "results"
    blocker.write_text("a file, not a folder")
    t0 = time.perf_counter()
    assert main(["explore", "--out", str(blocker / "atlas.npz")]) == 2
    assert time.perf_counter() - t0 < 5.0  # refused before any stop of the exploration
    assert "is a file, not a folder" in capsys.readouterr().err


# --- honest perception ---------------------------------------------------------------------


def _curve_image(tmp_path, curve, name):
    import cv2
    from synthetic import draw_rod

    path = tmp_path / name
    cv2.imwrite(str(path), cv2.cvtColor(draw_rod(curve=curve)[0], cv2.COLOR_RGB2BGR))
    return path


def _loop(t):
    """A rod that crosses itself: a loop of 55 px radius in its middle."""
    a = 2 * np.pi * np.clip((t - 0.3) / 0.35, 0, 1)
    inside = ((t > 0.3) & (t < 0.65))[:, None]
    return np.c_[520 - 400 * t, 250 + 0 * t] + inside * np.c_[55 * np.sin(a), 55 * (1 - np.cos(a))]


@pytest.mark.parametrize(
    ("curve", "says"),
    [
        (lambda t: np.c_[540 - 620 * t, 230 + 60 * t], "reaches the image's edge at (0,"),
        (_loop, "lie off the centerline: the rod crosses itself"),
    ],
)
def test_a_rod_cut_by_the_border_or_crossing_itself_is_never_reported_complete(
    tmp_path, curve, says
):
    from drake_rodservo.app.cli import main

    image = _curve_image(tmp_path, curve, "rod.png")
    out = tmp_path / "r.json"  # --length 300: shorter than the rod seen, so 1 would be claimed
    assert main(["extract", str(image), "--out", str(out), "--length", "300"]) == 0
    record = json.loads(out.read_text())
    assert record["complete"] is False and says in record["note"]
    assert record["visible_fraction"] is None or record["visible_fraction"] < 1.0
    whole = _curve_image(tmp_path, lambda t: np.c_[520 - 400 * t, 240 + 40 * t], "whole.png")
    assert main(["extract", str(whole), "--out", str(out), "--length", "300"]) == 0
    record = json.loads(out.read_text())
    assert record["complete"] is True and record["visible_fraction"] == 1.0


@pytest.mark.slow
def test_a_forced_save_frames_run_leaves_only_its_own_frames(tmp_path):
    from drake_rodservo.app.cli import main

    out = tmp_path / "out"
    for steps in (8, 3):  # the second run is shorter: none of the first run's frames stay
        scenario = tmp_path / f"s{steps}.yaml"
        controller = f"{{max_steps: {steps}, hold_steps: 0, settle_steps: 1}}"
        scenario.write_text("camera: {render_robot: false}\nbabbling: {steps: 2}\n"
                            f"controller: {controller}\n")  # fmt: skip
        assert main(["run", str(scenario), "--out", str(out), "--save-frames", "--force"]) == 0
        frames = sorted((out / "frames").iterdir())
        history = np.load(out / "history.npz")
        assert len(frames) == len(history["time"])
