"""A tracked hand's texture over a video: every texel seen in any frame kept, refined as more
frames see it.

Per texel: the mean colour over the frames that saw it (each frame's colour is the mean of
its visible pixels in that texel, `handtex.observed_texture.splat_texels`) and how many
frames did. The count is capped at `max_frames`, so once a texel has been seen that often the
mean becomes an exponential moving average with a window of about `max_frames` frames: a
texel keeps following slow changes of light instead of freezing on the first frames.

The pipeline takes the memory as a `handtex.runtime.pipeline.TexelMemory`: each frame's kept texels
(the pixels well inside the silhouette) go in, and what comes out, one sample at the centre
of every texel seen so far with its running colour, is what the completer is given and what
the texture keeps (`handtex.observed_texture.keep_observed`). One sample per texel splats
back onto exactly that texel, so the kept texture is the running colours where seen and the
completer's guess elsewhere, with the same border blend as for a single photo.
"""

from __future__ import annotations

import numpy as np

from handtex.observed_texture import splat_texels
from handtex.uv import texel_centres_uv

MAX_FRAMES = 30  # about a second at 30 fps (module docstring)


class TextureMemory:
    """Running per-texel colours of one hand (callable as a `TexelMemory`).

    Attributes:
        colour: (T, T, 3) float64 running mean in [0, 1]. frames: (T, T) frames that saw each
            texel, capped at `max_frames`. uv_mask: (T, T) bool, texels on the UV layout, or
            None (coverage is then over the whole square).
    """

    def __init__(self, size: int, uv_mask: np.ndarray | None = None, max_frames: int = MAX_FRAMES):
        if max_frames < 1:
            raise ValueError(f"max_frames must be at least 1, got {max_frames}")
        self.size, self.max_frames = size, max_frames
        self.uv_mask = None if uv_mask is None else np.asarray(uv_mask, bool)
        self.colour = np.zeros((size, size, 3))
        self.frames = np.zeros((size, size))
        self._centres = texel_centres_uv(size, size)

    def add(self, uv: np.ndarray, rgb: np.ndarray) -> None:
        """One frame's samples: uv (L, 2) in [0, 1]^2, v up, and rgb (L, 3) in [0, 1]."""
        if len(uv) == 0:
            return
        colour_sum, count = splat_texels(uv, rgb, self.size)
        hit = count > 0
        mean = colour_sum[hit] / count[hit, None]
        n = self.frames[hit]
        self.colour[hit] = (self.colour[hit] * n[:, None] + mean) / (n[:, None] + 1.0)
        self.frames[hit] = np.minimum(n + 1.0, self.max_frames)

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """uv (S, 2) at the centre of every texel seen so far and their colours (S, 3)."""
        seen = self.frames > 0
        return self._centres[seen], self.colour[seen]

    def __call__(self, uv: np.ndarray, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.add(uv, rgb)
        return self.samples()

    def coverage(self) -> float:
        """Share of the UV layout's texels seen in at least one frame, in [0, 1]."""
        seen = self.frames > 0
        if self.uv_mask is None:
            return float(seen.mean())
        return float((seen & self.uv_mask).sum() / max(int(self.uv_mask.sum()), 1))


class EveryNthCompletion:
    """A track's completer call that runs the network every `every` frames and otherwise
    returns its last output (`Pipeline.texture_hand`'s `complete`).

    Why it is safe to reuse: what the texture keeps from the photo (`keep_observed`, from the
    memory) is still this frame's; only the completer's guess for the texels no frame has
    seen yet is a few frames old, and that guess changes slowly as the seen part grows.
    The completer is the largest stage of a tracked frame (about a third of it on 2 cores):
    every 4 frames, a 40-frame moving clip ran at 10.5-10.7 frames/s against 6.5-7.9 with
    the completer on every frame (2026-12-15, 2-core shared CPU, 1 onnxruntime thread).
    """

    def __init__(self, complete, every: int):
        if every < 1:
            raise ValueError(f"every must be at least 1, got {every}")
        self._complete, self.every = complete, every
        self._calls = 0
        self._last: np.ndarray | None = None
        self.runs = 0

    def __call__(self, uv: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        if self._last is None or self._calls % self.every == 0:
            self._last = self._complete(uv, rgb)
            self.runs += 1
        self._calls += 1
        return self._last
