"""/reconstruct at the HTTP door: the core's steps in sequence, with the response's PNGs
deflating between them, and the body (JSON or GLB) they make.

The core's steps are `find_hands` -> `place_hand` -> `render` -> `texture_hand` ->
`composite` (handtex.runtime.pipeline). This door runs them as `Pipeline.reconstruct_hands`
does and starts encoding early: the overlay's rows away from the hands once the hands are
found, those the meshes miss once each mesh is rendered (`OverlayPNG`), and the textures'
PNGs before the overlay is drawn. The batch door writes files and needs none of this.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from handtex.runtime.encode import (
    PendingPNG,
    TopologyCache,
    hands_json,
    png_start,
    reconstruction_json,
)
from handtex.runtime.errors import NoHandFound
from handtex.runtime.glb import hands_glb
from handtex.runtime.pipeline import (
    SIDE_CHOICES,
    HandsResult,
    Pipeline,
    StageTimer,
    check_choice,
    hand_side,
    size_of,
)
from service.overlay_png import OverlayPNG


@dataclass
class Encoded:
    """What /reconstruct computed and started encoding: the hands, their textures' PNGs
    (one per hand, None where not asked for) and the overlay's."""

    result: HandsResult
    textures: list[PendingPNG | None] = field(default_factory=list)
    overlay: OverlayPNG | None = None
    albedos: list[PendingPNG | None] = field(default_factory=list)


def reconstruct_encoding(
    pipeline: Pipeline,
    photo: np.ndarray,
    side: str,
    box: np.ndarray | None,
    hands: str,
    wanted: set[str],
    encode: bool,
    timer: StageTimer,
) -> Encoded:
    """The hands of `photo` (`Pipeline.reconstruct_hands`'s steps and arguments; `wanted`:
    any of "texture", "overlay", "albedo"), their PNGs started as soon as their rows are
    final when `encode` (a JSON answer)."""
    check_choice("side", side, SIDE_CHOICES)
    texture, overlay, albedo = "texture" in wanted, "overlay" in wanted, "albedo" in wanted
    found = pipeline.find_hands(photo, box, hands, timer)
    textured = texture or overlay or albedo
    small = pipeline.timed_downscale(photo, timer) if textured and found else None
    overlay_png = OverlayPNG(size_of(photo)) if encode and overlay else None
    if overlay_png is not None and small is not None:
        overlay_png.found(found, small)
    recs = []
    for hand in found:
        own = StageTimer()
        rec = pipeline.place_hand(photo, hand, hand_side(hand, side), box, own)
        if small is not None:
            view = pipeline.render(small, rec, own)
            if overlay_png is not None:
                overlay_png.placed(view)
            done = pipeline.texture_hand(view, rec, own, overlay, albedo=albedo)
            pipeline.add_texture(rec, view, done)
        rec.timings_ms = own.total()
        timer.merge(own)
        recs.append(rec)
    out = Encoded(HandsResult(size_of(photo), recs), overlay=overlay_png)
    if encode:  # deflating while the overlay is drawn
        out.textures = png_start([r.texture if texture else None for r in recs])
        out.albedos = png_start([r.albedo if albedo else None for r in recs])
    if overlay:
        with timer.stage("overlay"):
            canvas = (small if small is not None else pipeline.downscale(photo)).copy()
            out.result.overlay = pipeline.composite(canvas, recs)
        if len(recs) == 1:
            recs[0].overlay = out.result.overlay
    for rec in recs:
        if not texture:
            rec.texture = None
        if not albedo:
            rec.albedo = None
    return out


class EncodeTimer:
    """The request's timings once the body is written: the encode stage ends when the JSON's
    last key, `timings_ms`, is read, so the timings the response reports include its own
    encoding."""

    def __init__(self, timer: StageTimer) -> None:
        self._timer = timer
        self._start = time.perf_counter()
        self._taken: dict[str, float] = {}

    def __call__(self) -> dict[str, float]:
        if not self._taken:
            self._timer.add("encode", 1000.0 * (time.perf_counter() - self._start))
            self._taken.update(self._timer.total())
        return self._taken


def glb_body(result: HandsResult) -> bytes:
    """The textured glTF binary of every hand (one mesh each), or `NoHandFound`."""
    if not result.hands:
        raise NoHandFound(
            "no hand found in the photo, so there is no mesh for a "
            "GLB; send a photo with a visible hand or give its "
            "bbox"
        )
    return hands_glb(
        [
            (f"hand_{i}_{rec.side}", (rec.vertices, rec.faces, rec.uvs, rec.faces_uv, rec.texture))
            for i, rec in enumerate(result.hands)
        ]
    )


def json_body(encoded: Encoded, hands: str, topology: TopologyCache, timings: EncodeTimer) -> bytes:
    """The JSON answer: one hand's object for hands=one, {image_size, hands, overlay_png,
    timings_ms} for hands=all."""
    result = encoded.result
    over = encoded.overlay.pending(result) if encoded.overlay is not None else None
    if hands == "all":
        return hands_json(result, topology, encoded.textures, over, timings, encoded.albedos)
    return reconstruction_json(
        result.hands[0], topology, encoded.textures[0], over, timings, encoded.albedos[0]
    )
