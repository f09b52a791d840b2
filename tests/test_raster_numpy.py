"""The numpy rasterizer (handtex.raster) against the torch one, and its torch-free import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from handtex import raster
from tests._meshes import checker, icosphere, random_triangles
from training.render import interpolate, project, rasterize, texture


def _meshes():
    rng = np.random.default_rng(3)
    for _ in range(3):
        yield random_triangles(rng, 25, 20, 24), (20, 24)
    v, f = icosphere(4)
    v = v * np.array([0.8, 0.6, 0.5]) @ np.array([[0.8, 0.6, 0], [-0.6, 0.8, 0], [0, 0, 1]])
    k = np.array([[70.0, 0, 32], [0, 70.0, 30], [0, 0, 1]])
    yield (raster.project(v + [0.1, 0.0, 2.0], k), f), (60, 64)


@pytest.mark.parametrize("case", range(4))
def test_numpy_matches_torch(case: int) -> None:
    (verts, faces), size = list(_meshes())[case]
    uv_corners = np.random.default_rng(case).uniform(size=(len(faces), 3, 2))
    tex = checker(16, 4)
    ours = raster.rasterize(verts, faces, size)
    ref = rasterize(torch.tensor(verts)[None], torch.tensor(faces), size)
    np.testing.assert_array_equal(ours.face_id, ref.face_id[0].numpy())
    np.testing.assert_allclose(ours.bary, ref.bary[0].numpy(), atol=1e-10)
    np.testing.assert_allclose(ours.depth, ref.depth[0].numpy(), rtol=1e-10)
    assert ours.mask.mean() > 0.2
    culled = raster.rasterize(verts, faces, size, cull_backfaces=True)
    ref_culled = rasterize(
        torch.tensor(verts)[None], torch.tensor(faces), size, cull_backfaces=True
    )
    np.testing.assert_array_equal(culled.face_id, ref_culled.face_id[0].numpy())
    np.testing.assert_allclose(culled.bary, ref_culled.bary[0].numpy(), atol=1e-10)
    np.testing.assert_allclose(culled.depth, ref_culled.depth[0].numpy(), rtol=1e-10)

    uv = raster.interpolate(uv_corners, ours.face_id, ours.bary)
    uv_ref = interpolate(torch.tensor(uv_corners)[None], ref.face_id, ref.bary)[0].numpy()
    np.testing.assert_allclose(uv, uv_ref, atol=1e-10)
    rgb = np.where(ours.mask[..., None], raster.sample_texture(tex, uv), 0.0)
    tex_t = torch.tensor(tex).permute(2, 0, 1)[None]
    rgb_ref = texture(tex_t, torch.tensor(uv_ref)[None], ref.mask)[0].numpy()
    np.testing.assert_allclose(rgb, rgb_ref, atol=1e-10)


def test_sample_texture_matches_grid_sample_everywhere() -> None:
    rng = np.random.default_rng(4)
    tex = rng.uniform(size=(5, 7, 3))
    uv = rng.uniform(-0.3, 1.3, size=(9, 11, 2))  # includes the clamped border region
    ref = texture(torch.tensor(tex).permute(2, 0, 1)[None], torch.tensor(uv)[None])[0]
    np.testing.assert_allclose(raster.sample_texture(tex, uv), ref.numpy(), atol=1e-12)


@pytest.mark.parametrize("shape", [(9, 11), (5000,), (4097,), (1,), (0,)])
def test_a_float32_texture_is_looked_up_as_the_float64_one_is(shape) -> None:
    # OpenCV's remap (float32 maps) for float32 textures: the same weights and border clamp,
    # within float32 rounding; several map rows once there are more than REMAP_COLUMNS UVs.
    rng = np.random.default_rng(6)
    tex = rng.uniform(size=(13, 17, 4)).astype(np.float32)
    uv = rng.uniform(-0.3, 1.3, size=(*shape, 2))
    got = raster.sample_texture(tex, uv)
    assert got.shape == (*shape, 4) and got.dtype == np.float32
    np.testing.assert_allclose(got, raster.sample_texture(tex.astype(np.float64), uv), atol=2e-5)


def test_project_matches_torch() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform([-1, -1, 1], [1, 1, 3], size=(10, 3))
    k = np.array([[500.0, 1.0, 120], [0, 480.0, 100], [0, 0, 1]])
    ref = project(torch.tensor(pts)[None], torch.tensor(k))[0].numpy()
    np.testing.assert_allclose(raster.project(pts, k), ref)
    x = raster.project(pts, k)
    np.testing.assert_allclose(x[:, 1], 480 * pts[:, 1] / pts[:, 2] + 100)


def test_render_textured_numpy() -> None:
    v, f = icosphere(2)
    k = np.array([[60.0, 0, 16], [0, 60.0, 16], [0, 0, 1]])
    uvs = np.random.default_rng(0).uniform(size=(len(v), 2))
    rgb, face_id = raster.render_textured(v + [0, 0, 3], f, k, (32, 32), checker(8), uvs, f, 0.5)
    assert rgb.shape == (32, 32, 3)
    assert (rgb[face_id < 0] == 0.5).all() and (face_id >= 0).mean() > 0.3


def test_raster_imports_without_torch() -> None:
    code = (
        "import sys; import handtex.raster, handtex.back_project; "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
