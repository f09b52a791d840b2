"""Rotation conversions: round trips, edge cases near 0 and pi, gradients."""

import math

import pytest
import torch

from training.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rot6d,
    rot6d_to_matrix,
)


def random_axis_angle(n, max_angle=math.pi - 1e-3, seed=0):
    g = torch.Generator().manual_seed(seed)
    axis = torch.nn.functional.normalize(
        torch.randn(n, 3, generator=g, dtype=torch.float64), dim=-1
    )
    return axis * torch.rand(n, 1, generator=g, dtype=torch.float64) * max_angle


def test_rodrigues_is_a_rotation_and_matches_known_case():
    r = axis_angle_to_matrix(random_axis_angle(100))
    eye = torch.eye(3, dtype=r.dtype).expand_as(r)
    torch.testing.assert_close(r @ r.transpose(-1, -2), eye)
    torch.testing.assert_close(torch.linalg.det(r), torch.ones(100, dtype=r.dtype))
    rz = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    torch.testing.assert_close(
        rz @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
        torch.tensor([0.0, 1, 0], dtype=torch.float64),
    )


@pytest.mark.parametrize("scale", [1.0, 1e-7, 0.0])
def test_axis_angle_round_trip(scale):
    aa = random_axis_angle(200) * scale
    torch.testing.assert_close(
        matrix_to_axis_angle(axis_angle_to_matrix(aa)), aa, atol=1e-7, rtol=0
    )


def test_axis_angle_round_trip_near_pi():
    aa = random_axis_angle(50, seed=3)
    aa = torch.nn.functional.normalize(aa, dim=-1) * (math.pi - 1e-6)
    r = axis_angle_to_matrix(aa)
    torch.testing.assert_close(axis_angle_to_matrix(matrix_to_axis_angle(r)), r, atol=1e-6, rtol=0)


def test_rot6d_round_trip_and_gram_schmidt():
    r = axis_angle_to_matrix(random_axis_angle(64))
    torch.testing.assert_close(rot6d_to_matrix(matrix_to_rot6d(r)), r)
    x = torch.randn(64, 6, dtype=torch.float64)
    m = rot6d_to_matrix(x)
    torch.testing.assert_close(torch.linalg.det(m), torch.ones(64, dtype=m.dtype))


def test_gradients_are_finite_at_zero():
    aa = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    axis_angle_to_matrix(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (random_axis_angle(3).requires_grad_(),))
