"""Perception on real-looking frames (drawn here, each with its true centerline): colours
learned from the image, an optional marker, distractors named, coverage only when known."""

import dataclasses

import cv2
import numpy as np
import pytest
from synthetic import distance_to_polyline, draw_rod

from drake_rodservo.config.build import load_scenario, perception_params
from drake_rodservo.core.perception import PerceptionError, extract_centerline, rod_colors

RNG = np.random.default_rng(21)


def _stroke(img, pts, color, thickness):
    cv2.polylines(img, [np.round(pts * 16).astype(np.int32)], False, color, thickness,
                  cv2.LINE_AA, 4)  # fmt: skip


def _cable(t):  # a cable crossing the rod's path
    return np.c_[150 + 380 * t, 60 + 360 * t]


def frame(kind: str):
    """(rgb, true centerline) of a real-looking frame of one kind."""
    color = {"dark": (10, 20, 45), "black": (30, 30, 35), "orange_rod": (230, 120, 20)}.get(
        kind, (25, 75, 240))  # fmt: skip
    img, pts, _ = draw_rod(thickness=9, color=color, marker=kind != "no_marker",
                           noise=4.0, rng=RNG)  # fmt: skip
    img = img.astype(float)
    if kind == "highlights":  # a specular streak along the rod
        _stroke(img, pts + [0.0, -2.0], (200, 210, 255), 2)
    if kind == "braid":  # darker twists along the rod
        for i in range(0, len(pts) - 8, 16):
            _stroke(img, pts[i : i + 6], (12, 40, 140), 9)
    if kind == "uneven":  # light falling off across the table
        img *= np.linspace(0.55, 1.15, img.shape[1])[None, :, None]
    if kind in ("crossing", "red_cable", "orange_cable"):
        cable = {"crossing": (230, 210, 40), "red_cable": (220, 20, 20),
                 "orange_cable": (235, 95, 15)}[kind]  # fmt: skip
        _stroke(img, _cable(np.linspace(0, 1, 200)), cable, 7)
    img = np.clip(img, 0, 255).astype(np.uint8)
    if kind == "blur":
        img = cv2.GaussianBlur(img, (7, 7), 1.5)
    if kind == "jpeg":
        ok, data = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, 55])  # fmt: skip
        img = cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return img, pts


KINDS = ["plain", "dark", "black", "orange_rod", "highlights", "braid", "uneven", "blur",
         "jpeg", "crossing", "red_cable", "orange_cable", "no_marker"]  # fmt: skip


@pytest.mark.parametrize("kind", KINDS)
def test_colours_learned_at_the_held_end_find_the_whole_rod(kind):
    rgb, truth = frame(kind)
    colors = rod_colors(rgb, truth[2])  # a pixel on the rod near its held end
    params = dataclasses.replace(perception_params(load_scenario().perception),
                                 rod_hsv_lower=colors.lower, rod_hsv_upper=colors.upper,
                                 closing_kernel=colors.closing_kernel)  # fmt: skip
    c = extract_centerline(rgb, params, start=truth[0])
    rms = float(np.sqrt(np.mean(distance_to_polyline(c.points, truth) ** 2)))
    length = float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum())
    assert rms < 1.5, (kind, rms)
    assert c.length_px >= 0.95 * length, (kind, c.length_px, length)
    assert np.linalg.norm(c.points[0] - truth[0]) < 4.0  # ordered from the held end
    assert c.marker is None  # with a start pixel the marker is never looked for


@pytest.mark.parametrize("kind", ["red_cable", "orange_cable", "plain"])
def test_only_a_marker_shaped_blob_is_the_marker(kind):
    rgb, truth = frame(kind)
    c = extract_centerline(rgb, perception_params(load_scenario().perception))
    assert np.linalg.norm(c.points[0] - truth[0]) < 4.0  # from the held end, not the cable


def test_without_a_marker_or_start_the_refusal_says_so():
    rgb, _ = frame("no_marker")
    with pytest.raises(PerceptionError, match="no marker in view"):
        extract_centerline(rgb, perception_params(load_scenario().perception))


def test_a_seed_off_the_rod_is_named():
    rgb, _ = frame("plain")
    with pytest.raises(PerceptionError, match="background"):
        rod_colors(rgb, (5, 5))
    with pytest.raises(PerceptionError, match="outside"):
        rod_colors(rgb, (5000, 5))


def test_coverage_is_unknown_without_a_length_and_measured_with_one():
    rgb, truth = frame("plain")
    params = perception_params(load_scenario().perception)
    c = extract_centerline(rgb, params)
    assert not c.coverage_known and c.length_px > 0
    assert extract_centerline(rgb, params, length=600.0).coverage_known


def test_the_cli_learns_colours_and_says_when_coverage_is_unknown(tmp_path, capsys):
    import json

    from drake_rodservo.app.cli import main
    from drake_rodservo.config.build import load_scenario as load

    rgb, truth = frame("dark")
    image = tmp_path / "dark.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    u, v = truth[2]
    assert main(["colors", str(image), "--at", str(u), str(v)]) == 0
    suggested = capsys.readouterr().out.strip().splitlines()[-1]
    assert load(text=suggested).perception.closing_kernel == 5  # pastes into a scenario
    out = tmp_path / "x.json"
    assert main(["extract", str(image), "--out", str(out)]) == 2  # the default thresholds
    assert "rod" in capsys.readouterr().err
    start = [str(x) for x in truth[0]]
    assert main(["extract", str(image), "--color", "auto", "--start", *start,
                 "--out", str(out)]) == 0  # fmt: skip
    record, said = json.loads(out.read_text()), capsys.readouterr().out
    assert record["visible_fraction"] is None and "coverage unknown" in said
    assert record["rod_hsv_upper"][2] < 255  # learned: a dark rod's value range
    length = float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum())
    assert main(["extract", str(image), "--color", "auto", "--start", *start, "--length",
                 str(2 * length), "--out", str(out)]) == 0  # fmt: skip
    assert json.loads(out.read_text())["visible_fraction"] == pytest.approx(0.5, abs=0.02)
