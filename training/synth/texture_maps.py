"""Per-texel geometry of a hand asset baked into its UV layout, once per asset.

Procedural textures need to know, for every valid texel, *where on the hand* it is:
its 3D rest position (so noise is a function of the surface and stays continuous
across UV seams), its normal (palm vs dorsum), which finger it belongs to, and how far
it is from each joint along and across that joint's bone. All of it is baked with
`handtex.uv.uv_attribute_map` from per-corner values and cached in memory per
(asset content hash, size).

Conventions:
- Texel layout is `handtex.uv`'s: row 0 at the top (v near 1), `mask` is `asset.uv_mask`.
  Per-texel arrays are *compact*: (N, ...) over the N valid texels in `np.nonzero(mask)`
  order; `TextureMaps.to_image` scatters them back to (H, W, ...).
- Positions are in a *hand frame* derived from the joints, not the asset's own frame,
  so MANO assets (which keep their own frame) work too: origin at the wrist joint,
  +x from the wrist to the middle MCP, +z towards the index MCP from the pinky MCP
  (orthogonalised), +y = z x x, hence the palm faces +y for a right hand. For the
  committed Anny asset this equals its canonical frame.
- Metres throughout. Finger ids follow `handtex.skeleton.FINGERTIP_ORDER`
  (0 thumb .. 4 pinky); -1 is the palm/dorsum of the hand (the wrist bone).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from handtex.assets import HandAsset
from handtex.skeleton import FINGERTIP_ORDER, JOINT_FINGER, MANO_JOINT_NAMES, NUM_JOINTS
from handtex.uv import uv_attribute_map

__all__ = ["TextureMaps", "bake_texture_maps", "hand_frame", "texture_maps"]

log = logging.getLogger(__name__)

# Joint ids by name, and the finger (FINGERTIP_ORDER index) of each joint, -1 for the wrist.
JOINT_ID = {name: i for i, name in enumerate(MANO_JOINT_NAMES)}
JOINT_FINGER_ID = np.array(
    [-1 if f == "wrist" else FINGERTIP_ORDER.index(f) for f in JOINT_FINGER], dtype=np.int64
)


@dataclass(frozen=True, eq=False)
class TextureMaps:
    """Baked per-texel geometry. N = number of valid texels, J = 16 joints.

    Attributes:
        size: texture side S.
        mask: (S, S) bool valid texels (the asset's `uv_mask`).
        rows, cols: (N,) int64 texel coordinates of the compact arrays.
        position: (N, 3) float32 rest position in the hand frame (m).
        normal: (N, 3) float32 unit rest normal in the hand frame.
        palm_weight: (N,) float32 in [0, 1]: 1 on the palm side, 0 on the dorsum
            (a smoothstep of normal . +y, so the sides of the hand blend).
        lbs: (N, J) float32 interpolated skinning weights.
        finger_id: (N,) int8 finger of the texel (FINGERTIP_ORDER), -1 on the hand body.
        joint_distance: (N, J) float32 Euclidean distance to each rest joint.
        joint_axial: (N, J) float32 signed distance along joint j's bone (towards its child
            joint or fingertip) from joint j.
        joint_radial: (N, J) float32 distance from joint j's bone axis line.
        tip_distance: (N, 5) float32 distance to each fingertip vertex (FINGERTIP_ORDER).
        nail: (N,) bool fingernail texels (False everywhere if the asset has no nail mask).
        joints: (J, 3) float32 rest joints in the hand frame.
        bone_direction: (J, 3) float32 unit direction of each joint's bone.
        bone_length: (J,) float32 length of each joint's bone (to child joint or tip).
        tips: (5, 3) float32 fingertip vertices in the hand frame.
        hand_length: wrist -> middle MCP distance (m), a scale for shape-relative layouts.
        texel_size: mean edge length of one texel on the surface (m).
    """

    size: int
    mask: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    palm_weight: np.ndarray
    lbs: np.ndarray
    finger_id: np.ndarray
    joint_distance: np.ndarray
    joint_axial: np.ndarray
    joint_radial: np.ndarray
    tip_distance: np.ndarray
    nail: np.ndarray
    joints: np.ndarray
    bone_direction: np.ndarray
    bone_length: np.ndarray
    tips: np.ndarray
    hand_length: float
    texel_size: float

    @property
    def num_texels(self) -> int:
        return int(self.rows.shape[0])

    def to_image(self, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Compact (N, ...) values -> (S, S, ...) image, `fill` outside the mask."""
        values = np.asarray(values)
        out = np.full((self.size, self.size) + values.shape[1:], fill, dtype=values.dtype)
        out[self.rows, self.cols] = values
        return out


