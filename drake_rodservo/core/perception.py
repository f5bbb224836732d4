"""Image -> ordered rod centerline (Section IV-A), plain OpenCV / numpy / scipy.

Steps: colour threshold in HSV; region of interest found on a 1/4-scale mask so the
full-resolution work covers only the rod's bounding box; morphological opening; the
largest blob; thinning (Zhang-Suen, as the paper: ``cv2.ximgproc.thinning``'s result,
computed on the rod's pixels only, ``skeleton_pixels``); the skeleton's pixels
become a graph (neighbours within ``max_gap`` pixels, which bridges one-pixel gaps) and the
geodesic path from the skeleton end nearest the gripper's marker to the farthest pixel is
the rod (spurs drop out); N points are taken on that path, ordered from the marker end,
by farthest point sampling (the paper) or at equal arc length after optional end
refinement and smoothing (``PerceptionParams``); rho_i is the path's arc length at point
i over its total length.
Pixel coordinates are (u, v) = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree


class PerceptionError(ValueError):
    """The image holds no usable rod (or marker); the message says what was missing."""


@dataclass(frozen=True, kw_only=True)
class PerceptionParams:
    """Settings of the extraction; the scenario's ``perception`` section documents each."""

    num_points: int
    rod_hsv_lower: tuple[int, int, int]
    rod_hsv_upper: tuple[int, int, int]
    marker_hsv_lower: tuple[int, int, int]
    marker_hsv_upper: tuple[int, int, int]
    opening_kernel: int
    max_gap: float
    """Skeleton pixels nearer than this (px) are neighbours; 2.9 bridges a 1 px gap."""
    roi_margin: int
    sampling: str
    """fps: farthest point sampling of skeleton pixels (the paper); uniform: N points at
    equal arc length along the smoothed path (far less frame-to-frame jitter)."""
    smoothing: float
    """Gaussian smoothing (px) of the ordered path before sampling; 0 keeps raw pixels."""
    refine_ends: bool
    """Extend the path ends to the rod's ends estimated from the mask area (sub-pixel)."""
    max_gap_fraction: float = 0.4
    """The widest hidden stretch allowed (a gap between pieces, or a hidden end), as a
    fraction of the rod's length."""
    min_visible_fraction: float = 0.5
    """Less of the rod in view than this: no usable rod."""
    prior_std_px: float = 3.0
    """Standard deviation (px) of the predicted curve used as the prior of a partial view."""
    point_std_px: float = 0.5
    """Standard deviation (px) of a visible centerline point."""
    closing_kernel: int = 1
    """Side (px) of a morphological closing before the opening (1: none): fills a
    highlight's streak that falls outside the thresholds (``rod_colors`` suggests 5)."""

    def __post_init__(self):
        if self.max_gap < 1.5:
            raise PerceptionError(
                f"max_gap: must be >= 1.5 px (8-connectivity), got {self.max_gap}"
            )
        if self.num_points < 3:
            raise PerceptionError(f"num_points: must be >= 3, got {self.num_points}")
        if self.sampling not in ("fps", "uniform"):
            raise PerceptionError(f"sampling: must be fps or uniform, got {self.sampling!r}")
        if self.smoothing < 0:
            raise PerceptionError(f"smoothing: must be >= 0, got {self.smoothing}")
        if self.opening_kernel < 1:
            raise PerceptionError(f"opening_kernel: must be >= 1, got {self.opening_kernel}")


@dataclass(frozen=True)
class Centerline:
    points: np.ndarray  # (N, 2) pixels (u, v), first point at the marker end
    rho: np.ndarray  # (N,) normalised arc length, rho_0 = 0, rho_N = 1
    marker: np.ndarray | None  # (2,) marker centroid (u, v), or None when not found
    path: np.ndarray  # (M, 2) the full ordered skeleton path (pixels; of a partial view:
    # its visible pieces, in order)
    dropped_px: int = 0  # rod-coloured pixels left out: specks, small blobs off the rod
    visible_fraction: float = 1.0  # length of rod in view / the rod's length
    pieces: int = 1  # visible pieces of the rod
    guided: bool = False  # a partial view placed along the guide (the previous shape)
    weights: np.ndarray | None = None  # (N,) fit weight per point: 1 seen, less if bridged
    coverage_known: bool = True  # the rod's length was known (a guide or a given length),
    # so visible_fraction measures the rod; else it is of the curve found, not of the rod
    length_px: float = 0.0  # length (px) of the rod seen (its visible pieces)

    @property
    def partial(self) -> bool:
        """Part of the rod is hidden (or it was seen in pieces): rho comes from the guide,
        or, without one, from bridging the gaps (see extract_centerline)."""
        return self.pieces > 1 or self.visible_fraction < 1.0

    @property
    def flat(self) -> np.ndarray:
        """The centerline as eq. (1): [u_1, v_1, ..., u_N, v_N]."""
        return self.points.reshape(-1)


def rgb_frame(image) -> np.ndarray:
    """The RGB array of a camera frame (an ImageRgba8U, or anything with ``data``, or an
    RGB(A) array); a station's ``color_image`` already is the frame as the camera
    delivers it (noise included)."""
    data = np.asarray(image.data if hasattr(image, "data") else image)
    return cv2.cvtColor(data, cv2.COLOR_RGBA2RGB) if data.shape[-1] == 4 else data


def as_rgb(image: np.ndarray) -> np.ndarray:
    """Validate an (H, W, 3 or 4) uint8 RGB(A) image and return its RGB view."""
    return as_pixels(image)[:, :, :3]


