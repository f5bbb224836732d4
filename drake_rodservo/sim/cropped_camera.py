"""A colour camera that renders only the part of the image its geometry can cover.

With the table as the clear colour (``camera.table_as_background``: no arm, no occluder
drawn) a frame is a few hundred pixels of rod and clamp on a uniform background, and most
of the render time goes to pixels that can only show that background (VTK renders on the
CPU: 640 x 480 costs about twice a 390 x 190 window). ``CroppedColorCamera`` projects
the bounding boxes of every perceptible geometry into the image, renders only the window
that holds them and the principal point (plus a margin, its size rounded up so that VTK
seldom resizes) with the camera's own focal lengths and a shifted principal point, and
fills the rest with the background colour. ``calibrate`` (``build_scene`` calls it
once, at the start pose) renders the full image and checks that everything outside the
window is one colour, the background; if not, or if a geometry is no box or cylinder, the
camera renders full frames. The window's pixels are the full render's but for edge pixels
of a different rasterisation (measured: 2 to 4 of about 74 000 pixels, by up to 12 grey
levels; tests bound it).

With the arm (or an occluder) drawn the table is geometry and the outside is never one
colour: ``fill="dominant"`` then takes the window from the rod and the marker
only, renders it with everything in it (the arm's links over the rod, an occluder), and
fills the outside with the table's colour. The perception sees the same rod; outside the
window the arm is not drawn (the saved frames show it cut at the window's edge).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    ColorRenderCamera,
    Cylinder,
    QueryObject,
    RenderCameraCore,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageRgba8U

WINDOW_MARGIN_PX = 8  # around the projected boxes (they already contain the shapes)
WINDOW_STEP_PX = 32  # window sizes are multiples of this (fewer resizes of VTK's window)


def _corners(shape) -> np.ndarray | None:
    """The 8 corners (3, 8) of a shape's bounding box in its own frame, None if unknown."""
    if isinstance(shape, Cylinder):
        half = np.array([shape.radius(), shape.radius(), 0.5 * shape.length()])
    elif isinstance(shape, Box):
        half = 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
    else:
        return None
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1)
    return half[:, None] * signs


def pixel_window(u: np.ndarray, v: np.ndarray, info: CameraInfo) -> tuple[int, int, int, int]:
    """(x0, y0, width, height): the window of the image that holds the pixels (u, v) with
    WINDOW_MARGIN_PX around them and the principal point strictly inside (a CameraInfo
    refuses a principal point outside its image), its size in steps of WINDOW_STEP_PX."""
    W, H, m = info.width(), info.height(), WINDOW_MARGIN_PX
    cx, cy = info.center_x(), info.center_y()
    x0 = max(0, min(math.floor(u.min()) - m, math.floor(cx) - 1))
    x1 = min(W, max(math.ceil(u.max()) + m + 1, math.ceil(cx) + 2))
    y0 = max(0, min(math.floor(v.min()) - m, math.floor(cy) - 1))
    y1 = min(H, max(math.ceil(v.max()) + m + 1, math.ceil(cy) + 2))
    w = min(W, WINDOW_STEP_PX * math.ceil((x1 - x0) / WINDOW_STEP_PX))
    h = min(H, WINDOW_STEP_PX * math.ceil((y1 - y0) / WINDOW_STEP_PX))
    return min(x0, W - w), min(y0, H - h), w, h


