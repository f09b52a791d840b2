"""HaMeR checkpoint import, on a same-layout Lightning checkpoint at tiny width written here.

The checkpoint's keys are spelled out in HaMeR's naming (not derived from our mapping),
and a functional re-implementation of HaMeR's ViT + MANO head on the raw checkpoint
tensors is the reference the imported model must match.
"""

import sys
import types
from collections import OrderedDict

import pytest
import torch
import torch.nn.functional as F
from _mano_fixture import write_mano_pickle

from handtex.assets.build_mano import build_mano_asset
from handtex.camera import CROP_SIZE
from training.models.hamer_checkpoint import (
    HamerCheckpointError,
    import_hamer_state_dict,
    load_hamer_checkpoint,
    load_lightning_checkpoint,
    map_hamer_key,
)
from training.models.regressor import Regressor, normalize_crop, with_sizes

# tiny widths with hamer-h's layout
D, DEPTH, HEADS, MLP = 32, 2, 2, 4 * 32
HD, HDEPTH, HHEADS, DIM_HEAD, HMLP = 24, 2, 2, 8, 40
INNER = HHEADS * DIM_HEAD
N_TOKENS = 16 * 12
SIZES = dict(
    name="hamer-h@tiny",
    embed_dim=D,
    depth=DEPTH,
    num_heads=HEADS,
    head_dim=HD,
    head_depth=HDEPTH,
    head_heads=HHEADS,
    head_dim_head=DIM_HEAD,
    head_mlp_dim=HMLP,
    drop_path=0.0,
)


def hamer_state_dict(seed: int = 0) -> dict[str, torch.Tensor]:
    """backbone.* and mano_head.* tensors named and shaped as HaMeR's (at tiny width)."""
    gen = torch.Generator().manual_seed(seed)

    def r(*shape, scale=0.2):
        return torch.randn(*shape, generator=gen) * scale

    sd = {
        "backbone.patch_embed.proj.weight": r(D, 3, 16, 16, scale=0.05),
        "backbone.patch_embed.proj.bias": r(D),
        "backbone.pos_embed": r(1, N_TOKENS + 1, D),
    }

    def norm(prefix, dim):
        sd[prefix + ".weight"], sd[prefix + ".bias"] = 1 + r(dim), r(dim)

    def linear(prefix, out_dim, in_dim, bias=True):
        sd[prefix + ".weight"] = r(out_dim, in_dim, scale=in_dim**-0.5)
        if bias:
            sd[prefix + ".bias"] = r(out_dim)

    for i in range(DEPTH):
        p = f"backbone.blocks.{i}."
        norm(p + "norm1", D)
        linear(p + "attn.qkv", 3 * D, D)
        linear(p + "attn.proj", D, D)
        norm(p + "norm2", D)
        linear(p + "mlp.fc1", MLP, D)
        linear(p + "mlp.fc2", D, MLP)
    norm("backbone.last_norm", D)
    t = "mano_head.transformer."
    linear(t + "to_token_embedding", HD, 1)
    sd[t + "pos_embedding"] = r(1, 1, HD)
    for i in range(HDEPTH):
        p = f"{t}transformer.layers.{i}."
        norm(p + "0.norm", HD)
        linear(p + "0.fn.to_qkv", 3 * INNER, HD, bias=False)
        linear(p + "0.fn.to_out.0", HD, INNER)
        norm(p + "1.norm", HD)
        linear(p + "1.fn.to_q", INNER, HD, bias=False)
        linear(p + "1.fn.to_kv", 2 * INNER, D, bias=False)
        linear(p + "1.fn.to_out.0", HD, INNER)
        norm(p + "2.norm", HD)
        linear(p + "2.fn.net.0", HMLP, HD)
        linear(p + "2.fn.net.3", HD, HMLP)
    linear("mano_head.decpose", 96, HD)
    linear("mano_head.decshape", 10, HD)
    linear("mano_head.deccam", 3, HD)
    sd["mano_head.deccam.weight"] = torch.zeros(3, HD)  # cam = bias + init_cam, by hand
    sd["mano_head.init_hand_pose"] = torch.tensor([1.0, 0, 0, 0, 1, 0]).repeat(16)[None] + r(1, 96)
    sd["mano_head.init_betas"] = r(1, 10)
    sd["mano_head.init_cam"] = torch.tensor([[6.0, 0.01, -0.02]])
    return sd


