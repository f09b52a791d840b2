"""Partial textures back-projected from renders through *predicted* meshes, for `bench texture`.

Held-out item i of `SyntheticHands(seed)`: its full-image render (`full_image(i)`: the same
hand, camera and texture as the crop sample, without occluders) goes through the service's
own default path given the hand's true box: the landmark network inside the box
(`Pipeline.find_hands`), the keypoint regressor and the fit (`Pipeline.fit_hand`,
`fitted_hand`), then the fitted mesh rasterized in the photo and back-projected
(`Pipeline.render_view`, `Pipeline.back_project`). The result is what the completer is given
in the service: (u, v, rgb) samples with the mesh's registration errors, the render's
shading baked in, and background where the mesh overhangs the hand. `inner` marks the
samples the service keeps in its output (`handtex.runtime.pipeline.OBSERVED_ERODE` pixels
inside the silhouette).

Per item, how good the predicted mesh was: `pck10`, the fitted keypoints' PCK@0.10 against
the true ones (box's longer side), `on_hand`, the share of the samples whose pixel lies
on the true hand's silhouette (the rest carries background colours), and `shading_l1`, how
far the photo's colours are from the albedo even through the true mesh (the render's
lighting: a floor under the L1 of any texel kept from the photo against the albedo).
Cached as an npz keyed by seed, count and `training.texture.samples.engine_version()`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from training.texture.samples import NpzRecord

log = logging.getLogger("bench.texture")


@dataclass
class PredictedSamples(NpzRecord):
    """Back-projected samples of N held-out renders, concatenated.

    Attributes:
        uv: (M, 2) float32, v up; rgb: (M, 3) uint8; inner: (M,) bool kept by the service.
        offset: (N + 1,) int64 start of item i's samples.
        found: (N,) bool the pipeline returned a mesh in the photo (else no samples).
        pck10, on_hand, shading_l1: (N,) float64 (module docstring; NaN where not found).
        seed: the SyntheticHands seed; engine: `engine_version()` of the renders.
    """

    uv: np.ndarray
    rgb: np.ndarray
    inner: np.ndarray
    offset: np.ndarray
    found: np.ndarray
    pck10: np.ndarray
    on_hand: np.ndarray
    shading_l1: np.ndarray
    seed: int
    engine: str

    def __len__(self) -> int:
        return len(self.found)

    def item(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Item i's uv (L, 2) float32, rgb (L, 3) float32 in [0, 1], inner (L,) bool."""
        a, b = self.offset[i], self.offset[i + 1]
        return self.uv[a:b], self.rgb[a:b].astype(np.float32) / 255.0, self.inner[a:b]


def silhouette(view, shape: tuple[int, ...]) -> np.ndarray:
    """(h, w) bool pixels of the photo at render scale (`shape`) that `view`'s mesh covers."""
    mask = np.zeros(shape[:2], bool)
    if view.frags is not None:
        x0, y0, x1, y1 = view.window
        mask[y0:y1, x0:x1] = view.frags.face_id >= 0
    return mask


def shading_l1(pipeline, view, faces_uv: np.ndarray, texture: np.ndarray) -> float:
    """L1 (0-255) between the photo's colours back-projected through the *true* mesh and the
    ground-truth texture on the texels they hit: what lighting alone puts between any
    photo-kept texel and the albedo (NaN when the true mesh shows no pixel)."""
    from training.texture.samples import scatter_mean, uv_to_index

    uv, rgb = pipeline.back_project(view, pipeline.pixel_uv(view, faces_uv))
    if len(uv) == 0:
        return float("nan")
    index, mean = scatter_mean(uv_to_index(uv), rgb)
    return float(np.abs(mean - texture.reshape(-1, 3)[index]).mean() * 255.0)


