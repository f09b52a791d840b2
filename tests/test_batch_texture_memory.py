"""service.batch.texture_memory: texels seen in any frame stay, colours average over the
frames that saw them (then a moving average), coverage is over the UV layout."""

import numpy as np
import pytest

from handtex.uv import texel_centres_uv
from service.batch.texture_memory import EveryNthCompletion, TextureMemory

SIZE = 16


def half(side: str) -> np.ndarray:
    """uv of every texel centre of the left or right half of the square."""
    uv = texel_centres_uv(SIZE, SIZE).reshape(-1, 2)
    return uv[uv[:, 0] < 0.5] if side == "left" else uv[uv[:, 0] >= 0.5]


def test_coverage_is_the_union_of_the_frames():
    memory = TextureMemory(SIZE)
    assert memory.coverage() == 0.0
    uv, rgb = memory(half("left"), np.full((SIZE * SIZE // 2, 3), 0.2))
    assert memory.coverage() == pytest.approx(0.5)
    assert len(uv) == SIZE * SIZE // 2
    memory(half("right"), np.full((SIZE * SIZE // 2, 3), 0.8))
    assert memory.coverage() == pytest.approx(1.0)
    uv, rgb = memory.samples()
    # The left half keeps the colour the first frame saw there, though the second did not.
    np.testing.assert_allclose(rgb[uv[:, 0] < 0.5], 0.2)
    np.testing.assert_allclose(rgb[uv[:, 0] >= 0.5], 0.8)


def test_colour_is_the_mean_over_frames_then_a_moving_average():
    memory = TextureMemory(SIZE, max_frames=4)
    uv = np.array([[0.5 / SIZE, 1.0 - 0.5 / SIZE]])  # the top-left texel's centre
    for value in (0.0, 0.4, 0.8):
        memory(uv, np.full((1, 3), value))
    np.testing.assert_allclose(memory.colour[0, 0], 0.4)  # (0 + 0.4 + 0.8) / 3
    memory(uv, np.full((1, 3), 0.4))  # 4 frames: the cap
    np.testing.assert_allclose(memory.colour[0, 0], 0.4)
    memory(uv, np.full((1, 3), 1.0))  # past the cap: weight 1 / 4
    np.testing.assert_allclose(memory.colour[0, 0], 0.4 + (1.0 - 0.4) / 5.0)
    assert memory.frames[0, 0] == 4


def test_many_pixels_in_one_texel_count_as_one_frame():
    memory = TextureMemory(SIZE)
    uv = np.full((50, 2), [0.5 / SIZE, 1.0 - 0.5 / SIZE])
    memory(uv, np.linspace(0, 1, 50)[:, None].repeat(3, 1))
    np.testing.assert_allclose(memory.colour[0, 0], 0.5)
    assert memory.frames[0, 0] == 1


def test_coverage_counts_only_the_uv_layout():
    mask = np.zeros((SIZE, SIZE), bool)
    mask[:, : SIZE // 4] = True  # a quarter of the square is the layout
    memory = TextureMemory(SIZE, mask)
    memory(half("left"), np.zeros((SIZE * SIZE // 2, 3)))
    assert memory.coverage() == pytest.approx(1.0)


def test_no_samples_changes_nothing():
    memory = TextureMemory(SIZE)
    uv, rgb = memory(np.zeros((0, 2)), np.zeros((0, 3)))
    assert uv.shape == (0, 2) and rgb.shape == (0, 3)
    with pytest.raises(ValueError, match="max_frames"):
        TextureMemory(SIZE, max_frames=0)


def test_every_nth_completion_reuses_the_last_texture_between_runs():
    calls = []

    def complete(uv, rgb):
        calls.append(len(uv))
        return np.full((4, 4, 3), float(len(calls)))

    every = EveryNthCompletion(complete, 3)
    outs = [every(np.zeros((n, 2)), np.zeros((n, 3)))[0, 0, 0] for n in range(1, 8)]
    assert calls == [1, 4, 7] and outs == [1, 1, 1, 2, 2, 2, 3] and every.runs == 3
    with pytest.raises(ValueError, match="every"):
        EveryNthCompletion(complete, 0)
