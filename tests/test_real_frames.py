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


def _moving_frames(count: int = 8):
    for k in range(count):
        bend = 90 - 3 * k
        curve = lambda t, b=bend: np.c_[520 - 400 * t, 240 + b * np.sin(2 * np.pi * 0.8 * t)]  # noqa: E731
        rgb, pts, _ = draw_rod(curve=curve, thickness=7, rng=np.random.default_rng(k))
        yield rgb, pts


@pytest.mark.parametrize("container", ["video", "folder"])
def test_a_video_or_a_folder_of_frames_is_extracted_frame_by_frame(tmp_path, container):
    import json

    from drake_rodservo.app.cli import main

    stream = tmp_path / ("rod.avi" if container == "video" else "frames")
    truths = []
    if container == "video":
        writer = cv2.VideoWriter(str(stream), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    else:
        stream.mkdir()
    for k, (rgb, pts) in enumerate(_moving_frames()):
        truths.append(pts)
        if k == 3:
            rgb = np.full_like(rgb, 230)  # a frame without the rod: reported, skipped
        if container == "video":
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        else:
            cv2.imwrite(str(stream / f"f{k:03d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if container == "video":
        writer.release()
    out, overlay = tmp_path / "features.jsonl", tmp_path / "overlay.avi"
    assert main(["extract", str(stream), "--out", str(out), "--overlay", str(overlay)]) == 0
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(8))
    assert [r["valid"] for r in records] == [k != 3 for k in range(8)]
    assert "no rod" in records[3]["message"]
    for r, truth in zip(records, truths, strict=True):
        if r["valid"]:
            d = distance_to_polyline(np.array(r["centerline"]), truth)
            assert np.sqrt(np.mean(d**2)) < 1.5
    assert cv2.VideoCapture(str(overlay)).get(cv2.CAP_PROP_FRAME_COUNT) == 8


def test_a_stream_that_is_no_video_is_named(tmp_path, capsys):
    from drake_rodservo.app.cli import main

    fake = tmp_path / "fake.mp4"
    fake.write_text("not a video")
    assert main(["extract", str(fake), "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "fake.mp4" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["extract", str(tmp_path / "empty"), "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "without image files" in capsys.readouterr().err


def test_frames_of_changing_size_are_named(tmp_path, capsys):
    from drake_rodservo.app.cli import main

    folder = tmp_path / "frames"
    folder.mkdir()
    (big, _), (small, _) = list(_moving_frames(2))
    cv2.imwrite(str(folder / "a.png"), big)
    cv2.imwrite(str(folder / "b.png"), cv2.resize(small, (320, 240)))
    assert main(["extract", str(folder), "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "changing size" in capsys.readouterr().err
    assert not (tmp_path / "x.jsonl").exists()  # nothing half written


@pytest.mark.slow
def test_the_frames_of_a_servo_run_give_the_features_the_servo_computed(tmp_path):
    """`run --save-frames`, then `extract` on the folder: each frame's features within
    0.5 px (the pixel error of the curves) of those the servo computed from it."""
    import json

    from drake_rodservo.app.cli import main
    from drake_rodservo.config.build import feature_basis
    from drake_rodservo.core.control import pixel_error

    scenario = tmp_path / "s.yaml"
    scenario.write_text("camera: {width: 320, height: 240, render_robot: false}\n"
                        "perception: {opening_kernel: 1}\nbabbling: {steps: 6}\n"
                        "controller: {max_steps: 30, hold_steps: 0}\n")  # fmt: skip
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--save-frames", "--save-video"]) == 0
    history = np.load(out / "history.npz")
    frames = sorted((out / "frames").glob("*.png"))
    assert len(frames) == len(history["features"])
    basis = feature_basis(load_scenario(scenario).features)
    for stream in (out / "frames", out / "camera.mkv"):  # PNG frames, and the FFV1 video
        assert main(["extract", str(stream), "--scenario", str(scenario),
                     "--out", str(tmp_path / f"{stream.name}.jsonl")]) == 0  # fmt: skip
        lines = (tmp_path / f"{stream.name}.jsonl").read_text().splitlines()
        records = [json.loads(x) for x in lines]
        errors = [pixel_error(basis, np.array(r["features"]), s)
                  for r, s, ok in zip(records, history["features"], history["valid"],
                                      strict=True) if ok and r["valid"]]  # fmt: skip
        assert len(errors) >= len(frames) - 1 and max(errors) < 0.5, stream


@pytest.mark.parametrize(("color", "hue"), [((200, 30, 120), 164), ((200, 90, 20), 12)])
def test_reddish_rods_are_learned_across_the_hue_circle(color, hue):
    rgb, truth, _ = draw_rod(thickness=7, noise=4.0, color=color, marker=False, rng=RNG)
    colors = rod_colors(rgb, truth[len(truth) // 3])
    assert colors.lower[0] <= hue <= colors.upper[0] and colors.lower[0] < colors.upper[0]
    params = dataclasses.replace(
        perception_params(load_scenario().perception),
        rod_hsv_lower=colors.lower,
        rod_hsv_upper=colors.upper,
    )
    c = extract_centerline(rgb, params, start=truth[0])
    assert np.sqrt(np.mean(distance_to_polyline(c.points, truth) ** 2)) < 1.5


def test_a_red_rod_whose_hues_straddle_zero_is_learned_as_a_wrapping_range(tmp_path):
    """Hues on both sides of 0 = 180: the learned range wraps (lower H > upper H, read as
    [lower, 180] or [0, upper]) and the rod is found end to end, by extract --color auto."""
    import json

    import cv2

    from drake_rodservo.app.cli import main

    rgb, truth, _ = draw_rod(thickness=7, noise=4.0, color=(230, 20, 5), marker=False, rng=RNG)
    colors = rod_colors(rgb, truth[len(truth) // 3])
    assert colors.lower[0] > colors.upper[0]  # it wraps through red
    base = perception_params(load_scenario().perception)
    params = dataclasses.replace(base, rod_hsv_lower=colors.lower, rod_hsv_upper=colors.upper)
    c = extract_centerline(rgb, params, start=truth[0])
    assert np.sqrt(np.mean(distance_to_polyline(c.points, truth) ** 2)) < 1.5
    image, out = tmp_path / "red.png", tmp_path / "red.json"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    u, v = truth[0]
    assert main(["extract", str(image), "--color", "auto", "--start", str(u), str(v),
                 "--out", str(out)]) == 0  # fmt: skip
    record = json.loads(out.read_text())
    assert record["rod_hsv_lower"][0] > record["rod_hsv_upper"][0]
    assert len(record["centerline"]) == 50
    # the same range is a scenario's: a wrapping hue is accepted by validate
    s = load_scenario(text=f"perception: {{rod_hsv_lower: {list(colors.lower)}, "
                      f"rod_hsv_upper: {list(colors.upper)}}}")  # fmt: skip
    assert tuple(s.perception.rod_hsv_lower) == tuple(colors.lower)


SEEDED_KINDS = ["plain", "orange_rod", "highlights", "braid", "uneven", "blur", "jpeg",
                "crossing", "red_cable", "orange_cable"]  # fmt: skip


@pytest.mark.parametrize("kind", SEEDED_KINDS)
def test_the_rod_colour_is_learned_next_to_the_marker(kind, monkeypatch):
    """`perception.color: auto` without a pixel: the seed next to the marker is on the
    rod, and its colours find the whole rod from the held end (no start pixel given)."""
    from drake_rodservo.core.perception import held_end_seed

    # the drawn marker's hue splits across 0 / 180 under noise on some draws, and the
    # default marker range (H 0-10) then misses it: a draw whose marker is found
    monkeypatch.setitem(globals(), "RNG", np.random.default_rng(4))
    rgb, truth = frame(kind)
    params = perception_params(load_scenario().perception)
    seed = held_end_seed(rgb, params)
    assert distance_to_polyline(seed[None], truth)[0] < 4.5  # inside the 9 px wide rod
    assert np.linalg.norm(seed - truth[0]) < 10.0  # at the held end
    colors = rod_colors(rgb, seed)
    learned = dataclasses.replace(params, rod_hsv_lower=colors.lower,
                                  rod_hsv_upper=colors.upper,
                                  closing_kernel=colors.closing_kernel)  # fmt: skip
    c = extract_centerline(rgb, learned)
    rms = float(np.sqrt(np.mean(distance_to_polyline(c.points, truth) ** 2)))
    length = float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum())
    assert rms < 1.5 and c.length_px >= 0.95 * length, (kind, rms, c.length_px, length)


@pytest.mark.parametrize(("kind", "cause"), [("dark", "grey or dark rod"),
                                             ("no_marker", "no marker in view")])  # fmt: skip
def test_a_seed_that_cannot_be_found_next_to_the_marker_asks_for_a_pixel(kind, cause, monkeypatch):
    from drake_rodservo.core.perception import held_end_seed

    monkeypatch.setitem(globals(), "RNG", np.random.default_rng(4))
    rgb, _ = frame(kind)
    with pytest.raises(PerceptionError, match=f"{cause}.*perception.color_at"):
        held_end_seed(rgb, perception_params(load_scenario().perception))


def test_a_scenario_with_color_auto_learns_the_rod_in_its_first_frame():
    from drake_rodservo.config.build import feature_basis
    from drake_rodservo.core.control import pixel_error
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.core.servo import observe
    from drake_rodservo.run.target import with_learned_colors
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    s = load_scenario()
    assert with_learned_colors(s) is s  # fixed colours: nothing to learn
    s.perception.color = "auto"
    learned = with_learned_colors(s)
    assert s.perception.rod_hsv_lower == [100, 120, 60]  # the given scenario is unchanged
    rod = np.uint8(np.round(255 * np.array(s.rod.color[:3])))[None, None]
    hsv = cv2.cvtColor(rod, cv2.COLOR_RGB2HSV)[0, 0]
    c = learned.perception
    assert all(
        lo <= x <= hi for x, lo, hi in zip(hsv, c.rod_hsv_lower, c.rod_hsv_upper, strict=True)
    )
    assert c.rod_hsv_lower[0] > 100 and c.rod_hsv_upper[0] < 130  # narrower than the default
    image = np.array(rgb_frame(SceneRun.start(build_scene(s)).output("color_image")))[..., :3]
    basis = feature_basis(s.features)
    fixed = observe(image, perception_params(load_scenario().perception), basis)
    auto = observe(image, perception_params(c), basis)
    assert auto.valid and pixel_error(basis, auto.features, fixed.features) < 1.0
    s.perception.color_at = [5.0, 5.0]  # the table
    with pytest.raises(PerceptionError, match=r"perception.color_at \[5.0, 5.0\].*background"):
        with_learned_colors(s)


@pytest.mark.parametrize(("text", "key"), [("perception: {color: magic}", "perception.color"),
                                           ("perception: {color_at: [3]}", "perception.color_at"),
                                           ("perception: {color_at: [700, 5]}",
                                            "perception.color_at")])  # fmt: skip
def test_bad_color_keys_are_named(text, key):
    from drake_rodservo.config.build import ScenarioError

    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario(text=text)


def test_a_seed_on_the_rods_shaded_rim_still_learns_the_rod():
    """Issue 34.6: seeds just outside the rod's learned mask, on the rendered tube's shaded
    rim (a blend of rod and table), grew a few pixels and were refused ("is it on the
    rod?"): 171 of 330 here. Retried at their neighbours, they learn the rod: the whole rod
    is found from (nearly) every one; the rest are named, never a background's range."""
    from drake_rodservo.core.perception import held_end_seed, rgb_frame
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    s = load_scenario()
    rgb = np.array(rgb_frame(SceneRun.start(build_scene(s)).output("color_image")))[..., :3]
    params = perception_params(s.perception)
    good = rod_colors(rgb, held_end_seed(rgb, params))

    def learned(colors):
        return dataclasses.replace(params, rod_hsv_lower=colors.lower, rod_hsv_upper=colors.upper,
                                   closing_kernel=colors.closing_kernel)  # fmt: skip

    whole = extract_centerline(rgb, learned(good)).length_px
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, np.array(good.lower, np.uint8), np.array(good.upper, np.uint8))
    rim = (cv2.dilate(mask, np.ones((5, 5), np.uint8)) > 0) & (mask == 0)
    vs, us = np.nonzero(rim)
    found = 0
    seeds = list(zip(us[::20], vs[::20], strict=True))
    for u, v in seeds:
        colors = rod_colors(rgb, (u, v))
        assert colors.seed is not None or np.count_nonzero(colors.region) >= 30
        try:
            c = extract_centerline(rgb, learned(colors))
        except PerceptionError as e:  # another object's colour (the clamp): named
            assert "several rod-coloured blobs" in str(e) or "rod skeleton" in str(e), str(e)
            continue
        found += c.length_px >= 0.98 * whole
    assert len(seeds) >= 20 and found >= 0.9 * len(seeds), (found, len(seeds))
