"""The texture completer T(S): a variable-length set of UV-RGB samples -> a full UV texture.

Architecture (paper sec. 3.1): RGB embedded by a 1x1 Conv1d to D, UV by random Fourier
features to D', concatenated to tokens of width d = D + D'; T = 7 x 7 learned queries attend
to the tokens through K decoder layers (self-attention among queries, cross-attention to the
samples, feed-forward); the 7 x 7 query grid is upsampled by 5 pixel-shuffle x2 stages to
224 x 224 and a final 3 x 3 conv maps to RGB, squashed by a sigmoid (bounded like the
[0, 1] textures it predicts, with a gradient everywhere, unlike a clamp).

Reading of the paper's "embedding dimension" 6 / 8 (table "layers x embedding"): a width
of 6 or 8 channels cannot carry 8 attention heads or a texture, so we read it as log2 of
the token width, d = D + D' = 2^e, split evenly, D = D' = 2^(e-1). It is the only reading
we found under which the paper's best row (K = 8, e = 6) lands on its stated 1.1M
parameters with a 5-stage decoder: d = 64 gives 1.07M here (d = 128 already puts 1.3M in
the transformer alone).

Two cross-attention implementations, same shapes and masking:
- `attention="torch"`: `nn.TransformerDecoder` (pre-norm layers), the paper's wording. Every
  layer projects all L samples to keys and values again.
- `attention="shared_kv"` (default): the memory is the same for every layer, so it is
  layer-normed and projected to keys/values ONCE, and all K layers attend to that one K/V
  (cross-layer K/V sharing, as in Brandon et al. 2024, "Cross-Layer Attention"); each layer
  keeps its own query/output projections, self-attention and feed-forward. This removes
  (K - 1) of the K projections of the L x d memory, which dominate the cost at large L.
  Deviation from `nn.TransformerDecoder`: one shared K/V projection instead of K.

Padding: `valid` (B, L) False entries are masked out of the attention (key padding mask)
and contribute nothing, so extra padding leaves the output unchanged. A learned "null"
memory token is appended to every row and never masked: a row with no valid sample then
attends to it alone (the prior texture) instead of producing NaN from an all -inf softmax.
Cost: linear in L (each of the 49 queries attends to L keys per layer; the K/V projection
and the embedding are O(L d)); the decoder is independent of L.

Residual mode (`fill="nearest"`, issue 23): a fourth input, `fill` (B, 4, T, T), holds a
classical fill of the samples computed outside the graph (`handtex.texture_fill.
completer_fill`: each texel's nearest sampled texel's colour, and the distance to it in
texels). The transformer and decoder run as in the paper's network on the raw colours (the
units they were warmed up in) and give their features and RGB prior; everything the head
reads is normalised per hand (minus the samples' mean colour, over their spread,
`training.texture.fill.colour_stats`): the prior, the nearest fill, a pull-push fill of the
samples computed in the graph (`training.texture.fill`), log(1 + distance) and the
pull-push weights at four levels (how directly each texel was seen). The head, a small
dilated CNN at half resolution, predicts a correction to the nearest fill, upsampled to full
resolution; the output is the corrected fill de-normalised (mean + spread x value), clamped
to [0, 1] outside training. The head's last conv starts at zero, so a fresh model outputs
exactly the nearest fill: it cannot start worse than it. (An in-graph pull-push base was
tried first: on real photos' UV-cell hold-out it is 1.2-1.9 x worse than nearest.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from handtex.surface_fill import SURFACE_EXTENSION, SURFACE_SMOOTHING, SurfaceSteps
from training.texture.fill import colour_stats, pull_push, splat
from training.texture.fourier import FourierFeatures

TEXTURE_SIZE = 224
QUERY_GRID = 7  # 7 * 2^5 = 224
UPSAMPLE_STAGES = 5
FILL_WEIGHT_LEVELS = 4  # the residual head sees the fill's weights at 224, 112, 56, 28


def _dilated_branch(c_in: int, width: int) -> list:
    """The head's wide-view layers (its coarse and far branches): a 3 x 3 conv to `width`
    channels, then two 3 x 3 convs dilated by 2, each followed by GELU."""
    return [
        nn.Conv2d(c_in, width, 3, padding=1),
        nn.GELU(),
        nn.Conv2d(width, width, 3, padding=2, dilation=2),
        nn.GELU(),
        nn.Conv2d(width, width, 3, padding=2, dilation=2),
        nn.GELU(),
    ]


@dataclass
class CompleterConfig:
    """Completer hyper-parameters (defaults: the paper's best row, K = 8, e = 6).

    Attributes:
        embed_exp: e, token width d = 2^e, D = D' = d / 2 (see module docstring).
        layers: K transformer decoder layers.
        heads: attention heads.
        ffn_mult: feed-forward width as a multiple of d.
        fourier_sigma: std of the random Fourier frequencies (cycles per unit UV).
        fourier_seed: seed of the fixed frequency matrix B.
        decoder_channels: output channels of the 5 pixel-shuffle stages (14 -> 224 px).
        attention: "shared_kv" (fast, default) or "torch" (`nn.TransformerDecoder`).
        dropout: attention/FFN dropout (0: the warm-up data is plentiful).
        fill: "none" (the paper's network) or "nearest" (residual mode over the `fill`
            input, with per-hand colour normalisation in and out, module docstring).
        head_channels: width of the residual head (residual mode only).
        head_coarse: width of the head's coarse branch at 28 x 28 (0: none): three dilated
            convs whose upsampled output joins the head's input, so the correction can
            depend on what lies 50+ texels away (a hidden patch's far side).
        head_far: width of a far branch at 14 x 14 (0: none): four convs (three dilated)
            on the head's inputs pooled 16 x, whose 3-channel output (zero at the start) is
            upsampled and added to the head's correction: a model with it, loaded from one
            without, starts as that model.
        surface_fill: width of a surface branch (0: none): a fifth input `surface_fill`
            (B, 4, T, T), the nearest given texel along the hand's surface and the geodesic
            distance to it (`handtex.surface_fill`, across UV seams, smoothed along the
            surface), read beside the head's inputs and its correction at half resolution by
            three convs whose 3-channel correction (zero at the start) is added to the
            head's: a model with it, loaded from one without, starts as that model.
        surface_size: the side of the layout the surface fill is computed on: 224 (the
            texture's), or 112 (the head's half resolution, where the branch reads it: a
            quarter of the graph, a fraction of the time).
        surface_extend: the surface fill also extended (`SurfaceGraph.extend`: the seen
            shading's gradients carried into the hidden texels), read as the input
            `surface_fill_extended`; the branch is the same.
        surface_blend: the surface branch also gives a per-texel weight (one 3 x 3 conv on
            its features, zero at the start) that blends the output's base, the UV nearest
            fill, towards the surface fill upsampled to full resolution: the branch's own
            correction is made at half resolution, so without it the output cannot take the
            surface fill's full-resolution values. A model with it, loaded from one without,
            starts as that model.
    """

    embed_exp: int = 6
    layers: int = 8
    heads: int = 4
    ffn_mult: int = 4
    fourier_sigma: float = 10.0
    fourier_seed: int = 0
    decoder_channels: list[int] = field(default_factory=lambda: [96, 64, 32, 16, 8])
    attention: str = "shared_kv"
    dropout: float = 0.0
    query_init: str = "random"
    fill: str = "none"
    head_channels: int = 16
    head_coarse: int = 0
    head_far: int = 0
    surface_fill: int = 0
    surface_size: int = TEXTURE_SIZE
    surface_extend: bool = False
    surface_blend: bool = False
    surface_smoothing: int = SURFACE_SMOOTHING
    surface_extension: int = SURFACE_EXTENSION

    @property
    def width(self) -> int:
        return 2**self.embed_exp


class SharedKVDecoderLayer(nn.Module):
    """Pre-norm decoder layer whose cross-attention uses precomputed keys/values.

    Same structure as `nn.TransformerDecoderLayer(norm_first=True, activation="gelu")`:
    x + SA(LN(x)), x + CA(LN(x), K, V), x + FFN(LN(x)); only the memory projection is
    taken out (it is done once for all layers, see `TextureCompleter`).
    """

    def __init__(self, width: int, heads: int, ffn: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.norm1, self.norm2, self.norm3 = (nn.LayerNorm(width) for _ in range(3))
        self.self_attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.q = nn.Linear(width, width)
        self.out = nn.Linear(width, width)
        self.ffn = nn.Sequential(
            nn.Linear(width, ffn), nn.GELU(), nn.Dropout(dropout), nn.Linear(ffn, width)
        )
        self.dropout = dropout

    def forward(self, x: Tensor, key: Tensor, value: Tensor, attn_mask: Tensor) -> Tensor:
        """x: (B, T, d); key/value: (B, h, L+1, d/h); attn_mask: (B, 1, 1, L+1) bool (True =
        attend). Returns (B, T, d)."""
        h = self.norm1(x)
        x = x + self.self_attn(h, h, h, need_weights=False)[0]
        b, t, d = x.shape
        q = self.q(self.norm2(x)).view(b, t, self.heads, d // self.heads).transpose(1, 2)
        p = self.dropout if self.training else 0.0
        a = F.scaled_dot_product_attention(q, key, value, attn_mask=attn_mask, dropout_p=p)
        x = x + self.out(a.transpose(1, 2).reshape(b, t, d))
        return x + self.ffn(self.norm3(x))


def upsample_decoder(width: int, channels: list[int]) -> nn.Sequential:
    """(B, width, 7, 7) -> (B, 3, 224, 224) logits: 5 x [conv3x3 -> PixelShuffle(2) -> GELU]
    then conv3x3 to RGB. The conv before each shuffle runs at the lower resolution, which is
    why pixel shuffle is cheaper than conv-after-upsample."""
    if len(channels) != UPSAMPLE_STAGES:
        raise ValueError(f"need {UPSAMPLE_STAGES} decoder stages, got {channels}")
    layers: list[nn.Module] = []
    c_in = width
    for c_out in channels:
        layers += [nn.Conv2d(c_in, 4 * c_out, 3, padding=1), nn.PixelShuffle(2), nn.GELU()]
        c_in = c_out
    layers.append(nn.Conv2d(c_in, 3, 3, padding=1))
    return nn.Sequential(*layers)


@lru_cache(maxsize=1)
def _subpixel_selection() -> np.ndarray:
    """(4, 4, 3, 3, 3, 3) 0/1: [s, t, i, j, u, v] = 1 where tap (u, v) of a 3 x 3 conv at
    output sub-pixel s = 2a + b of a PixelShuffle(2) grid reads sub-pixel t = 2a' + b' of the
    low-resolution cell at offset (i - 1, j - 1): fine row 2h + a + (u - 1) is coarse row
    h + di, sub-row a', with a + u - 1 = 2 di + a' (di in -1..1). numpy, so an ONNX export
    holds it as one constant."""
    sel = np.zeros((4, 4, 3, 3, 3, 3), np.float32)
    for a, b, u, v in np.ndindex(2, 2, 3, 3):
        di, a2 = divmod(a + u - 1, 2)
        dj, b2 = divmod(b + v - 1, 2)
        sel[2 * a + b, 2 * a2 + b2, di + 1, dj + 1, u, v] = 1.0
    return sel


def subpixel_conv(x: Tensor, conv: nn.Conv2d) -> Tensor:
    """`conv` (3 x 3, padding 1) applied to PixelShuffle(2)(x) without forming it:
    x (B, 4C, H, W) -> (B, 4, O, H, W), the output at fine pixel (2h + a, 2w + b) in
    [:, 2a + b, :, h, w]. Exact (the same sums, zero padding at the border on both grids)."""
    o, c = conv.weight.shape[:2]
    if conv.weight.shape[2:] != (3, 3) or conv.padding != (1, 1) or x.shape[1] != 4 * c:
        raise ValueError("subpixel_conv needs a 3 x 3 conv, padding 1, on 4 x its channels")
    # PixelShuffle reads input channel 4c + t as sub-pixel t of fine channel c
    selection = torch.from_numpy(_subpixel_selection()).to(conv.weight)
    weight = torch.einsum("stijuv,ocuv->soctij", selection, conv.weight)
    bias = conv.bias.repeat(4) if conv.bias is not None else None
    out = F.conv2d(x, weight.reshape(4 * o, 4 * c, 3, 3), bias, padding=1)
    return out.view(x.shape[0], 4, o, *x.shape[-2:])


def pooled_decoder(decoder: nn.Sequential, grid: Tensor) -> tuple[Tensor, Tensor]:
    """The decoder's last features (B, C, 224, 224) and its RGB prior, sigmoid of its last
    conv (B, 3, 224, 224), each 2 x 2 average-pooled: ((B, C, 112, 112), (B, 3, 112, 112)),
    from the last stage's input (B, 4C, 112, 112) without ever forming the 224 grid (the
    residual head reads them at half resolution only). Exact: PixelShuffle is a permutation
    and GELU is elementwise, so the pooled features are the mean of the 4 sub-pixel channels;
    the RGB conv runs as `subpixel_conv`. Why: the 224 x 224 pixel shuffle, GELU and conv
    were about 2 ms of the service's completer on 2 cores (onnxruntime's profile)."""
    if not isinstance(decoder[-3], nn.PixelShuffle) or decoder[-3].upscale_factor != 2:
        raise ValueError("pooled_decoder needs a decoder ending conv, PixelShuffle(2), act, conv")
    shuffled = decoder[-2](decoder[:-3](grid))  # (B, 4C, 112, 112), the act before the shuffle
    b, c4, h, w = shuffled.shape
    features = shuffled.view(b, c4 // 4, 4, h, w).mean(2)
    prior = torch.sigmoid(subpixel_conv(shuffled, decoder[-1])).mean(1)
    return features, prior


class TextureCompleter(nn.Module):
    """T(S): padded UV-RGB samples -> (B, 3, 224, 224) texture in [0, 1].

    Inputs (the ONNX contract in ARCHITECTURE.md): uv (B, L, 2) in [0, 1]^2 (u right, v up),
    rgb (B, L, 3) in [0, 1], valid (B, L) bool; any L >= 0.
    """

    def __init__(self, config: CompleterConfig | None = None) -> None:
        super().__init__()
        cfg = self.config = config or CompleterConfig()
        d = cfg.width
        if d % 2 or d % cfg.heads:
            raise ValueError(f"width {d} must be even and divisible by heads={cfg.heads}")
        self.rgb_embed = nn.Conv1d(3, d // 2, kernel_size=1)  # E_img, D = d/2
        self.pos_embed = FourierFeatures(d - d // 2, cfg.fourier_sigma, cfg.fourier_seed)
        self.null_token = nn.Parameter(torch.zeros(1, 1, d))
        self.queries = nn.Parameter(torch.randn(QUERY_GRID**2, d) * 0.02)
        ffn = cfg.ffn_mult * d
        if cfg.attention == "torch":
            layer = nn.TransformerDecoderLayer(
                d, cfg.heads, ffn, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
            )
            self.transformer = nn.TransformerDecoder(layer, cfg.layers, norm=nn.LayerNorm(d))
        elif cfg.attention == "shared_kv":
            self.memory_norm = nn.LayerNorm(d)
            self.kv = nn.Linear(d, 2 * d)
            self.layers = nn.ModuleList(
                SharedKVDecoderLayer(d, cfg.heads, ffn, cfg.dropout) for _ in range(cfg.layers)
            )
            self.final_norm = nn.LayerNorm(d)
        else:
            raise ValueError(f"attention must be 'shared_kv' or 'torch', got {cfg.attention!r}")
        self.decoder = upsample_decoder(d, list(cfg.decoder_channels))
        if cfg.fill == "nearest":
            # decoder features + prior, nearest, pull-push (3 each) + log distance + 4 weights
            c_in = cfg.decoder_channels[-1] + 3 * 3 + 1 + FILL_WEIGHT_LEVELS
            h, hc = cfg.head_channels, cfg.head_coarse
            if hc:
                self.coarse = nn.Sequential(*_dilated_branch(c_in, hc))
            self.head = nn.Sequential(
                nn.Conv2d(c_in + hc, h, 3, padding=1),
                nn.GELU(),
                nn.Conv2d(h, h, 3, padding=2, dilation=2),
                nn.GELU(),
                nn.Conv2d(h, 3, 3, padding=1),
            )
            nn.init.zeros_(self.head[-1].weight)
            nn.init.zeros_(self.head[-1].bias)
            if cfg.head_far:
                hf = cfg.head_far
                self.far = nn.Sequential(*_dilated_branch(c_in, hf), nn.Conv2d(hf, 3, 3, padding=1))
                # Starts at zero: a model with it, loaded from one without, is that model.
                nn.init.zeros_(self.far[-1].weight)
                nn.init.zeros_(self.far[-1].bias)
            if cfg.surface_fill:
                hs = cfg.surface_fill
                # its colour (3) and log distance (1) beside the head's inputs and the
                # correction so far (3): moving the output towards the surface fill is then
                # a linear function of what it reads
                self.surface = nn.Sequential(
                    *_dilated_branch(c_in + 4 + 3, hs), nn.Conv2d(hs, 3, 3, padding=1)
                )
                nn.init.zeros_(self.surface[-1].weight)
                nn.init.zeros_(self.surface[-1].bias)
                if cfg.surface_blend:
                    self.surface_gate = nn.Conv2d(hs, 1, 3, padding=1)
                    nn.init.zeros_(self.surface_gate.weight)
                    nn.init.zeros_(self.surface_gate.bias)
        elif cfg.fill != "none":
            raise ValueError(f"fill must be 'none' or 'nearest', got {cfg.fill!r}")
        if cfg.surface_fill and cfg.fill != "nearest":
            raise ValueError("surface_fill needs fill: nearest (it corrects the residual head)")
        if cfg.surface_blend and not cfg.surface_fill:
            raise ValueError("surface_blend needs a surface branch (surface_fill > 0)")
        if cfg.surface_size not in (TEXTURE_SIZE, TEXTURE_SIZE // 2):
            raise ValueError(f"surface_size must be {TEXTURE_SIZE} or {TEXTURE_SIZE // 2}")
        try:
            SurfaceSteps(cfg.surface_smoothing, cfg.surface_extension)
        except ValueError as err:
            raise ValueError(f"surface_smoothing, surface_extension: {err}") from err
        if cfg.query_init == "fourier":
            self._fourier_query_init()
        elif cfg.query_init != "random":
            raise ValueError(f"query_init must be 'random' or 'fourier', got {cfg.query_init!r}")

    def _fourier_query_init(self) -> None:
        """Start each query at its grid cell: its D' positional channels hold gamma(cell
        centre) and the positional blocks of the query/key projections start as identity, so
        from step 0 a query's positional heads score samples by a stationary kernel of their
        UV offset instead of uniformly (still learned queries; only the initialisation)."""
        g = QUERY_GRID
        rows, cols = torch.meshgrid(torch.arange(g), torch.arange(g), indexing="ij")
        centres = torch.stack([(cols + 0.5) / g, 1.0 - (rows + 0.5) / g], -1).reshape(-1, 2)
        d, dp = self.config.width, self.pos_embed.dim
        with torch.no_grad():
            self.queries[:, d - dp :] = self.pos_embed(centres.float())
            eye = torch.eye(dp)
            if self.config.attention == "shared_kv":
                self.kv.weight[d - dp : d, :] = 0.0
                self.kv.weight[d - dp : d, d - dp :] = eye
                for layer in self.layers:
                    layer.q.weight[d - dp :, :] = 0.0
                    layer.q.weight[d - dp :, d - dp :] = eye

    def embed(self, uv: Tensor, rgb: Tensor) -> Tensor:
        """Tokens E = [Conv1d(rgb) || gamma(uv)]: (B, L, d)."""
        if rgb.shape[1] == 0:  # Conv1d rejects an empty sequence; the null token remains
            e_img = rgb.new_zeros(rgb.shape[0], 0, self.rgb_embed.out_channels)
        else:
            e_img = self.rgb_embed((rgb - 0.5).transpose(1, 2)).transpose(1, 2)
        return torch.cat([e_img, self.pos_embed(uv)], dim=-1)

    def encode(self, uv: Tensor, rgb: Tensor, valid: Tensor) -> Tensor:
        """Latent Z: (B, 49, d)."""
        b = uv.shape[0]
        memory = torch.cat([self.embed(uv, rgb), self.null_token.expand(b, 1, -1)], dim=1)
        keep = torch.cat([valid.bool(), valid.new_ones(b, 1, dtype=torch.bool)], dim=1)
        queries = self.queries.expand(b, -1, -1)
        if self.config.attention == "torch":
            return self.transformer(queries, memory, memory_key_padding_mask=~keep)
        d, heads = memory.shape[-1], self.config.heads
        k, v = self.kv(self.memory_norm(memory)).view(b, -1, 2, heads, d // heads).unbind(2)
        k, v = k.transpose(1, 2), v.transpose(1, 2)  # (B, h, L+1, d/h)
        mask = keep[:, None, None, :]
        x = queries
        for layer in self.layers:
            x = layer(x, k, v, mask)
        return self.final_norm(x)

    @property
    def takes_fill(self) -> bool:
        """Whether `forward` needs the `fill` input (residual mode)."""
        return self.config.fill != "none"

    @property
    def input_names(self) -> tuple[str, ...]:
        """`forward`'s inputs in order, as the ONNX graph names them
        (`handtex.completer_inputs.completer_feed` builds them)."""
        from handtex.completer_inputs import completer_input_names

        return completer_input_names(self.takes_fill, self.surface_input)

    @property
    def surface_input(self) -> str | None:
        """The name of the surface branch's input (`handtex.surface_fill.SURFACE_INPUTS`),
        None without a branch."""
        from handtex.surface_fill import SURFACE_EXTENDED_INPUT, SURFACE_FILL_INPUT

        if not self.config.surface_fill:
            return None
        return SURFACE_EXTENDED_INPUT if self.config.surface_extend else SURFACE_FILL_INPUT

    @property
    def surface_steps(self) -> SurfaceSteps | None:
        """How the surface branch's input is made (`surface_smoothing`, and
        `surface_extension` when extended); None without a branch."""
        cfg = self.config
        if not cfg.surface_fill:
            return None
        extension = cfg.surface_extension if cfg.surface_extend else 0
        return SurfaceSteps(cfg.surface_smoothing, extension)

    def surface_of(self, uv: Tensor, rgb: Tensor, valid: Tensor) -> Tensor:
        """The surface branch's input (B, 4, S, S) of the samples, S = `surface_size`, in
        numpy on the default asset's layout (`handtex.surface_fill`, by `surface_steps`): no
        gradient flows through it."""
        from handtex.surface_fill import default_surface_graph, surface_fills

        fill = surface_fills(
            uv.detach().cpu().numpy(),
            rgb.detach().cpu().numpy(),
            valid.detach().cpu().numpy().astype(bool),
            default_surface_graph(self.config.surface_size),
            self.surface_steps,
        )
        return torch.from_numpy(fill).to(device=rgb.device, dtype=rgb.dtype)

    @staticmethod
    def fill_of(uv: Tensor, rgb: Tensor, valid: Tensor) -> Tensor:
        """The residual mode's `fill` input (B, 4, 224, 224) of the samples, computed in numpy
        (`handtex.texture_fill.completer_fills`): no gradient flows through it (the nearest
        colours are copies of the samples'; the head's other inputs carry the gradient)."""
        from handtex.texture_fill import completer_fills

        fill = completer_fills(
            uv.detach().cpu().numpy(),
            rgb.detach().cpu().numpy(),
            valid.detach().cpu().numpy().astype(bool),
            TEXTURE_SIZE,
        )
        return torch.from_numpy(fill).to(device=rgb.device, dtype=rgb.dtype)

    def forward(
        self,
        uv: Tensor,
        rgb: Tensor,
        valid: Tensor,
        fill: Tensor | None = None,
        surface: Tensor | None = None,
    ) -> Tensor:
        """(B, 3, 224, 224) texture; `fill` (B, 4, 224, 224) in residual mode only, `surface`
        (B, 4, S, S), S = `surface_size`, with a surface branch only (each computed from the
        samples when not given, `fill_of` / `surface_of`; the ONNX graph takes them as
        inputs)."""
        if self.config.fill == "none":
            z = self.encode(uv, rgb, valid)
            grid = z.transpose(1, 2).reshape(z.shape[0], -1, QUERY_GRID, QUERY_GRID)
            return torch.sigmoid(self.decoder(grid))
        if fill is None:  # callers in training (photometric loss, fine-tuning) pass none
            fill = self.fill_of(uv, rgb, valid)
        mean, scale = colour_stats(rgb, valid)
        mean_map, scale_map = mean[..., None, None], scale[..., None, None]
        # The transformer sees the colours it was trained on; its prior is read relative to
        # the hand's own colour statistics.
        z = self.encode(uv, rgb, valid)
        grid = z.transpose(1, 2).reshape(z.shape[0], -1, QUERY_GRID, QUERY_GRID)
        # The head's inputs are the decoder's features, its RGB prior, the nearest fill, the
        # samples' pull-push fill, log(1 + distance) and the pull-push weights, each at 224
        # and 2 x 2 average-pooled: the correction is computed at half resolution (4x
        # cheaper) and upsampled, and the nearest fill keeps the samples' own detail at full
        # resolution. Pooled one by one (the same values as pooling their concatenation), so
        # the decoder's can come from its 112 grid directly (`pooled_decoder`).
        features, prior = pooled_decoder(self.decoder, grid)  # (B, C, 112, 112), (B, 3, ...)
        prior = (prior - mean_map) / scale_map
        normal = (rgb - mean[:, None]) / scale[:, None]
        # Empty texels (no level sees a sample) get 0: the hand's mean colour.
        colour_sum, count = splat(uv, normal, valid, TEXTURE_SIZE)
        smooth, weights = pull_push(colour_sum, count)
        size = smooth.shape[-2:]
        levels = [weights[0]] + [
            F.interpolate(w, size=size, mode="bilinear", align_corners=False)
            for w in weights[1:FILL_WEIGHT_LEVELS]
        ]
        base = (fill[:, :3] - mean_map) / scale_map
        distance = torch.log1p(fill[:, 3:4])
        pooled = [F.avg_pool2d(x, 2) for x in (base, smooth, distance, *levels)]
        half = torch.cat([features, prior, *pooled], 1)
        n_inputs = half.shape[1]
        if self.config.head_coarse:
            coarse = self.coarse(F.avg_pool2d(half, 4))
            coarse = F.interpolate(
                coarse, size=half.shape[-2:], mode="bilinear", align_corners=False
            )
            half = torch.cat([half, coarse], 1)
        correction = self.head(half)
        if self.config.head_far:
            far = self.far(F.avg_pool2d(half[:, :n_inputs], 8))  # 14 x 14
            correction = correction + F.interpolate(
                far, size=half.shape[-2:], mode="bilinear", align_corners=False
            )
        if self.config.surface_fill:
            if surface is None:
                surface = self.surface_of(uv, rgb, valid)
            along = torch.cat(
                [(surface[:, :3] - mean_map) / scale_map, torch.log1p(surface[:, 3:4])], 1
            )
            if along.shape[-1] != half.shape[-1]:  # computed at the texture's side
                along = F.avg_pool2d(along, along.shape[-1] // half.shape[-1])
            head_inputs = half[:, :n_inputs]
            hidden = self.surface[:-1](torch.cat([head_inputs, along, correction], 1))
            correction = correction + self.surface[-1](hidden)
            if self.config.surface_blend:
                # a linear weight, not a squashed one: zero at the start gives the model
                # without it exactly, and its gradient does not vanish there
                weight = F.interpolate(
                    self.surface_gate(hidden), size=size, mode="bilinear", align_corners=False
                )
                along_full = F.interpolate(
                    along[:, :3], size=size, mode="bilinear", align_corners=False
                )
                base = base + weight * (along_full - base)
        correction = F.interpolate(correction, size=size, mode="bilinear", align_corners=False)
        out = mean_map + scale_map * (base + correction)
        return out if self.training else out.clamp(0.0, 1.0)


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters (the Fourier matrix B is a buffer and not counted)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
