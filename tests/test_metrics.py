"""Texture metrics on hand-computed cases."""

import numpy as np
import pytest

from handtex.metrics import K1, l1_255, ssim


def test_l1_255_over_valid_texels():
    pred = np.zeros((2, 2, 3))
    target = np.zeros((2, 2, 3))
    target[0, 0] = [0.1, 0.2, 0.3]
    target[1, 1] = 1.0  # invalid texel: ignored
    mask = np.array([[True, True], [False, False]])
    assert l1_255(pred, target, mask) == pytest.approx((0.1 + 0.2 + 0.3) / 6 * 255)
    assert l1_255(pred, target) == pytest.approx((0.6 + 3.0) / 12 * 255)


def test_ssim_identical_is_one():
    rng = np.random.default_rng(0)
    x = rng.random((32, 32, 3))
    assert ssim(x, x) == pytest.approx(1.0)


def test_ssim_of_constant_images_is_the_luminance_term():
    a, b = np.full((24, 24, 3), 0.2), np.full((24, 24, 3), 0.6)
    c1 = K1**2
    expected = (2 * 0.2 * 0.6 + c1) / (0.2**2 + 0.6**2 + c1)  # no variance: contrast term = 1
    assert ssim(a, b) == pytest.approx(expected, rel=1e-6)


def test_ssim_drops_with_noise_and_ignores_invalid_texels():
    rng = np.random.default_rng(1)
    x = rng.random((32, 32, 3)) * 0.5 + 0.25
    noisy = np.clip(x + rng.normal(0, 0.2, x.shape), 0, 1)
    assert ssim(noisy, x) < 0.8
    mask = np.zeros((32, 32), bool)
    mask[:, :16] = True
    y = x.copy()
    y[:, 20:] = 0.0  # far from the valid half (window radius 5)
    assert ssim(y, x, mask) == pytest.approx(1.0)


def test_empty_or_mismatched_mask_is_an_error():
    x = np.zeros((4, 4, 3))
    with pytest.raises(ValueError):
        l1_255(x, x, np.zeros((4, 4), bool))
    with pytest.raises(ValueError):
        ssim(x, x, np.ones((3, 3), bool))
