"""Procedural skin textures and the baked per-texel maps they are built on."""

import logging

import numpy as np
import pytest
from scipy import ndimage

from handtex.assets import load_asset
from training.synth.skin import (
    TONE_LAB,
    SkinTextureModel,
    randomize_colors,
    relative_luminance,
    srgb_to_lab,
    tone_lab,
)
from training.synth.texture_maps import bake_texture_maps, texture_maps

log = logging.getLogger(__name__)

BARE = dict(glove=False, tattoo=False, ring=False, paint=False, nail_polish=False)


@pytest.fixture(scope="module")
def asset():
    return load_asset()


@pytest.fixture(scope="module")
def model(asset):
    return SkinTextureModel(asset)


def _changed(a, b, maps, tol=1e-3):
    """(N,) texels where two samples differ."""
    return np.abs(a.texture - b.texture).max(-1)[maps.rows, maps.cols] > tol


# ----------------------------------------------------------------------------- maps


def test_maps_are_cached_and_consistent(asset, model):
    maps = texture_maps(asset)
    assert maps is model.maps is texture_maps(asset)
    np.testing.assert_array_equal(maps.mask, asset.uv_mask)
    np.testing.assert_allclose(np.linalg.norm(maps.normal, axis=1), 1.0, atol=1e-5)
    # Palm faces +y: palm texels' normals point up, dorsum ones down; both halves exist.
    assert maps.normal[maps.palm_weight > 0.9, 1].min() > 0
    assert maps.normal[maps.palm_weight < 0.1, 1].max() < 0
    assert 0.3 < maps.palm_weight.mean() < 0.7
    assert set(np.unique(maps.finger_id)) == {-1, 0, 1, 2, 3, 4}
    # Fingertips: the texels nearest each tip vertex belong to that finger.
    for f in range(5):
        assert maps.finger_id[np.argmin(maps.tip_distance[:, f])] == f
    assert maps.nail.sum() == asset.nail_mask.sum()


def test_baking_a_rigidly_moved_asset_gives_the_same_hand_frame(asset):
    """Positions are in the joint-derived hand frame, so a MANO-like frame change is harmless."""
    from dataclasses import replace

    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], np.float32)
    shift = np.array([0.1, -0.2, 0.3], np.float32)
    moved = replace(
        asset, vertices=asset.vertices @ rot.T + shift, joints=asset.joints @ rot.T + shift
    )
    a, b = texture_maps(asset), bake_texture_maps(moved)
    np.testing.assert_allclose(a.position, b.position, atol=1e-5)
    np.testing.assert_array_equal(a.finger_id, b.finger_id)


# ----------------------------------------------------------------------------- sampling


def test_same_rng_state_gives_identical_bytes(model):
    a = model.sample(np.random.default_rng(7))
    b = model.sample(np.random.default_rng(7))
    assert a.texture.tobytes() == b.texture.tobytes() and a.params == b.params
    c = model.sample(np.random.default_rng(8))
    assert a.texture.tobytes() != c.texture.tobytes()


def test_values_in_range_and_zero_outside_the_mask(model, asset):
    rng = np.random.default_rng(0)
    for _ in range(16):
        s = model.sample(rng)
        assert s.texture.shape == (224, 224, 3) and s.texture.dtype == np.float32
        assert s.texture.min() >= 0.0 and s.texture.max() <= 1.0
        np.testing.assert_array_equal(s.mask, asset.uv_mask)
        assert not s.texture[~s.mask].any()


