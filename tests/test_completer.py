"""Texture completer: size, shapes, padding invariance, degenerate inputs, overfitting."""

import numpy as np
import pytest
import torch

from training.synth.skin import SkinTextureModel
from training.texture.completer import (
    CompleterConfig,
    TextureCompleter,
    count_parameters,
    pooled_decoder,
    subpixel_conv,
)
from training.texture.losses import weak_loss


@pytest.fixture(autouse=True)
def one_thread():
    # One intra-op thread: on a shared, oversubscribed CPU, spinning OpenMP workers waiting at
    # barriers made the overfit test ~5x slower than single-threaded.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


TINY = dict(embed_exp=4, layers=2, heads=2, decoder_channels=[16, 16, 8, 8, 8])


@pytest.fixture(params=["shared_kv", "torch"])
def tiny(request):
    torch.manual_seed(0)
    return TextureCompleter(CompleterConfig(**TINY, attention=request.param)).eval()


def test_default_size_matches_the_paper():
    # the paper: 1.1M parameters at K = 8, embedding exponent 6 (d = 64)
    n = count_parameters(TextureCompleter())
    assert 0.95e6 < n < 1.2e6
    assert "pos_embed.B" in TextureCompleter().state_dict()  # a buffer, saved but not trained


def test_output_shape_and_range(tiny):
    uv, rgb = torch.rand(2, 50, 2), torch.rand(2, 50, 3)
    out = tiny(uv, rgb, torch.ones(2, 50, dtype=torch.bool))
    assert out.shape == (2, 3, 224, 224)
    assert out.min() >= 0 and out.max() <= 1


def test_padding_does_not_change_the_output(tiny):
    torch.manual_seed(1)
    uv, rgb = torch.rand(1, 40, 2), torch.rand(1, 40, 3)
    ref = tiny(uv, rgb, torch.ones(1, 40, dtype=torch.bool))
    # pad with 25 garbage entries, masked out
    uv_p = torch.cat([uv, torch.rand(1, 25, 2)], 1)
    rgb_p = torch.cat([rgb, torch.rand(1, 25, 3)], 1)
    valid = torch.cat([torch.ones(1, 40), torch.zeros(1, 25)], 1).bool()
    out = tiny(uv_p, rgb_p, valid)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    # and inside a batch whose other row is longer
    batch_uv = torch.cat([uv_p, torch.rand(1, 65, 2)])
    batch_rgb = torch.cat([rgb_p, torch.rand(1, 65, 3)])
    batch_valid = torch.cat([valid, torch.ones(1, 65, dtype=torch.bool)])
    torch.testing.assert_close(
        tiny(batch_uv, batch_rgb, batch_valid)[:1], ref, atol=1e-5, rtol=1e-5
    )


def test_single_sample_and_all_padding_rows_are_finite(tiny):
    uv, rgb = torch.rand(3, 1, 2), torch.rand(3, 1, 3)
    valid = torch.tensor([[True], [False], [True]])
    out = tiny(uv, rgb, valid)
    assert torch.isfinite(out).all()
    empty = tiny(torch.zeros(1, 0, 2), torch.zeros(1, 0, 3), torch.zeros(1, 0, dtype=torch.bool))
    torch.testing.assert_close(empty[0], out[1], atol=1e-5, rtol=1e-5)  # both: prior only


def test_a_tiny_completer_overfits_a_few_textures():
    torch.manual_seed(0)
    from handtex.assets import load_asset

    model = SkinTextureModel(load_asset())
    textures = [model.sample(np.random.default_rng(i)) for i in range(2)]
    mask = torch.from_numpy(textures[0].mask)
    target = torch.stack([torch.from_numpy(t.texture).permute(2, 0, 1) for t in textures])
    rows, cols = np.nonzero(textures[0].mask)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(rows), 300, replace=False)
    uv = torch.tensor(
        np.stack([(cols[pick] + 0.5) / 224, 1 - (rows[pick] + 0.5) / 224], -1), dtype=torch.float32
    ).expand(2, -1, -1)
    rgb = target[:, :, rows[pick], cols[pick]].transpose(1, 2)
    valid = torch.ones(2, 300, dtype=torch.bool)
    net = TextureCompleter(
        CompleterConfig(embed_exp=5, layers=2, heads=2, decoder_channels=[32, 32, 16, 16, 8])
    )
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    # supervised on the whole texture: the completer must memorise both from 300 samples each
    m = mask[None, None].float().expand(2, 1, -1, -1)
    losses = []
    for _ in range(160):
        loss = weak_loss(net(uv, rgb, valid), target, m, lambda_freq=0.5)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])


