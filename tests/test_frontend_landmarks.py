"""Landmark outputs carried from the crop to the image, against hand-computed cases."""

import math

import numpy as np
import pytest

from handtex.camera import apply_affine
from handtex.frontend.landmarks import (
    NORMALIZE_Z,
    crop_scale,
    is_mirrored,
    landmarks_to_image,
    right_hand_score,
    world_landmarks_to_image,
)
from handtex.frontend.roi import RotatedRect, rect_to_crop_matrix


@pytest.mark.parametrize("flip", [False, True])
def test_landmarks_back_to_image(flip):
    rect = RotatedRect(300, 200, 448, 448, 0.9)  # 2 image pixels per crop pixel
    m = rect_to_crop_matrix(rect, 224, flip)
    points = np.random.default_rng(1).uniform(100, 400, (21, 2))
    crop = np.concatenate([apply_affine(m, points), np.ones((21, 1))], axis=1)
    out = landmarks_to_image(crop, m)
    np.testing.assert_allclose(out[:, :2], points, atol=1e-9)
    np.testing.assert_allclose(out[:, 2], 2.0 / NORMALIZE_Z)  # z scaled like x, then / 0.4
    assert crop_scale(m) == pytest.approx(2.0)
    assert is_mirrored(m) == flip


def test_landmarks_batched():
    m = rect_to_crop_matrix(RotatedRect(112, 112, 224, 224), 224)
    lm = np.random.default_rng(2).uniform(0, 224, (3, 21, 3))
    out = landmarks_to_image(lm, m)
    np.testing.assert_allclose(out[..., :2], lm[..., :2])
    assert out.shape == (3, 21, 3)


def test_world_landmarks_turn_with_the_crop():
    world = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, -0.5]])
    m = rect_to_crop_matrix(RotatedRect(50, 50, 30, 30, math.pi / 2), 224)
    # WorldLandmarkProjection: x' = cos r x - sin r y, y' = sin r x + cos r y.
    np.testing.assert_allclose(
        world_landmarks_to_image(world, m), [[0, 1, 0.5], [-1, 0, -0.5]], atol=1e-12
    )
    mf = rect_to_crop_matrix(RotatedRect(50, 50, 30, 30, 0.0), 224, flip=True)
    np.testing.assert_allclose(
        world_landmarks_to_image(world, mf), [[-1, 0, 0.5], [0, 1, -0.5]], atol=1e-12
    )


def test_right_hand_score():
    # MediaPipe's score is "Left" for a mirrored selfie, i.e. right for an ordinary photo.
    np.testing.assert_allclose(right_hand_score(0.9, False), 0.9)
    np.testing.assert_allclose(right_hand_score(0.9, True), 0.1)
    np.testing.assert_allclose(right_hand_score([0.2, 0.2], [False, True]), [0.2, 0.8])