def as_pixels(image: np.ndarray) -> np.ndarray:
    """Validate an (H, W, 3 or 4) uint8 RGB(A) image and return it as it is (RGBA kept:
    OpenCV converts its colour without the copy an RGB view of it would cost)."""
    if not isinstance(image, np.ndarray):
        raise PerceptionError(f"image: expected a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise PerceptionError(f"image: expected dtype uint8, got {image.dtype}")
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise PerceptionError(f"image: expected shape (H, W, 3) or (H, W, 4), got {image.shape}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise PerceptionError(f"image: too small, {image.shape}")
    h, w = image.shape[:2]
    if h * w > MAX_PIXELS:
        raise PerceptionError(
            f"image: {w} x {h} is {h * w / 1e6:.1f} megapixels, more than the "
            f"{MAX_PIXELS / 1e6:.0f} allowed; downscale it first"
        )
    return image


def _in_range(hsv: np.ndarray, lower, upper) -> np.ndarray:
    """The pixels within [lower, upper] in H, S and V; a hue range whose lower bound is
    above its upper one wraps through 0 = 180 (red): [lower, 180] or [0, upper]."""
    if lower[0] <= upper[0]:
        return cv2.inRange(hsv, np.array(lower, np.uint8), np.array(upper, np.uint8))
    high = cv2.inRange(hsv, np.array(lower, np.uint8), np.array([180, *upper[1:]], np.uint8))
    low = cv2.inRange(hsv, np.array([0, *lower[1:]], np.uint8), np.array(upper, np.uint8))
    return cv2.bitwise_or(high, low)


def hsv_inside(hsv, lower, upper) -> bool:
    """One HSV colour within [lower, upper] (a hue range may wrap, as in _in_range)."""
    h, s, v = (int(x) for x in hsv)
    hue = lower[0] <= h <= upper[0] if lower[0] <= upper[0] else (h >= lower[0] or h <= upper[0])
    return hue and lower[1] <= s <= upper[1] and lower[2] <= v <= upper[2]


def _hsv(pixels: np.ndarray) -> np.ndarray:
    """HSV of RGB or RGBA pixels (alpha ignored); a window of an image is read in place."""
    if pixels.strides[-1] != 1 or pixels.strides[-2] != pixels.shape[-1]:
        pixels = np.ascontiguousarray(pixels)  # an RGB view of RGBA, or a strided view
    return cv2.cvtColor(pixels, cv2.COLOR_RGB2HSV)


def _coarse_hsv(pixels: np.ndarray) -> np.ndarray:
    """HSV of every COARSE-th pixel of each COARSE-th row. RGBA pixels are gathered as one
    32-bit word each (a tenth of the cost of gathering their three colour bytes)."""
    if pixels.shape[2] == 4 and pixels.strides[1:] == (4, 1) and pixels.strides[0] % 4 == 0:
        words = pixels.view(np.uint32)[::COARSE, ::COARSE]
        return cv2.cvtColor(words.copy().view(np.uint8), cv2.COLOR_RGB2HSV)
    return _hsv(pixels[::COARSE, ::COARSE])


COARSE = 4  # the region of interest and the marker are found on a 1/4-scale image
MAX_PIXELS = 16_000_000  # larger images are refused (time and memory stay bounded)
MAX_MASK_FRACTION = 0.35  # a rod covers far less of a frame; more is a threshold gone wrong
SIMILAR_BLOB = 0.3  # a blob off the rod this large, relative to the rod's, is ambiguous


def find_marker(
    rgb: np.ndarray, coarse_hsv: np.ndarray, params: PerceptionParams
) -> tuple[np.ndarray | None, float]:
    """Centroid (u, v) of the red fiducial marker (None if there is none) and its radius
    (px, from its area; 0 if none): the largest of ``marker_candidates``."""
    candidates = marker_candidates(rgb, coarse_hsv, params)
    return candidates[0] if candidates else (None, 0.0)


MARKER_MIN_RADIUS = 2.0  # px: smaller marker-coloured specks are no marker
MARKER_MAX_RADIUS_FRACTION = 0.05  # of the image's smaller side
MARKER_MIN_FILL = 0.45  # area over bounding-box area: a disc or square fills 0.79 or 1
MARKER_MAX_ASPECT = 2.5  # bounding-box sides: a cable of the marker's colour is longer


def marker_candidates(
    rgb: np.ndarray, coarse_hsv: np.ndarray, params: PerceptionParams
) -> list[tuple[np.ndarray, float]]:
    """Blobs of the marker's colour that look like a marker: compact (they fill their
    bounding box, which is not elongated) and of a marker's size; as (centroid, radius),
    largest first. Found on the 1/4-scale image, then measured at full scale in a window
    around each. Anything else of the marker's colour (a red cable, an orange one) is not
    a marker."""
    mask = _in_range(coarse_hsv, params.marker_hsv_lower, params.marker_hsv_upper)
    count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    max_radius = MARKER_MAX_RADIUS_FRACTION * min(rgb.shape[:2])
    found = []
    for x, y, w, h, _ in stats[1:count]:
        if max(w, h) * COARSE > 2 * max_radius + 2 * COARSE:
            continue  # far too large at the coarse scale already
        m = COARSE + params.roi_margin
        u0, v0 = max(COARSE * x - m, 0), max(COARSE * y - m, 0)
        window = rgb[v0 : COARSE * (y + h) + m, u0 : COARSE * (x + w) + m]
        fine = _in_range(_hsv(window), params.marker_hsv_lower, params.marker_hsv_upper)
        n, _, fstats, fcentroids = cv2.connectedComponentsWithStats(fine, connectivity=8)
        if n < 2:
            continue
        i = 1 + int(np.argmax(fstats[1:, cv2.CC_STAT_AREA]))
        fx, fy, fw, fh, area = fstats[i]
        radius = float(np.sqrt(area / np.pi))
        fill = area / float(fw * fh)
        aspect = max(fw, fh) / max(min(fw, fh), 1)
        if (
            MARKER_MIN_RADIUS <= radius <= max_radius
            and fill >= MARKER_MIN_FILL
            and (aspect <= MARKER_MAX_ASPECT)
        ):
            found.append((np.array([u0, v0], dtype=float) + fcentroids[i], radius))
    return sorted(found, key=lambda c: -c[1])


@dataclass(frozen=True)
class RodMask:
    mask: np.ndarray  # uint8 mask (255 = rod) of the blobs kept, over the region of interest
    offset: np.ndarray  # (u0, v0) of the region in the image
    labels: np.ndarray  # connected-component labels over the region
    kept: np.ndarray  # labels of the blobs kept
    areas: np.ndarray  # area (px) of every label (index 0: background)
    dropped_px: int  # rod-coloured pixels in blobs too small to keep


def rod_mask(rgb: np.ndarray, coarse_hsv: np.ndarray, params: PerceptionParams) -> RodMask:
    """Binary rod mask over the rod's region of interest, its blobs and what was dropped."""
    coarse = _in_range(coarse_hsv, params.rod_hsv_lower, params.rod_hsv_upper)
    found = cv2.countNonZero(coarse)
    if not found:
        raise PerceptionError("no rod-coloured pixels in the image (check the HSV thresholds)")
    fraction = found / coarse.size
    if fraction > MAX_MASK_FRACTION:
        raise PerceptionError(
            f"{100 * fraction:.0f} % of the image is rod-coloured: that is not a rod (check the "
            "HSV thresholds, or other objects of the rod's colour in view, such as a rendered "
            "robot arm)"
        )
    x, y, w, h = cv2.boundingRect(coarse)  # of the rod-coloured pixels
    m = params.roi_margin
    v0, v1 = max(COARSE * y - m, 0), min(COARSE * (y + h - 1) + m, rgb.shape[0])
    u0, u1 = max(COARSE * x - m, 0), min(COARSE * (x + w - 1) + m, rgb.shape[1])
    mask = _in_range(_hsv(rgb[v0:v1, u0:u1]), params.rod_hsv_lower, params.rod_hsv_upper)
    if params.closing_kernel > 1:  # fill a highlight's streak before specks are removed
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (params.closing_kernel,) * 2)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    k = params.opening_kernel
    if k > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    count, labels = cv2.connectedComponents(mask, connectivity=8)  # stats: 6x the cost
    if count < 2:
        raise PerceptionError("the rod mask is empty after the morphological opening")
    # Keep the largest blob and those nearly as large (a rod cut by a small gap).
    areas = np.bincount(labels.reshape(-1), minlength=count)
    areas[0] = 0
    kept = np.nonzero(areas >= 0.05 * areas.max())[0]
    kept = kept[kept > 0]
    dropped = int(areas[1:].sum() - areas[kept].sum())
    if len(kept) < count - 1:  # else every blob is kept: the mask as it is
        keep = np.zeros(count, np.uint8)
        keep[kept] = 255
        mask = keep[labels]
    return RodMask(mask, np.array([u0, v0], float), labels, kept, areas, dropped)


def _zhang_suen_tables() -> tuple[np.ndarray, np.ndarray]:
    """Zhang-Suen's deletion rule for each 8-neighbourhood (code: bit k set when neighbour
    P(k+2) is on, P2 = north, then clockwise), for its first and its second sub-iteration:
    one 0 -> 1 transition around the pixel, 2 to 6 neighbours on, and P2 P4 P6 = P4 P6 P8 =
    0 (first) or P2 P4 P8 = P2 P6 P8 = 0 (second)."""
    code = np.arange(256)
    p2, p3, p4, p5, p6, p7, p8, p9 = ((code >> k) & 1 for k in range(8))
    ring = (p2, p3, p4, p5, p6, p7, p8, p9, p2)
    transitions = sum((a == 0) & (b == 1) for a, b in zip(ring[:-1], ring[1:], strict=True))
    on = p2 + p3 + p4 + p5 + p6 + p7 + p8 + p9
    base = (transitions == 1) & (on >= 2) & (on <= 6)
    first = base & (p2 * p4 * p6 == 0) & (p4 * p6 * p8 == 0)
    second = base & (p2 * p4 * p8 == 0) & (p2 * p6 * p8 == 0)
    return first, second


_THINNING_TABLES = _zhang_suen_tables()
_NEIGHBOURS = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))  # P2..P9
_NEIGHBOUR_BITS = (1 << np.arange(8)).astype(np.int32)


