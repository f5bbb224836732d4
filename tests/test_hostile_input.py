"""Hostile but realistic input: a named refusal (exit 2), never a traceback, hang or loss."""

import os
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drake_rodservo.app.cli import main
from drake_rodservo.config.build import load_scenario
from drake_rodservo.config.scenario import ScenarioError
from drake_rodservo.io.outputs import lock_folder, prepare_run_folder

BOMB = (
    'a: &a ["x","x","x","x","x","x","x","x","x"]\n'
    "b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
    "rod: {length: [*c,*c,*c,*c,*c,*c,*c,*c,*c]}\n"
)


@pytest.mark.parametrize(("text", "says"), [
    (BOMB, "anchors (&a) are not allowed"),
    ("rod: {length: *x}", "aliases"),
    ("rod: {length: " + "9" * 400 + "}", "rod.length: must be finite"),
    ("rod: {length: " + "9" * 5001 + "}", "a value YAML cannot read"),
    ("? [a, b]\n: 1\n", "a key must be a name"),
    ("[" * 20000, "nested deeper than 16"),
    ("{a: " * 5000, "nested deeper than 16"),
])  # fmt: skip
def test_yaml_that_would_explode_is_refused_at_once_and_briefly(text, says):
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as e:
        load_scenario(text=text)
    assert time.perf_counter() - t0 < 1.0
    assert says in str(e.value) and len(str(e.value)) < 600


def test_yaml_1_2_numbers_and_merge_keys_are_read():
    s = load_scenario(text="estimator: {min_motion: 1e-3}\nrod: {<<: {length: 0.6}, diameter: "
                      "0.007}")  # fmt: skip
    assert s.estimator.min_motion == 0.001 and s.rod.length == 0.6 and s.rod.diameter == 0.007
    assert load_scenario(text="rod: {<<: {length: 0.6}, length: 0.55}").rod.length == 0.55


@pytest.mark.parametrize("argv", [
    ["benchmark", "--seed", "-1"],
    ["benchmark", "--tasks", "1000000000"],
    ["noise", "--frames", "2"],
    ["shape", "--grip", "0.5", "0.06", "--yaw", "1e308", "--out", "x.json"],
    ["shape", "--grip", "0.5", "0.06", "--speed", "1e-300", "--out", "x.json"],
    ["shape", "--grip", "0.5", "0.06", "--settle", "1e12", "--out", "x.json"],
    ["extract", "x.png", "--start", "1e300", "1e300", "--out", "x.json"],
])  # fmt: skip
def test_cli_numbers_out_of_range_are_refused_by_flag(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "error: argument --" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing created


def test_an_input_is_never_an_output_by_identity(tmp_path, capsys):
    image = tmp_path / "img.json"
    image.write_text('{"x": 1}')
    os.link(image, tmp_path / "hard.json")
    (tmp_path / "soft.json").symlink_to(image)
    for out in ("hard.json", "soft.json"):
        assert main(["extract", str(image), "--out", str(tmp_path / out)]) == 2
        assert "is an input of this command" in capsys.readouterr().err
    assert image.read_text() == '{"x": 1}'
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".rodservo-run").write_text("")
    (folder / "scenario.yaml").write_text("# mine\ncamera: {width: 320, height: 240}\n")
    for argv in (["run", str(folder / "scenario.yaml")],
                 ["benchmark", "--scenario", str(folder / "scenario.yaml")]):  # fmt: skip
        assert main([*argv, "--out", str(folder)]) == 2
        assert "an input of this command" in capsys.readouterr().err
    assert (folder / "scenario.yaml").read_text().startswith("# mine")


def test_odd_inputs_and_outputs_say_what_they_are(tmp_path, capsys):
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "x")
    cases = {
        ("extract", str(tmp_path), "--out", str(tmp_path / "x.json")): "a folder without image",
        ("extract", "/dev/zero", "--out", str(tmp_path / "x.json")): "not a regular file",
        ("extract", "/dev/null", "--out", str(tmp_path / "x.json")): "not a regular file",
        ("run", "--out", str(tmp_path / "loop1")): "cannot be resolved",
        ("run", "--out", str(tmp_path / "dangling")): "dangling symbolic link",
        ("reproduce", "--dask", "garbage", "--out", str(tmp_path / "r")): "--dask garbage",
        ("benchmark", "--dask", "garbage", "--out", str(tmp_path / "b")): "--dask garbage",
        ("benchmark", "--class", "small", "small", "--out", str(tmp_path / "b")): "more than once",
    }
    for argv, says in cases.items():
        assert main(list(argv)) == 2, argv
        assert says in capsys.readouterr().err, argv