class CroppedColorCamera(LeafSystem):
    """Input ``query_object``; output ``color_image`` (ImageRgba8U, the camera's size)."""

    def __init__(self, scene_graph, core: RenderCameraCore, X_WC: RigidTransform,
                 window_ids=None, fill: str = "uniform"):  # fmt: skip
        """`core`: the full camera's (renderer, intrinsics, clipping, sensor pose).
        `window_ids`: the geometries whose boxes set the window (default: every perceptible
        one). `fill`: "uniform" crops only if everything outside the window is one colour
        (then the image is the full render's); "dominant" fills the outside with the most
        frequent colour outside the window at calibration (the table) and always crops:
        the window is the full render's, outside it geometry such as the arm is not drawn
        (for the perception, whose rod and marker the window holds)."""
        super().__init__()
        if fill not in ("uniform", "dominant"):
            raise ValueError(f"fill: uniform or dominant, got {fill!r}")
        self.core, self.info, self.X_WC, self.fill = core, core.intrinsics(), X_WC, fill
        self.X_CW = X_WC.inverse().GetAsMatrix34()  # (3, 4), for window()
        self.world = scene_graph.world_frame_id()
        inspector = scene_graph.model_inspector()
        self.ids, corners = [], []
        chosen = None if window_ids is None else set(window_ids)
        for gid in inspector.GetAllGeometryIds():
            if inspector.GetPerceptionProperties(gid) is not None and (
                chosen is None or gid in chosen
            ):
                self.ids.append(gid)
                corners.append(_corners(inspector.GetShape(gid)))
        if any(c is None for c in corners):  # a mesh, say: full frames
            self.ids, corners = [], []
        self.corners = np.array(corners)  # (geometries, 3, 8), in the geometries' frames
        self.background: np.ndarray | None = None  # the image of the background; None: full
        self.query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        ).get_index()
        self.DeclareAbstractOutputPort(
            "color_image",
            lambda: AbstractValue.Make(ImageRgba8U(self.info.width(), self.info.height())),
            self._calc_image,
        )

    def window(self, query) -> tuple[int, int, int, int]:
        """(x0, y0, width, height) of the image window that holds every perceptible
        geometry's projected bounding box, with the margin, in steps of WINDOW_STEP_PX."""
        X_WG = np.array([query.GetPoseInWorld(gid).GetAsMatrix34() for gid in self.ids])
        p_W = X_WG[:, :, :3] @ self.corners + X_WG[:, :, 3:]  # (geometries, 3, 8)
        p = self.X_CW[:, :3] @ np.hstack(p_W) + self.X_CW[:, 3:]  # camera frame, (3, 8 x n)
        W, H = self.info.width(), self.info.height()
        if np.any(p[2] <= 1e-3):  # something at or behind the camera: no window
            return 0, 0, W, H
        u = self.info.focal_x() * p[0] / p[2] + self.info.center_x()
        v = self.info.focal_y() * p[1] / p[2] + self.info.center_y()
        return pixel_window(u, v, self.info)

    def _render(self, query, x0: int, y0: int, w: int, h: int) -> np.ndarray:
        i = self.info
        info = CameraInfo(w, h, i.focal_x(), i.focal_y(), i.center_x() - x0, i.center_y() - y0)
        c = self.core
        core = RenderCameraCore(
            c.renderer_name(), info, c.clipping(), c.sensor_pose_in_camera_body()
        )
        image = query.RenderColorImage(ColorRenderCamera(core, False), self.world, self.X_WC)
        return np.asarray(image.data)

    def _calc_image(self, context, output) -> None:
        query = self.get_input_port(self.query_port).Eval(context)
        W, H = self.info.width(), self.info.height()
        x0, y0, w, h = self.window(query) if self.background is not None else (0, 0, W, H)
        data = output.get_mutable_value().mutable_data
        if (w, h) == (W, H):
            data[:] = self._render(query, 0, 0, W, H)
            return
        np.copyto(data, self.background)  # a memcpy (filling with one colour is slower)
        data[y0 : y0 + h, x0 : x0 + w] = self._render(query, x0, y0, w, h)

    def calibrate(self, root_context) -> bool:
        """Render the full frame at the poses of `root_context` (a context of the diagram
        that holds this camera): if everything outside the window is one colour, crop from
        now on with it as the background. Returns whether the camera crops."""
        self.background = None
        if not self.ids:
            return False
        query = self.get_input_port(self.query_port).Eval(self.GetMyContextFromRoot(root_context))
        x0, y0, w, h = self.window(query)
        full = self._render(query, 0, 0, self.info.width(), self.info.height())
        outside = np.ones(full.shape[:2], dtype=bool)
        outside[y0 : y0 + h, x0 : x0 + w] = False
        pixels = full[outside]  # (N, 4); one colour? (np.unique would sort them: 0.2 s)
        if self.fill == "dominant" and len(pixels):
            packed = pixels.view(np.uint32).reshape(-1)
            values, counts = np.unique(packed[:: max(1, len(packed) // 20000)],
                                       return_counts=True)  # fmt: skip
            colour = np.array([values[np.argmax(counts)]], np.uint32).view(np.uint8)
            self.background = np.broadcast_to(colour, full.shape).copy()
        elif len(pixels) and np.all(pixels == pixels[0]):
            self.background = np.broadcast_to(pixels[0], full.shape).copy()
        return self.background is not None