def test_fourier_query_init_places_queries_on_their_cells():
    net = TextureCompleter(CompleterConfig(**TINY, query_init="fourier")).eval()
    d, dp = net.config.width, net.pos_embed.dim
    centre = torch.tensor([[0.5 / 7, 1 - 0.5 / 7]])  # query 0: top-left cell
    torch.testing.assert_close(net.queries[:1, d - dp :], net.pos_embed(centre))
    out = net(torch.rand(1, 30, 2), torch.rand(1, 30, 3), torch.ones(1, 30, dtype=torch.bool))
    assert torch.isfinite(out).all()


RESIDUAL = dict(TINY, fill="nearest", head_channels=4)


def _fill_batch(uv, rgb, valid):
    from handtex.texture_fill import completer_fills

    return torch.from_numpy(completer_fills(uv.numpy(), rgb.numpy(), valid.numpy(), 224))


def test_a_fresh_residual_completer_returns_the_nearest_fill():
    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(**RESIDUAL)).eval()
    uv, rgb = torch.rand(2, 300, 2), torch.rand(2, 300, 3)
    valid = torch.ones(2, 300, dtype=torch.bool)
    valid[1, 100:] = False
    fill = _fill_batch(uv, rgb, valid)
    with torch.no_grad():
        out = model(uv, rgb, valid, fill)
    assert torch.allclose(out, fill[:, :3], atol=1e-5)
    with torch.no_grad():  # without the input, the model computes the same fill itself
        assert torch.equal(model(uv, rgb, valid), out)


def test_the_residual_head_changes_the_output_and_padding_does_not():
    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(**RESIDUAL)).eval()
    torch.nn.init.normal_(model.head[-1].weight, std=0.1)
    uv, rgb = torch.rand(1, 200, 2), torch.rand(1, 200, 3)
    valid = torch.ones(1, 200, dtype=torch.bool)
    padded_uv = torch.cat([uv, torch.rand(1, 50, 2)], 1)
    padded_rgb = torch.cat([rgb, torch.rand(1, 50, 3)], 1)
    padded_valid = torch.cat([valid, torch.zeros(1, 50, dtype=torch.bool)], 1)
    with torch.no_grad():
        fill = _fill_batch(uv, rgb, valid)
        out = model(uv, rgb, valid, fill)
        padded = model(
            padded_uv, padded_rgb, padded_valid, _fill_batch(padded_uv, padded_rgb, padded_valid)
        )
    assert (out - fill[:, :3]).abs().max() > 1e-3
    assert torch.allclose(out, padded, atol=1e-5)
    assert out.min() >= 0 and out.max() <= 1


def test_a_subpixel_conv_is_the_conv_of_the_shuffled_grid():
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(5, 3, 3, padding=1)
    x = torch.randn(2, 20, 6, 7)
    with torch.no_grad():
        fine = conv(torch.nn.functional.pixel_shuffle(x, 2))  # (2, 3, 12, 14)
        out = subpixel_conv(x, conv)  # (2, 4, 3, 6, 7): sub-pixel 2a + b of each cell
    for a in range(2):
        for b in range(2):
            assert torch.allclose(out[:, 2 * a + b], fine[:, :, a::2, b::2], atol=1e-5)
    with pytest.raises(ValueError, match="4 x its channels"):
        subpixel_conv(torch.randn(1, 8, 4, 4), conv)


def test_the_pooled_decoder_is_the_decoder_pooled():
    # the residual head reads the decoder's last stage at half resolution only: computed
    # there, it must equal the 224 grid pooled (the committed graph's textures unchanged)
    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(**RESIDUAL)).eval()
    grid = torch.randn(1, model.config.width, 7, 7)
    with torch.no_grad():
        features = model.decoder[:-1](grid)
        prior = torch.sigmoid(model.decoder[-1](features))
        pooled_features, pooled_prior = pooled_decoder(model.decoder, grid)
    assert pooled_features.shape == (1, features.shape[1], 112, 112)
    assert torch.allclose(pooled_features, torch.nn.functional.avg_pool2d(features, 2), atol=1e-6)
    assert torch.allclose(pooled_prior, torch.nn.functional.avg_pool2d(prior, 2), atol=1e-6)