EXTRA_KEYS = (
    "mano.betas",
    "mano.global_orient",
    "mano.faces_tensor",
    "mano.shapedirs",
    "discriminator.D_conv1.weight",
    "discriminator.D_alljoints_out.bias",
    "initialized",
)


@pytest.fixture(scope="module")
def mano(tmp_path_factory):
    path, data = write_mano_pickle(tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl")
    return build_mano_asset(path, uv_source="auto"), data


@pytest.fixture(scope="module")
def lightning_checkpoint(mano, tmp_path_factory):
    """A Lightning-layout file: state_dict + extras, and a yacs-like CfgNode in hparams."""
    _, data = mano
    sd = hamer_state_dict()
    sd["mano.v_template"] = torch.as_tensor(data["v_template"], dtype=torch.float32)
    for key in EXTRA_KEYS:
        sd[key] = torch.ones(2, 3)
    path = tmp_path_factory.mktemp("ckpt") / "hamer.ckpt"
    fake_yacs = types.ModuleType("yacs.config")

    class CfgNode(dict):  # pickles like yacs': dict items plus attributes in __dict__
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.__dict__["__immutable__"] = False

    CfgNode.__module__, CfgNode.__qualname__ = "yacs.config", "CfgNode"
    fake_yacs.CfgNode = CfgNode
    saved = {k: sys.modules.get(k) for k in ("yacs", "yacs.config")}
    sys.modules["yacs"] = types.ModuleType("yacs")
    sys.modules["yacs.config"] = fake_yacs
    try:
        torch.save(
            {
                "epoch": 3,
                "global_step": 1200,
                "pytorch-lightning_version": "2.1.0",
                "state_dict": sd,
                "optimizer_states": [{"state": {}}],
                "lr_schedulers": [],
                "hyper_parameters": {"cfg": CfgNode(MODEL=CfgNode(IMAGE_SIZE=256))},
            },
            path,
        )
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return path, sd


def _ln(x, sd, prefix, eps):
    return F.layer_norm(x, x.shape[-1:], sd[prefix + ".weight"], sd[prefix + ".bias"], eps)


def _lin(x, sd, prefix):
    return F.linear(x, sd[prefix + ".weight"], sd.get(prefix + ".bias"))


def _attend(q, k, v, heads):
    """HaMeR's attention: 'b n (h d) -> b h n d', softmax(q k^T / sqrt(d)) v, back."""
    split = [t.reshape(t.shape[0], t.shape[1], heads, -1).transpose(1, 2) for t in (q, k, v)]
    q, k, v = split
    attn = (q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5).softmax(-1)
    out = attn @ v
    return out.transpose(1, 2).reshape(out.shape[0], out.shape[2], -1)


def hamer_reference(sd, x):
    """HaMeR's forward on raw checkpoint tensors (float64): (B, 3, 256, 192) normalised
    image -> 6D pose (B, 96), betas (B, 10), cam (B, 3)."""
    sd = {k: v.double() for k, v in sd.items()}
    x = F.conv2d(
        x.double(),
        sd["backbone.patch_embed.proj.weight"],
        sd["backbone.patch_embed.proj.bias"],
        stride=16,
        padding=2,
    )
    b, d, hp, wp = x.shape
    x = x.flatten(2).transpose(1, 2)
    pos = sd["backbone.pos_embed"]
    x = x + pos[:, 1:] + pos[:, :1]
    for i in range(DEPTH):
        p = f"backbone.blocks.{i}."
        h = _ln(x, sd, p + "norm1", 1e-6)
        qkv = _lin(h, sd, p + "attn.qkv").reshape(b, hp * wp, 3, HEADS, -1)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)
        attn = (q * q.shape[-1] ** -0.5 @ k.transpose(-2, -1)).softmax(-1)
        x = x + _lin((attn @ v).transpose(1, 2).reshape(b, hp * wp, d), sd, p + "attn.proj")
        h = _ln(x, sd, p + "norm2", 1e-6)
        x = x + _lin(F.gelu(_lin(h, sd, p + "mlp.fc1")), sd, p + "mlp.fc2")
    x = _ln(x, sd, "backbone.last_norm", 1e-6)
    feat = x.permute(0, 2, 1).reshape(b, d, hp, wp)  # HaMeR's backbone output
    context = feat.flatten(2).transpose(1, 2)  # its head: 'b c h w -> b (h w) c'
    t = "mano_head.transformer."
    y = _lin(torch.zeros(b, 1, 1, dtype=torch.float64), sd, t + "to_token_embedding")
    y = y + sd[t + "pos_embedding"][:, :1]
    for i in range(HDEPTH):
        p = f"{t}transformer.layers.{i}."
        q, k, v = _lin(_ln(y, sd, p + "0.norm", 1e-5), sd, p + "0.fn.to_qkv").chunk(3, -1)
        y = y + _lin(_attend(q, k, v, HHEADS), sd, p + "0.fn.to_out.0")
        q = _lin(_ln(y, sd, p + "1.norm", 1e-5), sd, p + "1.fn.to_q")
        k, v = _lin(context, sd, p + "1.fn.to_kv").chunk(2, -1)
        y = y + _lin(_attend(q, k, v, HHEADS), sd, p + "1.fn.to_out.0")
        h = _ln(y, sd, p + "2.norm", 1e-5)
        y = y + _lin(F.gelu(_lin(h, sd, p + "2.fn.net.0")), sd, p + "2.fn.net.3")
    token = y[:, 0]
    pose = _lin(token, sd, "mano_head.decpose") + sd["mano_head.init_hand_pose"]
    betas = _lin(token, sd, "mano_head.decshape") + sd["mano_head.init_betas"]
    cam = _lin(token, sd, "mano_head.deccam") + sd["mano_head.init_cam"]
    return pose, betas, cam