def test_tone_spans_very_light_to_very_dark(model):
    """Mean dorsum luminance falls monotonically over the tone scale; logs the range."""
    dorsum = model.maps.palm_weight < 0.1
    tones = np.arange(1, 11)
    lum, lightness = [], []
    for tone in tones:
        rgb = np.concatenate(
            [
                model.sample(np.random.default_rng(s), tone=float(tone), **BARE).texture[
                    model.maps.rows[dorsum], model.maps.cols[dorsum]
                ]
                for s in range(3)
            ]
        )
        lum.append(relative_luminance(rgb).mean())
        lightness.append(srgb_to_lab(rgb)[:, 0].mean())
    log.info("dorsum luminance Y by tone: %s", np.round(lum, 3).tolist())
    log.info("dorsum L* by tone: %s", np.round(lightness, 1).tolist())
    assert np.all(np.diff(lum) < 0)
    assert lum[0] > 0.45 and lum[-1] < 0.06  # very light .. very dark
    assert lightness[0] - lightness[-1] > 45


def test_default_tone_distribution_covers_the_whole_scale(model):
    rng = np.random.default_rng(1)
    tones = np.array([model.sample(rng).params["tone"] for _ in range(200)])
    counts = np.histogram(tones, bins=9, range=(1, 10))[0]
    assert counts.min() >= 10  # every unit of the scale is drawn
    assert tones.min() < 1.3 and tones.max() > 9.7


def test_tone_table_is_ordered_light_to_dark():
    assert np.all(np.diff(TONE_LAB[:, 0]) < 0)
    np.testing.assert_allclose(tone_lab(1.0), TONE_LAB[0])
    np.testing.assert_allclose(tone_lab(10.0), TONE_LAB[-1])
    np.testing.assert_allclose(tone_lab(1.5), (TONE_LAB[0] + TONE_LAB[1]) / 2)


@pytest.mark.parametrize("tone", [1.0, 5.0, 10.0])
def test_palm_is_lighter_and_less_saturated_than_the_dorsum(model, tone):
    m = model.maps
    s = model.sample(np.random.default_rng(2), tone=tone, **BARE)
    rgb = s.texture[m.rows, m.cols]
    lightness = srgb_to_lab(rgb)[:, 0]
    saturation = (rgb.max(1) - rgb.min(1)) / np.maximum(rgb.max(1), 1e-6)  # HSV saturation
    palm, dorsum = m.palm_weight > 0.9, m.palm_weight < 0.1
    assert lightness[palm].mean() > lightness[dorsum].mean() + 3
    assert saturation[palm].mean() < saturation[dorsum].mean()


def test_nails_differ_from_the_surrounding_skin(model):
    m = model.maps
    nail_img = m.to_image(m.nail)
    around = ndimage.binary_dilation(nail_img, iterations=3) & ~nail_img & m.mask
    for tone in (2.0, 9.0):
        s = model.sample(np.random.default_rng(3), tone=tone, **BARE)
        lab = srgb_to_lab(s.texture)
        delta = lab[nail_img].mean(0) - lab[around].mean(0)
        assert delta[0] > 2  # lighter
        assert np.linalg.norm(delta) > 4


def test_ring_changes_only_one_fingers_proximal_segment(model):
    m = model.maps
    for finger in (1, 3):
        base = model.sample(np.random.default_rng(4), ring=False, ring_finger=finger)
        ring = model.sample(np.random.default_rng(4), ring=True, ring_finger=finger)
        changed = _changed(base, ring, m, 1e-4)
        assert changed.sum() > 10
        assert np.all(m.finger_id[changed] == finger)
        t = model._finger_t[changed]
        assert t.min() > 0.15 and t.max() < 0.75  # on the proximal phalanx, not the tip


def test_glove_covers_most_texels_and_fingerless_spares_fingertips(model):
    m = model.maps
    for style in ("uniform", "stripes", "knit", "two_tone", "latex"):
        base = model.sample(np.random.default_rng(5), **BARE)
        glove = model.sample(
            np.random.default_rng(5), **{**BARE, "glove": True}, glove_style=style, fingerless=False
        )
        changed = _changed(base, glove, m)
        assert changed.mean() > 0.95, style
    fingerless = model.sample(np.random.default_rng(5), **{**BARE, "glove": True}, fingerless=True)
    changed = _changed(base, fingerless, m)
    tips = m.tip_distance.min(1) < 0.01
    assert not changed[tips].any()
    assert changed[m.finger_id == -1].mean() > 0.95