@pytest.mark.parametrize(("option", "branch"), [("head_far", "far"), ("surface_fill", "surface")])
def test_a_new_branch_starts_as_the_model_it_is_loaded_from(option, branch):
    # the far branch, and the surface branch over the fill along the surface (issue 23)
    torch.manual_seed(0)
    base = TextureCompleter(CompleterConfig(**RESIDUAL, head_coarse=8)).eval()
    torch.nn.init.normal_(base.head[-1].weight, std=0.1)
    grown = TextureCompleter(CompleterConfig(**RESIDUAL, head_coarse=8, **{option: 8})).eval()
    missing, unexpected = grown.load_state_dict(base.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith(f"{branch}.") for k in missing)
    uv, rgb = torch.rand(2, 300, 2), torch.rand(2, 300, 3)
    valid = torch.ones(2, 300, dtype=torch.bool)
    with torch.no_grad():
        assert torch.equal(grown(uv, rgb, valid), base(uv, rgb, valid))
        torch.nn.init.normal_(getattr(grown, branch)[-1].weight, std=0.1)
        assert (grown(uv, rgb, valid) - base(uv, rgb, valid)).abs().max() > 1e-3


@pytest.fixture(scope="module")
def lit_pool():
    from training.texture.samples import build_pool

    return build_pool(seed=5, count=2, progress=False, preset="+framing", lit=True)


def test_lit_textures_match_the_render_better_than_the_albedo(lit_pool):
    # "lit targets" (issue 23): the engine's light baked into the texture. At the texels the
    # true mesh back-projects from the render, the lit texture is nearer the photo's colours
    # than the albedo is.
    from handtex.assets import load_asset
    from training.data.shards import quantize_texture
    from training.render import back_project
    from training.synth.engine import SyntheticHands
    from training.texture.samples import (
        SceneCapture,
        TexelGeometry,
        lit_texture,
        synth_config,
        uv_to_index,
    )

    assert lit_pool.has_lit and lit_pool.lit.shape == lit_pool.textures.shape
    mask = lit_pool.mask
    assert (lit_pool.lit[:, ~mask] == lit_pool.textures[:, ~mask]).all()
    ds = SyntheticHands(synth_config(2, "+framing"), seed=5)
    hand = load_asset("anny_right")
    geometry, capture = TexelGeometry(hand), SceneCapture()
    uvs = torch.as_tensor(hand.uvs, dtype=torch.float32)
    faces_uv = torch.as_tensor(hand.faces_uv, dtype=torch.long)
    for i in range(2):
        with capture:
            s = ds[i]
        assert capture.light is not None and capture.camera is not None
        lit = lit_texture(geometry, s.texture, s.vertices, ds.faces, capture).reshape(-1, 3)
        image = torch.from_numpy(s.image.copy()).permute(2, 0, 1)[None].float() / 255.0
        with torch.no_grad():
            bp = back_project(
                image,
                torch.as_tensor(s.vertices)[None],
                ds.faces,
                torch.as_tensor(s.intrinsics),
                uvs,
                faces_uv,
            )
        n = int(bp.valid[0].sum())
        idx, rgb = uv_to_index(bp.uv[0, :n].numpy()), bp.rgb[0, :n].numpy()
        albedo = s.texture.reshape(-1, 3)
        assert np.abs(lit[idx] - rgb).mean() < 0.8 * np.abs(albedo[idx] - rgb).mean()
        assert (
            quantize_texture(lit).reshape(lit_pool.lit[i].shape) == lit_pool.lit[i]
        ).mean() > 0.99


def test_a_lit_pool_builds_the_same_renders(lit_pool):
    # SceneCapture only records the engine's draws: the pool's other arrays do not change.
    from training.texture.samples import build_pool

    plain = build_pool(seed=5, count=2, progress=False, preset="+framing")
    assert not plain.has_lit
    assert (plain.textures == lit_pool.textures).all()
    assert (plain.bp_rgb == lit_pool.bp_rgb).all() and (plain.visible == lit_pool.visible).all()


