"""Real photos: how well a texture prior predicts the skin a photo does not show.

No ground-truth texture is needed: each annotated hand of a folder in the format of
`../shared/realhands-dev` goes through the service's own pipeline with its box (front end,
keypoint regressor, fit, rasterize, back-project); its inner samples (the pixels the
service keeps in the texture, `Pipeline.inner_samples`) are the photo's own texels. Some
are hidden, every method predicts them from the rest, and the score is the mean absolute
error in 0-255 levels at the hidden pixels (each looked up at its texel), per hand, then
averaged over hands. Protocols:
  (a) cells: the UV square cut into G x G cells (`--grid`), a seeded share (`--share`) of
      the occupied cells hidden (`training.texture.samples.holdout_cells`), per seed;
  (b) density: N of the hand's seen texels given (per-texel mean colours at texel centres),
      every other seen texel scored, for each N of `--densities`;
  (c) far field: (a)'s hidden pixels whose texel is more than k texels (`--far`) from
      every given texel.
Methods: each completer as the service runs it (`Pipeline.complete` on a seeded subsample
of `texture_samples` of the given pixels, then the given texels blended in by
`handtex.observed_texture`, what `/reconstruct` returns) and raw (its network output);
mean colour, nearest given texel, Telea and Navier-Stokes inpainting (OpenCV), pull-push
(normalised convolution, `handtex.texture_fill`): the classical fills; and the surface fill
(`handtex.surface_fill`: the nearest given texel along the hand's surface, smoothed over
it, on the texture's 224 layout; the first surface branch read the same fill made on the
head's 112 layout) and the extended surface fill (the same on the 112 layout, extended by
`SurfaceGraph.extend`, upsampled bilinearly, the given texels held: the input the extended
surface branch reads). Per protocol: the mean, standard
deviation and median over hands, and for each completer the share of hands on which it beats
the best classical fill (the one with the lowest mean), its mean over that fill's, and its
mean over the best of every fill's (the surface fill included).
Also, on the texture `/reconstruct` returns from all samples: the border jump (mean colour
difference between each completed texel within `--ring` texels of the seen region and its
nearest seen texel) and the off-skin share (`handtex.texture_quality`).
Writes bench/results/<output>.{json,md} and a contact sheet <output>_sheet.png (git-ignored
as bench/results/real_*.png: the photos are research-licensed): per hand, photo crop |
overlay | then per completer its served texture (off the UV layout grey) | protocol (a)'s
error map (seed 0: hidden texels black (0) to yellow (64+ levels), given texels blue-grey,
the rest of the layout dark grey).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.machine import onnx_machine_info

RESULTS = Path(__file__).resolve().parent / "results"
# The classical fills: "the best fill" is the best of these.
CLASSICAL_FILLS = ("mean_color", "nearest", "telea", "navier_stokes", "pull_push")
# And the fills along the surface (across UV seams, `handtex.surface_fill`): smoothed, on the
# texture's layout, and extended, on the head's half layout as the surface branch reads it;
# scored beside them, a completer's ratio to the best of every fill reported too, so that a
# completer must be seen to beat its own kind of input as well.
OWN_FILLS = ("surface", "surface_extended")
FILLS = CLASSICAL_FILLS + OWN_FILLS
log = logging.getLogger("bench.texture_real")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--root",
        type=Path,
        default=Path("../shared/realhands-dev"),
        help="folder with INDEX.json and the photos (annotated hands: those with a bbox)",
    )
    parser.add_argument(
        "--renders",
        type=int,
        default=0,
        metavar="N",
        help="instead of --root, N realistic renders of the synthetic engine (their boxes "
        "from their keypoints): lit skin the engine knows, a set to choose methods on "
        "that is not the measuring set",
    )
    parser.add_argument(
        "--render-seed", type=int, default=2323, help="--renders: the engine's seed"
    )
    parser.add_argument(
        "--model-dir", type=Path, default=Path("models"), help="the service's models"
    )
    parser.add_argument(
        "--completer",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="also score this completer (an exported .onnx or a save_completer .pt) under "
        "NAME, run the way the service runs the default one; repeatable",
    )
    parser.add_argument(
        "--samples",
        type=int,
        nargs="+",
        default=[],
        metavar="N",
        help="also score the default completer given N of the pixels instead of the "
        "service's texture_samples (one row per N: what fewer samples cost)",
    )
    parser.add_argument(
        "--token-sides",
        type=int,
        nargs="+",
        default=[],
        metavar="S",
        help="also score the default completer with the samples its transformer reads merged "
        "per texel of an S x S layout instead of the graph's own handtex.token_side "
        "(handtex.completer_inputs.token_feed); 0: every sample its own token",
    )
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime / torch threads")
    parser.add_argument("--grid", type=int, default=6, help="(a): cells per side of the UV square")
    parser.add_argument("--share", type=float, default=0.35, help="(a): share of cells hidden")
    parser.add_argument("--seeds", type=int, default=3, help="(a), (b): seeds 0..N-1")
    parser.add_argument(
        "--densities", type=int, nargs="+", default=[200, 500, 1000, 2000], help="(b): N"
    )
    parser.add_argument("--far", type=float, nargs="+", default=[4.0, 8.0], help="(c): k texels")
    parser.add_argument(
        "--ring", type=int, default=3, help="border jump: completed texels this close to seen"
    )
    parser.add_argument(
        "--timing-repeat",
        type=int,
        default=5,
        help="completer timings per hand, at each completer's samples",
    )
    parser.add_argument(
        "--skin-filter",
        action="store_true",
        help="the photo's texels are the inner samples the service keeps with its skin filter "
        "(handtex.texture_quality.skin_samples) instead of all of them",
    )
    parser.add_argument(
        "--delight",
        action="store_true",
        help="also score every method de-lit: the lighting fitted to the given texels on the "
        "fitted mesh's normals (handtex.lighting), the fill or completion made in albedo and "
        "relit",
    )
    parser.add_argument("--limit", type=int, default=0, help="first N hands only (0: all)")
    parser.add_argument("--tile", type=int, default=220, help="contact sheet tile side")
    parser.add_argument(
        "--output",
        default="texture_real",
        help="results file stem (the sheet is bench/results/real_<output>_sheet.png)",
    )


# -- the photo's texels ---------------------------------------------------------------------


class RealHand:
    """One annotated hand through the service: its inner samples and what the sheet shows.

    Attributes:
        uv (L, 2), rgb (L, 3) in [0, 1]: the inner samples. index (L,): their flat texel ids.
        texture (T, T, 3): what /reconstruct returned. crop, overlay: (h, w, 3) uint8.
    """

    def __init__(
        self, name, uv, rgb, index, texture, crop, overlay, normals, facing, on_hand=None
    ) -> None:
        self.name, self.uv, self.rgb, self.index = name, uv, rgb, index
        self.on_hand = on_hand  # (L,) bool, renders only: the sample's pixel is the true hand's
        self.normals = normals  # (T, T, 3) the fitted mesh's camera-frame texel normals
        self.facing = facing  # (L,) cosine of each sample's view angle (Pipeline.facing)
        self.texture, self.crop, self.overlay = texture, crop, overlay
        self.textures: dict[str, np.ndarray] = {}  # completer -> served, all samples
        self.error_maps: dict[str, np.ndarray] = {}  # completer -> (a)'s seed-0 error map


def collect(pipeline, entries: list[dict], skin_filter: bool = False) -> list[RealHand]:
    from tqdm import tqdm

    from handtex.runtime.errors import BadInput
    from handtex.runtime.real_photos import read_photo
    from handtex.texture_quality import skin_samples
    from training.texture.samples import uv_to_index

    hands = []
    size = pipeline.models.texture_size
    for e in tqdm(entries, desc="hands"):
        photo = e["photo"] if "photo" in e else read_photo(e["path"])
        box = np.asarray(e["bbox"], np.float64)
        try:
            res = pipeline.reconstruct_hands(photo, "auto", box, "one")
        except BadInput as err:
            log.warning("%s: %s", e["image"], err)
            continue
        rec = res.hands[0]
        uv, rgb = pipeline.back_project(rec.view, pipeline.pixel_uv(rec.view, rec.faces_uv))
        inner = pipeline.inner_samples(rec.view)
        if skin_filter:  # what the service keeps with its skin filter on
            inner &= skin_samples(rgb)
        if inner.sum() < 100:
            log.warning("%s: %d inner samples, skipped", e["image"], int(inner.sum()))
            continue
        sx, sy = rec.view.scale
        x0, y0, x1, y1 = (box * [sx, sy, sx, sy]).round().astype(int)
        small = rec.view.image
        pad = int(0.15 * max(x1 - x0, y1 - y0))
        ys = slice(max(0, y0 - pad), min(small.shape[0], y1 + pad))
        xs = slice(max(0, x0 - pad), min(small.shape[1], x1 + pad))
        hands.append(
            RealHand(
                e["image"],
                uv[inner].astype(np.float32),
                rgb[inner].astype(np.float32),
                uv_to_index(uv[inner], size),
                rec.texture,
                small[ys, xs].copy(),
                res.overlay[ys, xs].copy(),
                pipeline.surface.texel_normals(rec.vertices, rec.faces),
                pipeline.facing(rec.view, rec)[inner],
                on_true_hand(rec.view, e["hand_mask"])[inner] if "hand_mask" in e else None,
            )
        )
    return hands


def render_entries(count: int, seed: int, faces: np.ndarray) -> list[dict]:
    """`count` photos of the engine's default (most realistic) configuration at `seed`, as
    entries of `collect` ({image, photo, bbox, hand_mask}: the (H, W) pixels of the true
    hand mesh, `faces` its topology, not its forearm's or a held object's); every other one
    mirrored to a left hand."""
    from tqdm import tqdm

    from handtex.raster import project, rasterize
    from training.synth.engine import SyntheticHands
    from training.synth.presets import ABLATION, preset

    engine = SyntheticHands(preset(ABLATION[-1], count=count), seed)
    out = []
    for i in tqdm(range(count), desc="renders"):
        full = engine.full_image(i)
        photo, box = full.image, full.bbox.astype(np.float64)
        screen = project(full.vertices.astype(np.float64), full.intrinsics.astype(np.float64))
        hand = rasterize(screen, faces, photo.shape[:2]).face_id >= 0
        if i % 2:
            photo, hand = np.ascontiguousarray(photo[:, ::-1]), hand[:, ::-1]
            w = photo.shape[1]
            box = np.array([w - box[2], box[1], w - box[0], box[3]])
        out.append(
            {"image": f"render_{seed}_{i:04d}", "photo": photo, "bbox": box, "hand_mask": hand}
        )
    return out


def on_true_hand(view, hand_mask: np.ndarray) -> np.ndarray:
    """(L,) bool over `Pipeline.back_project(view, ...)`'s samples: whether each one's pixel,
    taken back to the full photo, is in `hand_mask` (H, W)."""
    from handtex.runtime.pipeline import ERODE

    ys, xs, inside = view.foreground
    keep = inside > ERODE
    x0, y0 = view.window[:2]
    sx, sy = view.scale
    h, w = hand_mask.shape
    col = np.clip(((xs[keep] + x0 + 0.5) / sx).astype(int), 0, w - 1)
    row = np.clip(((ys[keep] + y0 + 0.5) / sy).astype(int), 0, h - 1)
    return hand_mask[row, col]


# -- methods --------------------------------------------------------------------------------

Texels = tuple[np.ndarray, np.ndarray]  # flat ids (N,), mean colours (N, 3)


def fill(name: str, texels: Texels, mask: np.ndarray) -> np.ndarray:
    """(T, T, 3) classical fill `name` of the given texels."""
    from handtex import texture_fill
    from training.texture import baselines

    index, rgb = texels
    if name == "mean_color":
        return baselines.mean_color(index, rgb, mask)
    if name == "nearest":
        return baselines.nearest(index, rgb, mask)
    if name == "telea":
        return baselines.inpaint(index, rgb, mask)
    if name == "navier_stokes":
        return texture_fill.navier_stokes(index, rgb, mask)
    if name == "pull_push":
        return texture_fill.pull_push(index, rgb, mask)
    if name == "surface":
        from handtex.surface_fill import SURFACE_SMOOTHING, default_surface_graph

        graph = default_surface_graph(mask.shape[0])
        near = graph.nearest(index, rgb, SURFACE_SMOOTHING)[:3]
        return np.where(mask[..., None], np.moveaxis(near, 0, -1), 0.0).astype(np.float32)
    if name == "surface_extended":
        return _extended_surface_fill(index, rgb, mask)
    raise ValueError(name)


def _extended_surface_fill(index: np.ndarray, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(T, T, 3) the extended surface fill made on the T/2 layout from the given texels'
    means there (each texel's centre falls in its 2 x 2 block), upsampled bilinearly to T,
    the given texels held."""
    import cv2

    from handtex import texture_fill
    from handtex.surface_fill import SURFACE_EXTENSION, SURFACE_SMOOTHING, default_surface_graph

    size = mask.shape[0]
    half = size // 2
    blocks = texture_fill.texel_means(centre_uv(index, size), rgb, half)
    near = default_surface_graph(half).nearest(*blocks, SURFACE_SMOOTHING, SURFACE_EXTENSION)
    full = cv2.resize(np.moveaxis(near[:3], 0, -1), (size, size), interpolation=cv2.INTER_LINEAR)
    full.reshape(-1, 3)[index] = rgb
    return np.where(mask[..., None], full, 0.0).astype(np.float32)


