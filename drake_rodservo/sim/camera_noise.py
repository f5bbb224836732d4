"""Camera noise as a system of the Diagram: the image as the camera delivers it.

``CameraNoise`` sits after the ``RgbdSensor`` (``sim.scene.build_scene`` adds it when
camera.noise_std > 0), so every diagram built from the scene, the project's or a user's,
sees the same noisy frames. The noise of a frame is a window of a seeded field of Gaussian
pixel noise (grey levels) at an offset seeded by the frame's time: independent from frame
to frame to within the field's size, and far cheaper than drawing it anew (0.3 against
12 ms at 640 x 480). Adding the positive and subtracting the negative part with
saturation is clip(rgb + noise, 0, 255) exactly; the alpha channel stays.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

NOISE_MARGIN = 64  # px: the noise field is this much larger than the image on each axis


@lru_cache(maxsize=4)
def _noise_field(std: float, seed: int, height: int, width: int, channels: int):
    """A field of Gaussian pixel noise, larger than the image, as its positive and
    negative parts (uint8 each, never both nonzero at one element); a fourth (alpha)
    channel, if asked for, has none."""
    rng = np.random.default_rng(seed)
    shape = (height + NOISE_MARGIN, width + NOISE_MARGIN, 3)
    field = np.clip(np.rint(rng.normal(0.0, std, shape)), -255, 255)
    if channels == 4:
        field = np.concatenate([field, np.zeros(field.shape[:2] + (1,))], axis=2)
    return np.maximum(field, 0).astype(np.uint8), np.maximum(-field, 0).astype(np.uint8)


def noisy_frame(image: np.ndarray, std: float, seed: int, time: float,
                out: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """An RGB or RGBA uint8 image plus `std` grey levels of the noise of the frame at
    `time` (seconds); the image itself when std <= 0. `out` (an array of the image's
    shape and type, contiguous): written in place and returned."""
    image = np.asarray(image)
    if std <= 0:
        return image
    h, w, channels = image.shape
    up, down = _noise_field(float(std), int(seed), h, w, channels)
    dy, dx = np.random.default_rng([seed, int(round(time * 1e6))]).integers(0, NOISE_MARGIN, 2)
    window = np.s_[dy : dy + h, dx : dx + w]
    noisy = cv2.add(np.ascontiguousarray(image), up[window], dst=out)
    return cv2.subtract(noisy, down[window], dst=noisy)


class CameraNoise(LeafSystem):
    """Rendered RGBA image -> the same image with seeded Gaussian pixel noise.

    .. pydrake_system::

        name: camera_noise
        input_ports:
        - color_image
        output_ports:
        - color_image
    """

    def __init__(self, std: float, seed: int = 0):
        """`std`: grey levels of noise per channel; `seed`: the noise field's seed."""
        super().__init__()
        self.set_name("camera_noise")
        self._std, self._seed = float(std), int(seed)
        self.image_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self.DeclareAbstractOutputPort(
            "color_image",
            lambda: AbstractValue.Make(ImageRgba8U()),
            self._calc,
            prerequisites_of_calc={self.image_port.ticket(), self.time_ticket()},
        )

    def _calc(self, context, output):
        image = self.image_port.Eval(context)
        out = output.get_mutable_value()
        if out.width() != image.width() or out.height() != image.height():
            out.resize(image.width(), image.height())
        noisy_frame(image.data, self._std, self._seed, context.get_time(), out=out.mutable_data)
