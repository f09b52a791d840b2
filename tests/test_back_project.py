"""Back-projection P(I, M, c): round trip through a rendered texture, and torch/numpy parity."""

from __future__ import annotations

import numpy as np
import torch

from handtex import back_project as np_back_project
from handtex import raster
from tests._meshes import box, checker
from training.render import back_project, edge_neighbours, render_textured
from training.render.back_project import visible_mask

SIZE = 64
K = torch.tensor([[80.0, 0, 32], [0, 80.0, 30], [0, 0, 1]], dtype=torch.float64)


def _scene():
    """A textured box in two poses (batch 2), rendered with antialiased edges."""
    v, f, uvs, fuv = box((1.0, 0.8, 0.6), n=3)
    verts = torch.tensor(v)
    rot = torch.tensor([[0.8, 0.0, 0.6], [0.0, 1.0, 0.0], [-0.6, 0.0, 0.8]], dtype=torch.float64)
    posed = torch.stack(
        [
            verts @ rot.T + torch.tensor([0.0, 0.0, 2.5]),
            verts @ rot + torch.tensor([0.1, -0.1, 2.2]),
        ]
    )
    faces, uvs, fuv = torch.tensor(f), torch.tensor(uvs), torch.tensor(fuv)
    tex = torch.tensor(checker(128, 4)).permute(2, 0, 1)[None]
    out = render_textured(
        posed,
        faces,
        K,
        (SIZE, SIZE),
        tex,
        uvs,
        fuv,
        background=0.3,
        neighbours=edge_neighbours(faces),
    )
    return posed, faces, uvs, fuv, tex, out


def test_round_trip_recovers_texture() -> None:
    posed, faces, uvs, fuv, tex, out = _scene()
    samples = back_project(out.rgb, posed, faces, K, uvs, fuv, erode=1)
    tex_np = tex[0].permute(1, 2, 0).numpy()
    for i in range(2):
        valid = samples.valid[i]
        expected = raster.sample_texture(tex_np, samples.uv[i][valid].numpy())
        err = np.abs(samples.rgb[i][valid].numpy() - expected).max(-1)
        assert valid.sum() > 300
        assert np.median(err) < 2 / 255
        # Away from edges the pixel colour IS the texture at the pixel's UV.
        assert np.quantile(err, 0.95) < 1e-9


def test_one_sample_per_visible_pixel() -> None:
    posed, faces, uvs, fuv, _, out = _scene()
    samples = back_project(out.rgb, posed, faces, K, uvs, fuv)
    for i in range(2):
        visible = out.face_id[i] >= 0
        valid = samples.valid[i]
        assert int(valid.sum()) == int(visible.sum())
        assert valid[: int(valid.sum())].all()  # a prefix, padding after
        pix = (samples.pixel[i][valid] - 0.5).long()
        assert visible[pix[:, 1], pix[:, 0]].all()
        assert len({tuple(p) for p in pix.tolist()}) == len(pix)  # no pixel twice
        torch.testing.assert_close(
            samples.rgb[i][valid], out.rgb[i].permute(1, 2, 0)[pix[:, 1], pix[:, 0]]
        )
    assert (samples.uv[~samples.valid] == 0).all()


def test_erode_drops_silhouette_pixels() -> None:
    face_id = -torch.ones(1, 9, 9, dtype=torch.long)
    face_id[0, 2:7, 1:9] = 0  # touches the right image border
    kept = visible_mask(face_id, erode=1)[0]
    assert kept.sum() == 3 * 7  # one ring removed, but not along the image border
    np.testing.assert_array_equal(np_back_project.visible_mask(face_id[0].numpy(), 1), kept)


def test_background_distance_gives_every_erosion_at_once() -> None:
    # Random silhouettes, some touching or filling the image: distance > e is the erosion by
    # e that the torch version computes (outside the image counts as foreground).
    rng = np.random.default_rng(11)
    for trial in range(20):
        h, w = (int(v) for v in rng.integers(3, 24, 2))
        face_id = torch.where(torch.tensor(rng.random((1, h, w)) < 0.85), 0, -1)
        if trial % 5 == 0:
            face_id[:] = 0
        distance = np_back_project.background_distance(face_id[0].numpy())
        for erode in range(4):
            np.testing.assert_array_equal(
                distance > erode, visible_mask(face_id, erode=erode)[0].numpy()
            )


def test_numpy_matches_torch() -> None:
    posed, faces, uvs, fuv, _, out = _scene()
    for erode in (0, 2):
        samples = back_project(out.rgb, posed, faces, K, uvs, fuv, erode=erode)
        for i in range(2):
            image = out.rgb[i].permute(1, 2, 0).numpy()
            ours = np_back_project.back_project(
                image,
                posed[i].numpy(),
                faces.numpy(),
                K.numpy(),
                uvs.numpy(),
                fuv.numpy(),
                erode=erode,
            )
            valid = samples.valid[i]
            np.testing.assert_allclose(ours.uv, samples.uv[i][valid].numpy(), atol=1e-10)
            np.testing.assert_allclose(ours.rgb, samples.rgb[i][valid].numpy(), atol=1e-12)
            np.testing.assert_array_equal(ours.pixel, samples.pixel[i][valid].numpy())
