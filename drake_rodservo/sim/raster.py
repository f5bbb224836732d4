"""A rasterising camera on the CPU: the scene's boxes and cylinders drawn as polygons.

The camera's scene is flat-coloured primitives seen by a pinhole camera: a rod of
cylinder links, an arm of cylinders, boxes for the table, the clamp, the marker and any
occluder. ``RasterCamera`` reads the scene graph (its query object: the poses; its
inspector: the shapes, the perception properties, the perception role) and draws every
geometry with the perception role through the camera's intrinsics, farthest first (the
painter's order of the shapes' centres along the optical axis; the scene's shapes do not
interpenetrate but where the rod's links overlap, in one colour):

- a box: each face turned to the camera, the hull of its projected corners, shaded by
  its normal;
- a cylinder: the convex hull of its two projected end circles (a cylinder is the convex
  hull of its end discs, so this is its exact silhouette), sampled at CIRCLE_POINTS
  points each, lit as a round surface in BANDS bands across its width.

Colours are the perception properties' ``phong/diffuse``, lit as VTK lights a scene by
default (a light at the camera: ambient plus diffuse by the cosine to the viewer,
``shade``); edges are anti-aliased (OpenCV's LINE_AA at 1/16 px) so that a centerline
keeps sub-pixel accuracy. Its ``label_image`` fills each shape's render label. A shape
of another kind (a mesh, a sphere) is refused by name when the camera is built.

Why not a ``RenderEngine``: pydrake 1.51.1 lets a Python class derive from it and
``engine.RegisterVisual`` works when called from Python, but a SceneGraph that holds
geometry cannot use one: ``AddRenderer`` (or registering geometry after it) clones the
engine and passes it the scene's shapes, and that fails inside the bindings with
"return_value_policy = copy, but type is non-copyable" (measured: one Box anchored to a
fresh SceneGraph is enough). So the raster camera is a LeafSystem on the scene graph's
query port, in place of the RgbdSensor, with the sensor's port names.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, QueryObject, RenderCameraCore, RenderLabel
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageLabel16I, ImageRgba8U

CIRCLE_POINTS = 24  # points per end circle of a cylinder's silhouette
SHIFT = 4  # sub-pixel bits of OpenCV's polygon fill (1/16 px)
OFFSET = (0.0, -0.5)  # px (u, v) onto VTK's image: its rows sit half a pixel up (measured)
INSET_PX = 0.5  # the fill's outline pixels, taken back from each side
LINE = cv2.LINE_8  # VTK renders without anti-aliasing: hard edges at sub-pixel vertices
AMBIENT = 0.2  # the light's share that reaches every face
BANDS = 5  # shading bands across a cylinder's width
CAP_COS = 0.05  # a cylinder's end disc is drawn where it faces the camera more than this


class RasterShapeError(ValueError):
    """A geometry the raster camera cannot draw; the message names it."""


def lit(cos):
    """The lit share of a diffuse colour for the cosine (a number or an array) between a
    surface's normal and the direction to the camera: ambient plus diffuse by the cosine (a
    headlight, as VTK's default light)."""
    return np.minimum(1.0, AMBIENT + (1.0 - AMBIENT) * np.clip(cos, 0.0, None))


def shade(normal_C: np.ndarray, towards_camera_C: np.ndarray) -> float:
    """The lit share of a face's diffuse colour (``lit`` of its normal's cosine)."""
    return float(lit(float(np.dot(normal_C, towards_camera_C))))


