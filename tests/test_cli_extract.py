import json

import cv2
import numpy as np
from synthetic import draw_rod

from drake_rodservo.app.cli import main


def test_extract_writes_centerline_features_and_overlay(tmp_path):
    rgb, true_pts, _ = draw_rod(thickness=5)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    out, overlay = tmp_path / "c.json", tmp_path / "overlay.png"
    assert (
        main(
            [
                "extract",
                str(image),
                "--points",
                "30",
                "--basis",
                "bezier",
                "--order",
                "10",
                "--out",
                str(out),
                "--overlay",
                str(overlay),
            ]
        )
        == 0
    )
    record = json.loads(out.read_text())
    assert len(record["centerline"]) == 30 and len(record["rho"]) == 30
    assert len(record["features"]) == 22
    assert record["reconstruction_error_px"] < 1.0
    assert np.linalg.norm(np.array(record["centerline"][0]) - true_pts[0]) < 7
    assert cv2.imread(str(overlay)).shape == rgb.shape


def test_extract_with_start_and_hsv(tmp_path):
    rgb, true_pts, _ = draw_rod(thickness=5, marker=False)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    out = tmp_path / "c.json"
    u, v = true_pts[-1]
    assert (
        main(
            [
                "extract",
                str(image),
                "--start",
                str(u),
                str(v),
                "--hsv-lower",
                "100",
                "100",
                "50",
                "--hsv-upper",
                "130",
                "255",
                "255",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    first = np.array(json.loads(out.read_text())["centerline"][0])
    assert np.linalg.norm(first - true_pts[-1]) < 7


def test_extract_reports_bad_input(tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((100, 100, 3), 200, np.uint8))
    assert main(["extract", str(blank), "--out", str(tmp_path / "x.json")]) == 2
    assert "no rod" in capsys.readouterr().err
    assert main(["extract", str(tmp_path / "missing.png"), "--out", str(tmp_path / "x.json")]) == 2
    rgb, _, _ = draw_rod(thickness=5)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert (
        main(
            [
                "extract",
                str(image),
                "--points",
                "10",
                "--order",
                "9",
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    assert "order" in capsys.readouterr().err


def test_extract_uses_the_servo_pipeline_settings(tmp_path):
    from drake_rodservo.config.build import load_scenario, perception_params
    from drake_rodservo.core.perception import extract_centerline

    rgb, _, _ = draw_rod(thickness=5)
    image, out = tmp_path / "frame.png", tmp_path / "c.json"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert main(["extract", str(image), "--out", str(out)]) == 0
    expected = extract_centerline(rgb, perception_params(load_scenario().perception))
    np.testing.assert_allclose(json.loads(out.read_text())["centerline"], expected.points)
