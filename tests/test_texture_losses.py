"""Weak texture losses on hand-computed cases."""

import pytest
import torch

from training.texture.losses import fourier_loss, masked_l1, weak_loss


def test_masked_l1_counts_only_observed_texels():
    pred = torch.zeros(1, 3, 4, 4)
    target = torch.zeros(1, 3, 4, 4)
    target[0, :, 0, 0] = 0.3  # observed, error 0.3 on 3 channels
    target[0, :, 3, 3] = 0.9  # not observed
    mask = torch.zeros(1, 1, 4, 4)
    mask[0, 0, 0, 0] = mask[0, 0, 0, 1] = 1  # two observed texels
    assert masked_l1(pred, target, mask).item() == pytest.approx(0.3 * 3 / (2 * 3))


def test_masked_l1_averages_per_texture_then_batch():
    pred = torch.zeros(2, 3, 2, 2)
    target = torch.ones(2, 3, 2, 2)
    target[1] = 0.5
    mask = torch.ones(2, 1, 2, 2)
    mask[1, 0, 0] = 0  # second texture has fewer observations but the same weight
    assert masked_l1(pred, target, mask).item() == pytest.approx((1.0 + 0.5) / 2)


def test_empty_mask_gives_zero_not_nan():
    out = masked_l1(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 4), torch.zeros(1, 1, 4, 4))
    assert out.item() == 0.0


def test_fourier_loss_is_zero_for_identical_and_for_shifted_maps():
    torch.manual_seed(0)
    x = torch.rand(2, 3, 8, 8)
    mask = torch.ones(2, 1, 8, 8)
    assert fourier_loss(x, x, mask).item() == pytest.approx(0.0, abs=1e-6)
    # |DFT| ignores circular shifts: the frequency term compares content, not placement
    shifted = torch.roll(x, shifts=(2, 3), dims=(2, 3))
    assert fourier_loss(shifted, x, mask).item() == pytest.approx(0.0, abs=1e-5)


def test_fourier_loss_of_a_constant_offset_is_its_dc_term():
    pred, target = torch.full((1, 1, 4, 4), 0.5), torch.zeros(1, 1, 4, 4)
    mask = torch.ones(1, 1, 4, 4)
    # ortho DFT of a constant c on N = 16 texels: c * sqrt(N) at DC, 0 elsewhere; rfft2 keeps
    # 4 x 3 = 12 bins
    assert fourier_loss(pred, target, mask).item() == pytest.approx(0.5 * 4 / 12)


def test_weak_loss_combines_terms():
    torch.manual_seed(0)
    pred, target = torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8)
    mask = (torch.rand(1, 1, 8, 8) > 0.5).float()
    out = weak_loss(pred, target, mask, lambda_freq=0.25)
    assert out["loss"].item() == pytest.approx(out["l1"].item() + 0.25 * out["fourier"].item())
