"""task.target_image: s* from a photograph of the desired shape, by the same camera."""

import cv2
import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario
from drake_rodservo.core.perception import PerceptionError
from drake_rodservo.run.servo import run_servo
from drake_rodservo.run.target import record_target, target_from_image

pytestmark = pytest.mark.slow

EASY = """
task: {target: [0.475, 0.03, 90.0], name: easy}
babbling: {steps: 24}
controller: {tolerance_px: 1.5, settle_steps: 5, max_steps: 400, hold_steps: 10}
"""


def _save(path, rgb):
    cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    return path


def test_a_saved_frame_as_the_target_reaches_the_grip_poses_target(tmp_path):
    s = load_scenario(text=EASY)
    by_grip = record_target(s)
    frame = _save(tmp_path / "target.png", by_grip.image)
    s.task.target_image = str(frame)
    by_image = record_target(s)  # no motion: the photograph alone
    np.testing.assert_array_equal(by_image.features, by_grip.features)
    assert by_image.true_centerline is None and np.all(np.isnan(by_image.grip))
    result = run_servo(s, by_image)
    assert result.end_reason == "converged", result.message
    assert result.metrics["final_error_px"] < 1.5
    assert result.metrics["true_shape_error_m"] is None  # no grip pose made the target
    # the run ends on the grip pose's shape: its true shape is the grip target's
    final = result.history.true_centerline[-1].reshape(-1, 2)
    assert np.sqrt(np.mean(np.sum((final - by_grip.true_centerline) ** 2, axis=1))) < 0.003


def test_a_bad_target_image_is_named(tmp_path, scenario):
    with pytest.raises(PerceptionError, match="target.png: no such file"):
        target_from_image(scenario, tmp_path / "target.png")
    small = _save(tmp_path / "small.png", np.zeros((240, 320, 3), np.uint8))
    header = r"320 x 240 px .its header., the camera.s frames are 640 x 480"
    with pytest.raises(PerceptionError, match=header):
        target_from_image(scenario, small)
    empty = _save(tmp_path / "empty.png", np.full((480, 640, 3), 200, np.uint8))
    with pytest.raises(PerceptionError, match="empty.png: holds no usable rod"):
        target_from_image(scenario, empty)
    (tmp_path / "text.png").write_text("not a picture")
    with pytest.raises(PerceptionError, match="not an image"):
        target_from_image(scenario, tmp_path / "text.png")


def test_a_photograph_of_another_size_is_refused_from_its_header_before_decoding(tmp_path):
    """The size is read from the file's header (a small PNG can decode to gigabytes)."""
    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.zeros((960, 1280, 3), np.uint8))
    with pytest.raises(PerceptionError, match=r"1280 x 960 px \(its header\), the camera's"):
        target_from_image(load_scenario(), path)


def test_a_decompression_bomb_is_refused_from_its_header_in_one_line(tmp_path, capsys):
    """A 30000 x 30000 PNG header over a few bytes of data: past PIL's own bomb limit
    (which made the header reader give up, and OpenCV decode 5.5 GB), read from its
    header all the same; the command line says one line (no PIL warning, no progress)."""
    import struct
    import zlib

    from drake_rodservo.app.cli import main

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)  # fmt: skip

    path = tmp_path / "bomb.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 30000,
                     30000, 8, 0, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(b"\0" * 30001))
                     + chunk(b"IEND", b""))  # fmt: skip
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"task: {{target_image: {path}}}\n")
    assert main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "30000 x 30000 px (its header)" in err[0], err