@pytest.fixture(scope="module")
def crops():
    gen = torch.Generator().manual_seed(5)
    return torch.randint(0, 256, (2, CROP_SIZE, CROP_SIZE, 3), generator=gen, dtype=torch.uint8)


@pytest.fixture(scope="module")
def imported(mano, lightning_checkpoint):
    asset, _ = mano
    path, _ = lightning_checkpoint
    return load_hamer_checkpoint(path, asset, preset=with_sizes("hamer-h", **SIZES))


def test_every_key_is_used_or_reported(imported, lightning_checkpoint):
    _, report = imported
    _, sd = lightning_checkpoint
    hamer_keys = {k for k in sd if k.startswith(("backbone.", "mano_head."))}
    assert set(report.used) == hamer_keys
    assert set(report.unused) == set(sd) - hamer_keys
    assert set(report.unused) >= set(EXTRA_KEYS) | {"mano.v_template"}
    assert "MANO" in report.unused["mano.faces_tensor"]
    assert "training" in report.unused["discriminator.D_conv1.weight"]
    assert report.lightning_keys == sorted(
        [
            "epoch",
            "global_step",
            "pytorch-lightning_version",
            "optimizer_states",
            "lr_schedulers",
            "hyper_parameters",
        ]
    )
    assert report.placeholders == ["yacs.config.CfgNode"]
    assert "unused" in report.summary()


def test_the_yacs_config_loads_as_an_inert_placeholder(lightning_checkpoint):
    path, _ = lightning_checkpoint
    checkpoint, placeholders = load_lightning_checkpoint(path)
    cfg = checkpoint["hyper_parameters"]["cfg"]
    assert type(cfg) is OrderedDict and cfg["MODEL"]["IMAGE_SIZE"] == 256
    assert placeholders == ["yacs.config.CfgNode"]


