"""Synthetic camera images of a rod drawn along a known curve (for perception tests)."""

import cv2
import numpy as np

BACKGROUND = (230, 230, 225)
ROD = (25, 75, 240)
MARKER = (230, 15, 15)


def wave(t: np.ndarray) -> np.ndarray:
    """A smooth S-like test curve (pixels) for t in [0, 1], t = 0 at the marker end."""
    return np.c_[520 - 400 * t, 240 + 90 * np.sin(2 * np.pi * 0.8 * t) - 40 * t]


def draw_rod(
    curve=wave,
    thickness=5,
    size=(480, 640),
    noise=0.0,
    marker=True,
    spur=False,
    gap=False,
    specks=0,
    rng=None,
    samples=400,
    color=ROD,
):
    """An RGB uint8 image of a rod along curve(t), its true points, and the marker pixel."""
    rng = rng or np.random.default_rng(0)
    img = np.empty(size + (3,), np.uint8)
    img[:] = BACKGROUND
    t = np.linspace(0, 1, samples)
    pts = curve(t)
    shift = 4  # sub-pixel drawing
    cv2.polylines(
        img,
        [np.round(pts * 2**shift).astype(np.int32)],
        False,
        color,
        thickness,
        cv2.LINE_AA,
        shift,
    )
    if spur:
        mid = pts[samples // 2]
        tangent = pts[samples // 2 + 1] - pts[samples // 2 - 1]
        normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
        tip = mid + 10 * normal
        cv2.line(img, tuple(np.round(mid).astype(int)), tuple(np.round(tip).astype(int)), color, 3)
    if gap:
        mid = pts[samples // 3]
        tangent = pts[samples // 3 + 1] - pts[samples // 3 - 1]
        tangent /= np.linalg.norm(tangent)
        normal = np.array([-tangent[1], tangent[0]])
        a, b = mid + 6 * normal, mid - 6 * normal
        cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), BACKGROUND, 1)
    marker_px = None
    if marker:
        direction = pts[0] - pts[3]
        marker_px = pts[0] + 18 * direction / np.linalg.norm(direction)
        cv2.circle(img, tuple(np.round(marker_px).astype(int)), 7, MARKER, -1)
    for _ in range(specks):
        u, v = rng.integers(0, size[1]), rng.integers(0, size[0])
        img[v, u] = color
    if noise > 0:
        img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img, pts, marker_px


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest segment of a dense polyline."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    out = []
    for p in points:
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        out.append(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
    return np.array(out)
