"""handtex.lighting: the spherical-harmonics shading fit, its conventions, and the posed
normals per texel it is fitted on."""

import numpy as np
import pytest

from handtex.lighting import (
    MIN_SAMPLES,
    Lighting,
    UVSurface,
    fit_lighting,
    sample_normals,
    sh_basis,
    shading_map,
)
from handtex.mesh import vertex_normals


def hemisphere(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) unit normals facing the camera (z < 0 in the OpenCV camera frame)."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = -np.abs(v[:, 2])
    return v


def test_the_basis_is_orthonormal_on_the_sphere():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(200_000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    b = sh_basis(v)
    gram = 4 * np.pi * (b.T @ b) / len(v)  # the integral over the sphere, Monte Carlo
    np.testing.assert_allclose(gram, np.eye(9), atol=0.02)


def test_a_known_light_is_recovered_up_to_the_albedo_scale():
    normals = hemisphere(4000)
    light = np.array([2.0, 0.1, -0.6, 0.3, 0.05, 0.0, -0.1, 0.05, 0.02])
    shading = sh_basis(normals) @ light
    albedo = np.array([0.8, 0.55, 0.45])
    fitted = fit_lighting(normals, shading[:, None] * albedo)
    # The scale convention: the seen samples' median shading is 1.
    got = sh_basis(normals) @ fitted.coefficients
    assert np.median(got) == pytest.approx(1.0, abs=1e-6)
    # The ridge on the higher bands shrinks them a little (by design): a small mean error.
    assert np.abs(got - shading / np.median(shading)).mean() < 0.01
    assert fitted.samples == 4000


def test_dark_outliers_do_not_bend_the_light():
    # Nails, creases and gaps are darker than their light says: the robust weights keep
    # 10% of them from pulling the fit.
    normals = hemisphere(4000, seed=2)
    light = np.array([2.0, 0.0, -0.8, 0.4, 0, 0, 0, 0, 0])
    shading = sh_basis(normals) @ light
    rgb = np.repeat(shading[:, None] * 0.6, 3, axis=1)
    rgb[::10] *= 0.3
    fitted = fit_lighting(normals, rgb)
    want = shading / np.median(shading[np.arange(len(shading)) % 10 != 0])
    got = sh_basis(normals) @ fitted.coefficients
    keep = np.arange(len(got)) % 10 != 0
    assert np.abs(got[keep] - want[keep]).mean() < 0.02


def test_too_few_samples_give_no_lighting():
    normals = hemisphere(MIN_SAMPLES - 1)
    fitted = fit_lighting(normals, np.full((len(normals), 3), 0.5))
    assert fitted.samples == 0
    np.testing.assert_allclose(fitted.shading(hemisphere(10)), 1.0)
    np.testing.assert_allclose(fitted.coefficients, Lighting.flat().coefficients)


def test_shading_is_clamped_to_the_range_seen():
    # Normals facing away from everything seen get the nearest seen shading, not the
    # harmonic extrapolated.
    normals = hemisphere(3000, seed=3)
    light = np.array([2.0, 0.0, -1.2, 0.0, 0, 0, 0.3, 0, 0])
    rgb = np.repeat((sh_basis(normals) @ light)[:, None] * 0.5, 3, axis=1)
    fitted = fit_lighting(normals, rgb)
    away = -hemisphere(100, seed=4)
    s = fitted.shading(away)
    assert (s >= fitted.lo - 1e-12).all() and (s <= fitted.hi + 1e-12).all()
    assert fitted.lo > 0


def test_lighting_json_names_its_model_and_clamp():
    fitted = fit_lighting(hemisphere(500), np.full((500, 3), 0.4))
    out = fitted.to_json()
    assert out["model"] == "sh2_grey" and len(out["coefficients"]) == 9
    assert out["clamp"][0] <= out["clamp"][1] and out["samples"] == 500


def test_texel_normals_are_the_posed_mesh_normals():
    from handtex.assets.format import load_asset

    asset = load_asset()
    size = 64
    surface = UVSurface(asset.uvs, asset.faces_uv, asset.faces, size)
    normals = surface.texel_normals(asset.vertices, asset.faces)
    covered = np.isfinite(normals).all(-1)
    assert covered.sum() == surface.covered.sum() > 0
    np.testing.assert_allclose(np.linalg.norm(normals[covered], axis=-1), 1.0, atol=1e-9)
    # Rotating the mesh rotates every texel's normal alike.
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    vertices = asset.vertices.astype(np.float64)
    normals = surface.texel_normals(vertices, asset.faces)
    turned = surface.texel_normals(vertices @ rot.T, asset.faces)
    np.testing.assert_allclose(turned[covered], normals[covered] @ rot.T, atol=1e-9)
    # A texel's normal is an average of its face's corner normals: close to one of them.
    vn = vertex_normals(vertices, asset.faces)
    corner = vn[surface.corners]  # (M, 3, 3)
    best = np.max(np.einsum("mkc,mc->mk", corner, normals[covered]), axis=1)
    assert np.median(best) > 0.95
    # The samples' normals are their texels'.
    uv = np.array([[0.5, 0.5], [0.01, 0.99]])
    got = sample_normals(normals, uv)
    assert got.shape == (2, 3)
    # Off the layout: NaN, and shading 1 there.
    flat = shading_map(fit_lighting(hemisphere(500), np.full((500, 3), 0.4)), normals)
    np.testing.assert_array_equal(flat[~covered], 1.0)
