"""HTML `model.pkl` reader: the release layout, resampling to 224, sampling, refusals.

The fixture is written by the tests at HTML's real 1024^2 (channel, column, row) layout
with a sparse index_map (a 300 x 240 texel rectangle, shuffled) and a tiny 3-component basis.
"""

import os
import pickle

import numpy as np
import pytest
from scipy import ndimage

from handtex.assets.safe_pickle import UnsafePickleError
from training.synth.html_texture import HTML_RESOLUTION, HTMLTextureModel, html_index_to_texel

R = HTML_RESOLUTION
ROWS, COLS = (350, 650), (200, 440)  # valid source rectangle [lo, hi)


def _colour(row, col, channel):
    """A linear function of position: its box average is its value at the box centre."""
    return 0.1 + 0.4 * row / R + 0.2 * col / R + 0.1 * channel


def _write_fixture(path, transpose_basis=False, **replace):
    rows, cols = np.meshgrid(np.arange(*ROWS), np.arange(*COLS), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    channel = np.repeat(np.arange(3), rows.size)
    rows, cols = np.tile(rows, 3), np.tile(cols, 3)
    index_map = channel * R * R + cols * R + rows  # the release's (c, col, row) flat layout
    order = np.random.default_rng(0).permutation(index_map.size)
    index_map, rows, cols, channel = index_map[order], rows[order], cols[order], channel[order]
    mean = 255.0 * _colour(rows, cols, channel)
    basis = np.zeros((index_map.size, 3), np.float32)
    basis[channel == 0, 0] = 25.5  # component 0: +0.1 red everywhere
    basis[:, 1:] = np.random.default_rng(1).normal(0, 5, (index_map.size, 2))
    data = {"mean": mean, "basis": basis.T if transpose_basis else basis, "index_map": index_map}
    data.update(replace)
    with open(path, "wb") as fh:
        pickle.dump(data, fh, protocol=2)
    return path


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return HTMLTextureModel(_write_fixture(tmp_path_factory.mktemp("html") / "model.pkl"))


def test_index_layout_is_channel_column_row():
    row, col, ch = html_index_to_texel(np.array([0, 1, R, R * R + 5 * R + 7]))
    np.testing.assert_array_equal(row, [0, 1, 0, 7])
    np.testing.assert_array_equal(col, [0, 0, 1, 5])
    np.testing.assert_array_equal(ch, [0, 0, 0, 1])


def test_mean_texture_resamples_the_1024_layout_to_224(model):
    tex = model.decode(np.zeros(0))
    assert tex.shape == (224, 224, 3) and tex.dtype == np.float32
    # The valid block lands where the 1024 rectangle maps (rows, not columns, first).
    scale = R / 224
    rr, cc = np.nonzero(model.mask)
    assert abs(rr.min() - ROWS[0] / scale) <= 1 and abs(rr.max() + 1 - ROWS[1] / scale) <= 1
    assert abs(cc.min() - COLS[0] / scale) <= 1 and abs(cc.max() + 1 - COLS[1] / scale) <= 1
    assert np.all(tex[~model.mask] == 0)
    # Interior texels are exact box averages of the linear colour: its value at the centre.
    interior = ndimage.binary_erosion(model.mask, iterations=1)
    r, c = np.nonzero(interior)
    src_r, src_c = (r + 0.5) * scale - 0.5, (c + 0.5) * scale - 0.5
    expected = np.stack([_colour(src_r, src_c, k) for k in range(3)], -1)
    np.testing.assert_allclose(tex[r, c], expected, atol=1e-4)  # float32 storage
    # Border texels are normalised by their coverage, so they stay in the colour's range.
    border = model.mask & ~interior
    assert tex[border].min() > 0.09


def test_components_add_to_the_mean(model):
    base = model.decode(np.zeros(1))
    red = model.decode(np.array([1.0]))
    diff = red - base
    np.testing.assert_allclose(diff[model.mask][:, 0], 0.1, atol=1e-5)
    np.testing.assert_allclose(diff[..., 1:], 0.0, atol=1e-6)
    with pytest.raises(ValueError):
        model.decode(np.zeros(model.num_components + 1))


def test_sample_is_deterministic_and_respects_n_components(model):
    a = model.sample(np.random.default_rng(3), n_components=2)
    b = model.sample(np.random.default_rng(3), n_components=2)
    assert a.texture.tobytes() == b.texture.tobytes()
    assert len(a.params["alpha"]) == 2 and a.params["source"] == "html"
    assert a.texture.min() >= 0 and a.texture.max() <= 1
    np.testing.assert_array_equal(a.mask, model.mask)
    full = model.sample(np.random.default_rng(3))
    assert len(full.params["alpha"]) == model.num_components == 3
    with pytest.raises(ValueError):
        model.sample(np.random.default_rng(0), n_components=4)


def test_transposed_basis_is_accepted(tmp_path, model):
    other = HTMLTextureModel(_write_fixture(tmp_path / "t.pkl", transpose_basis=True))
    alpha = np.array([0.5, -1.0, 2.0])
    np.testing.assert_allclose(other.decode(alpha), model.decode(alpha), atol=1e-6)


def test_malformed_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match="missing"):
        HTMLTextureModel(_without_index_map(tmp_path / "a.pkl"))
    with pytest.raises(ValueError, match="repeated"):
        HTMLTextureModel(
            _write_fixture(tmp_path / "b.pkl", index_map=np.zeros(3 * 300 * 240, np.int64))
        )
    with pytest.raises(ValueError, match="outside"):
        HTMLTextureModel(
            _write_fixture(tmp_path / "c.pkl", index_map=np.arange(3 * 300 * 240) + 3 * R * R)
        )


def _without_index_map(path):
    with open(path, "wb") as fh:
        pickle.dump({"mean": np.zeros(3), "basis": np.zeros((3, 1))}, fh, protocol=2)
    return path


class _Exploit:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_code_in_the_pickle_is_never_run(tmp_path):
    path = tmp_path / "evil.pkl"
    with open(path, "wb") as fh:
        pickle.dump({"mean": _Exploit()}, fh, protocol=2)
    with pytest.raises(UnsafePickleError):
        HTMLTextureModel(path)
