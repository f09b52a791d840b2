"""The regressor's head: HaMeR's transformer decoder with one query token.

A single (zero) input token is embedded, then `depth` pre-norm layers of
self-attention, cross-attention to the backbone tokens and an MLP refine it; three
linear read-outs give residuals that are added to mean parameters (buffers
`init_hand_pose` (1, 16 * 6), `init_betas` (1, 10), `init_cam` (1, 3)): 6D rotations
of the 16 MANO joints (global orient first, HaMeR's 6D layout, `training.rotations`),
10 betas and the weak-perspective camera (s, tx, ty). With `ief_iters` > 1 the
residuals are added that many times: HaMeR's IEF loop feeds the same zero token on each
pass, so its decoder output repeats (its code defaults to one pass).

`cam_scale="log"` (our from-scratch presets) reads the scale residual multiplicatively,
s = s0 * exp(sum of residuals), instead of HaMeR's s = s0 + residuals ("linear", kept for
its checkpoints). Why: a hand at f = 5000 needs s ~ 5-10, and a 2D keypoint moves only
~6 px per unit of s, so with Adam's ~lr-sized steps a randomly initialised head takes
thousands of steps to move s, while the L1 2D loss shrinks the hand (s -> 1-2) during the
first steps, when the pose is still wrong. In log space a step changes the size by the
same fraction at any scale.

Names are our own; `training.models.hamer_checkpoint` maps HaMeR's
`mano_head.transformer.transformer.layers.i.{0,1,2}.{norm,fn}` onto them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from handtex.skeleton import NUM_BETAS, NUM_JOINTS
from training.models.vit import Mlp

ROT6D_DIM = 6
CAM_DIM = 3  # weak perspective (s, tx, ty)
TOKEN_DIM = 1  # HaMeR's TRANSFORMER_INPUT 'zero': a (B, 1, 1) zero token is embedded


@dataclass
class HeadOutput:
    """rot6d (B, 16, 6), betas (B, 10), cam (B, 3): mean parameters + residuals."""

    rot6d: torch.Tensor
    betas: torch.Tensor
    cam: torch.Tensor


def _split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    """(B, N, heads * d) -> (B, heads, N, d)."""
    b, n, _ = x.shape
    return x.reshape(b, n, heads, -1).transpose(1, 2)


def _merge_heads(x: torch.Tensor) -> torch.Tensor:
    """(B, heads, N, d) -> (B, N, heads * d)."""
    b, h, n, d = x.shape
    return x.transpose(1, 2).reshape(b, n, h * d)


class SelfAttention(nn.Module):
    """Self-attention with an inner width heads * dim_head (no qkv bias), output projection."""

    def __init__(self, dim: int, heads: int, dim_head: int):
        super().__init__()
        self.heads = heads
        inner = heads * dim_head
        self.qkv = nn.Linear(dim, 3 * inner, bias=False)
        self.proj = nn.Linear(inner, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, dim) -> (B, N, dim)."""
        q, k, v = (_split_heads(t, self.heads) for t in self.qkv(x).chunk(3, dim=-1))
        return self.proj(_merge_heads(F.scaled_dot_product_attention(q, k, v)))


