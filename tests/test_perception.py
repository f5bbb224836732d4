"""Centerline extraction on synthetic images drawn from known curves."""

import dataclasses

import numpy as np
import pytest
from synthetic import distance_to_polyline, draw_rod

from drake_rodservo.config.build import perception_params
from drake_rodservo.config.scenario import PerceptionConfig
from drake_rodservo.core.perception import (
    PerceptionError,
    extract_centerline,
    farthest_point_sampling,
)

PARAMS = perception_params(PerceptionConfig())  # the pipeline the servo runs
# The paper's: farthest point sampling of the raw skeleton, no smoothing, raw ends.
PAPER = dataclasses.replace(PARAMS, sampling="fps", smoothing=0.0, refine_ends=False)


def _rms_px(c, true_pts):
    return float(np.sqrt(np.mean(distance_to_polyline(c.points, true_pts) ** 2)))


@pytest.mark.parametrize(
    "case",
    [
        dict(thickness=3),
        dict(thickness=5),
        dict(thickness=9),
        dict(thickness=5, noise=10.0),
        dict(thickness=5, spur=True),
        dict(thickness=5, gap=True),
        dict(thickness=5, specks=300, noise=4.0),
    ],
    ids=["thin", "medium", "thick", "noise", "spur", "gap", "specks"],
)
@pytest.mark.parametrize("params", [PARAMS, PAPER], ids=["servo", "paper"])
def test_centerline_lies_on_the_true_curve_and_starts_at_the_marker(case, params):
    img, true_pts, marker_px = draw_rod(**case)
    c = extract_centerline(img, params)
    assert c.points.shape == (50, 2)
    assert _rms_px(c, true_pts) < 1.0
    # Starts at the marker end and ends at the other end (within the thinning's shrinkage).
    assert np.linalg.norm(c.points[0] - true_pts[0]) < case["thickness"] + 2
    assert np.linalg.norm(c.points[-1] - true_pts[-1]) < case["thickness"] + 2
    np.testing.assert_allclose(c.marker, marker_px, atol=3.0)
    assert c.rho[0] == 0.0 and c.rho[-1] == 1.0 and np.all(np.diff(c.rho) > 0)
    # rho is the arc length: compare with the true curve's normalised arc length.
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(c.points, axis=0), axis=1))]
    np.testing.assert_allclose(c.rho, arc / arc[-1], atol=0.02)


def test_rod_touching_the_border():
    def off_edge(t):
        return np.c_[600 - 640 * t, 200 + 60 * np.sin(3 * t)]

    img, true_pts, _ = draw_rod(curve=off_edge, thickness=5)
    c = extract_centerline(img, PARAMS)
    inside = true_pts[true_pts[:, 0] >= 0]
    assert _rms_px(c, inside) < 1.0
    assert c.points[-1][0] < 3  # the far end is cut by the image border


def test_start_pixel_overrides_the_marker():
    img, true_pts, _ = draw_rod(thickness=5, marker=False)
    c = extract_centerline(img, PARAMS, start=true_pts[-1])
    assert c.marker is None
    assert np.linalg.norm(c.points[0] - true_pts[-1]) < 7


def test_rgba_input_is_accepted():
    img, true_pts, _ = draw_rod(thickness=5)
    rgba = np.dstack([img, np.full(img.shape[:2], 255, np.uint8)])
    np.testing.assert_array_equal(
        extract_centerline(rgba, PARAMS).points, extract_centerline(img, PARAMS).points
    )


def test_farthest_point_sampling_keeps_both_ends_and_spreads():
    path = np.c_[np.arange(200.0), np.zeros(200)]
    idx = farthest_point_sampling(path, 11)
    assert idx[0] == 0 and idx[-1] == 199
    ideal = 199 / 10  # FPS covers within twice the optimal spacing
    assert np.max(np.diff(idx)) <= 2 * ideal and np.min(np.diff(idx)) >= ideal / 2


def test_image_without_a_rod_is_an_error():
    img = np.full((480, 640, 3), 200, np.uint8)
    with pytest.raises(PerceptionError, match="no rod-coloured pixels"):
        extract_centerline(img, PARAMS)


def test_mask_too_small_for_n_points():
    def stub(t):
        return np.c_[300 + 20 * t, 240 + 0 * t]

    img, _, _ = draw_rod(curve=stub, thickness=5)
    with pytest.raises(PerceptionError, match="fewer than num_points"):
        extract_centerline(img, PARAMS)


@pytest.mark.parametrize(
    "image, match",
    [
        (np.zeros((480, 640, 3), np.float32), "dtype uint8"),
        (np.zeros((480, 640), np.uint8), "shape"),
        (np.zeros((480, 640, 2), np.uint8), "shape"),
        ([[1, 2, 3]], "numpy array"),
    ],
)
def test_bad_images_are_named(image, match):
    with pytest.raises(PerceptionError, match=match):
        extract_centerline(image, PARAMS)


