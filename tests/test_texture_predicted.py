"""`bench.texture_predicted`: renders back-projected through the service's predicted mesh."""

import numpy as np
import pytest

from bench.texture_predicted import PredictedSamples, build, cached
from training.texture.samples import build_pool, engine_version


@pytest.fixture(scope="module")
def heldout():
    return build_pool(seed=21, count=2, progress=False)


@pytest.fixture(scope="module")
def predicted(heldout):
    return build(21, 2, "models", 1, heldout.textures)


def test_samples_are_the_predicted_meshes_and_carry_their_quality(predicted):
    assert predicted.found.all() and predicted.engine == engine_version()
    for i in range(len(predicted)):
        uv, rgb, inner = predicted.item(i)
        assert len(uv) > 100 and ((uv >= 0) & (uv <= 1)).all()
        assert 0 <= rgb.min() and rgb.max() <= 1
        assert 0 < inner.sum() < len(inner)  # the kept ones lie farther inside: fewer
    assert ((predicted.on_hand >= 0) & (predicted.on_hand <= 1)).all()
    assert ((predicted.pck10 >= 0) & (predicted.pck10 <= 1)).all()
    assert (predicted.shading_l1 > 0).all()  # lit renders are not their albedo


def test_cache_round_trips_and_rejects_other_renders(tmp_path, heldout, predicted):
    path = tmp_path / "predicted.npz"
    predicted.save(path)
    again = cached(path, 21, 2, "models", 1, heldout.textures)
    assert again.engine == predicted.engine
    np.testing.assert_array_equal(again.uv, predicted.uv)
    loaded = PredictedSamples.load(path)
    assert isinstance(loaded.seed, int) and isinstance(loaded.engine, str)
    loaded.engine, loaded.found[:] = "default-older", False
    loaded.save(path)
    assert cached(path, 21, 2, "models", 1, heldout.textures).found.all()  # rebuilt