def build(
    seed: int, count: int, model_dir: str, threads: int, textures: np.ndarray, preset: str = ""
) -> PredictedSamples:
    """Run the service's path on `count` held-out renders of engine preset `preset` (about
    half a second each); `textures` (count, S, S, 3) uint8 are their ground truth (the
    held-out `TexturePool`'s)."""
    from tqdm import tqdm

    from handtex.back_project import visible_mask
    from handtex.camera import intrinsics
    from handtex.pose_metrics import pck
    from handtex.runtime.errors import BadInput
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import ERODE, Pipeline
    from training.synth.engine import SyntheticHands
    from training.texture.samples import engine_version, synth_config

    pipeline = Pipeline(load_models(model_dir, threads))
    ds = SyntheticHands(synth_config(count, preset), seed=seed)
    uvs, rgbs, inners, offset = [], [], [], [0]
    found = np.zeros(count, bool)
    pck10, on_hand, shading = (np.full(count, np.nan) for _ in range(3))
    for i in tqdm(range(count), desc=f"predicted meshes seed={seed}"):
        full = ds.full_image(i)
        height, width = full.image.shape[:2]
        try:
            hand = pipeline.find_hands(full.image, full.bbox)[0]
            size = (width, height)
            fitted = pipeline.fit_hand(hand, "right", size)
            rec = pipeline.fitted_hand(fitted, hand, "right", size, full.bbox)
        except BadInput as err:  # e.g. a box the service refuses: no mesh, no samples
            log.warning("item %d: %s", i, err)
            offset.append(offset[-1])
            continue
        small = pipeline.downscale(full.image)
        k = intrinsics(rec.focal_length[0], rec.principal_point)
        view = pipeline.render_view(small, rec.vertices, rec.faces, k, (width, height))
        uv, rgb = pipeline.back_project(view, pipeline.pixel_uv(view, rec.faces_uv))
        if view.frags is None or len(uv) == 0:
            offset.append(offset[-1])
            continue
        inner = pipeline.inner_samples(view)
        ys, xs = np.nonzero(visible_mask(view.frags.face_id, ERODE))
        true_view = pipeline.render_view(
            small,
            full.vertices.astype(np.float64),
            rec.faces,
            full.intrinsics.astype(np.float64),
            (width, height),
        )
        x0, y0 = view.window[:2]
        found[i] = True
        on_hand[i] = float(silhouette(true_view, small.shape)[ys + y0, xs + x0].mean())
        shading[i] = shading_l1(pipeline, true_view, rec.faces_uv, textures[i] / 255.0)
        box_side = np.array([float(np.ptp(full.keypoints_2d, axis=0).max())])
        pck10[i] = pck(
            rec.keypoints_2d[None], full.keypoints_2d[None], np.ones((1, 21)), box_side, (0.10,)
        )[0.10]
        uvs.append(uv.astype(np.float32))
        rgbs.append((np.clip(rgb, 0, 1) * 255).round().astype(np.uint8))
        inners.append(inner)
        offset.append(offset[-1] + len(uv))
    return PredictedSamples(
        uv=np.concatenate(uvs) if uvs else np.zeros((0, 2), np.float32),
        rgb=np.concatenate(rgbs) if rgbs else np.zeros((0, 3), np.uint8),
        inner=np.concatenate(inners) if inners else np.zeros(0, bool),
        offset=np.asarray(offset, np.int64),
        found=found,
        pck10=pck10,
        on_hand=on_hand,
        shading_l1=shading,
        seed=seed,
        engine=engine_version(preset),
    )


def cached(
    path: Path | None,
    seed: int,
    count: int,
    model_dir: str,
    threads: int,
    textures: np.ndarray,
    preset: str = "",
) -> PredictedSamples:
    """`build`, stored at `path` and reused while seed, count and the engine match."""
    from training.texture.samples import engine_version

    if path is not None and path.exists():
        try:
            got = PredictedSamples.load(path)
        except TypeError:  # written before a field was added
            got = None
        if got and got.seed == seed and len(got) == count and got.engine == engine_version(preset):
            return got
        log.info("%s is stale (seed, count, fields or renders changed): rebuilding", path)
    got = build(seed, count, model_dir, threads, textures, preset)
    if path is not None:
        got.save(path)
    return got
