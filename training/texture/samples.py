"""Warm-up sample sets for the completer: what it sees (a sparse UV-RGB set) and what
weakly supervises it (a sparse map T* with mask M), paper sec. 3.1.

Sources (each item records which one in `source`):
- "view" (a): a parametric texture (`training.synth.skin`) sampled at the texels a rendered
  view sees. Texel visibility is geometric: the texel's 3D point on the posed ground-truth
  mesh projects inside the crop and is not behind the z-buffer there. A visibility mask
  depends only on the view, so any pool view is paired with any pool texture.
- "random" (a): the same textures sampled at random texels anywhere in the UV mask.
- "lit_view": like "view", but the texture is the render's own *lit* texture
  (`lit_texture`: the engine's light, shadow, metering and camera gain baked into every
  texel), seen from its own view, so the targets on the unseen side are the lit skin a photo
  would show there (issue 23's "lit targets").
- "perturbed_gt" (b): the synthetic image back-projected (`training.render.back_project`)
  with a *perturbed* ground-truth mesh (pose, shape, rotation, translation, scale noise),
  standing in for BaseNet predictions until a trained regressor exists: samples include
  shading, background and occluder colours and misregistered UVs, as real predictions give.

Weak supervision: the input is a random subset (L samples) of the observed set; T*/M hold the
whole observed set (several samples on one texel are averaged). For the parametric sources
the texture is known everywhere, so the observed set also includes a random fraction of all
texels (`supervise_fraction`): that is what teaches the prior for the unseen side.
Colour randomisation (`randomize_colors`) is applied to the texture (or to the back-projected
colours) before sampling, so inputs and targets see the same transform.
Kept texels: the service (and `bench texture`) puts the texels the samples show back into the
completed texture (`handtex.observed_texture.keep_observed`), so there the completer's output
is mostly replaced. `SampleConfig.observed_weight` < 1 weighs each supervised texel by
1 - (1 - observed_weight) * c, c being the same module's confidence for the input samples:
the loss then goes where the completer's output survives (unseen texels and the blended
border) instead of re-drawing what will be kept.

Held-out data: pools are built from `SyntheticHands(seed)`; train and held-out pools use
different seeds, so their textures and views never coincide.
Conventions: texel (r, c) has centre u = (c + 0.5) / S, v = 1 - (r + 0.5) / S (`handtex.uv`);
flat texel index = r * S + c.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from handtex.assets import HandAsset, load_asset
from handtex.observed_texture import observed_texture
from handtex.uv import uv_rasterize, uv_to_texel
from training.data.sample import HandSample
from training.data.shards import quantize_texture
from training.render import back_project, project, rasterize
from training.synth.skin import randomize_colors

log = logging.getLogger(__name__)

TEXTURE_SIZE = 224
SOURCES = ("view", "random", "perturbed_gt", "lit_view")


@dataclass
class PerturbConfig:
    """Noise on the ground-truth mesh that stands in for a regressor's error (std devs).

    Attributes:
        pose: per-joint axis-angle noise (rad); orient: global rotation noise (rad);
        betas: shape noise; translation: x/y offset (m); depth: relative z error;
        scale: relative size error (about the mesh centroid).
    """

    pose: float = 0.08
    orient: float = 0.05
    betas: float = 0.3
    translation: float = 0.004
    depth: float = 0.02
    scale: float = 0.03


@dataclass
class SampleConfig:
    """How warm-up items are drawn.

    Attributes:
        mix: probability of each source in `SOURCES` order ("view", "random", "perturbed_gt",
            "lit_view"; a 3-entry mix has no "lit_view", which needs a pool built with lit
            textures: `build_pool(lit=True)`).
        min_samples, max_samples: L is log-uniform in this range, drawn once per batch (so a
            batch pads little) and capped by what an item observed.
        supervise_fraction: fraction of all texels added to the observed set of parametric
            sources (see module docstring).
        color_prob: chance of the paper's colour randomisation per item.
        uv_jitter: texel-sampled UVs are jittered uniformly by this many texels, so they are
            not all exact centres (back-projected UVs are continuous).
        observed_weight: loss weight where the input samples' texels are kept at inference
            (module docstring); 1.0 = every supervised texel weighs the same.
        cell_holdout: chance per "view" / "perturbed_gt" item that its input leaves out whole
            UV cells (`holdout_cells`: a g x g grid, g uniform in `cell_grid`, a share
            uniform in `cell_share` of the occupied cells) while its target keeps them: the
            hold-out objective of `bench texture-real` (a), on renders, where what is unseen
            comes in patches, not as scattered texels.
    """

    mix: list[float] = field(default_factory=lambda: [0.45, 0.15, 0.40])
    min_samples: int = 150
    max_samples: int = 6000
    supervise_fraction: float = 0.5
    color_prob: float = 0.7
    uv_jitter: float = 0.5
    observed_weight: float = 1.0
    cell_holdout: float = 0.0
    cell_grid: list[int] = field(default_factory=lambda: [4, 8])
    cell_share: list[float] = field(default_factory=lambda: [0.2, 0.5])

    @property
    def draws_lit(self) -> bool:
        """Whether the mix draws "lit_view" items (its pool then needs lit textures)."""
        i = SOURCES.index("lit_view")
        return len(self.mix) > i and self.mix[i] > 0


class TexelGeometry:
    """Per-asset texel layout: which face and barycentrics hold each valid texel centre."""

    def __init__(self, asset: HandAsset, size: int = TEXTURE_SIZE) -> None:
        face_id, bary = uv_rasterize(asset.uvs, asset.faces_uv, size)
        self.size = size
        self.mask = face_id >= 0  # (S, S)
        self.index = np.flatnonzero(self.mask)  # flat texel ids of valid texels
        self.face = face_id.reshape(-1)[self.index]
        self.bary = bary.reshape(-1, 3)[self.index].astype(np.float32)
        self.faces = np.asarray(asset.faces, np.int64)
        rows, cols = np.divmod(self.index, size)
        self.centre_uv = np.stack([(cols + 0.5) / size, 1.0 - (rows + 0.5) / size], -1)

    def positions(self, verts: np.ndarray) -> np.ndarray:
        """(V, 3) posed vertices -> (N, 3) 3D point of every valid texel."""
        corners = verts[self.faces[self.face]]  # (N, 3, 3)
        return np.einsum("nk,nkc->nc", self.bary, corners)


def texel_visibility(
    geometry: TexelGeometry,
    verts: np.ndarray,
    faces: torch.Tensor,
    k: np.ndarray,
    size: int,
    tol: float = 0.004,
) -> np.ndarray:
    """(S, S) bool texels seen by the camera: inside the crop and at most `tol` metres behind
    the rendered depth at their pixel (several texels share one pixel, hence a tolerance)."""
    v = torch.as_tensor(verts, dtype=torch.float32)[None]
    kt = torch.as_tensor(k, dtype=torch.float32)
    frags = rasterize(project(v, kt), faces, (size, size))
    pts = geometry.positions(verts)
    proj = pts @ k.T
    z = proj[:, 2]
    xy = proj[:, :2] / np.maximum(z, 1e-9)[:, None]
    px = np.floor(xy).astype(np.int64)
    inside = (px >= 0).all(1) & (px < size).all(1) & (z > 0)
    depth = frags.depth[0].numpy()
    face_id = frags.face_id[0].numpy()
    vis = np.zeros(len(pts), bool)
    x, y = px[inside, 0], px[inside, 1]
    vis[inside] = (face_id[y, x] >= 0) & (z[inside] <= depth[y, x] + tol)
    out = np.zeros(geometry.size**2, bool)
    out[geometry.index[vis]] = True
    return out.reshape(geometry.size, geometry.size)


def perturbed_vertices(
    sample: HandSample, layer, rng: np.random.Generator, noise: PerturbConfig
) -> np.ndarray:
    """The sample's mesh with regressor-like errors: (V, 3) camera-frame vertices."""
    go = sample.global_orient + rng.normal(0, noise.orient, 3)
    pose = sample.hand_pose + rng.normal(0, noise.pose, 45)
    betas = sample.betas + rng.normal(0, noise.betas, 10)
    f = torch.float32
    out = layer(
        torch.tensor(go[None], dtype=f),
        torch.tensor(pose[None], dtype=f),
        torch.tensor(betas[None], dtype=f),
    )
    verts = out.vertices[0].numpy() + sample.cam_t
    centre = verts.mean(0)
    shift = np.array([*rng.normal(0, noise.translation, 2), rng.normal(0, noise.depth) * centre[2]])
    return centre + (verts - centre) * (1.0 + rng.normal(0, noise.scale)) + shift


