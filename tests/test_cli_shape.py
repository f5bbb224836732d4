import json

import numpy as np
import pytest

from drake_rodservo.app.cli import main

pytestmark = pytest.mark.slow


def test_shape_writes_the_rod_shape(tmp_path):
    out, image = tmp_path / "shape.json", tmp_path / "frame.png"
    assert (
        main(
            [
                "shape",
                "--grip",
                "0.45",
                "0.0",
                "--out",
                str(out),
                "--image",
                str(image),
                "--settle",
                "0.5",
            ]
        )
        == 0
    )
    record = json.loads(out.read_text())
    assert set(record) >= {"rod_length", "clamp", "grip", "centerline"}
    pts = np.array(record["centerline"])
    np.testing.assert_allclose(pts[0], record["clamp"]["position"])
    np.testing.assert_allclose(pts[-1], [0.45, 0.0], atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(record["grip"]["tangent"]), 1.0)
    assert np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)) == pytest.approx(0.5)
    assert image.stat().st_size > 1000


def test_unreachable_grip_exits_with_code_2(tmp_path, capsys):
    out = tmp_path / "shape.json"
    assert main(["shape", "--grip", "0.55", "0.3", "--out", str(out)]) == 2
    assert "unreachable" in capsys.readouterr().err
    assert not out.exists()


def test_bad_scenario_exits_with_code_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rod: {diamter: 0.01}\n")
    assert (
        main(
            [
                "shape",
                "--grip",
                "0.45",
                "0.0",
                "--scenario",
                str(bad),
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    assert "rod.diamter" in capsys.readouterr().err


def test_shape_with_yaw_turns_the_held_end(tmp_path):
    out = tmp_path / "shape.json"
    assert main(["shape", "--grip", "0.48", "0.02", "--yaw", "110", "--out", str(out),
                 "--settle", "0.5"]) == 0  # fmt: skip
    tangent = json.loads(out.read_text())["grip"]["tangent"]
    assert np.degrees(np.arctan2(tangent[1], tangent[0])) == pytest.approx(110, abs=1.5)


def test_run_refuses_an_unreachable_target(tmp_path, capsys):
    scenario = tmp_path / "far.yaml"
    scenario.write_text("task: {target: [0.55, 0.30, 90.0]}\n")
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 2
    assert "task.target: grip point is 0.600 m from the clamp" in capsys.readouterr().err
