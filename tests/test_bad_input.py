"""Bad input never crashes, hangs, lies or destroys a file: every case of the hostile-user
probe, through the CLI, with exit code, message and untouched inputs checked."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from synthetic import ROD, draw_rod

from drake_rodservo.app.cli import main

SHORT = """
camera: {width: 320, height: 240}
perception: {opening_kernel: 1}
babbling: {steps: 2}
controller: {max_steps: 3, hold_steps: 0, settle_steps: 1}
"""


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _run(tmp_path, capsys, text, *extra):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(text)
    before = _digest(scenario)
    code = main(["run", str(scenario), "--out", str(tmp_path / "out"), *extra])
    err = capsys.readouterr().err
    assert _digest(scenario) == before
    return code, err


@pytest.mark.parametrize(
    "text, key",
    [
        ("rod: {num_links: 2}", "rod.num_links"),
        ("rod: {color: [5, -3, 900, 1]}", "rod.color"),
        ("perception: {roi_margin: -100}", "perception.roi_margin"),
        ("features: {basis: polynomial, order: 20}", "features.order"),
        ("camera: {rate_hz: 1000.0}", "camera.rate_hz"),
        ("camera: {rate_hz: 0.001}", "camera.rate_hz"),
        ("plant: {time_step: 1.0e-6}", "plant.time_step"),
        ("rod: {num_links: 500}", "rod.num_links"),
        ("task: {target: [0.44, -0.02, 3600.0]}", "task.target"),
        ("robot: {max_tool_speed: 0.001}", "robot.max_tool_speed"),
        ("rod: {youngs_modulus: 1.0e+15}", "rod.youngs_modulus"),
        ("rod: {diameter: 0.3}", "rod.diameter"),
        ("perception: {max_gap: 1.0e+6}", "perception.max_gap"),
        ("perception: {rod_hsv_upper: [130, 255, 300]}", "perception.rod_hsv_upper"),
        (
            "perception: {rod_hsv_lower: [100, 200, 0], rod_hsv_upper: [130, 100, 255]}",
            "perception.rod_hsv_upper",
        ),  # fmt: skip
    ],
)
def test_refused_up_front_naming_the_key(tmp_path, capsys, text, key):
    code, err = _run(tmp_path, capsys, text)
    assert code == 2
    assert err.startswith(f"rodservo run: bad scenario: {key}: "), err
    assert err.count("\n") == 1  # one line, no traceback
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_scenario_files_that_are_not_scenarios(tmp_path, capsys):
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"rod: {length: \xff\xfe}")
    assert main(["run", str(binary)]) == 2
    assert "not a UTF-8 text file" in capsys.readouterr().err
    dup = tmp_path / "d.yaml"
    dup.write_text("rod: {length: 0.5}\nrod: {length: 0.6}\n")
    assert main(["run", str(dup)]) == 2
    assert "duplicate key 'rod'" in capsys.readouterr().err
    assert main(["run", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_cli_numbers_are_checked_by_argparse(tmp_path, capsys):
    image = tmp_path / "i.png"
    cv2.imwrite(str(image), draw_rod()[0])
    for argv, message in (
        (["extract", str(image), "--out", "x.json", "--start", "nan", "nan"], "must be finite"),
        (["shape", "--grip", "0.45", "0", "--out", "x.json", "--speed", "0"], "must be > 0"),
        (["shape", "--grip", "0.45", "0", "--out", "x.json", "--settle", "-1"], "must be >= 0"),
        (["benchmark", "--tasks", "0"], "must be a whole number in [1, 1000]"),
    ):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
        assert message in capsys.readouterr().err
    assert main(["extract", str(image), "--out", str(tmp_path / "x.json"),
                 "--hsv-upper", "130", "255", "300"]) == 2  # fmt: skip
    assert "--hsv-upper" in capsys.readouterr().err


@pytest.fixture
def rod_image(tmp_path):
    path = tmp_path / "rod.png"
    cv2.imwrite(str(path), cv2.cvtColor(draw_rod(thickness=5)[0], cv2.COLOR_RGB2BGR))
    return path


def test_extract_never_overwrites_its_input_and_checks_outputs_first(tmp_path, capsys, rod_image):
    before = _digest(rod_image)
    assert main(["extract", str(rod_image), "--out", str(rod_image)]) == 2
    assert "is an input" in capsys.readouterr().err
    out = tmp_path / "c.json"
    assert main(["extract", str(rod_image), "--out", str(out), "--overlay", str(rod_image)]) == 2
    assert "is an input" in capsys.readouterr().err
    assert main(["extract", str(rod_image), "--out", str(out), "--overlay", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main(["extract", str(rod_image), "--out", str(out),
                 "--overlay", str(tmp_path / "o.xyz")]) == 2  # fmt: skip
    assert "unknown image format" in capsys.readouterr().err
    assert not out.exists()  # checked before any work: nothing written
    assert main(["extract", str(rod_image), "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    under_file = rod_image / "x.json"
    assert main(["extract", str(rod_image), "--out", str(under_file)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert _digest(rod_image) == before


@pytest.mark.parametrize(
    "draw, message",
    [
        (lambda img: img.__setitem__(slice(None), ROD), "not a rod"),
        (lambda img: cv2.circle(img, (320, 240), 150, ROD, 5), "closed curve"),
        (lambda img: (cv2.line(img, (60, 100), (560, 120), ROD, 5),
                      cv2.line(img, (60, 380), (560, 400), ROD, 5)), "several rod-coloured"),
    ],
    ids=["all_blue", "ring", "two_rods"],
)  # fmt: skip
def test_extract_refuses_what_is_not_a_rod(tmp_path, capsys, draw, message):
    img = np.full((480, 640, 3), 230, np.uint8)
    draw(img)
    path = tmp_path / "x.png"
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    assert main(["extract", str(path), "--out", str(tmp_path / "c.json")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


def test_run_refuses_a_folder_of_someone_elses(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "metrics.json").write_text("my own numbers")
    assert main(["run", "--out", str(folder)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert (folder / "metrics.json").read_text() == "my own numbers"
    (tmp_path / "afile").write_text("x")
    assert main(["run", "--out", str(tmp_path / "afile")]) == 2
    assert "is a file" in capsys.readouterr().err


@pytest.mark.slow
def test_a_robot_too_weak_to_reach_the_target_is_reported_not_servoed(tmp_path, capsys):
    code, err = _run(tmp_path, capsys, SHORT + "robot: {kp: [1, 1, 1, 1, 1, 1]}")
    assert code == 2
    assert "the gripper stopped" in err and "mm" in err
    assert not (tmp_path / "out" / "metrics.json").exists()


@pytest.mark.slow
def _default_signals() -> None:
    for which in (signal.SIGINT, signal.SIGHUP):
        signal.signal(which, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("signum", "code", "name"),
    [
        (signal.SIGINT, 130, "Ctrl-C"),
        (signal.SIGTERM, 143, "SIGTERM"),
        (signal.SIGHUP, 129, "SIGHUP"),
    ],
)
def test_a_signal_keeps_the_results_and_exits_128_plus_its_number(tmp_path, signum, code, name):
    scenario = tmp_path / "s.yaml"
    # a hold far longer than the wait for the first progress line, so the run is still
    # going when the signal comes
    scenario.write_text("camera: {width: 320, height: 240}\nperception: {opening_kernel: 1}\n"
                        "controller: {hold_steps: 3000}\n")  # fmt: skip
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # SIGINT and SIGHUP at their defaults in the child: a test runner started in the
    # background by a shell without job control inherits SIGINT ignored, one under nohup
    # SIGHUP, and so would the run (both measured: the run then ignores the signal, as a
    # nohup'd run should)
    proc = subprocess.Popen(
        [sys.executable, "-m", "drake_rodservo.app.cli", "run", str(scenario), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=_default_signals,
    )  # fmt: skip
    deadline = time.time() + 120
    for line in proc.stderr:  # progress lines once a second while servoing
        if line.startswith("frame ") or time.time() > deadline:
            break
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "interrupted" and f"({name})" in metrics["message"]
    assert metrics["steps"] > 0 and (out / "history.npz").exists()
    assert stdout.startswith("interrupted")


def test_a_signal_within_a_deferred_block_waits_for_the_check():
    """A signal during a Drake call must not surface inside it (pybind11 turned the
    interrupt into a TypeError, once in a full run): within deferred() it is raised at
    the next check, as Interrupted."""
    import os
    import signal

    from drake_rodservo.io import signals

    with signals.handled_signals():
        with pytest.raises(signals.Interrupted) as raised:
            with signals.deferred() as check:
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):  # the handler runs here and only notes it
                    pass
                reached = True
                check()
        assert reached and raised.value.signum == signal.SIGTERM