class NpzRecord:
    """Save / load for a dataclass of arrays and scalars as one uncompressed npz (cached pools:
    written once, read at every start). The write is atomic (a temporary file, then a rename),
    so a run killed mid-write leaves no truncated cache; int and str fields come back as
    Python scalars."""

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **{k: np.asarray(v) for k, v in asdict(self).items()})
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path):
        scalars = {
            f.name: {"int": int, "str": str}[f.type]
            for f in fields(cls)
            if f.type in ("int", "str")
        }
        with np.load(path) as z:
            return cls(**{k: scalars[k](z[k]) if k in scalars else z[k] for k in z.files})


@dataclass
class TexturePool(NpzRecord):
    """Pre-rendered views of `SyntheticHands(seed)[0:count]`.

    Attributes:
        textures: (N, S, S, 3) uint8 ground-truth textures; mask: (S, S) bool valid texels.
        visible: (N, S, S) bool texels seen by view i (ground-truth mesh).
        bp_uv: (M, 2) float32, bp_rgb: (M, 3) uint8 perturbed-GT back-projected samples of all
            views, concatenated; bp_offset: (N + 1,) int64 start of view i's samples.
        seed: the SyntheticHands seed.
        engine: `engine_version()` of the code that rendered it ("" for pools written before
            it was recorded).
        lit: (N, S, S, 3) uint8 lit ground-truth textures (`lit_texture`: view i's light,
            shadow and metering baked into every texel of texture i), or (0, 1, 1, 3) for a
            pool built without them (`build_pool(lit=False)`, pools written before them).
    """

    textures: np.ndarray
    mask: np.ndarray
    visible: np.ndarray
    bp_uv: np.ndarray
    bp_rgb: np.ndarray
    bp_offset: np.ndarray
    seed: int
    engine: str = ""
    lit: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 1, 3), np.uint8))

    def __len__(self) -> int:
        return len(self.textures)

    @property
    def has_lit(self) -> bool:
        """Whether the pool holds lit ground-truth textures (`lit_texture`)."""
        return len(self.lit) == len(self.textures) and len(self.textures) > 0

    def back_projected(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """View i's perturbed-GT samples: uv (M, 2) float32, rgb (M, 3) float32 in [0, 1]."""
        a, b = self.bp_offset[i], self.bp_offset[i + 1]
        return self.bp_uv[a:b], self.bp_rgb[a:b].astype(np.float32) / 255.0


def engine_version(preset: str = "") -> str:
    """The engine preset (`training.synth.presets`; "" = `SynthConfig()`'s defaults) and a
    digest of what a pool's pixels depend on: the synthetic engine's and the renderer's
    source and the committed hand assets. The render-realism work changes these often, and
    a pool cached from older renders must not pass for one of today's."""
    root = Path(__file__).resolve().parents[2]
    files = sorted(
        [
            *(root / "training" / "synth").glob("*.py"),
            *(root / "training" / "render").glob("*.py"),
            *(root / "handtex" / "assets").glob("*.npz"),
        ]
    )
    digest = hashlib.sha1()
    for path in files:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return f"{preset or 'default'}-{digest.hexdigest()[:12]}"


def synth_config(count: int, preset: str = "", asset: str = "anny_right"):
    """The engine config of a pool: preset `preset` ("" = the defaults) with its size."""
    from training.synth.engine import SynthConfig

    if not preset:
        return SynthConfig(count=count, asset=asset)
    from training.synth.presets import preset as named

    return named(preset, count=count, asset=asset)


def pool_path(
    pool_dir: str | Path, kind: str, seed: int, count: int, preset: str = "", lit: bool = False
) -> Path:
    """Where a cached pool of `kind` ("pool", "predicted") lives: one file per seed, size and
    engine preset (the engine's source is checked inside the file), and `_lit` for a pool
    with lit textures."""
    tail = f"_{preset}" if preset else ""
    lit_tail = "_lit" if lit else ""
    return Path(pool_dir) / f"{kind}_{seed}_{count}{tail.replace('+', 'plus')}{lit_tail}.npz"


class SceneCapture:
    """Records what the realistic engine drew for the sample it renders: its light
    (`draw_light`), the metering gain (`metering_gain`) and the camera's exposure / white
    balance gain and gamma (`apply_camera`'s first draws, replayed from a copy of its rng), by
    wrapping those names in `training.synth.engine` while the context is open. The engine's
    draws are unchanged: the wrappers call the originals with the same arguments."""

    def __init__(self) -> None:
        self.light = None
        self.metering = 1.0
        self.camera: tuple[np.ndarray, float] | None = None

    def reset(self) -> None:
        self.light, self.metering, self.camera = None, 1.0, None

    def __enter__(self) -> SceneCapture:
        from training.synth import engine

        self._engine = engine
        self._saved = (engine.draw_light, engine.metering_gain, engine.apply_camera)
        draw_light, metering_gain, apply_camera = self._saved

        def draw(rng, model, background):
            self.light = draw_light(rng, model, background)
            return self.light

        def meter(*args, **kwargs):
            self.metering = metering_gain(*args, **kwargs)
            return self.metering

        def camera(rng, image, scale, fx, *args, **kwargs):
            replay = np.random.Generator(type(rng.bit_generator)())
            replay.bit_generator.state = rng.bit_generator.state
            replay.random(4)
            replay.uniform(*fx.defocus_sigma)
            replay.uniform(*fx.motion_length), replay.uniform(0.0, np.pi)
            gain = replay.uniform(*fx.exposure) * (1.0 + replay.normal(0.0, fx.white_balance, 3))
            self.camera = (gain.astype(np.float32), float(replay.uniform(*fx.gamma)))
            return apply_camera(rng, image, scale, fx, *args, **kwargs)

        engine.draw_light, engine.metering_gain, engine.apply_camera = draw, meter, camera
        return self

    def __exit__(self, *exc) -> None:
        e = self._engine
        e.draw_light, e.metering_gain, e.apply_camera = self._saved


def lit_texture(
    geometry: TexelGeometry,
    albedo: np.ndarray,
    verts: np.ndarray,
    faces: torch.Tensor,
    capture: SceneCapture,
) -> np.ndarray:
    """(S, S, 3) float32 in [0, 1]: the albedo texture lit as the engine lit its render, at
    every valid texel (the lead "lit targets" of issue 23): each texel's point and normal on
    the posed mesh (V, 3) under the captured light (`training.synth.lighting.shade`: the
    environment, the key light with wrap and sheen, the key light's shadow map of the hand,
    softened in UV), the metering gain, then the camera's exposure, white balance and
    gamma. Not modelled: the forearm's and held objects' shadows, blur, noise, JPEG. Without
    a captured light (the plain engine) the albedo comes back."""
    from training.render.normals import vertex_normals
    from training.synth.lighting import shade, shadow_mask

    if capture.light is None:
        return albedo.astype(np.float32)
    size = geometry.size
    v = torch.as_tensor(verts, dtype=torch.float32)[None]
    vn = vertex_normals(v, faces)[0].numpy()
    corners = vn[geometry.faces[geometry.face]]  # (N, 3, 3)
    normal = np.einsum("nk,nkc->nc", geometry.bary, corners)
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
    points = np.zeros((size * size, 3), np.float32)
    normals = np.zeros((size * size, 3), np.float32)
    points[geometry.index] = geometry.positions(verts)
    normals[geometry.index] = normal
    points_t = torch.from_numpy(points).view(size, size, 3)
    normals_t = torch.from_numpy(normals).view(size, size, 3)
    mask_t = torch.from_numpy(geometry.mask)
    shadow = shadow_mask(v, faces, points_t, mask_t, capture.light.to_light)
    albedo_t = torch.as_tensor(albedo, dtype=torch.float32)
    # The shadow's softness is a share of the hand's size: the layout spans about half the
    # UV square, so half of its side stands for the hand's size in pixels.
    rgb = shade(capture.light, albedo_t, normals_t, points_t, mask_t, shadow, size / 2)
    rgb = rgb.numpy() * capture.metering
    if capture.camera is not None:
        gain, gamma = capture.camera
        rgb = np.clip(rgb * gain, 0.0, 1.0) ** np.float32(gamma)
    rgb = np.clip(rgb, 0.0, 1.0)
    return np.where(geometry.mask[..., None], rgb, albedo).astype(np.float32)


def build_pool(
    seed: int,
    count: int,
    perturb: PerturbConfig | None = None,
    asset: str = "anny_right",
    progress: bool = True,
    preset: str = "",
    lit: bool = False,
) -> TexturePool:
    """Render `count` synthetic hands (seed stream `seed`, engine preset `preset`) into a
    `TexturePool` (~0.1 s each; ~1 s with the realism presets); `lit`: also each sample's
    `lit_texture`."""
    from training.synth.engine import SyntheticHands, single_thread

    perturb = perturb or PerturbConfig()
    ds = SyntheticHands(synth_config(count, preset, asset), seed=seed)
    hand = load_asset(asset)
    geometry = TexelGeometry(hand)
    uvs = torch.as_tensor(hand.uvs, dtype=torch.float32)
    faces_uv = torch.as_tensor(hand.faces_uv, dtype=torch.long)
    textures, visible, bp_uv, bp_rgb, offset, lits = [], [], [], [], [0], []
    capture = SceneCapture()
    for i in tqdm(range(count), desc=f"texture pool seed={seed}", disable=not progress):
        capture.reset()
        with capture:
            s = ds[i]
        if lit:
            with single_thread(), torch.no_grad():
                tex = lit_texture(geometry, s.texture, s.vertices, ds.faces, capture)
            lits.append(quantize_texture(tex))
        # Its own stream, so the perturbation does not depend on the engine's draws.
        rng = np.random.default_rng([seed, i, 7])
        with single_thread(), torch.no_grad():
            visible.append(
                texel_visibility(geometry, s.vertices, ds.faces, s.intrinsics, s.image.shape[0])
            )
            verts = perturbed_vertices(s, ds.layer, rng, perturb)
            image = torch.from_numpy(s.image).permute(2, 0, 1)[None].float() / 255.0
            bp = back_project(
                image,
                torch.as_tensor(verts, dtype=torch.float32)[None],
                ds.faces,
                torch.as_tensor(s.intrinsics),
                uvs,
                faces_uv,
            )
        n = int(bp.valid[0].sum())
        bp_uv.append(bp.uv[0, :n].numpy().astype(np.float32))
        bp_rgb.append(quantize_texture(bp.rgb[0, :n].numpy()))
        offset.append(offset[-1] + n)
        textures.append(quantize_texture(s.texture))
    return TexturePool(
        textures=np.stack(textures),
        mask=geometry.mask,
        visible=np.stack(visible),
        bp_uv=np.concatenate(bp_uv),
        bp_rgb=np.concatenate(bp_rgb),
        bp_offset=np.asarray(offset, np.int64),
        seed=seed,
        engine=engine_version(preset),
        lit=np.stack(lits) if lits else np.zeros((0, 1, 1, 3), np.uint8),
    )


def cached_pool(
    path: Path | None,
    seed: int,
    count: int,
    perturb: PerturbConfig | None = None,
    progress: bool = True,
    preset: str = "",
    lit: bool = False,
) -> TexturePool:
    """`build_pool`, stored at `path` and reused when its seed, size and
    `engine_version(preset)` match, and it holds lit textures if `lit` asks for them (read
    when the pool is built: a run keeps its pool)."""
    if path is not None and path.exists():
        pool = TexturePool.load(path)
        engine = engine_version(preset)
        fits = pool.seed == seed and len(pool) == count and pool.engine == engine
        if fits and (pool.has_lit or not lit):
            return pool
        log.info(
            "pool %s (seed %d, %d items, engine %r) does not match seed=%d count=%d "
            "engine %r: rebuilding",
            path,
            pool.seed,
            len(pool),
            pool.engine,
            seed,
            count,
            engine,
        )
    pool = build_pool(seed, count, perturb, progress=progress, preset=preset, lit=lit)
    if path is not None:
        pool.save(path)
    return pool


@dataclass
class TextureItem:
    """One training/evaluation item.

    Attributes:
        uv: (L, 2) float32 input UVs; rgb: (L, 3) float32 input colours in [0, 1].
        target_index: (N,) int64 flat texel ids of the observed set; target_rgb: (N, 3).
        source: one of `SOURCES`.
        texture: optional (S, S, 3) float32 full ground truth (evaluation only).
    """

    uv: np.ndarray
    rgb: np.ndarray
    target_index: np.ndarray
    target_rgb: np.ndarray
    source: str
    texture: np.ndarray | None = None


def uv_to_index(uv: np.ndarray, size: int = TEXTURE_SIZE) -> np.ndarray:
    """(N, 2) UV -> (N,) flat id of the texel containing it (clamped to the texture)."""
    xy = np.clip(np.floor(uv_to_texel(uv, size, size)).astype(np.int64), 0, size - 1)
    return xy[:, 1] * size + xy[:, 0]


def texel_uv(
    index: np.ndarray, rng: np.random.Generator | None, jitter: float, size: int = TEXTURE_SIZE
) -> np.ndarray:
    """(N,) flat texel ids -> (N, 2) float32 UV of their centres, jittered by +-jitter texels."""
    rows, cols = np.divmod(index, size)
    x, y = cols + 0.5, rows + 0.5
    if rng is not None and jitter > 0:
        x = x + rng.uniform(-jitter, jitter, len(index)) * 0.999
        y = y + rng.uniform(-jitter, jitter, len(index)) * 0.999
    return np.stack([x / size, 1.0 - y / size], -1).astype(np.float32)


def subset(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """k distinct positions out of n (all of them, shuffled, when k >= n)."""
    return rng.permutation(n)[: min(k, n)]


class WarmupSampler:
    """Draws `TextureItem`s from a pool, deterministically from the rng it is given."""

    def __init__(
        self, pool: TexturePool, config: SampleConfig | None = None, fill: bool = False
    ) -> None:
        self.pool = pool
        self.fill = fill  # batches carry the residual completer's `fill` input
        self.config = config or SampleConfig()
        self.valid_index = np.flatnonzero(pool.mask)
        mix = np.zeros(len(SOURCES))
        mix[: len(self.config.mix)] = self.config.mix  # a 3-entry mix: no "lit_view"
        if self.config.draws_lit and not pool.has_lit:
            raise ValueError('the mix asks for "lit_view" items but the pool has no lit textures')
        self.mix = mix / mix.sum()

    def batch_length(self, rng: np.random.Generator) -> int:
        lo, hi = self.config.min_samples, self.config.max_samples
        return int(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    def texture(self, i: int, rng: np.random.Generator, lit: bool = False) -> np.ndarray:
        """Pool texture i (its lit texture with `lit`) in [0, 1], colours randomised at
        `color_prob`."""
        tex = (self.pool.lit if lit else self.pool.textures)[i].astype(np.float32) / 255.0
        if rng.random() < self.config.color_prob:
            tex = randomize_colors(tex, rng, mask=self.pool.mask)
        return tex

    def draw(self, rng: np.random.Generator, length: int) -> TextureItem:
        source = SOURCES[int(rng.choice(len(SOURCES), p=self.mix))]
        n = len(self.pool)
        cfg = self.config
        if source == "lit_view":
            return self.draw_lit(rng, length)
        if source == "perturbed_gt":
            uv, rgb = self.pool.back_projected(int(rng.integers(n)))
            if len(uv) == 0:  # the perturbed mesh left the crop: fall back to a view
                source = "view"
            else:
                if rng.random() < cfg.color_prob:
                    rgb = randomize_colors(rgb[:, None], rng)[:, 0]
                index, target = scatter_mean(uv_to_index(uv), rgb)
                given = np.arange(len(uv))
                if rng.random() < cfg.cell_holdout:
                    given = given[~self.held_cells(uv_to_index(uv), rng)]
                pick = given[subset(len(given), length, rng)]
                return TextureItem(uv[pick], rgb[pick], index, target, source)
        tex = self.texture(int(rng.integers(n)), rng).reshape(-1, 3)
        if source == "view":
            observed = np.flatnonzero(self.pool.visible[int(rng.integers(n))] & self.pool.mask)
        else:
            frac = rng.uniform(0.02, 0.5)
            observed = self.valid_index[
                subset(len(self.valid_index), int(frac * len(self.valid_index)), rng)
            ]
        return self.texel_item(tex, observed, source, rng, length)

    def draw_lit(self, rng: np.random.Generator, length: int) -> TextureItem:
        """A "lit_view" item: render j's lit texture (`lit_texture`: its light baked into
        every texel) at the texels its own view sees (so the lit side is the seen side, as in
        a photo), whole UV cells held out at `cell_holdout`; the target is the lit texture at
        the seen texels and at a `supervise_fraction` of all the others."""
        j = int(rng.integers(len(self.pool)))
        tex = self.texture(j, rng, lit=True).reshape(-1, 3)
        observed = np.flatnonzero(self.pool.visible[j] & self.pool.mask)
        return self.texel_item(tex, observed, "lit_view", rng, length)

    def texel_item(
        self,
        tex: np.ndarray,
        observed: np.ndarray,
        source: str,
        rng: np.random.Generator,
        length: int,
    ) -> TextureItem:
        """An item of a texture's texels (tex (S*S, 3)): `length` of the `observed` flat ids
        given (whole UV cells held out at `cell_holdout` for a view), the target the observed
        texels and a `supervise_fraction` of all the others."""
        cfg = self.config
        given = observed
        if source != "random" and rng.random() < cfg.cell_holdout:
            given = observed[~self.held_cells(observed, rng)]
        pick = given[subset(len(given), length, rng)]
        extra = self.valid_index[rng.random(len(self.valid_index)) < cfg.supervise_fraction]
        target_index = np.union1d(observed, extra)
        return TextureItem(
            texel_uv(pick, rng, cfg.uv_jitter), tex[pick], target_index, tex[target_index], source
        )

    def held_cells(self, index: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(N,) bool: which of the texels `index` (flat ids) fall in held-out cells
        (`SampleConfig.cell_holdout`); never all of them."""
        lo, hi = self.config.cell_grid
        share_lo, share_hi = self.config.cell_share
        grid = int(rng.integers(lo, hi + 1))
        held = holdout_cells(index, grid, rng.uniform(share_lo, share_hi), rng, TEXTURE_SIZE)
        return held if not held.all() else np.zeros_like(held)

    def batch(self, rng: np.random.Generator, size: int) -> dict[str, torch.Tensor]:
        length = self.batch_length(rng)
        return collate(
            [self.draw(rng, length) for _ in range(size)],
            observed_weight=self.config.observed_weight,
            fill=self.fill,
        )


def holdout_cells(
    index: np.ndarray, grid: int, share: float, rng: np.random.Generator, size: int = TEXTURE_SIZE
) -> np.ndarray:
    """Cut the T x T texture into grid x grid cells and hold out round(share x occupied)
    of the cells the texels `index` (N,) occupy (at least one): (N,) bool, True = held out.
    `bench texture-real`'s protocol (a) and the training's `cell_holdout` both use it."""
    rows, cols = np.divmod(np.asarray(index, np.int64), size)
    cell = (rows * grid // size) * grid + cols * grid // size
    occupied = np.unique(cell)
    count = max(1, int(round(share * len(occupied))))
    held = rng.choice(occupied, size=min(count, len(occupied)), replace=False)
    return np.isin(cell, held)


def scatter_mean(index: np.ndarray, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Average the colours that land on one texel: unique ids (N,), mean rgb (N, 3)."""
    uniq, inverse, counts = np.unique(index, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, rgb[:, c], len(uniq)) for c in range(3)], -1)
    return uniq, (sums / counts[:, None]).astype(np.float32)


def collate(
    items: list[TextureItem],
    size: int = TEXTURE_SIZE,
    observed_weight: float = 1.0,
    fill: bool = False,
) -> dict[str, torch.Tensor]:
    """Pad a list of items to one batch.

    Args:
        observed_weight: see `SampleConfig`; < 1 makes M a weight map (1 where nothing is
            kept, observed_weight where the input samples are kept in full).
        fill: add each item's `handtex.texture_fill.completer_fill` of its input samples.
    Returns:
        uv (B, L, 2), rgb (B, L, 3) float32 (0 where padded), valid (B, L) bool,
        target (B, 3, S, S) float32 sparse map T*, mask (B, 1, S, S) float32 M;
        with `fill`, fill (B, 4, S, S) float32.
    """
    b = len(items)
    length = max([len(it.uv) for it in items] + [1])
    uv = np.zeros((b, length, 2), np.float32)
    rgb = np.zeros((b, length, 3), np.float32)
    valid = np.zeros((b, length), bool)
    target = np.zeros((b, size * size, 3), np.float32)
    mask = np.zeros((b, size * size), np.float32)
    for i, it in enumerate(items):
        n = len(it.uv)
        uv[i, :n], rgb[i, :n], valid[i, :n] = it.uv, it.rgb, True
        target[i, it.target_index] = it.target_rgb
        mask[i, it.target_index] = 1.0
        if observed_weight < 1.0 and n:
            _, kept = observed_texture(it.uv, it.rgb, size)
            mask[i] *= 1.0 - (1.0 - observed_weight) * kept.reshape(-1)
    batch = {}
    if fill:
        from handtex.texture_fill import completer_fill

        batch["fill"] = torch.from_numpy(
            np.stack([completer_fill(it.uv, it.rgb, size) for it in items])
        )
    return batch | {
        "uv": torch.from_numpy(uv),
        "rgb": torch.from_numpy(rgb),
        "valid": torch.from_numpy(valid),
        "target": torch.from_numpy(target).view(b, size, size, 3).permute(0, 3, 1, 2).contiguous(),
        "mask": torch.from_numpy(mask).view(b, 1, size, size),
    }


def view_item(
    pool: TexturePool, i: int, count: int | None, rng: np.random.Generator | None
) -> TextureItem:
    """Evaluation item: texture i seen from its own view i, `count` visible texels (None = all),
    exact texel-centre UVs, the full ground truth attached."""
    tex = pool.textures[i].astype(np.float32) / 255.0
    observed = np.flatnonzero(pool.visible[i] & pool.mask)
    pick = observed if count is None else observed[np.sort(subset(len(observed), count, rng))]
    flat = tex.reshape(-1, 3)
    return TextureItem(texel_uv(pick, None, 0.0), flat[pick], pick, flat[pick], "view", tex)
