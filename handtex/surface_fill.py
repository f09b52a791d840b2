"""The nearest given texel along the hand's surface, not across the UV square.

A UV layout cuts the hand into islands: two texels side by side on the skin can lie far
apart in UV (across a seam), and texels near each other in UV can lie on different
islands. A fill by UV distance (`handtex.texture_fill.nearest_with_distance`) therefore
fills a hidden region at a seam from the far side of its own island. `SurfaceGraph` links
every covered texel to its nearest texels on the asset's rest surface (in 3D, so across
seams) and runs a multi-source Dijkstra from the given texels: each texel gets the colour of
the given texel nearest *along the surface* and that geodesic distance. A few averaging
steps over the same graph then smooth the nearest fill's polygon edges along the surface
(towards the harmonic fill, the given texels held). An extension (`SurfaceGraph.extend`)
can then carry the seen shading's gradients into the hidden texels: a few steps towards the
fill of least bending, which continues a ramp where the harmonic fill goes flat.

On 40 renders of the realistic engine (seed 2323, `bench texture-real`'s UV-cell hold-out,
scratch measurements 2026-12-24, L1 on the hidden cells): the UV nearest fill 21.17,
pull-push 22.03; along the surface, nearest 20.18 (5 ms a texture on this 2-core CPU), and
after SURFACE_SMOOTHING steps 18.40 (12 ms); on the 112 layout, upsampled, smoothed 18.60
and extended by SURFACE_EXTENSION steps 16.35 (a scratch measure: `bench texture-real`,
which zeroes the texels off the layout, 16.79). The residual completer's surface branch
(`training.texture.completer`, `surface_fill`) takes it as its `surface_fill` input (extended:
`surface_fill_extended`), on the
texture's layout or on the head's half-resolution one (a quarter of the texels), by the
averaging and extension steps the graph was trained on (`SurfaceSteps`: the committed graph
takes 5 and 30: 5.7 ms a texture alone against 8.7 ms for the defaults, 3000 samples on
this 2-core CPU; models/MODEL_CARD.md).

Units: distances are in texel pitches (the median spacing of neighbouring texel centres on
the rest surface), so they read like the UV fill's texel distances.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from handtex.onnx_format import COMPLETER_CONFIG_KEY

SURFACE_NEIGHBOURS = 8  # graph edges per texel (symmetrised): enough to span seams
# Averaging steps over the graph after the nearest fill (given texels held): they smooth the
# nearest fill's polygon edges along the surface. On 40 renders of seed 2323 (the UV-cell
# hold-out; scratch measurement, 2026-12-24): 0 steps 20.18 L1, 10 steps 18.74, 30 steps
# 18.23 (the exact harmonic fill, the limit, 18.85); 20 costs about 10 ms here.
SURFACE_SMOOTHING = 20
# Conjugate-gradient steps of `SurfaceGraph.extend` after the smoothing, for the extended
# fill. On the 40 renders of seed 2323 (the UV-cell hold-out, made at 112 and upsampled, as
# the surface branch reads it; scratch measurement, 2026-12-24): 0 steps 18.60 L1, 50 steps
# 16.35, 75 16.29, 100 16.45 (the exact least-bending fill 17.31); 50 costs about 5 ms
# (bench texture-real, which zeroes the texels off the layout, scores the 50-step one 16.79).
SURFACE_EXTENSION = 50
SURFACE_FILL_INPUT = "surface_fill"  # the ONNX input name of a completer's surface fill
SURFACE_EXTENDED_INPUT = "surface_fill_extended"  # the same, extended (`extend`)
# A completer's surface input names, each with the extension steps its fill takes unless the
# graph says otherwise (`SurfaceSteps.of_graph`): a graph says by its input's name which fill
# it was trained on.
SURFACE_INPUTS = {SURFACE_FILL_INPUT: 0, SURFACE_EXTENDED_INPUT: SURFACE_EXTENSION}


@dataclass(frozen=True)
class SurfaceSteps:
    """How a completer's surface fill is made: `SurfaceGraph.nearest`'s averaging steps and
    extension steps. They are the fill's cost in the service (numpy, beside the graph's first
    part) as well as its quality, so a model may be trained on fewer than the defaults; it
    must then be fed the same (`of_graph` reads them from the exported graph)."""

    smoothing: int = SURFACE_SMOOTHING
    extension: int = 0

    def __post_init__(self) -> None:
        for value in (self.smoothing, self.extension):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"surface fill steps must be counts >= 0, got {value!r}")

    @classmethod
    def of_graph(cls, name: str, metadata: Mapping[str, str] | None = None) -> SurfaceSteps:
        """The steps of a graph whose surface input is `name` (a key of SURFACE_INPUTS): those
        its `CompleterConfig` in `metadata` names (`surface_smoothing`, and
        `surface_extension` for the extended input), else the defaults a graph exported before
        they were options was trained on. Raises ValueError for a config that is not a JSON
        object or steps that are not counts >= 0."""
        config = json.loads((metadata or {}).get(COMPLETER_CONFIG_KEY, "{}"))
        if not isinstance(config, dict):
            raise ValueError(f"{COMPLETER_CONFIG_KEY} is not a JSON object")
        extension = SURFACE_INPUTS[name]
        if extension:
            extension = config.get("surface_extension", extension)
        return cls(config.get("surface_smoothing", SURFACE_SMOOTHING), extension)


class SurfaceGraph:
    """Covered texels of a T x T layout as a graph on the rest surface.

    Args:
        points: (M, 3) rest-surface point of each covered texel (`UVSurface.texel_points`).
        flat: (M,) their flat texel ids (row * T + col).
        size: T.
        neighbours: edges per texel to its nearest texels in 3D.
    """

    def __init__(
        self, points: np.ndarray, flat: np.ndarray, size: int, neighbours: int = SURFACE_NEIGHBOURS
    ) -> None:
        from scipy.sparse import csr_matrix, diags, identity
        from scipy.spatial import cKDTree

        points = np.asarray(points, np.float64)
        self.size, self.flat = size, np.asarray(flat, np.int64)
        m = len(points)
        k = min(neighbours, m - 1)
        dist, near = cKDTree(points).query(points, k=k + 1)
        dist, near = dist[:, 1:], near[:, 1:]  # drop each texel itself
        self.pitch = float(np.median(dist[:, 0])) if m > 1 else 1.0
        weight = np.maximum(dist.reshape(-1), 1e-12) / self.pitch  # 0 would mean "no edge"
        graph = csr_matrix((weight, (np.repeat(np.arange(m), k), near.reshape(-1))), (m, m))
        self.graph = graph.maximum(graph.T).tocsr()
        # One averaging step: each texel's neighbours weighted by 1 / edge length.
        conductance = self.graph.copy()
        conductance.data = 1.0 / conductance.data
        degree = np.asarray(conductance.sum(1)).ravel()
        average = conductance.multiply(1.0 / degree[:, None]).tocsr()
        self.average = average.astype(np.float32)
        # The bending energy ||L x||^2 of the random-walk Laplacian L = I - average, weighted
        # by the degree, as one symmetric matrix: L^T D L (`extend`).
        laplacian = (identity(m, format="csr") - average).tocsr()
        self.bending = (laplacian.T @ diags(degree) @ laplacian).tocsr()
        self.row_of = np.full(size * size, -1, np.int64)  # flat id -> graph row, -1 uncovered
        self.row_of[self.flat] = np.arange(m)

    @classmethod
    def of_asset(cls, asset, size: int) -> SurfaceGraph:
        """The graph of `asset`'s UV layout at T = `size`, on its rest template."""
        from handtex.lighting import UVSurface

        surface = UVSurface(asset.uvs, asset.faces_uv, asset.faces, size)
        return cls(surface.texel_points(asset.vertices), surface.flat, size)

    def nearest(
        self, index: np.ndarray, rgb: np.ndarray, smoothing: int = 0, extension: int = 0
    ) -> np.ndarray:
        """(4, T, T) float32: each covered texel's nearest given texel along the surface, its
        colour and the geodesic distance to it in texel pitches; given texels: their own
        colour at 0. Texels off the layout, or every texel when no given one is covered: grey
        0.5 at distance T (`nearest_with_distance`'s "nothing given"). With `smoothing` > 0,
        the colours then take that many averaging steps over the graph, the given texels held
        at their own (a few Jacobi steps towards the harmonic fill, from the nearest one).
        With `extension` > 0, `extend` then carries the seen shading's gradients into the
        hidden texels (that many conjugate-gradient steps).

        index: (N,) flat ids of the given texels (each once, `texel_means`); rgb (N, 3)."""
        from scipy.sparse.csgraph import dijkstra

        size = self.size
        out = np.empty((4, size * size), np.float32)
        out[:3], out[3] = 0.5, float(size)
        rows = self.row_of[np.asarray(index, np.int64)]
        seen = rows >= 0
        if not seen.any():
            return out.reshape(4, size, size)
        rows, rgb = rows[seen], np.asarray(rgb, np.float32)[seen]
        dist, _, source = dijkstra(
            self.graph, directed=False, indices=rows, min_only=True, return_predecessors=True
        )
        reached = source >= 0  # a texel on an island no given texel's graph part reaches: none
        given_of = np.full(len(self.flat), -1, np.int64)
        given_of[rows] = np.arange(len(rows))
        ids = self.flat[reached]
        out[:3, ids] = rgb[given_of[source[reached]]].T
        out[3, ids] = dist[reached]
        if smoothing or extension:
            colour = out[:3, self.flat]
            step = np.empty(len(self.flat), np.float32)
            for c in range(3 if smoothing else 0):  # a vector at a time: scipy's fastest here
                given = rgb[:, c]
                for _ in range(smoothing):
                    colour[c] = _product_into(self.average, colour[c], step)
                    colour[c, rows] = given
            if extension:
                hidden = reached.copy()
                hidden[rows] = False
                colour = self.extend(colour, hidden, extension)
            out[:3, ids] = colour[:, reached]
        return out.reshape(4, size, size)

    def extend(self, colour: np.ndarray, hidden: np.ndarray, steps: int) -> np.ndarray:
        """(3, M) `colour` with its `hidden` (M,) bool texels moved towards the fill of least
        bending (the biharmonic fill: min ||L x||^2, the others held), by `steps` steps of
        Jacobi-preconditioned conjugate gradients from `colour` itself.

        Why: a harmonic fill (what the smoothing tends to) is flat inside a hole, while lit
        skin is a ramp of shading across a finger: the least-bending fill continues the
        seen gradients. Stopped early, it moves the texels near the seen ones and leaves the
        far ones near the start, which on the renders scores better than either limit
        (SURFACE_EXTENSION). It acts on the luminance (the mean of the channels) alone, and
        scales each texel's colour by the luminance's change: a third of the cost, and skin's
        hue barely varies."""
        if not hidden.any() or steps <= 0:
            return colour
        luma = colour.mean(0).astype(np.float64)
        a = self.bending[hidden][:, hidden].tocsr()
        # the held texels' pull on the hidden ones: one product with the held part of the
        # luminance (zeros elsewhere add nothing), far cheaper than slicing the held columns
        b = -(self.bending @ np.where(hidden, 0.0, luma))[hidden]
        x = _conjugate_gradients(a, b, luma[hidden], steps)
        out = colour.copy()
        ratio = np.maximum(x, 1e-3) / np.maximum(luma[hidden], 1e-3)
        out[:, hidden] = np.clip(colour[:, hidden] * ratio.astype(np.float32), 0.0, 1.0)
        return out