def test_lit_view_items_come_from_the_lit_texture(lit_pool):
    from training.texture.samples import SampleConfig, WarmupSampler

    cfg = SampleConfig(mix=[0, 0, 0, 1], color_prob=0.0, cell_holdout=1.0)
    sampler = WarmupSampler(lit_pool, cfg)
    rng = np.random.default_rng(0)
    item = sampler.draw(rng, 400)
    assert item.source == "lit_view" and len(item.uv) <= 400
    # the targets are one pool item's lit texture, and reach beyond what that view sees
    matches = [
        np.allclose(item.target_rgb, lit_pool.lit[j].reshape(-1, 3)[item.target_index] / 255.0)
        for j in range(len(lit_pool))
    ]
    assert any(matches)
    j = matches.index(True)
    assert not lit_pool.visible[j].reshape(-1)[item.target_index].all()
    with pytest.raises(ValueError, match="lit textures"):
        from training.texture.samples import build_pool

        WarmupSampler(build_pool(seed=5, count=1, progress=False), cfg)


@pytest.mark.parametrize(
    ("side", "extend", "name"),
    [
        (224, False, "surface_fill"),
        (112, False, "surface_fill"),
        (112, True, "surface_fill_extended"),
    ],
)
def test_a_surface_branch_takes_its_fill_as_a_fifth_input(side, extend, name):
    from handtex.completer_inputs import completer_feed
    from handtex.surface_fill import default_surface_graph

    torch.manual_seed(0)
    cfg = CompleterConfig(**RESIDUAL, surface_fill=4, surface_size=side, surface_extend=extend)
    along = TextureCompleter(cfg).eval()
    torch.nn.init.normal_(along.surface[-1].weight, std=0.1)
    assert along.input_names == ("uv", "rgb", "valid", "fill", name)
    uv, rgb = torch.rand(1, 300, 2), torch.rand(1, 300, 3)
    valid = torch.ones(1, 300, dtype=torch.bool)
    surface = along.surface_of(uv, rgb, valid)
    assert surface.shape == (1, 4, side, side)
    # the service's feed for that input name is what the model computes for itself
    feed = completer_feed(
        along.input_names,
        uv.numpy(),
        rgb.numpy(),
        valid.numpy(),
        224,
        lambda: default_surface_graph(side),
    )
    np.testing.assert_array_equal(feed[name], surface.numpy())
    with torch.no_grad():
        # the input it computes itself is the one a caller passes (the ONNX graph's)
        assert torch.equal(along(uv, rgb, valid, None, surface), along(uv, rgb, valid))


def test_a_surface_branch_needs_the_residual_mode():
    with pytest.raises(ValueError, match="surface_fill needs fill: nearest"):
        TextureCompleter(CompleterConfig(**TINY, surface_fill=4))


def test_a_surface_blend_starts_as_the_branch_it_is_loaded_from_and_reaches_the_fill():
    torch.manual_seed(0)
    cfg = dict(**RESIDUAL, surface_fill=4, surface_size=112, surface_extend=True)
    branch = TextureCompleter(CompleterConfig(**cfg)).eval()
    torch.nn.init.normal_(branch.surface[-1].weight, std=0.1)
    blend = TextureCompleter(CompleterConfig(**cfg, surface_blend=True)).eval()
    missing, unexpected = blend.load_state_dict(branch.state_dict(), strict=False)
    assert not unexpected and sorted(missing) == ["surface_gate.bias", "surface_gate.weight"]
    uv, rgb = torch.rand(1, 300, 2), torch.rand(1, 300, 3)
    valid = torch.ones(1, 300, dtype=torch.bool)
    fill = blend.fill_of(uv, rgb, valid)
    surface = blend.surface_of(uv, rgb, valid)
    with torch.no_grad():
        assert torch.equal(
            blend(uv, rgb, valid, fill, surface), branch(uv, rgb, valid, fill, surface)
        )
        # a weight of one everywhere, no correction: the output is the surface fill itself
        for conv in (
            blend.head[-1],
            blend.far[-1] if blend.config.head_far else None,
            blend.surface[-1],
        ):
            if conv is not None:
                torch.nn.init.zeros_(conv.weight)
                torch.nn.init.zeros_(conv.bias)
        torch.nn.init.zeros_(blend.surface_gate.weight)
        torch.nn.init.ones_(blend.surface_gate.bias)
        out = blend(uv, rgb, valid, fill, surface)
    up = torch.nn.functional.interpolate(
        surface[:, :3], size=224, mode="bilinear", align_corners=False
    )
    assert torch.allclose(out, up.clamp(0, 1), atol=1e-5)


def test_a_surface_blend_needs_a_surface_branch():
    with pytest.raises(ValueError, match="surface_blend needs a surface branch"):
        TextureCompleter(CompleterConfig(**RESIDUAL, surface_blend=True))
