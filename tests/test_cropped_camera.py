"""The cropped camera's window (sim.cropped_camera.pixel_window), without rendering."""

import numpy as np


def test_the_cropped_cameras_window_holds_its_pixels_and_the_principal_point():
    """A CameraInfo refuses a principal point outside its image (measured: the benchmark's
    sampler crashed on a rod far from the image centre), so the window always holds it."""
    from pydrake.systems.sensors import CameraInfo

    from drake_rodservo.sim.cropped_camera import WINDOW_MARGIN_PX, pixel_window

    info = CameraInfo(640, 480, 0.8)
    rng = np.random.default_rng(4)
    for _ in range(200):
        u0, v0 = rng.uniform(-50, 690), rng.uniform(-50, 530)
        u, v = u0 + rng.uniform(0, 150, 5), v0 + rng.uniform(0, 100, 5)
        x0, y0, w, h = pixel_window(u, v, info)
        assert 0 <= x0 and x0 + w <= 640 and 0 <= y0 and y0 + h <= 480
        assert 0 < info.center_x() - x0 < w and 0 < info.center_y() - y0 < h
        inside_u = np.clip(u, 0, 639)
        inside_v = np.clip(v, 0, 479)
        assert np.all(x0 <= np.maximum(inside_u - WINDOW_MARGIN_PX, 0))
        assert np.all(inside_u < x0 + w) and np.all(y0 <= inside_v) and np.all(inside_v < y0 + h)
        CameraInfo(w, h, info.focal_x(), info.focal_y(),
                   info.center_x() - x0, info.center_y() - y0)  # fmt: skip
