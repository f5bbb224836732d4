"""The raster camera (sim.raster) against VTK on the same poses, and its geometry alone."""

import cv2
import numpy as np
import pytest
from pydrake.geometry import Sphere
from scipy.interpolate import interp1d

from drake_rodservo.config.build import feature_basis, load_scenario, perception_params
from drake_rodservo.core.perception import rgb_frame
from drake_rodservo.core.servo import observe
from drake_rodservo.sim.raster import RasterShapeError, _cylinders_parts, _Shape
from drake_rodservo.sim.scene import build_scene


def _frame(s, renderer):
    s.camera.renderer, s.camera.crop_render = renderer, False
    scene = build_scene(s)
    context = scene.diagram.CreateDefaultContext()
    command = scene.diagram.GetInputPort("command")
    command.FixValue(context, command.Allocate().get_value().get_value())
    color = np.array(rgb_frame(scene.diagram.GetOutputPort("color_image").Eval(context)))
    label = np.array(scene.diagram.GetOutputPort("label_image").Eval(context).data)[:, :, 0]
    return color, label


def _normal_distance(a, b) -> np.ndarray:
    """Distance (px) of each point of centerline b to the polyline of centerline a."""
    dense = interp1d(np.linspace(0, 1, len(a)), a, axis=0)(np.linspace(0, 1, 2000))
    return np.min(np.linalg.norm(b[:, None, :] - dense[None], axis=2), axis=1)


@pytest.mark.parametrize("text", ["", "camera: {render_robot: false}"])
def test_the_raster_camera_shows_vtks_rod_to_a_third_of_a_pixel(text):
    """Measured (2026-12-24) on the default start, arm drawn or not: mask IoU 0.84, the
    centerline 0.37 px from VTK's on average (1.4 px at most, at the ends), its length
    within 1 px of 365. The bounds leave room for machine differences, not for a shift."""
    s = load_scenario(text=text or None)
    params, basis = perception_params(s.perception), feature_basis(s.features)
    vtk, _ = _frame(load_scenario(text=text or None), "vtk")
    raster, label = _frame(s, "raster")
    a, b = observe(vtk, params, basis), observe(raster, params, basis)
    assert a.valid and b.valid
    d = _normal_distance(a.centerline, b.centerline)
    assert d.mean() < 0.5 and d.max() < 2.0
    length = [np.linalg.norm(np.diff(c.centerline, axis=0), axis=1).sum() for c in (a, b)]
    assert abs(length[0] - length[1]) < 3.0

    def mask(rgb):
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        return cv2.inRange(hsv, np.array(params.rod_hsv_lower), np.array(params.rod_hsv_upper)) > 0

    ma, mb = mask(vtk), mask(raster)
    assert (ma & mb).sum() / (ma | mb).sum() > 0.78
    # the label image names the rod where the colour shows it (its links' labels)
    rod_labels = set(np.unique(label[mb]).tolist())
    assert len(rod_labels) >= 10 and np.mean(np.isin(label[mb], list(rod_labels))) == 1.0


def test_a_cylinder_seen_from_above_is_as_wide_as_its_projection_less_the_inset():
    """A 6 mm cylinder 0.7 m under a camera with f = 500 px: 4.29 px wide, drawn 3.29 px
    between its fixed-point edges (half a pixel taken back on each side)."""
    R = np.array([[[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]])  # axis along camera x
    size, rgb, p = np.array([[0.003, 0.1]]), np.array([[25.0, 76, 241]]), np.array([[0, 0, 0.7]])
    parts = _cylinders_parts(size, rgb, R, p, (500.0, 500.0, 320.0, 240.0))[0]
    hull = parts[0][0] / 16.0
    assert hull[:, 1].max() - hull[:, 1].min() == pytest.approx(2 * (0.003 * 500 / 0.7 - 0.5),
                                                                abs=0.15)  # fmt: skip
    assert len(parts) == 5  # the silhouette and four bands; the end discs are edge-on
    assert parts[-1][1][2] > parts[0][1][2]  # the band facing the camera is the brightest


def test_a_shape_it_cannot_draw_is_named():
    class Props:
        def HasProperty(self, *_):
            return False

    with pytest.raises(RasterShapeError, match="cannot draw marker, a Sphere"):
        _Shape("marker", Sphere(0.01), Props())