class _Shape:
    """One perceptible geometry: its kind, size (m), colour and label."""

    def __init__(self, name: str, shape, properties):
        if isinstance(shape, Box):
            self.kind, size = "box", (shape.width(), shape.depth(), shape.height())
        elif isinstance(shape, Cylinder):
            self.kind, size = "cylinder", (shape.radius(), shape.length())
        else:
            raise RasterShapeError(f"camera.renderer raster: cannot draw {name}, a "
                                   f"{type(shape).__name__} (boxes and cylinders only; "
                                   "camera.renderer vtk draws any shape)")  # fmt: skip
        self.size = np.asarray(size, dtype=float)
        self.rgba = np.array([0.9, 0.9, 0.9, 1.0])
        if properties.HasProperty("phong", "diffuse"):
            c = properties.GetProperty("phong", "diffuse")
            self.rgba = np.array([c.r(), c.g(), c.b(), c.a()])
        label = RenderLabel.kDontCare
        if properties.HasProperty("label", "id"):
            label = properties.GetProperty("label", "id")
        self.label = int(label)


class RasterCamera(LeafSystem):
    """Input ``query_object``; outputs ``color_image`` (ImageRgba8U) and ``label_image``
    (ImageLabel16I), the camera's size (see the module docstring).

    .. pydrake_system::

        name: camera
        input_ports:
        - query_object
        output_ports:
        - color_image
        - label_image
    """

    def __init__(self, scene_graph, core: RenderCameraCore, X_WC: RigidTransform,
                 clear_color=(204 / 255, 229 / 255, 1.0, 1.0)):  # fmt: skip
        """`core`: the camera's intrinsics (and sensor pose); `X_WC`: its pose in the world
        (Drake's camera frame: z along the optical axis, x right, y down); `clear_color`:
        the background's RGBA in [0, 1] (VTK's default, or the table's where the table is
        the background)."""
        super().__init__()
        self.set_name("camera")
        info = self.info = core.intrinsics()
        self.K = (info.focal_x(), info.focal_y(), info.center_x(), info.center_y())
        self.X_CW = (X_WC @ core.sensor_pose_in_camera_body()).inverse()
        self.clear = np.round(255 * np.asarray(clear_color, dtype=float)).astype(np.uint8)
        inspector = scene_graph.model_inspector()
        self.ids, self.shapes = [], []
        for gid in inspector.GetAllGeometryIds():
            props = inspector.GetPerceptionProperties(gid)
            if props is not None:
                self.ids.append(gid)
                self.shapes.append(_Shape(inspector.GetName(gid), inspector.GetShape(gid),
                                          props))  # fmt: skip
        kinds = [shape.kind for shape in self.shapes]
        self._boxes = [i for i, k in enumerate(kinds) if k == "box"]
        self._cylinders = np.array([i for i, k in enumerate(kinds) if k == "cylinder"], int)
        self._cylinder_size = np.array([self.shapes[i].size for i in self._cylinders]).reshape(
            -1, 2)  # fmt: skip
        self._cylinder_rgb = np.array([255 * self.shapes[i].rgba[:3] for i in self._cylinders]
                                      ).reshape(-1, 3)  # fmt: skip
        self.query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject()))  # fmt: skip
        w, h = info.width(), info.height()
        self._background = np.broadcast_to(self.clear, (h, w, 4)).copy()
        self.color_port = self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U(w, h)), self._calc_color
        )
        self.label_port = self.DeclareAbstractOutputPort(
            "label_image", lambda: AbstractValue.Make(ImageLabel16I(w, h)), self._calc_label
        )

    def color_image_output_port(self):
        return self.color_port

    def label_image_output_port(self):
        return self.label_port

    def query_object_input_port(self):
        return self.query_port

    def parts(self, query) -> list:
        """(polygon in 1/16 px, RGBA 0-255, label) of every visible part at the query's
        poses, the shapes farthest first (the painter's order of their centres' depths; a
        shape's parts in their own order)."""
        X_CW = self.X_CW.GetAsMatrix34()
        X_WG = np.array([query.GetPoseInWorld(gid).GetAsMatrix34() for gid in self.ids])
        R = X_CW[:, :3] @ X_WG[:, :, :3]  # (n, 3, 3): R_CG
        p = (X_CW[:, :3] @ X_WG[:, :, 3:])[:, :, 0] + X_CW[:, 3]  # (n, 3): p_CG
        shapes = [[] for _ in self.shapes]
        for i in self._boxes:
            shapes[i] = _box_parts(self.shapes[i], RigidTransform(np.c_[R[i], p[i]]), self.K)
        if len(self._cylinders):
            for i, parts in zip(self._cylinders, _cylinders_parts(
                    self._cylinder_size, self._cylinder_rgb, R[self._cylinders],
                    p[self._cylinders], self.K), strict=True):  # fmt: skip
                shapes[i] = parts
        order = np.argsort(-p[:, 2], kind="stable")
        return [(polygon, color, self.shapes[i].label) for i in order
                for polygon, color in shapes[i]]  # fmt: skip

    def _calc_color(self, context, output):
        image = output.get_mutable_value().mutable_data
        np.copyto(image, self._background)  # a memcpy (filling with one colour is slower)
        for polygon, color, _ in self.parts(self.query_port.Eval(context)):
            cv2.fillPoly(image, [polygon], color, lineType=LINE, shift=SHIFT)

    def _calc_label(self, context, output):
        image = output.get_mutable_value().mutable_data
        image[:] = int(RenderLabel.kEmpty)
        for polygon, _, label in self.parts(self.query_port.Eval(context)):
            cv2.fillPoly(image, [polygon], label, lineType=cv2.LINE_8, shift=SHIFT)


