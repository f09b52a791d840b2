"""service.encode's own PNG writer: what Pillow (an independent decoder) reads back is the
image, bit for bit, for every colour type, size and content, and floats are quantised."""

import io

import numpy as np
import pytest
from PIL import Image

from service.encode import png_bytes, png_many


def decoded(data: bytes) -> np.ndarray:
    img = Image.open(io.BytesIO(data))
    img.load()
    return np.asarray(img)


@pytest.mark.parametrize("shape", [(1, 1, 3), (7, 5, 3), (48, 64, 3), (33, 17, 4), (20, 30),
                                   (20, 30, 1)])  # fmt: skip
def test_png_round_trips_random_and_smooth_images(shape):
    rng = np.random.default_rng(sum(shape))
    noisy = rng.integers(0, 256, shape, dtype=np.uint8)
    smooth = (np.linspace(0, 255, int(np.prod(shape))).reshape(shape)).astype(np.uint8)
    for image in (noisy, smooth):
        back = decoded(png_bytes(image))
        np.testing.assert_array_equal(back.reshape(image.shape), image)
    mode = {3: "RGB", 4: "RGBA"}.get(shape[-1] if len(shape) == 3 else 1, "L")
    assert Image.open(io.BytesIO(png_bytes(noisy))).mode == mode


def test_png_of_floats_rounds_and_clips_to_8_bit():
    image = np.array([[[0.0, 0.5, 1.0], [-0.2, 1.7, 0.25]]])
    np.testing.assert_array_equal(decoded(png_bytes(image)), [[[0, 128, 255], [0, 255, 64]]])


def test_png_many_keeps_order_and_nones():
    a = np.zeros((4, 4, 3), np.uint8)
    b = np.full((2, 3, 3), 200, np.uint8)
    out = png_many([a, None, b])
    assert out[1] is None
    np.testing.assert_array_equal(decoded(out[0]), a)
    np.testing.assert_array_equal(decoded(out[2]), b)