class CrossAttention(nn.Module):
    """Queries (B, N, dim) attend to context (B, M, context_dim); k and v share one linear."""

    def __init__(self, dim: int, context_dim: int, heads: int, dim_head: int):
        super().__init__()
        self.heads = heads
        inner = heads * dim_head
        self.q = nn.Linear(dim, inner, bias=False)
        self.kv = nn.Linear(context_dim, 2 * inner, bias=False)
        self.proj = nn.Linear(inner, dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """(B, N, dim), (B, M, context_dim) -> (B, N, dim)."""
        q = _split_heads(self.q(x), self.heads)
        k, v = (_split_heads(t, self.heads) for t in self.kv(context).chunk(2, dim=-1))
        return self.proj(_merge_heads(F.scaled_dot_product_attention(q, k, v)))


class DecoderLayer(nn.Module):
    """Pre-norm: x += self_attn(n1(x)); x += cross_attn(n2(x), context); x += mlp(n3(x))."""

    def __init__(self, dim: int, context_dim: int, heads: int, dim_head: int, mlp_dim: int):
        super().__init__()
        self.self_norm = nn.LayerNorm(dim)  # HaMeR's head uses LayerNorm's default eps
        self.self_attn = SelfAttention(dim, heads, dim_head)
        self.cross_norm = nn.LayerNorm(dim)
        self.cross_attn = CrossAttention(dim, context_dim, heads, dim_head)
        self.mlp_norm = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, mlp_dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        x = x + self.self_attn(self.self_norm(x))
        x = x + self.cross_attn(self.cross_norm(x), context)
        return x + self.mlp(self.mlp_norm(x))


def identity_rot6d(num_joints: int = NUM_JOINTS) -> torch.Tensor:
    """(1, num_joints * 6): identity rotations in 6D, (1, 0, 0, 0, 1, 0) per joint."""
    one = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    return one.repeat(num_joints)[None]


class HandHead(nn.Module):
    """Backbone tokens (B, M, context_dim) -> `HeadOutput` (mean parameters + residuals).

    Args:
        context_dim: backbone width. dim: decoder width (HaMeR: 1024).
        depth, heads, dim_head, mlp_dim: decoder sizes (HaMeR: 6, 8, 64, 1024).
        ief_iters: HaMeR's IEF passes (each adds the residuals once more).
        init_rot6d (1, 96), init_betas (1, 10), init_cam (1, 3): mean parameters
            (identity pose, zero betas, cam (1, 0, 0) when not given).
        cam_scale: "linear" (HaMeR: s = s0 + residual) or "log" (s = s0 * exp(residual)).
    """

    def __init__(
        self,
        context_dim: int,
        dim: int,
        depth: int,
        heads: int,
        dim_head: int,
        mlp_dim: int,
        ief_iters: int = 1,
        init_rot6d: torch.Tensor | None = None,
        init_betas: torch.Tensor | None = None,
        init_cam: torch.Tensor | None = None,
        cam_scale: str = "linear",
    ):
        super().__init__()
        if ief_iters < 1:
            raise ValueError(f"ief_iters must be >= 1, got {ief_iters}")
        if cam_scale not in ("linear", "log"):
            raise ValueError(f"cam_scale must be 'linear' or 'log', got {cam_scale!r}")
        self.cam_scale = cam_scale
        self.ief_iters = ief_iters
        self.token_embed = nn.Linear(TOKEN_DIM, dim)
        self.query_pos = nn.Parameter(torch.randn(1, 1, dim))  # HaMeR: randn, one token
        self.layers = nn.ModuleList(
            DecoderLayer(dim, context_dim, heads, dim_head, mlp_dim) for _ in range(depth)
        )
        self.dec_pose = nn.Linear(dim, NUM_JOINTS * ROT6D_DIM)
        self.dec_betas = nn.Linear(dim, NUM_BETAS)
        self.dec_cam = nn.Linear(dim, CAM_DIM)
        # HaMeR's read-out init (xavier, gain 0.01): the first predictions are the mean
        # parameters. With PyTorch's default init a random default-preset head started at
        # s = 12.8, tx = -0.75 m (the mean camera: s = 5.3, tx = 0), i.e. off the crop.
        for read_out in (self.dec_pose, self.dec_betas, self.dec_cam):
            nn.init.xavier_uniform_(read_out.weight, gain=0.01)
            nn.init.zeros_(read_out.bias)
        f = torch.float32
        init_rot6d = identity_rot6d() if init_rot6d is None else init_rot6d
        init_betas = torch.zeros(1, NUM_BETAS) if init_betas is None else init_betas
        init_cam = torch.tensor([[1.0, 0.0, 0.0]]) if init_cam is None else init_cam
        self.register_buffer("init_hand_pose", torch.as_tensor(init_rot6d, dtype=f).reshape(1, -1))
        self.register_buffer("init_betas", torch.as_tensor(init_betas, dtype=f).reshape(1, -1))
        self.register_buffer("init_cam", torch.as_tensor(init_cam, dtype=f).reshape(1, -1))

    def decode(self, context: torch.Tensor) -> torch.Tensor:
        """(B, M, context_dim) -> (B, dim): the query token after all decoder layers."""
        # The zero token's embedding is the bias; kept as a Linear for HaMeR's weights.
        token = self.token_embed(context.new_zeros(context.shape[0], 1, TOKEN_DIM))
        x = token + self.query_pos
        for layer in self.layers:
            x = layer(x, context)
        return x[:, 0]

    def forward(self, context: torch.Tensor) -> HeadOutput:
        """Backbone tokens (B, M, context_dim) -> rot6d (B, 16, 6), betas (B, 10), cam (B, 3)."""
        b = context.shape[0]
        pose = self.init_hand_pose.expand(b, -1)
        betas = self.init_betas.expand(b, -1)
        cam = self.init_cam.expand(b, -1)
        # HaMeR feeds the same zero token on every IEF pass, so the decoder output does not
        # change between passes: decode once, add the residuals `ief_iters` times (the
        # same sums HaMeR computes, at 1 / ief_iters of the cost).
        feat = self.decode(context)
        d_pose, d_betas, d_cam = self.dec_pose(feat), self.dec_betas(feat), self.dec_cam(feat)
        for _ in range(self.ief_iters):  # a constant count: unrolled by tracing
            pose, betas, cam = pose + d_pose, betas + d_betas, cam + d_cam
        if self.cam_scale == "log":  # cam[:, 0] - s0 is then the summed log-scale residual
            s0 = self.init_cam[:, :1]
            cam = torch.cat([s0 * torch.exp(cam[:, :1] - s0), cam[:, 1:]], dim=1)
        return HeadOutput(rot6d=pose.reshape(b, NUM_JOINTS, ROT6D_DIM), betas=betas, cam=cam)
