"""UV conventions: v up, texel centres, and UV-space rasterization."""

import numpy as np

from handtex.assets import load_asset
from handtex.uv import texel_centres_uv, uv_attribute_map, uv_coverage_mask, uv_to_texel


def test_v_up_means_row_zero_is_the_top():
    np.testing.assert_allclose(
        uv_to_texel(np.array([[0.0, 1.0], [1.0, 0.0]]), 224, 224), [[0.0, 0.0], [224.0, 224.0]]
    )
    c = texel_centres_uv(4, 4)
    np.testing.assert_allclose(c[0, 0], [0.125, 0.875])
    np.testing.assert_allclose(uv_to_texel(c, 4, 4)[2, 3], [3.5, 2.5])


def test_baking_the_uvs_themselves_gives_the_texel_centres():
    """Interpolation inside UV triangles is exact for an affine attribute."""
    asset = load_asset()
    corner_uv = asset.uvs[asset.faces_uv]  # (F, 3, 2)
    baked, covered = uv_attribute_map(asset.uvs, asset.faces_uv, corner_uv, 64)
    np.testing.assert_allclose(baked[covered], texel_centres_uv(64, 64)[covered], atol=1e-9)
    assert covered.mean() > 0.2


def test_coverage_of_one_triangle():
    uvs = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    mask = uv_coverage_mask(uvs, np.array([[0, 1, 2]]), 8)
    # The lower-left half of UV space: texel centres with u + v <= 1 (v up, row 0 on top).
    rows, cols = np.indices((8, 8))
    expected = (cols + 0.5) / 8 + (1 - (rows + 0.5) / 8) <= 1.0 + 1e-9
    np.testing.assert_array_equal(mask, expected)
    assert mask[7, 0] and not mask[0, 7]


def test_uv_to_index_is_the_flat_id_of_the_texel_centre_it_lies_in():
    from handtex.uv import uv_to_index

    size = 8
    centres = texel_centres_uv(size, size).reshape(-1, 2)
    np.testing.assert_array_equal(uv_to_index(centres, size), np.arange(size * size))
    # v up: (0, 1) is the top-left texel, (1, 0) the bottom-right; outside clamps to the edge
    corners = np.array([[0.0, 1.0], [1.0, 0.0], [-0.5, 1.5], [1.5, -0.5]])
    assert uv_to_index(corners, size).tolist() == [0, size * size - 1, 0, size * size - 1]