def skeleton_pixels(mask: np.ndarray) -> np.ndarray:
    """The pixels (K, 2; u, v, row-major order) that ``cv2.ximgproc.thinning(mask)`` keeps
    (Zhang-Suen, the paper's thinning; the default THINNING_ZHANGSUEN), computed on the
    mask's pixels only: each sub-iteration tests the pixels still on, in parallel, with
    the rule as a lookup table of their 8-neighbourhood, until a pass removes none. The
    image's border pixels are never removed, as in OpenCV. OpenCV passes over every pixel
    of the image each sub-iteration, and a rod's box is mostly background (the default
    rod's: 1500 of 36 000 pixels; 0.26 ms here against OpenCV's 0.41 at best, 0.39
    against 0.80 typically). Tests check that both give the same skeleton."""
    on = (np.asarray(mask) >= 128).astype(np.uint8)  # OpenCV's mask / 255, rounded
    h, w = on.shape
    flat = on.reshape(-1)
    candidates = np.flatnonzero(flat)  # the interior pixels on, row-major
    rows, cols = np.divmod(candidates, w)
    candidates = candidates[(rows > 0) & (rows < h - 1) & (cols > 0) & (cols < w - 1)]
    steps = np.array([dv * w + du for dv, du in _NEIGHBOURS])
    while len(candidates):
        removed = False
        for table in _THINNING_TABLES:
            codes = flat[candidates[:, None] + steps] @ _NEIGHBOUR_BITS
            gone = candidates[table[codes]]
            if len(gone):
                flat[gone] = 0
                candidates = candidates[flat[candidates] == 1]
                removed = True
        if not removed:
            break
    kept = np.flatnonzero(flat)
    return np.column_stack((kept % w, kept // w))


def _skeleton_graph(mask: np.ndarray, max_gap: float):
    """The skeleton's pixels (K, 2), their KD-tree and the graph joining pixels nearer than
    max_gap (edge weight: distance)."""
    # Thin the mask's bounding box with a 1-pixel border: the same skeleton (the thinning
    # is local and never removes the image's border pixels), on fewer pixels.
    x, y, w, h = cv2.boundingRect(mask)
    x0, y0 = max(x - 1, 0), max(y - 1, 0)
    box = np.s_[y0 : min(y + h + 1, mask.shape[0]), x0 : min(x + w + 1, mask.shape[1])]
    skeleton = skeleton_pixels(mask[box])  # (K, 2) u, v; row-major
    if len(skeleton) < 2:
        raise PerceptionError("the rod skeleton has fewer than 2 pixels")
    pixels = (skeleton + (x0, y0)).astype(float)
    tree = cKDTree(pixels)
    pairs = tree.query_pairs(max_gap, output_type="ndarray")  # max_gap >= 1.5
    weights = np.linalg.norm(pixels[pairs[:, 0]] - pixels[pairs[:, 1]], axis=1)
    # 8-connected neighbours: pairs at most 1.5 px apart (1 or sqrt 2 on the pixel grid)
    neighbours = np.bincount(pairs[weights <= 1.5].ravel(), minlength=len(pixels))
    if not np.any(neighbours <= 1):
        raise PerceptionError(
            "the rod's skeleton is a closed curve without ends (a ring?): no end to start from"
        )
    n = len(pixels)
    graph = coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    return pixels, tree, graph


def _farthest(graph, i: int) -> tuple[int, float, np.ndarray]:
    """The pixel of i's piece geodesically farthest from i, its distance (px), and the
    shortest paths' predecessors from i."""
    dist, pred = dijkstra(graph, directed=False, indices=i, return_predecessors=True)
    far = int(np.argmax(np.where(np.isfinite(dist), dist, -1)))
    return far, float(dist[far]), pred


def _walk(pixels: np.ndarray, pred: np.ndarray, start: int, end: int) -> np.ndarray:
    """The pixels of the shortest path from start to end (`pred`: predecessors from start)."""
    order = [end]
    while order[-1] != start:
        order.append(int(pred[order[-1]]))
    return pixels[order[::-1]]


def _geodesic(graph, pixels: np.ndarray, end_a: int | None, seed: int) -> np.ndarray:
    """The longest geodesic path (pixels) of seed's connected piece, from end_a when given
    (else from one end of a double sweep) to the pixel farthest from it."""
    if end_a is None:
        end_a, _, _ = _farthest(graph, seed)
    end_b, _, pred = _farthest(graph, end_a)
    return _walk(pixels, pred, end_a, end_b)


INSIDE_SLACK_PX = 10.0  # a path from the anchor this much shorter than the longest: inside
INSIDE_SLACK_FRACTION = 0.03  # ... or this fraction of the longest, whichever is more


def _from_the_end_nearest(graph, pixels: np.ndarray, anchor_index: int, anchor) -> np.ndarray:
    """The rod's path from its end nearest the anchor: the longest path from the anchor's
    skeleton pixel where that pixel is at an end (the held end's marker, a start pixel at
    the rod's end); where it lies inside the rod (a lab's click on the rod's body: measured
    on a real rope's photograph, the path from there covered 51-90 % of it), the piece's
    longest path, from its end nearer the anchor."""
    # one sweep from the anchor gives both the path from it and one end of the longest
    # path (the double sweep's first half); a second from that end, the longest
    end, length, pred = _farthest(graph, anchor_index)
    other, whole, pred_end = _farthest(graph, end)
    if length >= whole - max(INSIDE_SLACK_PX, INSIDE_SLACK_FRACTION * whole):
        return _walk(pixels, pred, anchor_index, end)
    longest = _walk(pixels, pred_end, end, other)
    first, last = (np.linalg.norm(longest[i] - anchor) for i in (0, -1))
    return longest if first <= last else longest[::-1]


def _pieces(pixels: np.ndarray, graph, min_pixels: int = 8) -> list[np.ndarray]:
    """The longest geodesic path of each connected piece of the skeleton graph."""
    count, labels = connected_components(graph, directed=False)
    if count == 1:
        return [_geodesic(graph, pixels, None, 0)]
    sizes = np.bincount(labels, minlength=count)
    pieces = [
        _geodesic(graph, pixels, None, int(np.flatnonzero(labels == c)[0]))
        for c in np.argsort(-sizes)
        if sizes[c] >= min_pixels
    ]
    return pieces or [pixels[:1]]


def _arc(path: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.concatenate(([0.0], np.cumsum(steps)))


def farthest_point_sampling(path: np.ndarray, count: int) -> np.ndarray:
    """Indices (sorted) of `count` path points chosen by FPS, seeded with both path ends."""
    chosen = [0, len(path) - 1]
    d = np.minimum(np.linalg.norm(path - path[0], axis=1), np.linalg.norm(path - path[-1], axis=1))
    for _ in range(count - 2):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(path - path[i], axis=1))
    return np.sort(np.array(chosen))


FULL_VIEW = 0.95  # one piece at least this long, relative to the guide, is the whole rod
GUIDE_DISTANCE_PX = 20.0  # a piece farther than this from the guide (median) is not the rod
BRIDGE_WEIGHT = 0.1  # fit weight of a bridged (assumed, not seen) point
BRIDGE_COS = 0.5  # a bridge leaves and enters its pieces within 60 degrees of their tangents
END_ANCHOR = 0.03  # a piece ending this near (x the rod's length) an end of the guide ends
# at the rod's end there: rho 0 or 1 exactly (else a hidden length error would drift)
OVERLAP = 0.05  # pieces overlapping along the guide by more than this (rho) are refused
HELD_END_GAP = 5.0  # without a guide, a marker this far (x its radius) from the rod's
# nearest end means the held end is hidden (it sits 2.5-3.5 radii beyond the end)


def extract_centerline(
    image: np.ndarray,
    params: PerceptionParams,
    start: np.ndarray | None = None,
    guide: np.ndarray | None = None,
    length: float | None = None,
) -> Centerline:
    """Ordered centerline of the rod in an RGB(A) image.

    The first point is the skeleton end nearest `start` (pixels), or nearest the red marker
    when `start` is None, or, with the marker hidden, nearest the guide's start. Raises
    PerceptionError when the image holds no usable rod, or none of the three is known.

    Partial views (an occluder or the arm hides part of the rod): `guide` is the previous
    frame's shape moved by the commanded motion, a dense curve (K, 2) from the held end
    (rho 0) to the clamp end (rho 1). Each visible piece is placed along it: oriented by
    where its pixels project on the guide, and starting at rho 0 if it starts at the
    guide's start (within 3 % of the length), ending at rho 1 if it ends at the guide's
    end, else offset so that its own arc length best matches the projections; so a
    piece's rho is measured along the rod, a gap is not a kink, and a hidden end is seen
    as hidden. Without a guide (a first frame), pieces
    are chained from the marker end by smooth continuation, the gaps bridged by a cubic
    Hermite curve along the pieces' end tangents (its points get a low fit weight), and the
    result says it was not guided. A stretch wider than max_gap_fraction of the rod, or a
    visible fraction below min_visible_fraction, is no usable rod.

    `length` (px): the rod's length in the image, if known (the servo passes the target
    curve's: the rod is inextensible and moves in a plane facing the camera). rho is
    measured over it; without it, over the guide's own length, which would let a
    completion's error in the hidden length feed back into the next frame's rho.
    """
    rgb = as_pixels(image)
    coarse_hsv = _coarse_hsv(rgb)
    rm = rod_mask(rgb, coarse_hsv, params)
    mask, offset = rm.mask, rm.offset
    pixels, tree, graph = _skeleton_graph(mask, params.max_gap)
    marker, marker_radius = None, 0.0  # with a start pixel the marker is never looked for
    if start is None:
        candidates = marker_candidates(rgb, coarse_hsv, params)
        if candidates:  # the one nearest the rod (a marker sits beside the held end)
            marker, marker_radius = min(
                candidates, key=lambda c: tree.query(c[0] - offset)[0] / max(c[1], 1.0)
            )
    anchor = np.asarray(start, dtype=float) if start is not None else marker
    if anchor is None and guide is not None:
        anchor = np.asarray(guide, dtype=float)[0]  # the marker is hidden: the predicted end
    local_anchor = None if anchor is None else anchor - offset
    guide = None if guide is None else np.asarray(guide, dtype=float)
    if guide is not None and length is None:
        length = float(_arc(guide)[-1])
    # One blob kept gives one connected skeleton (8-connected thinning, max_gap >= 1.5).
    one_piece = len(rm.kept) == 1 or connected_components(graph, directed=False)[0] == 1
    path = None  # the whole-view path, from the end nearest the anchor
    if one_piece and local_anchor is not None:
        # From the end nearest the anchor; also the one piece of a view.
        path = _from_the_end_nearest(graph, pixels, int(tree.query(local_anchor)[1]),
                                     local_anchor)  # fmt: skip
        pieces = [path]
    else:
        pieces = None if one_piece and guide is None else _pieces(pixels, graph)
    whole = pieces is None or (
        len(pieces) == 1
        and (guide is None or _reaches_both_ends(pieces[0] + offset, guide, length))  # fmt: skip
    )
    if not whole:
        held = (marker, marker_radius) if start is None else (None, 0.0)
        return _partial_centerline(pieces, rm, held, anchor, guide, length, params)
    if local_anchor is None:
        _check_one_rod(rm, _geodesic(graph, pixels, None, 0) + offset)  # two rods: say so
        raise PerceptionError(
            "no marker in view (nor a start pixel, nor a previous shape): which end of the "
            "rod is held is unknown"
        )
    if path is None:
        path = _from_the_end_nearest(graph, pixels, int(tree.query(local_anchor)[1]),
                                     local_anchor)  # fmt: skip
    path = path + offset
    _check_one_rod(rm, path)
    if len(path) < params.num_points:
        raise PerceptionError(
            f"the rod skeleton has {len(path)} pixels, fewer than num_points = {params.num_points}"
        )
    if guide is None and start is None:
        _check_held_end(marker, marker_radius, path[0])
    if params.refine_ends:
        path = refine_ends(path, mask, offset)
    if params.smoothing > 0:
        path = smooth_path(path, params.smoothing)
    arc = _arc(path)
    known = length is not None  # given, or the guide's
    if params.sampling == "uniform":
        rho = np.linspace(0.0, 1.0, params.num_points)
        points = np.column_stack(
            (np.interp(rho * arc[-1], arc, path[:, 0]), np.interp(rho * arc[-1], arc, path[:, 1]))
        )
        return Centerline(points, rho, marker, path, rm.dropped_px, coverage_known=known,
                          length_px=float(arc[-1]))  # fmt: skip
    idx = farthest_point_sampling(path, params.num_points)
    if idx[-1] != len(path) - 1 or len(np.unique(idx)) < params.num_points:
        raise PerceptionError("farthest point sampling did not reach both rod ends")
    return Centerline(path[idx], arc[idx] / arc[-1], marker, path, rm.dropped_px,
                      coverage_known=known, length_px=float(arc[-1]))  # fmt: skip


def _reaches_both_ends(path: np.ndarray, guide: np.ndarray, length: float) -> bool:
    """One piece is the whole rod when it is FULL_VIEW of the rod's length long and its ends
    lie where the guide's do (within END_ANCHOR of the length): a piece as long, but that
    starts short of the held end (the arm over it) and runs on, is a partial view."""
    if _arc(path)[-1] < FULL_VIEW * length:
        return False
    near = END_ANCHOR * length
    ends = (path[0], path[-1])
    return any(np.linalg.norm(a - guide[0]) < near and np.linalg.norm(b - guide[-1]) < near
               for a, b in (ends, ends[::-1]))  # fmt: skip


def _partial_centerline(pieces, rm: RodMask, held, anchor, guide, length, params) -> Centerline:
    """The centerline of a partial view (see extract_centerline): visible points with their
    rho, and the fit weight of each. held: the marker and its radius (None, 0: unchecked)."""
    marker = held[0]
    pieces = [p + rm.offset for p in pieces]
    width = np.count_nonzero(rm.mask) / max(sum(_arc(p)[-1] for p in pieces), 1.0)

    def finish(path, rod_start: bool, rod_end: bool):
        """Refine the ends that are the rod's (not an occluder's cut), then smooth."""
        if params.refine_ends and (rod_start or rod_end) and len(path) > 2:
            path = refine_ends(path, rm.mask, rm.offset, (rod_start, rod_end), width)
        return smooth_path(path, params.smoothing) if params.smoothing > 0 else path

    known = length is not None  # given, or the guide's
    if guide is not None:
        placed, left = _place_along_guide(pieces, guide, length, finish)
    else:
        placed, length, left = _chain_from_anchor(pieces, anchor, held, finish)
    _check_left_out(placed, left)
    # Hidden stretches (bridged or not): between the seen pieces, and at both ends.
    spans = [(r0, r0 + _arc(p)[-1] / length) for r0, p, w in placed if w == 1.0]
    edges = [0.0] + [x for span in spans for x in span] + [1.0]
    gaps = [(edges[i], edges[i + 1]) for i in range(0, len(edges), 2)]
    widest = max(gaps, key=lambda g: g[1] - g[0])
    if widest[1] - widest[0] > params.max_gap_fraction:
        raise PerceptionError(
            f"{100 * (widest[1] - widest[0]):.0f} % of the rod's length is hidden in one "
            f"stretch (rho {max(widest[0], 0):.2f} to {min(widest[1], 1):.2f}), more than "
            f"perception.max_gap_fraction = {params.max_gap_fraction}"
        )
    seen = sum(_arc(p)[-1] for _, p, w in placed if w == 1.0)
    visible = min(seen / length, 1.0)
    if visible < params.min_visible_fraction:
        raise PerceptionError(
            f"only {100 * visible:.0f} % of the rod is in view, less than "
            f"perception.min_visible_fraction = {params.min_visible_fraction}"
        )
    step = length / (params.num_points - 1)
    points, rho, weights = [], [], []
    for r0, path, weight in placed:
        arc = _arc(path)
        a = np.arange(0.0, arc[-1] + 1e-9, step) if arc[-1] > 0 else np.zeros(1)
        r = r0 + a / length
        keep = (r >= 0.0) & (r <= 1.0)
        points.append(np.c_[np.interp(a, arc, path[:, 0]), np.interp(a, arc, path[:, 1])][keep])
        rho.append(r[keep])
        weights.append(np.full(int(keep.sum()), weight))
    points, rho, weights = np.vstack(points), np.concatenate(rho), np.concatenate(weights)
    order = np.argsort(rho, kind="stable")
    seen_pieces = sum(w == 1.0 for _, _, w in placed)
    return Centerline(
        points[order], rho[order], marker, np.vstack([p for _, p, _ in placed]),
        rm.dropped_px, visible, seen_pieces, guide is not None, weights[order], known, seen,
    )  # fmt: skip


def _place_along_guide(pieces, guide, length: float, finish):
    """[(rho0, path oriented along the guide, weight 1)] sorted by rho0 (rho measured over
    `length`, px), and the pieces off the guide. finish(path, rod_start, rod_end) refines
    and smooths a raw piece."""
    guide_arc = _arc(guide)
    if not guide_arc[-1] > 0 or not length > 0:
        raise PerceptionError("the guide (the previous shape) or the rod's length is zero")
    guide_rho = guide_arc / guide_arc[-1]
    tree = cKDTree(guide)
    placed, left = [], []
    for path in pieces:
        distance, index = tree.query(path)
        if np.median(distance) > GUIDE_DISTANCE_PX:
            left.append(path)
            continue
        if len(path) > 2 and np.corrcoef(_arc(path), guide_rho[index])[0, 1] < 0:
            path = path[::-1]
        rod_start = np.linalg.norm(path[0] - guide[0]) < END_ANCHOR * length
        rod_end = np.linalg.norm(path[-1] - guide[-1]) < END_ANCHOR * length
        path = finish(path, rod_start, rod_end)
        a = _arc(path)
        if rod_start:
            r0 = 0.0  # it starts where the rod's held end is expected: that end is seen
        elif rod_end:
            r0 = 1.0 - a[-1] / length  # it ends at the clamp end
        else:
            r0 = float(np.median(guide_rho[tree.query(path)[1]] - a / length))
        placed.append((r0, path, 1.0))
    if not placed:
        raise PerceptionError(
            f"no rod-coloured piece lies within {GUIDE_DISTANCE_PX:.0f} px of the previous "
            "shape: the rod jumped, or what is seen is not the rod"
        )
    placed.sort(key=lambda item: item[0])
    for (r0, p0, _), (r1, _, _) in zip(placed, placed[1:], strict=False):
        if r1 < r0 + _arc(p0)[-1] / length - OVERLAP:
            raise PerceptionError(
                "two visible pieces overlap along the previous shape (the rod crosses "
                "itself, or the shape changed too much between frames)"
            )
    return placed, left


def _tangent(path: np.ndarray, at_end: bool) -> np.ndarray:
    """Unit tangent at an end of a path, pointing out of it."""
    k = min(8, len(path) - 1)
    d = path[-1] - path[-1 - k] if at_end else path[0] - path[k]
    return d / max(np.linalg.norm(d), 1e-9)


def _chain_from_anchor(pieces, anchor, held, finish):
    """Without a guide: chain the pieces from the marker end by smooth continuation and
    bridge each gap with a cubic Hermite curve; [(rho0, path, weight)], the length (px) of
    the chain, and the pieces left out. The chain's two ends are taken as the rod's (refined
    by finish(path, rod_start, rod_end), as a guided view's are), the cut ends are not."""
    if anchor is None:
        _check_left_out([(0.0, pieces[0], 1.0)], pieces[1:])
        raise PerceptionError(
            f"the rod is seen in {len(pieces)} pieces and there is no marker (nor start) to "
            "order them from, nor a previous shape"
        )
    first = min(range(len(pieces)), key=lambda i: min(
        np.linalg.norm(pieces[i][0] - anchor), np.linalg.norm(pieces[i][-1] - anchor)))  # fmt: skip
    path = pieces[first]
    if np.linalg.norm(path[-1] - anchor) < np.linalg.norm(path[0] - anchor):
        path = path[::-1]
    chain, rest = [(path, 1.0)], [p for i, p in enumerate(pieces) if i != first]
    _check_held_end(held[0], held[1], path[0])
    while rest:
        end, out = chain[-1][0][-1], _tangent(chain[-1][0], at_end=True)
        best = None
        for i, piece in enumerate(rest):
            for p in (piece, piece[::-1]):
                d = p[0] - end
                gap = np.linalg.norm(d)
                into = -_tangent(p, at_end=False)
                if gap > 0 and out @ d > BRIDGE_COS * gap and into @ d > BRIDGE_COS * gap:
                    if best is None or gap < best[0]:
                        best = (gap, i, p)
        if best is None:
            break
        gap, i, p = best
        bridge = CubicHermiteSpline([0.0, 1.0], np.vstack([end, p[0]]),
                                    np.vstack([out * gap, -_tangent(p, False) * gap]))  # fmt: skip
        samples = bridge(np.linspace(0.0, 1.0, max(int(gap), 2) + 1))
        chain += [(samples[1:-1] if len(samples) > 2 else samples, BRIDGE_WEIGHT), (p, 1.0)]
        rest.pop(i)
    seen = [k for k, (_, w) in enumerate(chain) if w == 1.0]
    chain = [
        (finish(p, k == seen[0], k == seen[-1]) if w == 1.0 and len(p) > 1 else p, w)
        for k, (p, w) in enumerate(chain)
    ]
    length = sum(_arc(p)[-1] for p, _ in chain) + sum(
        np.linalg.norm(b[0] - a[-1]) for (a, _), (b, _) in zip(chain, chain[1:], strict=False)
    )
    placed, at = [], 0.0
    for k, (p, weight) in enumerate(chain):
        if k > 0:
            at += np.linalg.norm(p[0] - chain[k - 1][0][-1])
        placed.append((at / length, p, weight))
        at += _arc(p)[-1]
    return placed, length, rest


def _check_held_end(marker, radius: float, end) -> None:
    """Without a guide, refuse a view whose held end is hidden: its length is unknown."""
    if marker is None or radius <= 0:
        return
    gap = float(np.linalg.norm(np.asarray(end) - marker))
    if gap > HELD_END_GAP * radius:
        raise PerceptionError(
            f"the rod's held end looks hidden: the nearest rod end is {gap:.0f} px from the "
            f"marker, {gap / radius:.1f} marker radii (it sits 2.5-3.5 beyond the end); "
            "without a previous shape the hidden length is unknown"
        )


def _check_left_out(placed, left) -> None:
    """Pieces that are not part of the rod: refused when as large as a good part of it."""
    if not left:
        return
    rod_px = sum(_arc(p)[-1] for _, p, w in placed if w == 1.0)
    big = [_arc(p)[-1] for p in left if _arc(p)[-1] >= SIMILAR_BLOB * rod_px]
    if big:
        raise PerceptionError(
            f"several rod-coloured blobs of similar size: the rod's path is {rod_px:.0f} px "
            f"long, other pieces {', '.join(f'{b:.0f}' for b in sorted(big, reverse=True))} px "
            "that do not continue it; which is the rod? (check the HSV thresholds, or what "
            "else of the rod's colour is in view)"
        )


def _check_one_rod(rm: RodMask, path: np.ndarray) -> None:
    """Refuse a mask the path does not explain: blobs of similar size off the path."""
    local = np.round(path - rm.offset).astype(int)
    h, w = rm.labels.shape
    inside = (local[:, 0] >= 0) & (local[:, 0] < w) & (local[:, 1] >= 0) & (local[:, 1] < h)
    on_path = set(np.unique(rm.labels[local[inside, 1], local[inside, 0]]).tolist())
    rod_area = max(rm.areas[list(on_path - {0})].sum(), 1) if on_path - {0} else 1
    off = [int(rm.areas[i]) for i in rm.kept if i not in on_path]
    big = [a for a in off if a >= SIMILAR_BLOB * rod_area]
    if big:
        raise PerceptionError(
            f"several rod-coloured blobs of similar size: the rod's path covers {rod_area} px, "
            f"other blobs {', '.join(map(str, sorted(big, reverse=True)))} px; which is the rod? "
            "(check the HSV thresholds, or what else of the rod's colour is in view)"
        )


def refine_ends(
    path: np.ndarray,
    mask: np.ndarray,
    offset: np.ndarray,
    ends: tuple[bool, bool] = (True, True),
    width: float | None = None,
) -> np.ndarray:
    """Extend the path's ends (both, or those `ends` names: start, end) to the rod's ends,
    measured from the mask's area (`width`: the rod's, px; default: the mask's area over
    the path's length).

    Thinning stops about half a rod width short of each end, at a pixel that jitters from
    frame to frame. The mask area beyond the end (along the end tangent, within a rod
    width of the axis) divided by the rod width is a sub-pixel estimate of the missing
    length, far steadier than the skeleton's last pixel.
    """
    if width is None:
        width = cv2.countNonZero(mask) / max(_arc(path)[-1], 1.0)
    reach = int(np.ceil(3.2 * width)) + 1  # the pixels that count lie within 3.2 widths
    out = []
    for end, at_end, wanted in ((path[0], False, ends[0]), (path[-1], True, ends[1])):
        if not wanted:
            out.append(np.empty((0, 2)))
            continue
        t = _tangent(path, at_end)
        u, v = (int(np.floor(c)) for c in end - offset)
        u0, v0 = max(u - reach, 0), max(v - reach, 0)
        found = cv2.findNonZero(mask[v0 : max(v + reach + 1, 0), u0 : max(u + reach + 1, 0)])
        near = np.zeros((0, 2)) if found is None else found.reshape(-1, 2) + (u0, v0)
        rel = (near + offset) - end
        along, across = rel @ t, rel @ np.array([-t[1], t[0]])
        beyond = (along > 0) & (along < 3 * width) & (np.abs(across) <= width)
        out.append((end + t * (np.count_nonzero(beyond) / width))[None, :])
    return np.vstack([out[0], path, out[1]])


def smooth_path(path: np.ndarray, sigma: float) -> np.ndarray:
    """The pixel path resampled every pixel of arc length and Gaussian-smoothed (sigma px).

    Removes the staircase of the skeleton, whose jitter from frame to frame would otherwise
    dominate the change of the features between two frames.
    """
    arc = _arc(path)
    s = np.linspace(0.0, arc[-1], max(int(np.ceil(arc[-1])) + 1, 2))
    dense = np.column_stack((np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])))
    return gaussian_filter1d(dense, sigma, axis=0, mode="nearest")


