"""The torch renderer: reference agreement, perspective correctness, gradients, optimisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests._meshes import box, checker, icosphere, random_triangles
from training.render import (
    antialias,
    edge_neighbours,
    interpolate,
    project,
    rasterize,
    render_silhouette,
    render_textured,
    texture,
)

H, W = 13, 17


def brute_force_rasterize(verts: np.ndarray, faces: np.ndarray, height: int, width: int):
    """Obviously-correct reference: every pixel against every face, nearest 1/z wins."""
    face_id = -np.ones((height, width), np.int64)
    bary = np.zeros((height, width, 3))
    depth = np.zeros((height, width))
    for y in range(height):
        for x in range(width):
            px, py = x + 0.5, y + 0.5
            best = -np.inf
            for f, (a, b, c) in enumerate(verts[faces]):
                area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
                if area == 0:
                    continue
                l0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area
                l1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area
                lam = np.array([l0, l1, 1.0 - l0 - l1])
                if (lam < 0).any():
                    continue
                w = lam / np.array([a[2], b[2], c[2]])
                if w.sum() > best:
                    best = w.sum()
                    face_id[y, x], depth[y, x], bary[y, x] = f, 1.0 / w.sum(), w / w.sum()
    return face_id, bary, depth


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_rasterize_matches_brute_force(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(0)
    meshes = [random_triangles(rng, 12, H, W) for _ in range(3)]
    verts = torch.tensor(np.stack([v for v, _ in meshes]), dtype=dtype)
    faces = torch.tensor(meshes[0][1])
    frags = rasterize(verts, faces, (H, W))
    assert frags.face_id.dtype == torch.long and frags.bary.dtype == dtype
    tol = 1e-9 if dtype == torch.float64 else 1e-4
    covered = 0
    for i, (v, f) in enumerate(meshes):
        ref_id, ref_bary, ref_depth = brute_force_rasterize(v, f, H, W)
        got = frags.face_id[i].numpy()
        same = got == ref_id
        # float32 may flip pixels whose centre sits within rounding of an edge or a depth tie.
        assert same.mean() >= (1.0 if dtype == torch.float64 else 0.99)
        np.testing.assert_allclose(frags.bary[i].numpy()[same], ref_bary[same], atol=tol)
        np.testing.assert_allclose(frags.depth[i].numpy()[same], ref_depth[same], rtol=tol)
        covered += (ref_id >= 0).sum()
    assert covered > 0.2 * 3 * H * W  # the random meshes really cover the image


def test_rasterize_chunking_and_culling() -> None:
    rng = np.random.default_rng(1)
    v, f = random_triangles(rng, 30, 32, 32)
    verts = torch.tensor(v)[None]
    faces = torch.tensor(f)
    full = rasterize(verts, faces, (32, 32))
    small = rasterize(verts, faces, (32, 32), chunk=7)
    assert torch.equal(full.face_id, small.face_id)
    behind = verts.clone()
    behind[..., 2] = -1.0  # everything behind the camera
    assert (rasterize(behind, faces, (32, 32)).face_id == -1).all()


def test_both_windings_drawn_and_ties_to_smallest_id() -> None:
    # The same triangle twice, once per winding, at one depth: both cover, the lower id wins.
    tri = torch.tensor([[[1.0, 1.0, 2.0], [9.0, 2.0, 2.0], [3.0, 9.0, 2.0]]], dtype=torch.float64)
    verts = torch.cat([tri, tri.flip(1)], dim=1)
    faces = torch.tensor([[3, 4, 5], [0, 1, 2]])
    frags = rasterize(verts, faces, (10, 10))
    assert frags.mask.sum() > 20
    assert (frags.face_id[frags.mask] == 0).all()


def test_front_faces_have_negative_pixel_area_and_culling_is_invisible() -> None:
    v, f, _, _ = box((1.0, 0.8, 0.6), n=2)
    rot = torch.tensor([[0.8, 0.0, 0.6], [0.0, 1.0, 0.0], [-0.6, 0.0, 0.8]], dtype=torch.float64)
    screen = project((torch.tensor(v) @ rot.T + torch.tensor([0.1, 0.0, 3.0]))[None], K)
    faces = torch.tensor(f)
    both = rasterize(screen, faces, (SIZE, SIZE))
    culled = rasterize(screen, faces, (SIZE, SIZE), cull_backfaces=True)
    assert torch.equal(both.face_id, culled.face_id)
    tri = screen[0, faces[both.face_id[both.mask]], :2]  # the visible triangles
    area = (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1]) - (
        tri[:, 1, 1] - tri[:, 0, 1]
    ) * (tri[:, 2, 0] - tri[:, 0, 0])
    assert (area < 0).all()


def test_interpolate_vertex_and_corner_attributes() -> None:
    rng = np.random.default_rng(2)
    v, f = random_triangles(rng, 10, H, W)
    verts, faces = torch.tensor(v)[None], torch.tensor(f)
    frags = rasterize(verts, faces, (H, W))
    attr = torch.rand(1, len(v), 4, dtype=torch.float64)
    per_vertex = interpolate(attr, frags.face_id, frags.bary, faces)
    per_corner = interpolate(attr[:, faces], frags.face_id, frags.bary)
    torch.testing.assert_close(per_vertex, per_corner)
    # Interpolating the screen positions themselves gives pixel centres back... in screen
    # space only for affine barycentrics; perspective-correct ones give the 3D point instead,
    # whose depth must equal the rasterized depth.
    z = interpolate(verts[..., 2:], frags.face_id, frags.bary, faces)[..., 0]
    torch.testing.assert_close(z, frags.depth)
    assert (per_vertex[~frags.mask] == 0).all()


def test_texture_hits_texel_centres_and_clamps_border() -> None:
    tex = torch.rand(1, 3, 4, 5, dtype=torch.float64)
    rows, cols = torch.meshgrid(torch.arange(4), torch.arange(5), indexing="ij")
    uv = torch.stack([(cols + 0.5) / 5, 1.0 - (rows + 0.5) / 4], dim=-1)[None].double()
    out = texture(tex, uv)
    torch.testing.assert_close(out[0].permute(2, 0, 1), tex[0])
    far = texture(tex, torch.tensor([[[[-3.0, 5.0]]]], dtype=torch.float64))  # above-left
    torch.testing.assert_close(far[0, 0, 0], tex[0, :, 0, 0])
    masked = texture(tex, uv, torch.zeros(1, 4, 5, dtype=torch.bool), background=0.25)
    assert (masked == 0.25).all()


def test_perspective_correct_uv_on_tilted_quad() -> None:
    """UVs of a steeply tilted parallelogram against an analytic ray-plane intersection."""
    size = 48
    k = torch.tensor([[60.0, 0, 24], [0, 60.0, 24], [0, 0, 1]], dtype=torch.float64)
    origin = np.array([-0.8, -0.6, 1.2])
    e1, e2 = np.array([1.6, 0.0, 2.5]), np.array([0.0, 1.2, 0.4])  # receding to the right
    corners = np.stack([origin, origin + e1, origin + e1 + e2, origin + e2])
    uvs = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    screen = project(torch.tensor(corners)[None], k)
    frags = rasterize(screen, faces, (size, size))
    uv = interpolate(uvs[None, faces], frags.face_id, frags.bary)[0].numpy()
    mask = frags.mask[0].numpy()
    assert mask.mean() > 0.3
    ys, xs = np.nonzero(mask)
    rays = np.linalg.inv(k.numpy()) @ np.stack([xs + 0.5, ys + 0.5, np.ones_like(xs)])
    # origin + u e1 + v e2 = s ray  ->  [e1, e2, -ray] (u, v, s) = -origin, per pixel.
    systems = np.stack(
        [np.broadcast_to(e1, rays.T.shape), np.broadcast_to(e2, rays.T.shape), -rays.T], axis=-1
    )
    exact = np.linalg.solve(systems, -np.broadcast_to(origin, rays.T.shape)[..., None])[..., 0]
    np.testing.assert_allclose(uv[ys, xs], exact[:, :2], atol=1e-9)
    # The affine (screen-space) interpolation would be visibly wrong on this quad.
    lam = frags.bary[0] / screen[0, faces[frags.face_id[0].clamp(min=0)], 2]
    affine = interpolate(uvs[None, faces], frags.face_id, lam / lam.sum(-1, keepdim=True))
    assert np.abs(affine[0].numpy()[ys, xs] - exact[:, :2]).max() > 0.05
    # And the textured colour is the texture at the exact UV.
    tex = torch.tensor(checker(32, 4)).permute(2, 0, 1)[None]
    rgb = texture(tex, torch.tensor(uv)[None])[0].numpy()[ys, xs]
    ref = texture(tex, torch.tensor(exact[None, None, :, :2]))[0, 0].numpy()
    np.testing.assert_allclose(rgb, ref, atol=1e-7)


def _tiny_scene():
    """Two triangles over a 7x8 image and a 4x4 texture, placed off pixel-centre ties."""
    verts = torch.tensor(
        [[[0.7, 0.9, 2.0], [7.1, 1.6, 2.4], [2.2, 6.3, 1.7],
          [4.3, 2.2, 1.5], [7.6, 6.7, 1.9], [1.4, 5.6, 2.2]]], dtype=torch.float64,
    )  # fmt: skip
    faces = torch.tensor([[0, 1, 2], [3, 4, 5]])
    uv_corners = torch.tensor(
        [[[0.1, 0.2], [0.9, 0.3], [0.4, 0.8]], [[0.2, 0.1], [0.8, 0.9], [0.15, 0.7]]],
        dtype=torch.float64,
    )[None]
    tex = torch.rand(1, 3, 4, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    return verts, faces, uv_corners, tex


def test_gradcheck_textured_colours_wrt_vertices() -> None:
    verts, faces, uv_corners, tex = _tiny_scene()

    def shade(v: torch.Tensor) -> torch.Tensor:
        frags = rasterize(v, faces, (7, 8))
        uv = interpolate(uv_corners, frags.face_id, frags.bary)
        rgb = texture(tex, uv, frags.mask)
        return antialias(rgb, frags.face_id, frags.depth, v, faces)

    assert torch.autograd.gradcheck(shade, (verts.requires_grad_(),), eps=1e-6, atol=1e-5)


def test_gradcheck_antialias_silhouette() -> None:
    verts, faces, _, _ = _tiny_scene()
    colour = torch.rand(1, 7, 8, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(1))

    neighbours = edge_neighbours(faces)

    def soft(v: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        frags = rasterize(v, faces, (7, 8))
        mask = c * frags.mask[..., None]
        return antialias(mask, frags.face_id, frags.depth, v, faces, neighbours)

    inputs = (verts.requires_grad_(), colour.requires_grad_())
    assert torch.autograd.gradcheck(soft, inputs, eps=1e-6, atol=1e-5)
    # The edge really carries gradient to the vertices.
    soft(*inputs).sum().backward()
    assert verts.grad.abs().sum() > 0


@pytest.mark.parametrize("edge_x", [4.2, 4.8, 5.35, 6.9])
def test_antialiased_alpha_is_box_filtered_coverage(edge_x: float) -> None:
    """A rectangle's vertical right edge: alpha of each pixel is the area it covers exactly,
    and its diagonal (an inner edge shared by two triangles) is left alone."""
    x0, y0, y1 = -10.0, -10.0, 30.0
    verts = torch.tensor(
        [[[x0, y0, 2.0], [edge_x, y0, 2.0], [edge_x, y1, 2.0], [x0, y1, 2.0]]], dtype=torch.float64
    )
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    frags = rasterize(verts, faces, (10, 10))
    alpha = antialias(frags.mask[..., None].double(), frags.face_id, frags.depth, verts, faces)
    coverage = (edge_x - torch.arange(10, dtype=torch.float64)).clamp(0, 1)
    torch.testing.assert_close(alpha[0, :, :, 0], coverage.expand(10, 10))


def test_edge_neighbours_of_closed_mesh() -> None:
    _, f = icosphere(2)
    faces = torch.tensor(f)
    nb = edge_neighbours(faces)
    assert (nb >= 0).all()
    for face in range(0, len(f), 7):
        for e in range(3):
            other = nb[face, e, 0]
            shared = {int(faces[face, (e + 1) % 3]), int(faces[face, (e + 2) % 3])}
            assert shared <= set(faces[other].tolist())
            assert int(nb[face, e, 1]) in set(faces[other].tolist()) - shared


def _rodrigues(axis_angle: torch.Tensor) -> torch.Tensor:
    theta = axis_angle.norm() + 1e-12
    kx, ky, kz = (axis_angle / theta).unbind()
    zero = torch.zeros_like(kx)
    cross = torch.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero]).view(3, 3)
    eye = torch.eye(3, dtype=axis_angle.dtype)
    return eye + torch.sin(theta) * cross + (1 - torch.cos(theta)) * cross @ cross


SIZE = 64
K = torch.tensor([[1.2 * SIZE, 0, SIZE / 2], [0, 1.2 * SIZE, SIZE / 2], [0, 0, 1]]).double()


@pytest.mark.parametrize("loss_kind", ["photometric", "silhouette"])
def test_pose_recovered_from_image_alone(loss_kind: str) -> None:
    v, f, uvs, fuv = box((1.0, 0.7, 0.5), n=2)
    verts, faces = torch.tensor(v), torch.tensor(f)
    uvs, faces_uv = torch.tensor(uvs), torch.tensor(fuv)
    tex = torch.tensor(checker(64, 6)).permute(2, 0, 1)[None]
    neighbours = edge_neighbours(faces)

    def render(axis_angle: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        posed = (verts @ _rodrigues(axis_angle).T + t)[None]
        if loss_kind == "silhouette":
            return render_silhouette(posed, faces, K, (SIZE, SIZE), neighbours=neighbours)
        out = render_textured(
            posed, faces, K, (SIZE, SIZE), tex, uvs, faces_uv, neighbours=neighbours
        )
        return out.rgb

    aa_true = torch.tensor([0.5, 0.6, 0.2], dtype=torch.float64)
    t_true = torch.tensor([0.0, 0.0, 3.0], dtype=torch.float64)
    with torch.no_grad():
        target = render(aa_true, t_true)
    aa = (aa_true + torch.tensor([0.15, -0.15, 0.1], dtype=torch.float64)).requires_grad_()
    t = (t_true + torch.tensor([0.08, -0.06, 0.2], dtype=torch.float64)).requires_grad_()

    def error() -> float:
        return float(((aa - aa_true).norm() + (t - t_true).norm()).detach())

    start = error()
    opt = torch.optim.Adam([aa, t], lr=0.01)
    for _ in range(120):
        opt.zero_grad()
        (render(aa, t) - target).abs().mean().backward()
        opt.step()
    assert error() < 0.2 * start


def test_silhouette_gradient_comes_from_antialias() -> None:
    v, f = icosphere(2)
    verts = (torch.tensor(v) * 0.5 + torch.tensor([0.1, 0.0, 3.0]))[None].requires_grad_()
    faces = torch.tensor(f)
    hard = rasterize(project(verts, K), faces, (SIZE, SIZE)).mask
    assert not hard.requires_grad  # hard coverage alone carries no gradient
    alpha = render_silhouette(verts, faces, K, (SIZE, SIZE))
    alpha[..., : SIZE // 2].sum().backward()  # coverage of the left half
    # Moving the sphere left (-x) increases left-half coverage, so d/dx < 0 overall.
    assert verts.grad[..., 0].sum() < 0


def test_float32_batch_runs_and_matches_float64() -> None:
    v, f = icosphere(3)
    verts = torch.tensor(v) * 0.6 + torch.tensor([0.0, 0.0, 3.0])
    verts = torch.stack([verts, verts + torch.tensor([0.2, -0.1, 0.3])])
    screen = project(verts, K)
    f64 = rasterize(screen, torch.tensor(f), (SIZE, SIZE))
    f32 = rasterize(screen.float(), torch.tensor(f), (SIZE, SIZE))
    assert (f64.face_id == f32.face_id).float().mean() > 0.995
    assert f32.bary.dtype == torch.float32


def test_project_pinhole_formula_and_intrinsics_shapes() -> None:
    pts = torch.tensor([[[0.1, -0.2, 2.0], [0.3, 0.4, 4.0]]], dtype=torch.float64).repeat(2, 1, 1)
    k = torch.tensor([[500.0, 0, 112], [0, 480.0, 100], [0, 0, 1]], dtype=torch.float64)
    expected = torch.stack(
        [500 * pts[..., 0] / pts[..., 2] + 112, 480 * pts[..., 1] / pts[..., 2] + 100, pts[..., 2]],
        dim=-1,
    )
    for intrinsics in (k, k[None], k[None].repeat(2, 1, 1)):
        torch.testing.assert_close(project(pts, intrinsics), expected)
