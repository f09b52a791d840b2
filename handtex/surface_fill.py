"""The nearest given texel along the hand's surface, not across the UV square.

A UV layout cuts the hand into islands: two texels side by side on the skin can lie far
apart in UV (across a seam), and texels near each other in UV can lie on different
islands. A fill by UV distance (`handtex.texture_fill.nearest_with_distance`) therefore
fills a hidden region at a seam from the far side of its own island. `SurfaceGraph` links
every covered texel to its nearest texels on the asset's rest surface (in 3D, so across
seams) and runs a multi-source Dijkstra from the given texels: each texel gets the colour of
the given texel nearest *along the surface* and that geodesic distance. A few averaging
steps over the same graph then smooth the nearest fill's polygon edges along the surface
(towards the harmonic fill, the given texels held).

On 40 renders of the realistic engine (seed 2323, `bench texture-real`'s UV-cell hold-out,
scratch measurements 2026-12-24, L1 on the hidden cells): the UV nearest fill 21.17,
pull-push 22.03; along the surface, nearest 20.18 (5 ms a texture on this 2-core CPU), and
after SURFACE_SMOOTHING steps 18.40 (12 ms). The residual completer's surface branch
(`training.texture.completer`, `surface_fill`) takes it as its `surface_fill` input, on the
texture's layout or on the head's half-resolution one (a quarter of the texels).

Units: distances are in texel pitches (the median spacing of neighbouring texel centres on
the rest surface), so they read like the UV fill's texel distances.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

SURFACE_NEIGHBOURS = 8  # graph edges per texel (symmetrised): enough to span seams
# Averaging steps over the graph after the nearest fill (given texels held): they smooth the
# nearest fill's polygon edges along the surface. On 40 renders of seed 2323 (the UV-cell
# hold-out; scratch measurement, 2026-12-24): 0 steps 20.18 L1, 10 steps 18.74, 30 steps
# 18.23 (the exact harmonic fill, the limit, 18.85); 20 costs about 10 ms here.
SURFACE_SMOOTHING = 20
SURFACE_FILL_INPUT = "surface_fill"  # the ONNX input name of a completer's surface fill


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
        from scipy.sparse import csr_matrix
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
        conductance = conductance.multiply(1.0 / np.asarray(conductance.sum(1)).ravel()[:, None])
        self.average = conductance.tocsr().astype(np.float32)
        self.row_of = np.full(size * size, -1, np.int64)  # flat id -> graph row, -1 uncovered
        self.row_of[self.flat] = np.arange(m)

    @classmethod
    def of_asset(cls, asset, size: int) -> SurfaceGraph:
        """The graph of `asset`'s UV layout at T = `size`, on its rest template."""
        from handtex.lighting import UVSurface

        surface = UVSurface(asset.uvs, asset.faces_uv, asset.faces, size)
        return cls(surface.texel_points(asset.vertices), surface.flat, size)

    def nearest(self, index: np.ndarray, rgb: np.ndarray, smoothing: int = 0) -> np.ndarray:
        """(4, T, T) float32: each covered texel's nearest given texel along the surface, its
        colour and the geodesic distance to it in texel pitches; given texels: their own
        colour at 0. Texels off the layout, or every texel when no given one is covered: grey
        0.5 at distance T (`nearest_with_distance`'s "nothing given"). With `smoothing` > 0,
        the colours then take that many averaging steps over the graph, the given texels held
        at their own (a few Jacobi steps towards the harmonic fill, from the nearest one).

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
        if smoothing:
            for c in range(3):  # a vector at a time: scipy's fastest product here
                colour, given = out[c, self.flat], rgb[:, c]
                for _ in range(smoothing):
                    colour = self.average @ colour
                    colour[rows] = given
                out[c, ids] = colour[reached]
        return out.reshape(4, size, size)


def surface_fills(
    uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray, graph: SurfaceGraph
) -> np.ndarray:
    """(B, 4, T, T) `SurfaceGraph.nearest` of each row's valid samples' texel means, smoothed
    by SURFACE_SMOOTHING steps: uv (B, L, 2), rgb (B, L, 3), valid (B, L) bool; what the
    service feeds a completer's `surface_fill` input."""
    from handtex.texture_fill import texel_means

    return np.stack(
        [
            graph.nearest(*texel_means(u[v], c[v], graph.size), SURFACE_SMOOTHING)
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