def test_a_folder_being_written_is_refused_to_a_second_writer(tmp_path):
    import subprocess
    import sys

    folder = prepare_run_folder(tmp_path / "out")
    lock_folder(folder)  # held by this process until it exits
    code = (
        "import sys\nfrom drake_rodservo.io.outputs import prepare_run_folder, OutputError\n"
        "try:\n    prepare_run_folder(sys.argv[1])\nexcept OutputError as e:\n"
        "    print(e)\n    sys.exit(2)\n"
    )
    other = subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True,
                           text=True, timeout=60)  # fmt: skip
    assert other.returncode == 2 and f"process {os.getpid()}" in other.stdout
    assert "is being written by" in other.stdout


@given(st.one_of(st.text(max_size=30), st.floats().map(repr), st.integers().map(str)))
def test_every_cli_number_is_a_finite_value_in_range_or_a_named_refusal(text):
    """The CLI's number types (fuzzed): a value within the bounds, or argparse's error."""
    import argparse
    import math

    from drake_rodservo.app.commands.common import number as _number
    from drake_rodservo.app.commands.common import whole as _whole

    for parse, low, high in ((_number("positive", 0.001, 1.0), 0.001, 1.0),
                             (_number("any", -360.0, 360.0), -360.0, 360.0),
                             (_whole(0, 2**32 - 1), 0, 2**32 - 1)):  # fmt: skip
        try:
            value = parse(text)
        except argparse.ArgumentTypeError as e:
            assert len(str(e)) < 200
            continue
        assert math.isfinite(value) and low <= value <= high


def test_a_failed_image_write_is_an_error_and_leaves_no_file(tmp_path, monkeypatch):
    import cv2
    import numpy as np

    from drake_rodservo.io.outputs import OutputError, write_image

    monkeypatch.setattr(cv2, "imwrite", lambda *a, **k: False)  # as on a full disk
    with pytest.raises(OutputError, match="could not write image"):
        write_image(tmp_path / "target.png", np.zeros((8, 8, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_an_occlusion_task_whose_target_is_refused_ends_alone(monkeypatch, scenario):
    from drake_rodservo.app import experiments
    from drake_rodservo.config.scenario import dump_scenario
    from drake_rodservo.core.perception import PerceptionError

    def refuse(s):
        raise PerceptionError("several rod-coloured blobs of similar size")

    monkeypatch.setattr(experiments, "record_target", refuse)
    unit = {"task": experiments.TASKS[0].name, "fraction": 0.3,
            "scenario": dump_scenario(scenario), "out": "."}  # fmt: skip
    result = experiments._occlusion_unit(unit)
    assert result["end_reason"] == "target_refused" and "blobs" in result["message"]


def test_a_target_whose_recording_fails_in_sap_is_recorded_again_slower(monkeypatch):
    """Drake's SAP solver failing on the way to a target (as at 5 cm/s for two of seed 0's
    benchmark targets): the recorder drives the path again slower; if every speed fails,
    the error says so."""
    from drake_rodservo.run import target as target_module
    from drake_rodservo.sim.motion import SceneRun, SimulationError

    speeds, move_to = [], SceneRun.move_to

    def failing_fast(self, goal, speed=0.05, **kwargs):
        speeds.append(speed)
        if speed > 0.025:
            raise SimulationError("The SAP solver failed to converge at simulation time = 1.0")
        return move_to(self, goal, speed=speed, **kwargs)

    monkeypatch.setattr(SceneRun, "move_to", failing_fast)
    s = load_scenario(text="camera: {width: 320, height: 240, render_robot: false}\n"
                           "perception: {opening_kernel: 1}\n")  # fmt: skip
    target = target_module.record_target(s)
    assert np.allclose(speeds, [0.05, 0.03, 0.02]) and target.features.shape == (18,)
    assert abs(target.reached[0] - s.task.target[0]) < 1e-3
    monkeypatch.setattr(target_module, "RETRY_SPEEDS", (1.0, 0.6))
    with pytest.raises(SimulationError, match="after 1 slower tries"):
        target_module.record_target(s)