class Completer:
    """A completer run as the service runs its own: (uv (L, 2), rgb (L, 3)) -> (T, T, 3)."""

    def __init__(
        self, name: str, run: Callable[[np.ndarray, np.ndarray], np.ndarray], pipeline=None
    ) -> None:
        self.name, self.run = name, run
        self.pipeline = pipeline  # the service's pipeline running it (ONNX files only)


def open_completer(name: str, path: Path, pipeline, threads: int) -> Completer:
    """`--completer NAME=PATH`: an ONNX graph in a copy of `pipeline`, or a .pt file in torch."""
    if path.suffix == ".pt":
        import torch

        from training.stages.warmup import load_completer

        torch.set_num_threads(threads)
        model = load_completer(path)

        def run(uv: np.ndarray, rgb: np.ndarray) -> np.ndarray:
            from handtex.completer_inputs import fill_feed, token_feed
            from handtex.surface_fill import default_surface_graph

            valid = np.ones(len(uv), bool)
            if len(uv) == 0:
                uv, rgb, valid = np.full((1, 2), 0.5), np.zeros((1, 3)), np.zeros(1, bool)
            names = model.input_names
            size = pipeline.models.texture_size
            uv, rgb, valid = uv[None], rgb[None], valid[None]
            # as the service feeds its own graph: merged tokens, fills from every sample
            feed = {
                **token_feed(uv, rgb, valid, pipeline.models.token_side),
                **fill_feed(
                    names,
                    uv,
                    rgb,
                    valid,
                    size,
                    lambda: default_surface_graph(model.config.surface_size),
                    model.surface_steps,
                ),
            }
            with torch.no_grad():
                out = model(*(torch.from_numpy(feed[n]) for n in names))
            return np.clip(out[0].permute(1, 2, 0).numpy(), 0.0, 1.0)

        return Completer(name, run)
    import onnxruntime as ort

    from handtex.runtime.models import completer_feeding, load_completer_parts, model_file
    from handtex.runtime.pipeline import Pipeline

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    # the file's inputs say whether it takes a fill (`Models.complete`), and its parts (if
    # any beside it), its token side and its surface fill's steps are its own, never the
    # service's
    file = model_file(Path(path), session)
    models = dataclasses.replace(
        pipeline.models,
        completer_session=session,
        completer_file=file,
        completer_parts=load_completer_parts(file, threads),
        **completer_feeding(file),
    )
    other = Pipeline(models)
    return Completer(name, other.complete, other)