def _pixels(points_C: np.ndarray, K) -> np.ndarray:
    """Pixel coordinates (..., 2) of camera-frame points (..., 3) through the pinhole K
    (fx, fy, cx, cy), on VTK's image (OFFSET)."""
    fx, fy, cx, cy = K
    z = points_C[..., 2]
    return np.stack([fx * points_C[..., 0] / z + cx + OFFSET[0],
                     fy * points_C[..., 1] / z + cy + OFFSET[1]], axis=-1)  # fmt: skip


def _project(points_C: np.ndarray, K) -> np.ndarray | None:
    """Pixel coordinates (n, 2) of camera-frame points (n, 3), None if any is behind."""
    return None if np.any(points_C[:, 2] <= 1e-6) else _pixels(points_C, K)


def _fixed(pixels: np.ndarray) -> np.ndarray:
    """A convex polygon in OpenCV's fixed point (1/16 px), from pixels (n, 2)."""
    hull = cv2.convexHull(np.round(pixels * (1 << SHIFT)).astype(np.int32))
    return hull.reshape(-1, 2)


def _color(shape: _Shape, share: float) -> tuple:
    rgb = np.clip(np.round(255 * share * shape.rgba[:3]), 0, 255)
    return (*rgb.tolist(), 255.0)


def _box_parts(shape: _Shape, X_CG: RigidTransform, K) -> list:
    """A box's visible faces (those turned to the camera), each shaded by its normal:
    [(polygon, colour), ...]."""
    half = 0.5 * shape.size
    R, p = X_CG.rotation().matrix(), X_CG.translation()
    inset = INSET_PX * p[2] / K[0]  # metres of half a pixel at the box's depth
    parts = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n_C = sign * R[:, axis]
            center = p + half[axis] * n_C
            towards = -center / np.linalg.norm(center)
            if np.dot(n_C, towards) <= 0:
                continue  # a face turned away
            u, v = [a for a in range(3) if a != axis]
            hu, hv = max(half[u] - inset, 0.5 * half[u]), max(half[v] - inset, 0.5 * half[v])
            corners = [center + su * hu * R[:, u] + sv * hv * R[:, v]
                       for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]  # fmt: skip
            pixels = _project(np.array(corners), K)
            if pixels is None:
                continue
            parts.append((_fixed(pixels), _color(shape, shade(n_C, towards))))
    return parts


_ANGLES = np.linspace(0.0, 2 * np.pi, CIRCLE_POINTS, endpoint=False)
_RING = np.c_[np.cos(_ANGLES), np.sin(_ANGLES), np.zeros(CIRCLE_POINTS)]


