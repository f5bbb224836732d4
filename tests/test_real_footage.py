"""Perception on real footage (tests/data/real): the colour learner seeded on a real
rope's body and on its shaded edge, and the centerline from there, against a reference
that shares no code with the perception (a fixed HSV threshold of the dark blue rope,
OpenCV's thinning). Measured before the fix of the path's start: from a seed on the body
the curve covered 51-90 % of the rope (549-974 px of about 1075), and was valid."""

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario, perception_params
from drake_rodservo.core.perception import extract_centerline, rod_colors

ROPE = Path(__file__).parent / "data" / "real" / "trackdlo_rope.png"


@pytest.fixture(scope="module")
def rope():
    return rope_reference()


def rope_reference():
    """(rgb, reference mask, reference skeleton length px, seeds by kind)."""
    rgb = cv2.cvtColor(cv2.imread(str(ROPE)), cv2.COLOR_BGR2RGB)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    ref = ((h > 95) & (h < 130) & (s > 90) & (v < 160)).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(ref)
    ref = (labels == 1 + np.argmax(stats[1:, cv2.CC_STAT_AREA])).astype(np.uint8)
    skeleton = cv2.ximgproc.thinning(ref * 255) > 0
    vs, us = np.nonzero(skeleton)
    pick = np.random.default_rng(0).choice(len(us), 10, replace=False)
    body = [(int(us[i]), int(vs[i])) for i in pick]
    # the edge: from each body seed across the rope (perpendicular to the skeleton's local
    # direction) to its last pixel inside the reference mask, the shaded rim
    edge = []
    for u, v in body:
        near = np.hypot(us - u, vs - v) < 6
        direction = np.linalg.svd(np.c_[us[near] - u, vs[near] - v] - 0.0)[2][0]
        across = np.array([-direction[1], direction[0]])
        t = 0
        while ref[int(round(v + across[1] * (t + 1))), int(round(u + across[0] * (t + 1)))]:
            t += 1
        edge.append((int(round(u + across[0] * t)), int(round(v + across[1] * t))))
    return rgb, ref > 0, int(skeleton.sum()), {"body": body, "edge": edge}


@pytest.mark.parametrize("kind", ["body", "edge"])
def test_a_seed_on_a_real_ropes_body_or_edge_finds_the_whole_rope(rope, kind):
    rgb, ref, ref_length, seeds = rope
    params = perception_params(load_scenario().perception)
    for seed in seeds[kind]:
        colors = rod_colors(rgb, seed)
        learned = dataclasses.replace(params, rod_hsv_lower=tuple(colors.lower),
                                      rod_hsv_upper=tuple(colors.upper))  # fmt: skip
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        mask = cv2.inRange(hsv, np.array(colors.lower), np.array(colors.upper)) > 0
        iou = (mask & ref).sum() / (mask | ref).sum()
        assert iou > 0.8, (seed, iou)  # the learned range is the rope's, not the table's
        c = extract_centerline(rgb, learned, start=seed)
        # the whole rope, end to end (the reference's pixel count: within 6 %)
        assert 0.94 * ref_length < c.length_px < 1.06 * ref_length, (seed, c.length_px)
        near, far = (np.linalg.norm(np.asarray(c.path[i]) - seed) for i in (0, -1))
        assert near <= far + 20.0  # from the end nearer the seed (a tie within 20 px either)


if __name__ == "__main__":  # the table of docs/RESULTS.md: python tests/test_real_footage.py
    rgb, ref, ref_length, seeds = rope_reference()
    params = perception_params(load_scenario().perception)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    print(f"reference: {ref.sum()} px of rope, skeleton {ref_length} px")
    print("| seed | (u, v) | learned mask IoU | curve px | of the reference |")
    print("|---|---|---|---|---|")
    for kind, points in seeds.items():
        for seed in points:
            colors = rod_colors(rgb, seed)
            mask = cv2.inRange(hsv, np.array(colors.lower), np.array(colors.upper)) > 0
            learned = dataclasses.replace(params, rod_hsv_lower=tuple(colors.lower),
                                          rod_hsv_upper=tuple(colors.upper))  # fmt: skip
            c = extract_centerline(rgb, learned, start=seed)
            iou = (mask & ref).sum() / (mask | ref).sum()
            print(f"| {kind} | {seed} | {iou:.2f} | {c.length_px:.0f} | "
                  f"{c.length_px / ref_length:.2f} |")  # fmt: skip


def test_a_seed_whose_colours_join_another_object_is_called_ambiguous():
    """A box of nearly the rod's colour touching the rod: the colours learned at a seed on
    the rod join the box (far more than the seed's region grew), and the seed is refused
    as ambiguous rather than a curve along the box called valid."""
    from synthetic import ROD, draw_rod

    from drake_rodservo.core.perception import PerceptionError

    rgb, points, _ = draw_rod(thickness=7, marker=False, rng=np.random.default_rng(4))
    u, v = (int(x) for x in points[len(points) // 2])
    shade = tuple(int(min(c * 0.8, 255)) for c in ROD)  # the rod's hue, a little darker
    cv2.rectangle(rgb, (u, v + 3), (u + 160, v + 120), shade, -1)  # touching the rod
    seed = tuple(int(x) for x in points[len(points) // 4])
    with pytest.raises(PerceptionError, match="ambiguous: the colours learned there make a blob"):
        rod_colors(rgb, seed)
    alone = draw_rod(thickness=7, marker=False, rng=np.random.default_rng(4))[0]
    rod_colors(alone, seed)  # the same rod without the box: learned