def test_bad_parameters():
    with pytest.raises(PerceptionError, match="num_points"):
        dataclasses.replace(PARAMS, num_points=2)
    with pytest.raises(PerceptionError, match="max_gap"):
        dataclasses.replace(PARAMS, max_gap=1.0)


def test_a_frame_full_of_rod_colour_is_refused():
    img = np.empty((480, 640, 3), np.uint8)
    img[:] = (25, 75, 240)
    with pytest.raises(PerceptionError, match="rod-coloured: that is not a rod"):
        extract_centerline(img, PARAMS)


def test_a_closed_ring_is_refused():
    def ring(t):
        return np.c_[320 + 150 * np.cos(2 * np.pi * t), 240 + 150 * np.sin(2 * np.pi * t)]

    img, _, _ = draw_rod(curve=ring, thickness=5, marker=False)
    with pytest.raises(PerceptionError, match="closed curve"):
        extract_centerline(img, PARAMS)


def test_two_blobs_of_similar_size_are_refused_even_with_the_marker_on_one():
    img, _, _ = draw_rod(thickness=5)
    import cv2

    cv2.line(img, (100, 420), (400, 440), (25, 75, 240), 5)  # a second, similar rod
    with pytest.raises(PerceptionError, match="several rod-coloured blobs"):
        extract_centerline(img, PARAMS)


def test_specks_are_dropped_and_counted():
    img, true_pts, _ = draw_rod(thickness=5)
    img[10:14, 10:14] = (25, 75, 240)  # a 16 px speck
    c = extract_centerline(img, PARAMS)
    assert 0 < c.dropped_px <= 16  # the opening trims its corners first
    assert _rms_px(c, true_pts) < 1.0


def test_a_huge_image_is_refused_by_its_size():
    img = np.zeros((5000, 4000, 3), np.uint8)
    with pytest.raises(PerceptionError, match="20.0 megapixels"):
        extract_centerline(img, PARAMS)


def test_the_skeleton_of_the_masks_bounding_box_is_the_whole_masks():
    """_skeleton_graph thins only the mask's bounding box: the same pixels, also for masks
    that touch the image border (whose pixels the thinning keeps)."""
    import cv2

    from drake_rodservo.core.perception import _skeleton_graph

    rng = np.random.default_rng(3)
    for _ in range(200):
        h, w = rng.integers(12, 90, 2)
        mask = np.zeros((h, w), np.uint8)
        corners = rng.random((4, 2)) * [1.3 * w, 1.3 * h] - [0.15 * w, 0.15 * h]
        cv2.polylines(mask, [corners.astype(np.int32)], False, 255, int(rng.integers(1, 8)))
        rows, cols = np.nonzero(cv2.ximgproc.thinning(mask))
        if len(rows) < 2:
            continue
        try:
            pixels, _, _ = _skeleton_graph(mask, 1.5)
        except PerceptionError:  # a ring: no ends
            continue
        np.testing.assert_array_equal(pixels, np.c_[cols, rows])


def test_skeleton_pixels_are_opencvs_thinning():
    """skeleton_pixels (Zhang-Suen on the mask's pixels only) keeps exactly the pixels that
    cv2.ximgproc.thinning keeps: on drawn rods of every width, on speckled and blobby
    masks (spurs, holes, touching borders), and on masks that are not 0/255 (OpenCV
    rounds mask / 255: 127 is off, 128 on)."""
    import cv2

    from drake_rodservo.core.perception import skeleton_pixels

    rng = np.random.default_rng(11)
    masks = []
    for width in (1, 2, 3, 5, 8, 13):
        image, _, _ = draw_rod(thickness=width)
        # the rod's pixels (blue, not the near-white background: a blue channel over 200
        # alone took the background, and thinned the whole frame, 3 s a mask)
        rod = (image[:, :, 2] > 200) & (image[:, :, 0] < 100)
        masks.append(np.where(rod, 255, 0).astype(np.uint8))
    for k in range(300):
        h, w = rng.integers(3, 70, 2)
        mask = (rng.random((h, w)) < rng.uniform(0.2, 0.95)).astype(np.uint8) * 255
        if k % 3 == 0:
            mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
        masks.append(mask)
    masks.append(rng.choice(np.array([0, 100, 127, 128, 200, 255], np.uint8), (40, 50)))
    assert all(0 < np.count_nonzero(m) < 0.2 * m.size for m in masks[:6])  # rods, not frames
    for mask in masks:
        rows, cols = np.nonzero(cv2.ximgproc.thinning(mask))
        np.testing.assert_array_equal(skeleton_pixels(mask), np.c_[cols, rows])
