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


def test_extract_reports_a_partial_view_and_completes_it_with_a_prior(tmp_path, capsys):
    from test_occlusion import _banded, previous

    before, _, _ = draw_rod(curve=previous)
    after, _ = _banded(0.2, "end")
    paths = {}
    for name, rgb in (("before", before), ("after", after)):
        paths[name] = tmp_path / f"{name}.png"
        cv2.imwrite(str(paths[name]), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    prior, out, overlay = tmp_path / "before.json", tmp_path / "after.json", tmp_path / "o.png"
    assert main(["extract", str(paths["before"]), "--out", str(prior)]) == 0
    args = ["extract", str(paths["after"]), "--out", str(out), "--overlay", str(overlay)]
    assert main([*args, "--prior", str(prior)]) == 0
    record = json.loads(out.read_text())
    assert record["completed_with_prior"] and 0.7 < record["visible_fraction"] < 0.85
    assert "% of the rod in view" in capsys.readouterr().out
    assert len(record["centerline"]) == 50  # the completed curve, hidden part included
    assert cv2.imread(str(overlay)).shape == after.shape
    # A prior of another basis is refused by name.
    assert main([*args, "--prior", str(prior), "--basis", "nurbs", "--force"]) == 2
    assert "--prior" in capsys.readouterr().err
