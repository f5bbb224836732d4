"""Image -> ordered rod centerline (Section IV-A), plain OpenCV / numpy / scipy.

Steps: colour threshold in HSV; region of interest found on a 1/4-scale mask so the
full-resolution work covers only the rod's bounding box; morphological opening; the
largest blob; thinning (``cv2.ximgproc.thinning``, as the paper); the skeleton's pixels
become a graph (neighbours within ``max_gap`` pixels, which bridges one-pixel gaps) and the
geodesic path from the skeleton end nearest the gripper's marker to the farthest pixel is
the rod (spurs drop out); N points are taken on that path, ordered from the marker end,
by farthest point sampling (the paper) or at equal arc length after optional end
refinement and smoothing (``PerceptionParams``); rho_i is the path's arc length at point
i over its total length.
Pixel coordinates are (u, v) = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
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
    path: np.ndarray  # (M, 2) the full ordered skeleton path (pixels)
    dropped_px: int = 0  # rod-coloured pixels left out: specks, small blobs off the rod

    @property
    def flat(self) -> np.ndarray:
        """The centerline as eq. (1): [u_1, v_1, ..., u_N, v_N]."""
        return self.points.reshape(-1)


def as_rgb(image: np.ndarray) -> np.ndarray:
    """Validate an (H, W, 3 or 4) uint8 RGB(A) image and return its RGB view."""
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
    return image[:, :, :3]


def _in_range(hsv: np.ndarray, lower, upper) -> np.ndarray:
    return cv2.inRange(hsv, np.array(lower, np.uint8), np.array(upper, np.uint8))


def _hsv(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)


COARSE = 4  # the region of interest and the marker are found on a 1/4-scale image
MAX_PIXELS = 16_000_000  # larger images are refused (time and memory stay bounded)
MAX_MASK_FRACTION = 0.35  # a rod covers far less of a frame; more is a threshold gone wrong
SIMILAR_BLOB = 0.3  # a blob off the rod this large, relative to the rod's, is ambiguous


def find_marker(
    rgb: np.ndarray, coarse_hsv: np.ndarray, params: PerceptionParams
) -> np.ndarray | None:
    """Centroid (u, v) of the red fiducial marker, or None.

    Found on the 1/4-scale image, then refined at full scale in a window around it.
    """
    mask = _in_range(coarse_hsv, params.marker_hsv_lower, params.marker_hsv_upper)
    moments = cv2.moments(mask, binaryImage=True)
    if moments["m00"] < 1:
        return None
    u, v = COARSE * np.array([moments["m10"], moments["m01"]]) / moments["m00"]
    h = 6 * COARSE + params.roi_margin
    u0, v0 = max(int(u) - h, 0), max(int(v) - h, 0)
    window = rgb[v0 : int(v) + h, u0 : int(u) + h]
    fine = cv2.moments(
        _in_range(_hsv(window), params.marker_hsv_lower, params.marker_hsv_upper), True
    )
    return np.array([u0 + fine["m10"] / fine["m00"], v0 + fine["m01"] / fine["m00"]])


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
    if not coarse.any():
        raise PerceptionError("no rod-coloured pixels in the image (check the HSV thresholds)")
    fraction = np.count_nonzero(coarse) / coarse.size
    if fraction > MAX_MASK_FRACTION:
        raise PerceptionError(
            f"{100 * fraction:.0f} % of the image is rod-coloured: that is not a rod (check the "
            "HSV thresholds, or other objects of the rod's colour in view, such as a rendered "
            "robot arm)"
        )
    rows, cols = np.nonzero(coarse)
    m = params.roi_margin
    v0, v1 = max(COARSE * rows.min() - m, 0), min(COARSE * rows.max() + m, rgb.shape[0])
    u0, u1 = max(COARSE * cols.min() - m, 0), min(COARSE * cols.max() + m, rgb.shape[1])
    mask = _in_range(_hsv(rgb[v0:v1, u0:u1]), params.rod_hsv_lower, params.rod_hsv_upper)
    k = params.opening_kernel
    if k > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count < 2:
        raise PerceptionError("the rod mask is empty after the morphological opening")
    # Keep the largest blob and those nearly as large (a rod cut by a small gap).
    areas = stats[:, cv2.CC_STAT_AREA].copy()
    areas[0] = 0
    kept = np.nonzero(areas >= 0.05 * areas.max())[0]
    kept = kept[kept > 0]
    dropped = int(areas[1:].sum() - areas[kept].sum())
    return RodMask(np.isin(labels, kept).astype(np.uint8) * 255, np.array([u0, v0], float),
                   labels, kept, areas, dropped)  # fmt: skip


def skeleton_path(mask: np.ndarray, start_near: np.ndarray | None, max_gap: float) -> np.ndarray:
    """Ordered pixels (M, 2) of the longest geodesic skeleton path, from the end near start.

    With `start_near`, the path starts at the skeleton pixel nearest it (the marker sits
    just beyond the rod's held end); without, at one end of a double sweep.
    """
    skeleton = cv2.ximgproc.thinning(mask)
    rows, cols = np.nonzero(skeleton)
    pixels = np.c_[cols, rows].astype(float)
    if len(pixels) < 2:
        raise PerceptionError("the rod skeleton has fewer than 2 pixels")
    tree = cKDTree(pixels)
    neighbours = np.bincount(tree.query_pairs(1.5, output_type="ndarray").ravel(),
                             minlength=len(pixels))  # fmt: skip
    if not np.any(neighbours <= 1):
        raise PerceptionError(
            "the rod's skeleton is a closed curve without ends (a ring?): no end to start from"
        )
    pairs = tree.query_pairs(max_gap, output_type="ndarray")
    weights = np.linalg.norm(pixels[pairs[:, 0]] - pixels[pairs[:, 1]], axis=1)
    n = len(pixels)
    graph = coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()

    def farthest(i):
        dist, pred = dijkstra(graph, directed=False, indices=i, return_predecessors=True)
        return int(np.argmax(np.where(np.isfinite(dist), dist, -1))), pred

    if start_near is not None:
        end_a = int(tree.query(start_near)[1])
    else:
        end_a, _ = farthest(0)
    end_b, pred = farthest(end_a)
    order = [end_b]
    while order[-1] != end_a:
        order.append(int(pred[order[-1]]))
    return pixels[order[::-1]]


def farthest_point_sampling(path: np.ndarray, count: int) -> np.ndarray:
    """Indices (sorted) of `count` path points chosen by FPS, seeded with both path ends."""
    chosen = [0, len(path) - 1]
    d = np.minimum(np.linalg.norm(path - path[0], axis=1), np.linalg.norm(path - path[-1], axis=1))
    for _ in range(count - 2):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(path - path[i], axis=1))
    return np.sort(np.array(chosen))


def extract_centerline(
    image: np.ndarray,
    params: PerceptionParams,
    start: np.ndarray | None = None,
) -> Centerline:
    """Ordered centerline of the rod in an RGB(A) image.

    The first point is the skeleton end nearest `start` (pixels), or nearest the red marker
    when `start` is None. Raises PerceptionError when the image holds no usable rod.
    """
    rgb = as_rgb(image)
    coarse_hsv = _hsv(rgb[::COARSE, ::COARSE])
    marker = find_marker(rgb, coarse_hsv, params)
    anchor = np.asarray(start, dtype=float) if start is not None else marker
    rm = rod_mask(rgb, coarse_hsv, params)
    mask, offset = rm.mask, rm.offset
    local_anchor = None if anchor is None else anchor - offset
    path = skeleton_path(mask, local_anchor, params.max_gap) + offset
    _check_one_rod(rm, path)
    if len(path) < params.num_points:
        raise PerceptionError(
            f"the rod skeleton has {len(path)} pixels, fewer than num_points = {params.num_points}"
        )
    if params.refine_ends:
        path = refine_ends(path, mask, offset)
    if params.smoothing > 0:
        path = smooth_path(path, params.smoothing)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    if params.sampling == "uniform":
        rho = np.linspace(0.0, 1.0, params.num_points)
        points = np.c_[
            np.interp(rho * arc[-1], arc, path[:, 0]), np.interp(rho * arc[-1], arc, path[:, 1])
        ]
        return Centerline(points, rho, marker, path, rm.dropped_px)
    idx = farthest_point_sampling(path, params.num_points)
    if idx[-1] != len(path) - 1 or len(np.unique(idx)) < params.num_points:
        raise PerceptionError("farthest point sampling did not reach both rod ends")
    return Centerline(path[idx], arc[idx] / arc[-1], marker, path, rm.dropped_px)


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


def refine_ends(path: np.ndarray, mask: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Extend both path ends to the rod's ends, measured from the mask's area.

    Thinning stops about half a rod width short of each end, at a pixel that jitters from
    frame to frame. The mask area beyond the end (along the end tangent, within a rod
    width of the axis) divided by the rod width is a sub-pixel estimate of the missing
    length, far steadier than the skeleton's last pixel.
    """
    rows, cols = np.nonzero(mask)
    pixels = np.c_[cols, rows] + offset
    length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
    width = len(pixels) / max(length, 1.0)
    k = min(8, len(path) - 1)
    ends = []
    for end, inner in ((path[0], path[k]), (path[-1], path[-1 - k])):
        t = (end - inner) / max(np.linalg.norm(end - inner), 1e-9)
        rel = pixels - end
        along, across = rel @ t, rel @ np.array([-t[1], t[0]])
        beyond = (along > 0) & (along < 3 * width) & (np.abs(across) <= width)
        ends.append(end + t * (np.count_nonzero(beyond) / width))
    return np.vstack([ends[0], path, ends[1]])


def smooth_path(path: np.ndarray, sigma: float) -> np.ndarray:
    """The pixel path resampled every pixel of arc length and Gaussian-smoothed (sigma px).

    Removes the staircase of the skeleton, whose jitter from frame to frame would otherwise
    dominate the change of the features between two frames.
    """
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    s = np.linspace(0.0, arc[-1], max(int(np.ceil(arc[-1])) + 1, 2))
    dense = np.c_[np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])]
    return gaussian_filter1d(dense, sigma, axis=0, mode="nearest")