def hand_frame(joints: np.ndarray) -> np.ndarray:
    """Rigid transform (4, 4) from an asset's frame to the hand frame of the module docstring.

    Args:
        joints: (16, 3) rest joints in MANO order.
    """
    wrist = joints[JOINT_ID["wrist"]]
    x = joints[JOINT_ID["middle1"]] - wrist
    x = x / np.linalg.norm(x)
    z = joints[JOINT_ID["index1"]] - joints[JOINT_ID["pinky1"]]
    z = z - (z @ x) * x
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    rot = np.stack([x, y, z])  # rows: hand axes expressed in the asset frame
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = -rot @ wrist
    return out


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals of a CCW-from-outside mesh."""
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_n)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)


def _bones(joints: np.ndarray, tips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Direction (J, 3) and length (J,) of each joint's bone: to its child, or to the tip."""
    direction = np.zeros((NUM_JOINTS, 3))
    length = np.zeros(NUM_JOINTS)
    for j in range(NUM_JOINTS):
        if j == JOINT_ID["wrist"]:
            end = joints[JOINT_ID["middle1"]]
        elif JOINT_FINGER[j] != JOINT_FINGER[min(j + 1, NUM_JOINTS - 1)] or j == NUM_JOINTS - 1:
            end = tips[JOINT_FINGER_ID[j]]  # the last joint of a chain points at its tip
        else:
            end = joints[j + 1]  # MANO order keeps each finger's joints consecutive
        vec = end - joints[j]
        length[j] = np.linalg.norm(vec)
        direction[j] = vec / max(length[j], 1e-12)
    return direction, length


def _smoothstep(lo: float, hi: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def bake_texture_maps(asset: HandAsset) -> TextureMaps:
    """Bake the per-texel maps of `asset` at its UV mask size (uncached; see `texture_maps`)."""
    size = asset.uv_mask.shape[0]
    transform = hand_frame(asset.joints.astype(np.float64))
    rot, trans = transform[:3, :3], transform[:3, 3]
    verts = asset.vertices.astype(np.float64) @ rot.T + trans
    joints = asset.joints.astype(np.float64) @ rot.T + trans
    tips = verts[asset.tip_vertex_ids]
    normals = _vertex_normals(verts, asset.faces)

    corner = np.concatenate(
        [verts[asset.faces], normals[asset.faces], asset.lbs_weights[asset.faces]], axis=-1
    )  # (F, 3, 3 + 3 + J)
    baked, covered = uv_attribute_map(asset.uvs, asset.faces_uv, corner, size)
    mask = asset.uv_mask.copy()
    if (mask & ~covered).any():
        # The asset's mask may include texels whose centre misses every triangle (dilation,
        # another rasterizer); give them their nearest baked texel.
        log.debug("filling %d uncovered mask texels by nearest", int((mask & ~covered).sum()))
        _, (ir, ic) = ndimage.distance_transform_edt(~covered, return_indices=True)
        baked = baked[ir, ic]
    rows, cols = np.nonzero(mask)
    values = baked[rows, cols]
    position, normal, lbs = values[:, :3], values[:, 3:6], values[:, 6:]
    normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    lbs = lbs / np.maximum(lbs.sum(1, keepdims=True), 1e-12)

    direction, length = _bones(joints, tips)
    rel = position[:, None, :] - joints[None]  # (N, J, 3)
    axial = np.einsum("njc,jc->nj", rel, direction)
    radial = np.linalg.norm(rel - axial[..., None] * direction[None], axis=-1)

    # Finger membership from skinning: the finger whose joints carry most weight, unless
    # the wrist (hand body) carries more.
    per_finger = np.stack([lbs[:, JOINT_FINGER_ID == f].sum(1) for f in range(5)], axis=1)
    finger_id = np.where(
        per_finger.max(1) > lbs[:, JOINT_ID["wrist"]], per_finger.argmax(1), -1
    ).astype(np.int8)

    nail = asset.nail_mask[rows, cols] if asset.nail_mask is not None else np.zeros(len(rows), bool)
    tri = verts[asset.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f32 = np.float32
    return TextureMaps(
        size=size,
        mask=mask,
        rows=rows,
        cols=cols,
        position=position.astype(f32),
        normal=normal.astype(f32),
        palm_weight=_smoothstep(-0.2, 0.3, normal[:, 1]).astype(f32),
        lbs=lbs.astype(f32),
        finger_id=finger_id,
        joint_distance=np.linalg.norm(rel, axis=-1).astype(f32),
        joint_axial=axial.astype(f32),
        joint_radial=radial.astype(f32),
        tip_distance=np.linalg.norm(position[:, None] - tips[None], axis=-1).astype(f32),
        nail=nail,
        joints=joints.astype(f32),
        bone_direction=direction.astype(f32),
        bone_length=length.astype(f32),
        tips=tips.astype(f32),
        hand_length=float(np.linalg.norm(joints[JOINT_ID["middle1"]])),
        texel_size=float(np.sqrt(area.sum() / max(covered.sum(), 1))),
    )


_CACHE: dict[str, TextureMaps] = {}
_CACHE_MAX = 8


def texture_maps(asset: HandAsset) -> TextureMaps:
    """`bake_texture_maps(asset)`, cached in memory by the asset's content hash."""
    key = asset.sha256
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_MAX:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = bake_texture_maps(asset)
    return _CACHE[key]
