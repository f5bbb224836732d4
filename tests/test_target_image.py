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