def predict(
    completer: Completer, pipeline, uv: np.ndarray, rgb: np.ndarray, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(raw, as served) textures from given pixels uv (L, 2), rgb (L, 3): the service's
    `Pipeline.complete_samples` with this completer; raw is its network output."""
    own = completer.pipeline or pipeline
    done = own.complete_samples(uv, rgb, complete=completer.run, seed=seed)
    return done.raw, done.texture


def predict_delit(
    completer: Completer, pipeline, uv: np.ndarray, rgb: np.ndarray, seed: int, normals
) -> np.ndarray:
    """--delight: the texture completed in albedo and relit (`handtex.lighting`, fitted to
    the given pixels on the fitted mesh's texel `normals`), the given texels blended in."""
    from handtex.lighting import delight, shading_map
    from handtex.observed_texture import blend_observed
    from handtex.runtime.pipeline import subsample

    lighting, albedo = delight(normals, uv, rgb)
    keep = subsample(len(uv), pipeline.texture_samples, seed)
    raw = completer.run(uv[keep], albedo[keep]) * shading_map(lighting, normals)[..., None]
    return blend_observed(raw, *pipeline.observed_texels(uv, rgb))


def texel_means(index: np.ndarray, rgb: np.ndarray) -> Texels:
    from training.texture.samples import scatter_mean

    return scatter_mean(index, rgb)


def centre_uv(index: np.ndarray, size: int) -> np.ndarray:
    rows, cols = np.divmod(index, size)
    return np.stack([(cols + 0.5) / size, 1.0 - (rows + 0.5) / size], -1).astype(np.float32)


def score(texture: np.ndarray, index: np.ndarray, rgb: np.ndarray) -> float:
    """Mean |texture at each pixel's texel - its colour|, 0-255 levels."""
    pred = texture.reshape(-1, 3)[index]
    return float(np.abs(pred - rgb).mean() * 255.0)


def far_from(given: np.ndarray, size: int) -> np.ndarray:
    """(T * T,) distance in texels from each texel to the nearest given one."""
    from scipy.ndimage import distance_transform_edt

    seen = np.zeros(size * size, bool)
    seen[given] = True
    return distance_transform_edt(~seen.reshape(size, size)).reshape(-1)


# -- protocols ------------------------------------------------------------------------------


def run_hand(hand: RealHand, pipeline, completers: list[Completer], mask, args) -> dict:
    """Every protocol's per-method L1 for one hand: {protocol: {method: L1 or NaN}}."""
    from training.texture.samples import holdout_cells, subset

    size = mask.shape[0]
    out: dict[str, dict[str, list[float]]] = {}

    def add(protocol: str, method: str, value: float) -> None:
        out.setdefault(protocol, {}).setdefault(method, []).append(value)

    def all_methods(given_uv, given_rgb, texels, seed):
        """Every method's texture from the given pixels (completers) and texels (fills)."""
        textures = {name: fill(name, texels, mask) for name in FILLS}
        for c in completers:
            raw, served = predict(c, pipeline, given_uv, given_rgb, seed)
            textures[c.name], textures[f"{c.name} raw"] = served, raw
        if args.delight:  # de-lighting alone, with a classical fill
            from handtex.lighting import fit_lighting, sample_normals, sample_shading, shading_map

            lighting = fit_lighting(sample_normals(hand.normals, given_uv), given_rgb)
            centres = centre_uv(texels[0], size)
            albedo = texels[1] / sample_shading(lighting, hand.normals, centres)[:, None]
            shade = shading_map(lighting, hand.normals)[..., None]
            for name in FILLS:
                textures[f"{name} de-lit"] = fill(name, (texels[0], albedo), mask) * shade
            for c in completers:
                textures[f"{c.name} de-lit"] = predict_delit(
                    c, pipeline, given_uv, given_rgb, seed, hand.normals
                )
        return textures

    for seed in range(args.seeds):
        rng = np.random.default_rng([23, seed])
        held = holdout_cells(hand.index, args.grid, args.share, rng, size)
        given = ~held
        texels = texel_means(hand.index[given], hand.rgb[given])
        textures = all_methods(hand.uv[given], hand.rgb[given], texels, seed)
        dist = far_from(texels[0], size)[hand.index[held]]
        for name, tex in textures.items():
            add("a", name, score(tex, hand.index[held], hand.rgb[held]))
            for k in args.far:
                far = dist > k
                value = (
                    score(tex, hand.index[held][far], hand.rgb[held][far]) if far.any() else np.nan
                )
                add(f"c{k:g}", name, value)
        if seed == 0:
            for c in completers:
                hand.error_maps[c.name] = error_map(textures[c.name], hand, held, mask)
    seen_index, seen_rgb = texel_means(hand.index, hand.rgb)
    for n in args.densities:
        for seed in range(args.seeds):
            rng = np.random.default_rng([23, n, seed])
            if n >= len(seen_index):
                for name in list(out["a"]):
                    add(f"b{n}", name, np.nan)
                continue
            pick = np.zeros(len(seen_index), bool)
            pick[subset(len(seen_index), n, rng)] = True
            texels = (seen_index[pick], seen_rgb[pick])
            uv = centre_uv(texels[0], size)
            textures = all_methods(uv, texels[1], texels, seed)
            for name, tex in textures.items():
                add(f"b{n}", name, score(tex, seen_index[~pick], seen_rgb[~pick]))
    return {
        p: {m: float(np.nanmean(v)) if np.isfinite(v).any() else np.nan for m, v in ms.items()}
        for p, ms in out.items()
    }


def error_map(tex: np.ndarray, hand: RealHand, held, mask) -> np.ndarray:
    """(T, T, 3) uint8 of a served texture's error on the hidden texels (seed 0): 0-64
    levels black to yellow-white, given texels grey-blue, the rest of the layout dark grey,
    off-layout black."""
    size = mask.shape[0]
    index, rgb = texel_means(hand.index[held], hand.rgb[held])
    err = np.abs(tex.reshape(-1, 3)[index] - rgb).mean(1) * 255.0
    img = np.zeros((size * size, 3), np.float32)
    img[mask.reshape(-1)] = (40, 40, 40)
    img[hand.index[~held]] = (90, 110, 150)
    level = np.clip(err / 64.0, 0, 1) * 255
    img[index] = np.stack([level, level * 0.85, level * 0.3], -1)
    return img.reshape(size, size, 3).astype(np.uint8)


def summarise(per_hand: list[dict], completers: list[Completer]) -> dict:
    """{protocol: {methods: {name: mean, std, median}, best_fill, wins: {completer: ...}}}."""
    report = {}
    for protocol in per_hand[0]:
        methods = per_hand[0][protocol].keys()
        table = {}
        for m in methods:
            v = np.array([h[protocol][m] for h in per_hand], np.float64)
            ok = np.isfinite(v)
            table[m] = {
                "mean": round(float(v[ok].mean()), 3) if ok.any() else None,
                "std": round(float(v[ok].std()), 3) if ok.any() else None,
                "median": round(float(np.median(v[ok])), 3) if ok.any() else None,
                "hands": int(ok.sum()),
            }
        fills = [f for f in CLASSICAL_FILLS if table[f]["mean"] is not None]
        best = min(fills, key=lambda f: table[f]["mean"]) if fills else None
        every = [f for f in FILLS if table[f]["mean"] is not None]
        best_any = min(every, key=lambda f: table[f]["mean"]) if every else None
        wins = {}
        for c in completers:
            for name in (c.name, f"{c.name} raw"):
                pairs = [
                    (h[protocol][name], h[protocol][best])
                    for h in per_hand
                    if np.isfinite(h[protocol][name]) and np.isfinite(h[protocol][best])
                ]
                if not pairs or table[name]["mean"] is None:
                    continue
                a = np.array(pairs)
                wins[name] = {
                    "share_of_hands_beating_best_fill": round(float((a[:, 0] < a[:, 1]).mean()), 3),
                    "ratio_to_best_fill": round(table[name]["mean"] / table[best]["mean"], 3),
                    "ratio_to_best_of_every_fill": round(
                        table[name]["mean"] / table[best_any]["mean"], 3
                    ),
                }
        report[protocol] = {
            "methods": table,
            "best_fill": best,
            "best_of_every_fill": best_any,
            "wins": wins,
        }
    return report


# The texels the quality rows complete from: all inner samples, those the skin filter keeps,
# and those the service keeps (skin filter, then no sample seen beyond GRAZING_COS).
FILTERS = ("", "+ skin filter", "+ skin and grazing filters (the service)")

# -- seams and background -------------------------------------------------------------------


def texture_quality(
    hands: list[RealHand], pipeline, completers: list[Completer], ring: int, delight=False
) -> dict:
    """Border jump and off-skin share of each completer's served texture from all of a
    hand's inner samples, from those `handtex.texture_quality.skin_samples` keeps
    ("+ skin filter"), and from those the service keeps (`FILTERS`); with `delight`, also
    completed in albedo and relit (`predict_delit`): {row: {border_jump,
    off_skin_share_seen, ..._all, samples_dropped, per_hand}}. The skin reference of the
    off-skin share is always that of all the hand's samples."""
    from handtex.runtime.pipeline import GRAZING_COS
    from handtex.texture_quality import border_jump, off_skin_share, skin_samples

    mask = pipeline.uv_mask

    def row(h: RealHand, served: np.ndarray, keep: np.ndarray) -> dict:
        _, confidence = pipeline.observed_texels(h.uv[keep], h.rgb[keep])
        seen = confidence >= 0.5
        out = {
            "border_jump": border_jump(served, seen, mask, ring),
            "off_skin_share_seen": off_skin_share(served, seen & mask, h.rgb),
            "off_skin_share_all": off_skin_share(served, mask, h.rgb),
            "samples_dropped": float(1.0 - keep.mean()),
        }
        if h.on_hand is not None:  # renders: what the filters keep, by the truth
            off = ~h.on_hand
            out["off_hand_kept"] = float(off[keep].mean()) if keep.any() else np.nan
            out["off_hand_dropped"] = float((~keep)[off].mean()) if off.any() else np.nan
            out["hand_dropped"] = float((~keep)[h.on_hand].mean())
        return out

    def mean(rows: list[dict]) -> dict:
        keys = rows[0]
        return {
            **{k: round(float(np.nanmean([r[k] for r in rows])), 4) for k in keys},
            "per_hand": rows,
        }

    out = {}
    for c in completers:
        for filtered in FILTERS:
            rows = []
            for h in hands:
                keep = np.ones(len(h.rgb), bool)
                if filtered == FILTERS[2]:  # in the service's order: grazing, then skin
                    keep = h.facing >= GRAZING_COS
                if filtered:
                    keep[keep] = skin_samples(h.rgb[keep])
                _, served = predict(c, pipeline, h.uv[keep], h.rgb[keep], 0)
                if not filtered:
                    h.textures[c.name] = served
                rows.append(row(h, served, keep))
            out[f"{c.name} {filtered}" if filtered else c.name] = mean(rows)
        if delight:  # completed in albedo and relit, from all inner samples
            every = [np.ones(len(h.rgb), bool) for h in hands]
            rows = [
                row(h, predict_delit(c, pipeline, h.uv, h.rgb, 0, h.normals), k)
                for h, k in zip(hands, every, strict=True)
            ]
            out[f"{c.name} de-lit"] = mean(rows)
    return out


def completer_timing(
    hands: list[RealHand], completers: list[Completer], repeat: int, pipeline
) -> dict:
    """p50 ms of each completer at its pipeline's `texture_samples` of a hand's samples (or
    all, if fewer)."""
    from handtex.runtime.pipeline import subsample

    out = {}
    for c in completers:
        samples = (c.pipeline or pipeline).texture_samples
        ms = []
        for h in hands:
            keep = subsample(len(h.uv), samples)
            c.run(h.uv[keep], h.rgb[keep])
            for _ in range(repeat):
                start = time.perf_counter()
                c.run(h.uv[keep], h.rgb[keep])
                ms.append(1000 * (time.perf_counter() - start))
        out[c.name] = round(float(np.median(ms)), 2)
    return out


def reconstruct_timing(entries: list[dict], completers: list[Completer], repeat: int) -> dict:
    """p50 ms per stage of `/reconstruct` (the service's pipeline, box given) with each ONNX
    completer, and with the default one asked for the albedo too (`include=albedo`), over
    the annotated photos, runs interleaved so all see the same load."""
    from handtex.runtime.pipeline import StageTimer
    from handtex.runtime.real_photos import read_photo

    photos = [
        (e["photo"] if "photo" in e else read_photo(e["path"]), np.asarray(e["bbox"], np.float64))
        for e in entries
    ]
    runs = [(c.name, c.pipeline, False) for c in completers if c.pipeline is not None]
    runs.insert(1, (f"{runs[0][0]} + albedo", runs[0][1], True))
    stages: dict[str, dict[str, list[float]]] = {name: {} for name, _, _ in runs}
    for photo, box in photos:
        for r in range(repeat + 1):
            for name, pipeline, albedo in runs:
                timer = StageTimer()
                pipeline.reconstruct_hands(photo, "auto", box, "one", timer=timer, albedo=albedo)
                if r == 0:
                    continue  # warm
                for k, v in timer.total().items():
                    stages[name].setdefault(k, []).append(v)
    return {
        name: {k: round(float(np.median(v)), 2) for k, v in per.items()}
        for name, per in stages.items()
    }


# -- output ---------------------------------------------------------------------------------


def write_sheet(hands: list[RealHand], path: Path, tile: int, mask: np.ndarray) -> None:
    from PIL import Image

    def fit(img: np.ndarray) -> np.ndarray:
        im = Image.fromarray(img)
        im.thumbnail((tile, tile))
        out = np.full((tile, tile, 3), 255, np.uint8)
        a = np.asarray(im)
        out[: a.shape[0], : a.shape[1]] = a
        return out

    rows = []
    for h in hands:
        tiles = [h.crop, h.overlay]
        for name, texture in h.textures.items():
            shown = np.where(mask[..., None], np.clip(texture, 0, 1), 0.25)  # off-layout grey
            tiles += [(shown * 255).round().astype(np.uint8), h.error_maps[name]]
        rows.append(np.concatenate([fit(t) for t in tiles], 1))
    Image.fromarray(np.concatenate(rows, 0)).save(path)


def markdown(report: dict) -> str:
    lines = [
        "# Texture prior on real photos (`python -m bench texture-real`)",
        "",
        f"Command: `{report['command']}`",
        f"{report['hands']} annotated hands of `{report['root']}`"
        + (" (their samples through the service's skin filter)" if report["skin_filter"] else "")
        + "; L1 in 0-255 levels at the "
        "hidden pixels, mean over hands (std, median); a completer's *served* row is what "
        "`/reconstruct` returns (given texels blended in), *raw* its network output.",
        "",
    ]
    titles = {
        "a": f"(a) UV cells: {report['grid']} x {report['grid']}, {report['share']:.0%} hidden, "
        f"{report['seeds']} seeds",
    }
    for p, block in report["protocols"].items():
        title = titles.get(p)
        if title is None and p.startswith("b"):
            title = f"(b) {p[1:]} seen texels given, the rest of the seen texels scored"
        if title is None:
            title = f"(c) far field: (a)'s hidden pixels more than {p[1:]} texels from any given"
        lines += [
            f"## {title}",
            "",
            "| method | L1 mean | std | median | hands |",
            "|---|---|---|---|---|",
        ]
        for m, row in sorted(block["methods"].items(), key=lambda kv: kv[1]["mean"] or 1e9):
            bold = "**" if m == block["best_fill"] else ""
            cells = f"{row['mean']} | {row['std']} | {row['median']} | {row['hands']}"
            lines.append(f"| {bold}{m}{bold} | {cells} |")
        lines.append("")
        for name, w in block["wins"].items():
            lines.append(
                f"- {name}: {w['ratio_to_best_fill']} x the best classical fill "
                f"({block['best_fill']}), better on {w['share_of_hands_beating_best_fill']:.0%} "
                f"of hands; {w['ratio_to_best_of_every_fill']} x the best fill of all "
                f"({block['best_of_every_fill']})"
            )
        lines.append("")
    lines += [
        "## Seams and background (served texture from all inner samples)",
        "",
        f"Border jump: completed texels within {report['ring']} texels of the seen region "
        "against their nearest seen texel, 0-255. Off-skin: share of texels whose "
        "chromaticity is far from the hand's median (`handtex.texture_quality`).",
        "",
        "| completer | border jump | off-skin share, seen | off-skin share, all "
        "| samples dropped |",
        "|---|---|---|---|---|",
        *[
            f"| {k} | {q['border_jump']} | {q['off_skin_share_seen']} | "
            f"{q['off_skin_share_all']} | {q['samples_dropped']} |"
            for k, q in report["quality"].items()
        ],
        "",
        *truth_lines(report["quality"]),
        "## Completer time at its samples (the service's `texture_samples`; p50 ms, this CPU)",
        "",
        *[f"- {k}: {v}" for k, v in report["completer_ms_p50"].items()],
        "",
        "## `/reconstruct` stages (p50 ms over the annotated photos, box given, this CPU)",
        "",
        *[
            f"- {k}: " + ", ".join(f"{s} {ms}" for s, ms in v.items())
            for k, v in report["reconstruct_stage_ms_p50"].items()
        ],
        "",
    ]
    return "\n".join(lines)


def truth_lines(quality: dict) -> list[str]:
    """Renders only: what each filter keeps, by the true hand mask."""
    rows = [(k, q) for k, q in quality.items() if "off_hand_kept" in q]
    if not rows:
        return []
    return [
        "By the renders' true hand mask (the inner samples whose pixel is not the hand's: "
        "background, forearm or a held object):",
        "",
        "| completer | off-hand share of the kept samples | off-hand samples dropped "
        "| hand samples dropped |",
        "|---|---|---|---|",
        *[
            f"| {k} | {q['off_hand_kept']} | {q['off_hand_dropped']} | {q['hand_dropped']} |"
            for k, q in rows
        ],
        "",
    ]


def run(args: argparse.Namespace) -> int:
    import sys

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from tqdm import tqdm

    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline
    from handtex.runtime.real_photos import load_index

    models = load_models(args.model_dir, args.threads)
    models.warm_up()
    if args.renders > 0:
        entries = render_entries(args.renders, args.render_seed, models.asset.faces)
        args.root = f"renders: {args.renders} of seed {args.render_seed}"
    else:
        entries = [e for e in load_index(args.root) if e["bbox"] is not None]
    entries = entries[: args.limit] if args.limit > 0 else entries
    pipeline = Pipeline(models)
    if pipeline.uv_mask is None:
        raise SystemExit("the completer's texture size does not match the asset's UV mask")
    hands = collect(pipeline, entries, args.skin_filter)
    if not hands:
        raise SystemExit(f"no annotated hand of {args.root} gave samples")
    completers = [Completer("completer", pipeline.complete, pipeline)]
    for n in args.samples:
        fewer = Pipeline(models, texture_samples=n)
        completers.append(Completer(f"completer at {n} samples", fewer.complete, fewer))
    for side in args.token_sides:
        merged = Pipeline(dataclasses.replace(models, token_side=side))
        name = f"completer, tokens at {side}" if side else "completer, every sample a token"
        completers.append(Completer(name, merged.complete, merged))
    for spec in args.completer:
        name, _, path = spec.partition("=")
        if not path:
            raise SystemExit(f"--completer takes NAME=PATH, got {spec!r}")
        completers.append(open_completer(name, Path(path), pipeline, args.threads))
    per_hand = [
        run_hand(h, pipeline, completers, pipeline.uv_mask, args) for h in tqdm(hands, desc="score")
    ]
    report = {
        "command": "python -m bench texture-real "
        + " ".join(sys.argv[2:] if len(sys.argv) > 2 else []),
        "root": str(args.root),
        "hands": len(hands),
        "skin_filter": args.skin_filter,
        "grid": args.grid,
        "share": args.share,
        "seeds": args.seeds,
        "ring": args.ring,
        "completers": {c.name: ("models" if c.name == "completer" else "") for c in completers},
        "protocols": summarise(per_hand, completers),
        "per_hand": [{"hand": h.name, **p} for h, p in zip(hands, per_hand, strict=True)],
        "quality": texture_quality(hands, pipeline, completers, args.ring, args.delight),
        "completer_ms_p50": completer_timing(hands, completers, args.timing_repeat, pipeline),
        "reconstruct_stage_ms_p50": reconstruct_timing(entries, completers, 2),
        "machine": onnx_machine_info(),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(report, indent=1, default=float))
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    sheet = RESULTS / f"real_{args.output}_sheet.png"
    write_sheet(hands, sheet, args.tile, pipeline.uv_mask)
    log.info("wrote %s.{json,md} and %s", RESULTS / args.output, sheet)
    return 0
