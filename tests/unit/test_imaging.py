"""PNG and .npy encoding of grid arrays."""

import io

import numpy as np
import pytest
from PIL import Image

from shared.imaging import gray_png, npy_bytes, rgb_png


def test_gray_png_maps_values_and_flips_rows():
    a = np.array([[0.0, 1.0], [0.5, np.nan]])     # row 0 is the south row
    img = np.asarray(Image.open(io.BytesIO(gray_png(a, 0.0, 1.0))))
    assert img.shape == (2, 2, 3)
    # north row (a[1]) is drawn first: 0.5 -> mid grey, NaN -> the unknown colour
    assert tuple(img[0, 0]) == (127, 127, 127) or tuple(img[0, 0]) == (128, 128, 128)
    assert tuple(img[0, 1]) == (200, 60, 60)
    assert tuple(img[1, 0]) == (255, 255, 255) and tuple(img[1, 1]) == (0, 0, 0)


def test_rgb_png_and_errors():
    rgb = np.zeros((3, 4, 3), dtype=np.uint8)
    rgb[0, 0] = (10, 20, 30)
    img = np.asarray(Image.open(io.BytesIO(rgb_png(rgb, flip_y=False))))
    assert tuple(img[0, 0]) == (10, 20, 30)
    with pytest.raises(ValueError):
        rgb_png(np.zeros((3, 4)))
    with pytest.raises(ValueError):
        gray_png(np.zeros(5))


def test_npy_round_trip():
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    assert np.array_equal(np.load(io.BytesIO(npy_bytes(a))), a)
