"""The regressor's image backbone: HaMeR's ViT (ViTPose layout) on the 256 x 192 crop centre.

Input is an already normalised (B, 3, H, W) image, H x W = CROP_SIZE x BACKBONE_WIDTH
(the regressor cuts the columns with `handtex.camera.backbone_columns`). Patches are
16 x 16 with ViTPose's conv padding of 2 pixels, so a 256 x 192 input gives a 16 x 12
token map exactly as HaMeR's backbone does (its last 2 rows/columns are never seen;
kept for checkpoint parity). Blocks are pre-norm (LayerNorm eps 1e-6), attention with
a qkv bias, GELU MLP; a last LayerNorm; the output is the token map (B, D, Hp, Wp).

Parameter names follow HaMeR's backbone (`patch_embed.proj`, `blocks.i.attn.qkv`, ...)
except the position embedding, stored without ViTPose's unused class-token slot
(`training.models.hamer_checkpoint` folds that slot in on import).
Everything is static-shaped and traceable: no data-dependent control flow.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from handtex.camera import BACKBONE_WIDTH, CROP_SIZE

PATCH_SIZE = 16
# ViTPose's PatchEmbed pads by 4 + 2 * (ratio // 2 - 1) = 2 at ratio 1; HaMeR inherits it.
PATCH_PADDING = 2
LAYER_NORM_EPS = 1e-6  # ViTPose's norm_layer = partial(nn.LayerNorm, eps=1e-6)
BACKBONE_INPUT_SIZE = (CROP_SIZE, BACKBONE_WIDTH)  # (H, W) the backbone sees


def patch_grid(
    image_size: tuple[int, int] = BACKBONE_INPUT_SIZE,
    patch_size: int = PATCH_SIZE,
    padding: int = PATCH_PADDING,
) -> tuple[int, int]:
    """(Hp, Wp) tokens of the patch conv (kernel = stride = patch_size) on an (H, W) image."""
    return tuple((s + 2 * padding - patch_size) // patch_size + 1 for s in image_size)


class Attention(nn.Module):
    """Multi-head self-attention over (B, N, D) tokens, fused qkv projection (with bias)."""

    def __init__(self, dim: int, num_heads: int, qkv_bias: bool = True):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"dim {dim} is not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, D) -> (B, N, D)."""
        b, n, d = x.shape
        # (B, N, 3, heads, d_head) -> (3, B, heads, N, d_head): ViTPose's qkv layout.
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, d // self.num_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)
        out = F.scaled_dot_product_attention(q, k, v)  # scale 1/sqrt(d_head), as ViTPose
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    """fc1 -> GELU (exact) -> fc2."""

    def __init__(self, dim: int, hidden_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class DropPath(nn.Module):
    """Stochastic depth on the residual branch (per sample), identity in eval mode."""

    def __init__(self, p: float = 0.0):
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:  # a module attribute, not data: traceable
            return x
        keep = x.new_empty(x.shape[0], *([1] * (x.dim() - 1))).bernoulli_(1.0 - self.p)
        return x * keep / (1.0 - self.p)


class Block(nn.Module):
    """Pre-norm transformer block: x + attn(norm1(x)), then x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float, drop_path: float = 0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=LAYER_NORM_EPS)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=LAYER_NORM_EPS)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x)))
        return x + self.drop_path(self.mlp(self.norm2(x)))


class PatchEmbed(nn.Module):
    """(B, 3, H, W) -> (B, Hp * Wp, D) tokens, row-major over the patch grid."""

    def __init__(self, embed_dim: int, patch_size: int = PATCH_SIZE, padding: int = PATCH_PADDING):
        super().__init__()
        self.proj = nn.Conv2d(3, embed_dim, patch_size, stride=patch_size, padding=padding)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class ViT(nn.Module):
    """HaMeR's ViT backbone. (B, 3, 256, 192) normalised image -> (B, D, 16, 12) token map.

    Args:
        embed_dim, depth, num_heads, mlp_ratio: the usual ViT sizes (ViT-H: 1280, 32, 16, 4).
        image_size: (H, W) of the input; the position embedding is sized for it.
        drop_path: stochastic-depth rate at the last block (linear from 0), training only.
    """

    def __init__(
        self,
        embed_dim: int,
        depth: int,
        num_heads: int,
        mlp_ratio: float = 4.0,
        image_size: tuple[int, int] = BACKBONE_INPUT_SIZE,
        patch_size: int = PATCH_SIZE,
        patch_padding: int = PATCH_PADDING,
        drop_path: float = 0.0,
    ):
        super().__init__()
        self.embed_dim = embed_dim
        self.image_size = tuple(image_size)
        self.grid = patch_grid(self.image_size, patch_size, patch_padding)
        self.patch_embed = PatchEmbed(embed_dim, patch_size, patch_padding)
        num_tokens = self.grid[0] * self.grid[1]
        self.pos_embed = nn.Parameter(torch.zeros(1, num_tokens, embed_dim))
        rates = torch.linspace(0.0, drop_path, depth).tolist() if depth else []
        self.blocks = nn.ModuleList(Block(embed_dim, num_heads, mlp_ratio, r) for r in rates)
        self.last_norm = nn.LayerNorm(embed_dim, eps=LAYER_NORM_EPS)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """ViTPose's init: truncated normal (std 0.02) for linears and pos_embed, zero biases."""
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)

    def forward_tokens(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, Hp * Wp, D) normalised tokens."""
        x = self.patch_embed(x) + self.pos_embed
        for block in self.blocks:
            x = block(x)
        return self.last_norm(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, D, Hp, Wp) channel-first token map (HaMeR's backbone output)."""
        tokens = self.forward_tokens(x)
        hp, wp = self.grid
        return tokens.transpose(1, 2).reshape(tokens.shape[0], self.embed_dim, hp, wp)
