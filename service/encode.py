"""Results -> response bytes: PNG, base64, the /reconstruct JSON, Server-Timing headers.

Numbers are rounded to what they mean (vertices and translation to the micrometre, pixels
to a thousandth, angles and betas to 1e-6) so the JSON stays small; faces and UVs are the
same for every request of a side and their JSON text is built once (`TopologyCache`).
"""

from __future__ import annotations

import base64
import io
import json

import numpy as np
from PIL import Image

from service.pipeline import HandsResult, Reconstruction

PNG_COMPRESS_LEVEL = 1  # zlib level: 3x faster than Pillow's default 6 for ~30% more bytes


def png_bytes(image: np.ndarray, compress_level: int = PNG_COMPRESS_LEVEL) -> bytes:
    """(H, W, 3) uint8, or float in [0, 1], -> PNG file bytes."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        image = np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", compress_level=compress_level)
    return buffer.getvalue()


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _rounded(a: np.ndarray, decimals: int) -> list:
    return np.round(np.asarray(a, np.float64), decimals).tolist()


class TopologyCache:
    """JSON text of faces, uv and faces_uv per side (they never change between requests)."""

    def __init__(self) -> None:
        self._text: dict[tuple[str, int], str] = {}

    def text(self, side: str, faces: np.ndarray, uvs: np.ndarray, faces_uv: np.ndarray) -> str:
        key = (side, id(faces))
        if key not in self._text:
            self._text[key] = (
                f'"faces": {json.dumps(np.asarray(faces).tolist())}, '
                f'"uv": {json.dumps(_rounded(uvs, 6))}, '
                f'"faces_uv": {json.dumps(np.asarray(faces_uv).tolist())}'
            )
        return self._text[key]


def _optional(value: float | None, decimals: int = 6) -> float | None:
    return None if value is None else round(float(value), decimals)


def handedness_score(rec: Reconstruction) -> float | None:
    """The landmark network's probability that `rec` is the side it was reconstructed as."""
    if rec.hand is None:
        return None
    right = float(rec.hand.right_score)
    return right if rec.side == "right" else 1.0 - right


def reconstruction_json(
    rec: Reconstruction, cache: TopologyCache, texture_png: bytes | None,
    overlay_png: bytes | None, timings_ms: dict[str, float],
) -> bytes:  # fmt: skip
    """The /reconstruct body (schemas.ReconstructResponse, keys in the contract's order)."""
    return _hand_text(rec, cache, texture_png, overlay_png, timings_ms).encode()


def hands_json(
    result: HandsResult, cache: TopologyCache, texture_pngs: list[bytes | None],
    overlay_png: bytes | None, timings_ms: dict[str, float],
) -> bytes:  # fmt: skip
    """The /reconstruct body for hands=all (schemas.HandsResponse)."""
    hands = [_hand_text(rec, cache, tex, None, rec.timings_ms)
             for rec, tex in zip(result.hands, texture_pngs, strict=True)]  # fmt: skip
    w, h = result.image_size
    tail = {"overlay_png": b64(overlay_png) if overlay_png is not None else None,
            "timings_ms": timings_ms}  # fmt: skip
    return (f'{{"image_size": [{int(w)}, {int(h)}], "hands": [{", ".join(hands)}], '
            + json.dumps(tail, allow_nan=False)[1:]).encode()  # fmt: skip


def _hand_text(
    rec: Reconstruction, cache: TopologyCache, texture_png: bytes | None,
    overlay_png: bytes | None, timings_ms: dict[str, float],
) -> str:  # fmt: skip
    hand = rec.hand
    head = {
        "side": rec.side,
        "image_size": [int(rec.image_size[0]), int(rec.image_size[1])],
        "bbox": _rounded(rec.bbox, 3),
        "vertices": _rounded(rec.vertices, 6),
    }
    tail = {
        "joints_3d": _rounded(rec.joints, 6),
        "keypoints_2d": _rounded(rec.keypoints_2d, 3),
        "landmarks_2d": _rounded(hand.keypoints, 3) if hand is not None else None,
        "presence": _optional(hand.presence) if hand is not None else None,
        "handedness_score": _optional(handedness_score(rec)),
        "detection_score": _optional(hand.detection_score) if hand is not None else None,
        "camera": {
            "focal_length": _rounded(rec.focal_length, 3),
            "principal_point": _rounded(rec.principal_point, 3),
            "translation": _rounded(rec.translation, 6),
        },
        "mano": {
            "global_orient": _rounded(rec.global_orient.reshape(-1), 6),
            "hand_pose": _rounded(rec.hand_pose.reshape(-1), 6),
            "betas": _rounded(rec.betas.reshape(-1), 6),
        },
        "texture_samples": int(rec.samples),
        "texture_png": b64(texture_png) if texture_png is not None else None,
        "overlay_png": b64(overlay_png) if overlay_png is not None else None,
        "timings_ms": timings_ms,
    }
    topology = cache.text(rec.side, rec.faces, rec.uvs, rec.faces_uv)
    # allow_nan=False: a non-finite number would make the body invalid JSON; fail loudly.
    return (json.dumps(head, allow_nan=False)[:-1] + ", " + topology + ", "
            + json.dumps(tail, allow_nan=False)[1:])  # fmt: skip


def server_timing(timings_ms: dict[str, float]) -> str:
    """A `Server-Timing` header value (browsers' devtools show it)."""
    return ", ".join(f"{name};dur={ms:.2f}" for name, ms in timings_ms.items())
