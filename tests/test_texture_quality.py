"""Border jump and off-skin share of completed textures (handtex.texture_quality)."""

import numpy as np

from handtex.texture_quality import border_jump, off_skin, off_skin_share, skin_reference

T = 64


def test_border_jump_is_zero_for_a_continued_texture_and_the_step_for_a_seam():
    mask = np.ones((T, T), bool)
    seen = np.zeros((T, T), bool)
    seen[:, : T // 2] = True
    flat = np.full((T, T, 3), 0.6)
    assert border_jump(flat, seen, mask) == 0.0
    seam = flat.copy()
    seam[:, T // 2 :] = 0.4  # a step of 0.2 = 51 levels
    assert abs(border_jump(seam, seen, mask) - 51.0) < 1e-6
    assert np.isnan(border_jump(flat, np.zeros_like(seen), mask))


def test_off_skin_finds_blue_but_not_shadowed_skin():
    skin = np.array([0.8, 0.55, 0.45])
    samples = np.stack([skin * s for s in np.linspace(0.5, 1.0, 20)])
    ref = skin_reference(samples)
    assert not off_skin(skin * 0.6, ref)  # a shadow scales the channels together
    assert off_skin(np.array([0.2, 0.4, 0.8]), ref)  # a blue fridge
    assert not off_skin(np.array([0.02, 0.01, 0.05]), ref)  # too dark to judge
    texture = np.tile(skin, (T, T, 1))
    texture[:8] = (0.2, 0.6, 0.3)
    assert abs(off_skin_share(texture, np.ones((T, T), bool), samples) - 8 / T) < 1e-9


def test_a_step_towards_green_counts_more_than_one_along_the_skin_tones():
    from handtex.texture_quality import OFF_SKIN_CHROMA, chromaticity, off_skin

    skin = np.array([0.80, 0.62, 0.52])  # pale skin
    reference = chromaticity(skin)
    # Two colours equally far from it in chromaticity: one redder (warm light, blood), one
    # greener (a pale grey-green ground), the step within the plain limit.
    total = skin.sum()
    step = 0.6 * OFF_SKIN_CHROMA / np.sqrt(2.0)
    redder = np.array([reference[0] + step, reference[1] - step])
    greener = np.array([reference[0] - step, reference[1] + step])
    colours = np.array([[*c, 1.0 - c.sum()] for c in (redder, greener)]) * total
    np.testing.assert_allclose(
        np.linalg.norm(chromaticity(colours) - reference, axis=1), 0.6 * OFF_SKIN_CHROMA
    )
    assert off_skin(colours, reference).tolist() == [False, True]