def test_imported_model_matches_hamers_forward(imported, lightning_checkpoint, crops):
    model, _ = imported
    _, sd = lightning_checkpoint
    hamer_sd = {k: v for k, v in sd.items() if k.startswith(("backbone.", "mano_head."))}
    x = normalize_crop(crops)
    pose, betas, cam = hamer_reference(hamer_sd, x)
    with torch.no_grad():
        out = model.head(model.backbone.forward_tokens(x))
        full = model(crops)
    torch.testing.assert_close(out.rot6d.reshape(2, 96).double(), pose, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(out.betas.double(), betas, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(full.cam.double(), cam, atol=1e-5, rtol=1e-5)
    # by hand: deccam.weight is zero, so cam = deccam.bias + init_cam for every crop
    expected = (sd["mano_head.deccam.bias"] + sd["mano_head.init_cam"][0]).expand(2, 3)
    torch.testing.assert_close(full.cam, expected, atol=1e-6, rtol=0)
    torch.testing.assert_close(
        model.backbone.pos_embed, sd["backbone.pos_embed"][:, 1:] + sd["backbone.pos_embed"][:, :1]
    )


def test_weights_change_the_outputs(mano, imported, crops):
    asset, _ = mano
    model, _ = imported
    torch.manual_seed(0)
    fresh = Regressor(with_sizes("hamer-h", **SIZES), asset).eval()
    with torch.no_grad():
        a, b = model(crops), fresh(crops)
    assert (a.cam - b.cam).abs().max() > 1e-2
    assert (a.vertices - b.vertices).abs().max() > 1e-4


def test_outputs_are_in_manos_frame(mano, imported, crops):
    """Rest pose, zero betas: the regressor's mesh is MANO's own template (not re-centred)."""
    asset, data = mano
    model, report = imported
    offset = torch.tensor(asset.provenance["mano_wrist_offset"], dtype=torch.float32)
    torch.testing.assert_close(model.frame_offset, offset)
    assert any("max" in n and "template" in n for n in report.notes)
    rest = Regressor(with_sizes("hamer-h", **SIZES), asset).eval()
    with torch.no_grad():
        for layer in (rest.head.dec_pose, rest.head.dec_betas, rest.head.dec_cam):
            layer.weight.zero_()
            layer.bias.zero_()
        out = rest(crops[:1])
    template = torch.as_tensor(data["v_template"], dtype=torch.float32)
    torch.testing.assert_close(out.vertices[0], template, atol=1e-5, rtol=0)


def test_shape_mismatch_is_a_clear_error(mano):
    asset, _ = mano
    model = Regressor(with_sizes("hamer-h", **SIZES), asset)
    sd = hamer_state_dict()
    sd["backbone.blocks.1.mlp.fc1.weight"] = torch.zeros(MLP + 8, D)
    with pytest.raises(HamerCheckpointError, match=r"backbone\.blocks\.1\.mlp\.fc1\.weight") as e:
        import_hamer_state_dict(model, {"state_dict": sd})
    assert "shape mismatches" in str(e.value) and f"({MLP}, {D})" in str(e.value)
    # a full-size model refuses a tiny checkpoint, naming the checkpoint's sizes
    with pytest.raises(HamerCheckpointError, match=f"embed_dim={D}"):
        import_hamer_state_dict(Regressor("tiny", asset), {"state_dict": hamer_state_dict()})


def test_missing_and_unknown_keys_are_errors(mano):
    asset, _ = mano
    model = Regressor(with_sizes("hamer-h", **SIZES), asset)
    sd = hamer_state_dict()
    del sd["mano_head.decshape.bias"]
    with pytest.raises(HamerCheckpointError, match="absent from the checkpoint"):
        import_hamer_state_dict(model, sd)
    sd = hamer_state_dict()
    sd["backbone.blocks.7.attn.qkv.weight"] = torch.zeros(3 * D, D)  # deeper than the model
    with pytest.raises(HamerCheckpointError, match="no place in this model"):
        import_hamer_state_dict(model, sd)
    with pytest.raises(HamerCheckpointError, match="no HaMeR"):
        import_hamer_state_dict(model, {"state_dict": {"discriminator.w": torch.ones(1)}})


def test_key_mapping_examples():
    layer = "mano_head.transformer.transformer.layers.5."
    assert map_hamer_key("backbone.blocks.31.attn.qkv.bias") == "backbone.blocks.31.attn.qkv.bias"
    assert map_hamer_key(layer + "1.fn.to_kv.weight") == "head.layers.5.cross_attn.kv.weight"
    assert map_hamer_key(layer + "2.fn.net.3.bias") == "head.layers.5.mlp.fc2.bias"
    assert map_hamer_key("mano_head.decshape.weight") == "head.dec_betas.weight"
    assert map_hamer_key("mano.v_template") is None