@pytest.mark.parametrize("style", ["circle", "star", "strokes", "tribal", "knuckles"])
def test_tattoo_darkens_the_dorsum_only(model, style):
    m = model.maps
    base = model.sample(np.random.default_rng(6), **BARE)
    ink = model.sample(
        np.random.default_rng(6),
        **{**BARE, "tattoo": True},
        tattoo_style=style,
        tattoo_coloured=False,
    )
    diff = (ink.texture - base.texture)[m.rows, m.cols]
    changed = np.abs(diff).max(-1) > 1e-3
    assert changed.sum() >= 5, style
    assert m.palm_weight[changed].max() < 0.5
    assert (diff[changed] <= 1e-6).all()  # ink only absorbs


def test_paint_adds_saturated_blobs(model):
    base = model.sample(np.random.default_rng(7), **BARE)
    paint = model.sample(np.random.default_rng(7), **{**BARE, "paint": True})
    m = model.maps
    changed = _changed(base, paint, m)
    assert 0.005 < changed.mean() < 0.6
    rgb = paint.texture[m.rows, m.cols]
    sat = lambda x: x.max(-1) - x.min(-1)  # noqa: E731
    assert sat(rgb[changed]).mean() > sat(base.texture[m.rows, m.cols][changed]).mean()


def test_overrides_change_only_their_component(model):
    """Child streams per component: enabling nail polish leaves every other texel alone."""
    m = model.maps
    base = model.sample(np.random.default_rng(8), **BARE)
    polish = model.sample(np.random.default_rng(8), **{**BARE, "nail_polish": True})
    changed = _changed(base, polish, m, 0.0)
    assert changed.any() and m.nail[changed].all()
    for key in ("tone", "variation", "knuckle"):
        assert base.params[key] == polish.params[key]


def test_unknown_override_is_an_error(model):
    with pytest.raises(ValueError, match="unknown texture parameters"):
        model.sample(np.random.default_rng(0), skin_colour=3)
    with pytest.raises(ValueError, match="unknown corner cases"):
        SkinTextureModel(load_asset(), corner_case_rates={"hat": 0.1})


def test_corner_case_rates_are_honoured(asset):
    always = SkinTextureModel(asset, corner_case_rates={"tattoo": 1.0, "glove": 0.0})
    rng = np.random.default_rng(9)
    params = [always.sample(rng).params for _ in range(5)]
    assert all(p["tattoo"] and not p["glove"] for p in params)


# ----------------------------------------------------------------------------- colour jitter


def test_randomize_colors_keeps_the_mask_and_range(model):
    s = model.sample(np.random.default_rng(10), **BARE)
    out = randomize_colors(s.texture, np.random.default_rng(0), s.mask)
    assert out.dtype == np.float32 and out.min() >= 0 and out.max() <= 1
    assert not out[~s.mask].any()
    assert np.abs(out - s.texture)[s.mask].mean() > 1e-3
    same = randomize_colors(
        s.texture,
        np.random.default_rng(0),
        s.mask,
        hue_degrees=0.0,
        saturation=(1.0, 1.0),
        brightness=(1.0, 1.0),
        contrast=(1.0, 1.0),
    )
    np.testing.assert_allclose(same, s.texture, atol=1e-6)


def test_hue_rotation_keeps_grey_grey():
    grey = np.full((4, 4, 3), 0.5, np.float32)
    out = randomize_colors(grey, np.random.default_rng(1), saturation=(1, 1), contrast=(1, 1))
    np.testing.assert_allclose(out[..., 0], out[..., 1], atol=1e-6)
    np.testing.assert_allclose(out[..., 1], out[..., 2], atol=1e-6)