def _product_into(a, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """`a @ x` (a CSR, square) written into `out`: scipy's own kernel without the new array
    and the checks of `@`, which cost more than the product at this size; `out`."""
    from scipy.sparse import _sparsetools

    n = a.shape[0]
    out.fill(0.0)  # the kernel adds into its output
    _sparsetools.csr_matvec(n, n, a.indptr, a.indices, a.data, x, out)
    return out


def _conjugate_gradients(a, b: np.ndarray, x: np.ndarray, steps: int) -> np.ndarray:
    """`steps` steps of Jacobi-preconditioned conjugate gradients on a x = b (a symmetric
    positive definite, CSR) from x, in place; one sparse product a step."""
    inverse_diagonal = 1.0 / a.diagonal()
    residual = b - a @ x
    z = residual * inverse_diagonal
    direction, rz = z.copy(), residual @ z
    done = 1e-24 * rz  # converged to round-off: a further step would divide by ~0
    product = np.empty_like(x)
    for _ in range(steps):
        if rz <= done:
            break
        _product_into(a, direction, product)
        curvature = direction @ product
        if curvature <= 0.0:
            break
        step = rz / curvature
        x += step * direction
        residual -= step * product
        z = residual * inverse_diagonal
        rz, previous = residual @ z, rz
        direction *= rz / previous
        direction += z
    return x


def surface_fills(
    uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray, graph: SurfaceGraph, steps: SurfaceSteps
) -> np.ndarray:
    """(B, 4, T, T) `SurfaceGraph.nearest` of each row's valid samples' texel means, smoothed
    and extended by `steps`: uv (B, L, 2), rgb (B, L, 3), valid (B, L) bool; what the service
    feeds a completer's surface input (`SurfaceSteps.of_graph` gives each graph's steps)."""
    from handtex.texture_fill import texel_means

    return np.stack(
        [
            graph.nearest(*texel_means(u[v], c[v], graph.size), steps.smoothing, steps.extension)
            for u, c, v in zip(uv, rgb, valid, strict=True)
        ]
    )


@lru_cache(maxsize=4)
def default_surface_graph(size: int) -> SurfaceGraph:
    """`SurfaceGraph.of_asset` of the default hand asset (`handtex.assets.DEFAULT_ASSET`),
    built once per process and size (0.4 s at 112, 0.9 s at 224 here): what training,
    export and the benches use."""
    from handtex.assets import load_asset

    return SurfaceGraph.of_asset(load_asset(), size)