def _cylinders_parts(size, rgb, R, p, K) -> list:
    """For each of n cylinders (size (n, 2): radius, length; rgb (n, 3) 0-255; R_CG
    (n, 3, 3), p_CG (n, 3)): [(polygon, colour), ...], the silhouette (the hull of its end
    circles) and BANDS - 1 narrower bands along its axis lit as a round surface (the band
    facing the camera brightest), then the end disc turned to the camera where it shows.
    One numpy pass for all (a cylinder at or behind the camera plane: none)."""
    inset = INSET_PX * p[:, 2] / K[0]
    radius = np.maximum(size[:, 0] - inset, 0.5 * size[:, 0])[:, None]
    half = 0.5 * np.maximum(size[:, 1] - 2 * inset, 0.5 * size[:, 1])[:, None]
    axis = R[:, :, 2]
    ends = np.stack([p - half * axis, p + half * axis], axis=1)  # (n, 2, 3)
    ring = radius[:, :, None] * (
        _RING[None, :, 0:1] * R[None, :, :, 0].transpose(1, 0, 2)
        + _RING[None, :, 1:2] * R[None, :, :, 1].transpose(1, 0, 2)
    )
    towards = -p / np.linalg.norm(p, axis=1, keepdims=True)
    side = np.cross(axis, towards)
    side_norm = np.linalg.norm(side, axis=1, keepdims=True)
    side = np.where(side_norm > 1e-9, side / np.maximum(side_norm, 1e-12), R[:, :, 0])
    facing = np.cross(side, axis)
    facing *= np.sign(np.sum(facing * towards, axis=1, keepdims=True) + 1e-12)
    cos_facing = np.sum(facing * towards, axis=1)  # of the surface turned to the camera
    cap_cos = np.sum(axis * towards, axis=1)  # > 0: the far end's disc faces the camera
    share = np.empty((len(p), BANDS + 1))
    for k in range(BANDS):
        mid = 1.0 - (k + 0.5) / BANDS
        share[:, k] = lit(np.sqrt(1 - mid * mid) * cos_facing)
    share[:, BANDS] = lit(np.abs(cap_cos))
    colors = np.clip(np.round(share[:, :, None] * rgb[:, None, :]), 0, 255)
    # every point to project: the two circles, then the bands' corners
    circles = (ends[:, :, None, :] + ring[:, None, :, :]).reshape(len(p), -1, 3)
    s = (1.0 - np.arange(1, BANDS) / BANDS)[None, :, None, None]  # (1, B - 1, 1, 1)
    corners = (
        ends[:, None, [0, 0, 1, 1], :]
        + np.array([-1, 1, 1, -1])[None, None, :, None]
        * s
        * radius[:, :, None, None]
        * side[:, None, None, :]
    )  # (n, B - 1, 4, 3)
    points = np.concatenate([circles, corners.reshape(len(p), -1, 3)], axis=1)
    zs = points[:, :, 2]
    fixed = np.round(_pixels(points, K) * (1 << SHIFT)).astype(np.int32)
    out = []
    m = 2 * CIRCLE_POINTS
    for i in range(len(p)):
        if np.any(zs[i] <= 1e-6):
            out.append([])
            continue
        hull = cv2.convexHull(fixed[i, :m]).reshape(-1, 2)
        parts = [(hull, (*colors[i, 0].tolist(), 255.0))]
        for k in range(1, BANDS):
            quad = fixed[i, m + 4 * (k - 1) : m + 4 * k]
            parts.append((quad, (*colors[i, k].tolist(), 255.0)))
        if abs(cap_cos[i]) > CAP_COS:  # (seen edge-on, a disc is a sliver: left out)
            disc = fixed[i, :CIRCLE_POINTS] if cap_cos[i] < 0 else fixed[i, CIRCLE_POINTS:m]
            parts.append((disc, (*colors[i, BANDS].tolist(), 255.0)))
        out.append(parts)
    return out