@dataclass(frozen=True)
class RodColors:
    """HSV thresholds found from an image (``rod_colors``), and the region they came from."""

    lower: tuple[int, int, int]  # OpenCV HSV units: H 0-180, S and V 0-255
    upper: tuple[int, int, int]
    region: np.ndarray  # uint8 mask (255) of the pixels grown from the seed
    seed_hsv: tuple[int, int, int]  # median HSV around the seed
    closing_kernel: int = 5  # the closing suggested with them (fills highlight streaks)
    seed: tuple[int, int] | None = None  # the pixel they were learned at (None: the one
    # given; else a neighbour of it, the given one being on the rod's shaded rim)


COLOR_TOLERANCE = (10, 70, 120)  # H, S, V: how far from the seed's colour the region grows
# (value widely: shading, uneven light and a braid's twists change it, not the hue)
GREY_TOLERANCE = (180, 70, 45)  # a grey or dark rod: any hue, by saturation and value
COLOR_MARGIN = (4, 25, 20)  # widening of the region's 2-98 % range on each side
GREY_SATURATION = 60  # saturation or value below: a grey or dark rod, told by S and V
HIGHLIGHT_SATURATION = 130  # a coloured rod's mask admits pixels this pale (highlights)


def _background(hsv: np.ndarray) -> np.ndarray:
    """The background's colour: the median HSV of the image's border."""
    border = np.concatenate([hsv[0], hsv[-1], hsv[:, 0], hsv[:, -1]]).astype(int)
    return np.median(border, axis=0)


def _seed_colour(hsv: np.ndarray, u: int, v: int, half: int = 4) -> tuple[int, int, int]:
    """The median colour of the pixels around (u, v) that are not the background (the
    median of the image's border): a seed on a streak or an edge still gets the rod's."""
    background = _background(hsv)
    patch = hsv[max(v - half, 0) : v + half + 1, max(u - half, 0) : u + half + 1]
    patch = patch.reshape(-1, 3).astype(int)
    differs = np.abs(patch[:, 1:] - background[1:]).max(axis=1) > 40  # by S or V
    chosen = patch[differs] if differs.sum() >= 5 else patch
    return tuple(int(x) for x in np.median(chosen, axis=0))


SEED_NEIGHBOURHOOD_PX = 12  # a seed whose colour grows no rod is retried this near it


def rod_colors(image: np.ndarray, seed, tolerance=COLOR_TOLERANCE) -> RodColors:
    """The rod's HSV thresholds learned from the image: the region of similar colour grown
    from `seed` (a pixel on the rod, (u, v)), then the 2-98 % range of its hue, saturation
    and value, widened by COLOR_MARGIN (any hue for a grey or black rod, whose hue is
    noise; for a coloured rod, down to HIGHLIGHT_SATURATION and up to full value, so that
    its highlights belong to it). A range whose mask swallows the background (more than
    MAX_MASK_FRACTION of the image) is refused like a region that does.

    A seed on the rod's shaded rim (a blend of rod and background: its colour grows a
    region of a few pixels, or leaks into the background) is retried at its neighbours,
    nearest first, within SEED_NEIGHBOURHOOD_PX: the first whose region and range are a
    rod's gives the thresholds (``seed`` says which).
    Raises PerceptionError when the seed is off the image, or when neither it nor any
    neighbour grows a rod-sized region (the seed is not on a rod, or on the background)."""
    raw = _hsv(as_pixels(image))  # once: a neighbour's try would convert it again
    try:
        return _rod_colors_at(image, seed, tolerance, raw)
    except PerceptionError as first:
        if "outside the" in str(first) or isinstance(first, AmbiguousSeedError):
            raise  # a neighbour would learn the same colours
        u, v = (int(round(x)) for x in np.asarray(seed, dtype=float))
        h, w = as_rgb(image).shape[:2]
        r = SEED_NEIGHBOURHOOD_PX
        du, dv = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
        ring = (du**2 + dv**2 <= r * r) & ((du != 0) | (dv != 0))
        order = np.argsort((du**2 + dv**2)[ring], kind="stable")
        for a, b in zip(du[ring][order], dv[ring][order], strict=True):
            if 0 <= u + a < w and 0 <= v + b < h:
                try:
                    found = _rod_colors_at(image, (u + a, v + b), tolerance, raw)
                except PerceptionError:
                    continue
                return replace(found, seed=(int(u + a), int(v + b)))
        raise PerceptionError(f"{first}; nor does any pixel within {r} px of it") from first


def _rod_colors_at(image: np.ndarray, seed, tolerance, raw: np.ndarray) -> RodColors:
    """rod_colors at exactly `seed`; `raw`: the image's HSV (_hsv)."""
    rgb = as_rgb(image)
    h, w = rgb.shape[:2]
    u, v = (int(round(x)) for x in np.asarray(seed, dtype=float))
    if not (0 <= u < w and 0 <= v < h):
        raise PerceptionError(f"color seed ({u}, {v}) is outside the {w} x {h} image")
    hsv = raw
    # Hue is a circle (0 = 180, red): grow and measure it turned by half a turn when the
    # seed is reddish, so that a red rod's hues do not split across 0 / 180.
    turn = 90 if min(_seed_colour(hsv, u, v)[0], 180 - _seed_colour(hsv, u, v)[0]) < 30 else 0
    if turn:
        hsv = hsv.copy()
        hsv[..., 0] = (hsv[..., 0].astype(int) + turn) % 180
    seed_hsv = _seed_colour(hsv, u, v)
    grey = min(seed_hsv[1], seed_hsv[2]) < GREY_SATURATION  # hue is noise: by S and V only
    tolerance = GREY_TOLERANCE if grey else tolerance
    filled = hsv.copy()
    filled[v, u] = seed_hsv
    mask = np.zeros((h + 2, w + 2), np.uint8)
    flags = 8 | cv2.FLOODFILL_FIXED_RANGE | cv2.FLOODFILL_MASK_ONLY | (255 << 8)
    cv2.floodFill(filled, mask, (u, v), 0, tuple(tolerance), tuple(tolerance), flags)
    region = mask[1:-1, 1:-1]
    count = int(np.count_nonzero(region))
    if count < 30:
        raise PerceptionError(
            f"color seed ({u}, {v}): only {count} pixels of its colour around it: is it on the "
            f"rod? (HSV there: {seed_hsv})"
        )
    if count > MAX_MASK_FRACTION * h * w:
        raise PerceptionError(
            f"color seed ({u}, {v}): its colour covers {100 * count / (h * w):.0f} % of the "
            "image: it looks like the background, not the rod"
        )
    pixels = hsv[region > 0].astype(int)
    lo, hi = np.percentile(pixels, 2, axis=0), np.percentile(pixels, 98, axis=0)
    lower = [max(int(lo[i]) - COLOR_MARGIN[i], 0) for i in range(3)]
    upper = [min(int(hi[i]) + COLOR_MARGIN[i], 255) for i in range(3)]
    upper[0] = min(upper[0], 180)
    if turn and not grey:  # back to OpenCV's hue; one box cannot hold a range across 0
        lower[0], upper[0] = lower[0] - turn, upper[0] - turn
        # A red rod's hues run across 0 / 180: lower[0] % 180 > upper[0], a range that
        # wraps (perception's thresholds read it so: [lower, 180] or [0, upper])
        lower[0], upper[0] = lower[0] % 180, upper[0] % 180
        seed_hsv = ((seed_hsv[0] - turn) % 180, seed_hsv[1], seed_hsv[2])
    if grey:
        lower[0], upper[0] = 0, 180
    else:  # a coloured rod: its highlights are bright and paler (less saturated)
        lower[1], upper[2] = min(lower[1], HIGHLIGHT_SATURATION), 255
    inside = int(np.count_nonzero(_in_range(raw, lower, upper)))
    if inside > MAX_MASK_FRACTION * h * w:
        raise PerceptionError(
            f"color seed ({u}, {v}): the colours learned there, H {lower[0]}-{upper[0]}, S "
            f"{lower[1]}-{upper[1]}, V {lower[2]}-{upper[2]}, cover {100 * inside / (h * w):.0f} "
            "% of the image: they swallow the background"
        )
    _check_rod_like(_in_range(raw, lower, upper), u, v)
    return RodColors(tuple(lower), tuple(upper), region, seed_hsv)


class AmbiguousSeedError(PerceptionError):
    """The colours learned at a seed hold more than a rod (``_check_rod_like``)."""


WIDTH_RATIO = 3.0  # the widest point of the learned colours' blob at the seed, at most this
# times its median width along its skeleton (a real rope's photograph: 1.2 from 20 seeds;
# a box of the rod's colour touching a 7 px rod: 11)


def _check_rod_like(mask: np.ndarray, u: int, v: int) -> None:
    """The blob of `mask` (the learned colours) at the seed is rod-like: no part of it far
    wider than the rest (another object of the rod's colour touching it); else the seed is
    ambiguous (PerceptionError)."""
    if not mask[v, u]:
        return
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    blob = (labels == labels[v, u]).astype(np.uint8)
    depth = cv2.distanceTransform(blob, cv2.DIST_L2, 3)
    skeleton = cv2.ximgproc.thinning(blob * 255) > 0
    if not skeleton.any():
        return
    widest, typical = float(depth.max()), float(np.median(depth[skeleton]))
    if widest > WIDTH_RATIO * max(typical, 1.0):
        raise AmbiguousSeedError(
            f"color seed ({u}, {v}): ambiguous: the colours learned there make a blob "
            f"{2 * widest:.0f} px wide at its widest, {widest / max(typical, 1.0):.1f} times its "
            "typical width (another object of the rod's colour touching the rod?): seed on "
            "the rod away from it, or give the thresholds"
        )


SEED_SEARCH_RADII = (1.5, 8.0)  # where a rod's held end lies from the marker (x its radius)


def held_end_seed(image: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """A pixel (u, v) on the rod next to the marker, to learn the rod's colour from: the
    nearest pixel, between 1.5 and 8 marker radii from its centre, of a saturated, bright
    colour that is neither the marker's (nor its fringe) nor the background's (after a
    3 x 3 erosion, so a pixel with such neighbours: not an edge's blend), then one marker
    radius farther along its blob (off the rod's very end). A grey or black rod, beside a
    grey gripper, cannot be told this way: give the pixel (``perception.color_at``).
    Raises PerceptionError when there is no marker or no such pixel."""
    rgb = as_pixels(image)
    candidates = marker_candidates(rgb, _coarse_hsv(rgb), params)
    if not candidates:
        raise PerceptionError(
            "color auto: no marker in view to find the rod's held end next to; give a pixel "
            "on the rod (perception.color_at, or --start)"
        )
    (mu, mv), radius = candidates[0]
    near, far = (f * radius for f in SEED_SEARCH_RADII)
    h, w = rgb.shape[:2]
    u0, u1 = max(int(mu - far), 0), min(int(mu + far) + 1, w)
    v0, v1 = max(int(mv - far), 0), min(int(mv + far) + 1, h)
    hsv = _hsv(rgb)
    background = _background(hsv)
    window = hsv[v0:v1, u0:u1].astype(int)
    coloured = (window[..., 1] >= GREY_SATURATION) & (window[..., 2] >= GREY_SATURATION)
    coloured &= np.abs(window[..., 1:] - background[1:]).max(axis=-1) > 40
    marker = _in_range(hsv[v0:v1, u0:u1], params.marker_hsv_lower, params.marker_hsv_upper)
    halo = 2 * int(np.ceil(radius / 2)) + 1  # a blurred or compressed marker's fringe
    marker = cv2.dilate(marker, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (halo, halo)))
    coloured &= marker == 0
    coloured = cv2.erode(coloured.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    rows, cols = np.nonzero(coloured)
    distance = np.hypot(cols + u0 - mu, rows + v0 - mv)
    inside = (distance >= near) & (distance <= far)
    if not inside.any():
        raise PerceptionError(
            f"color auto: no coloured pixel within {far:.0f} px of the marker at "
            f"({mu:.0f}, {mv:.0f}) (a grey or dark rod?): give a pixel on the rod "
            "(perception.color_at, or --start)"
        )
    # One marker radius farther along from the nearest such pixel, in its own blob: the
    # rod's end itself borders the gripper, whose colour would mix into the seed's patch.
    _, labels = cv2.connectedComponents(coloured.astype(np.uint8), connectivity=8)
    nearest = np.flatnonzero(inside)[np.argmin(distance[inside])]
    blob = labels[rows, cols] == labels[rows[nearest], cols[nearest]]
    i = np.flatnonzero(blob)[np.argmin(np.abs(distance[blob] - distance[nearest] - radius))]
    return np.array([cols[i] + u0, rows[i] + v0], dtype=float)


BORDER_PX = 2.0  # a skeleton point this near the image's edge: the rod may leave the view
BRANCH_PX = 12  # skeleton pixels off the centerline beyond this: a branch (a crossing)


@dataclass(frozen=True)
class ViewCheck:
    """What a centerline alone does not say of a view (``view_check``)."""

    border: np.ndarray | None  # (2,) a centerline end at the image's edge, or None
    off_path_px: int  # skeleton pixels not on the centerline (a crossing, a branch)

    @property
    def complete(self) -> bool:
        return self.border is None and self.off_path_px <= BRANCH_PX

    def notes(self) -> list[str]:
        out = []
        if self.border is not None:
            u, v = self.border
            out.append(f"the rod reaches the image's edge at ({u:.0f}, {v:.0f}): it may go on "
                       "outside the view, so its length in view is not the rod's")  # fmt: skip
        if self.off_path_px > BRANCH_PX:
            out.append(f"{self.off_path_px} px of the rod's skeleton lie off the centerline: "
                       "the rod crosses itself or touches something of its colour; the "
                       "centerline takes the shortest way through")  # fmt: skip
        return out


def view_check(image: np.ndarray, params: PerceptionParams, path: np.ndarray) -> ViewCheck:
    """Whether the rod whose skeleton path (M, 2, pixels) was extracted from `image` is all
    there: an end of the path at the image's edge (within BORDER_PX), or skeleton pixels of
    the rod off the path (a self-crossing: the path short-cuts the loop)."""
    rgb = as_pixels(image)
    h, w = rgb.shape[:2]
    path = np.asarray(path, dtype=float)
    border = None
    for end in (path[0], path[-1]):
        if min(end[0], end[1], w - 1 - end[0], h - 1 - end[1]) <= BORDER_PX:
            border = end
            break
    rm = rod_mask(rgb, _coarse_hsv(rgb), params)
    pixels, tree, _ = _skeleton_graph(rm.mask, params.max_gap)
    near = cKDTree(path - rm.offset).query(pixels)[0]
    return ViewCheck(border, int(np.count_nonzero(near > 2.0)))
