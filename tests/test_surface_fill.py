"""The nearest given texel along the surface (handtex.surface_fill) and the completer inputs
built from it (handtex.completer_inputs)."""

import numpy as np
import pytest

from handtex.completer_inputs import completer_feed, completer_input_names
from handtex.surface_fill import SURFACE_FILL_INPUT, SurfaceGraph, default_surface_graph


def _strip_graph():
    # A 4 x 4 layout whose first row is one strip on the surface, folded in UV: texel 0 and
    # texel 3 sit at the strip's two ends in UV but side by side on the surface (a seam).
    points = np.array([[0.0, 0, 0], [2, 0, 0], [3, 0, 0], [1, 0, 0]]) * 1e-3
    return SurfaceGraph(points, np.array([0, 1, 2, 3]), size=4, neighbours=2)


def test_the_nearest_texel_is_found_along_the_surface_not_across_the_uv_square():
    graph = _strip_graph()
    assert graph.pitch == pytest.approx(1e-3)
    red, blue = [1.0, 0, 0], [0, 0, 1.0]
    out = graph.nearest(np.array([0, 2]), np.array([red, blue]))
    assert out.shape == (4, 4, 4) and out.dtype == np.float32
    colour, dist = out[:3].reshape(3, -1).T, out[3].reshape(-1)
    # texel 3 is next to texel 0 in UV-far terms but 1 pitch from it on the surface
    np.testing.assert_allclose(colour[3], red)
    np.testing.assert_allclose(dist[3], 1.0, rtol=1e-6)
    # texel 1 is 1 pitch from texel 2 (blue) and 2 from texel 0 (red)
    np.testing.assert_allclose(colour[1], blue)
    np.testing.assert_allclose(dist[[0, 2]], 0.0, atol=1e-6)  # given texels: their own
    np.testing.assert_allclose(colour[[0, 2]], [red, blue])
    # texels off the layout: grey, at distance T
    np.testing.assert_allclose(colour[4:], 0.5)
    np.testing.assert_allclose(dist[4:], 4.0)


def test_nothing_given_or_nothing_on_the_layout_is_grey_and_far():
    graph = _strip_graph()
    for index in (np.array([], np.int64), np.array([9])):  # 9 is off the layout
        out = graph.nearest(index, np.ones((len(index), 3)))
        np.testing.assert_allclose(out[:3], 0.5)
        np.testing.assert_allclose(out[3], 4.0)


def test_the_asset_graph_reaches_the_whole_layout_from_one_texel():
    graph = default_surface_graph(224)
    assert graph.graph.shape[0] == len(graph.flat) > 10_000
    out = graph.nearest(graph.flat[:1], np.array([[0.2, 0.4, 0.6]]))
    reached = out[3].reshape(-1)[graph.flat] < 224
    assert reached.mean() > 0.99
    # the geodesic distance from one texel grows to the far end of the hand (tens of cm of
    # skin at about a millimetre a pitch), never below the straight line in UV would suggest
    assert out[3].reshape(-1)[graph.flat][reached].max() > 50


def test_the_completer_feed_builds_only_what_a_graph_declares():
    calls = []

    def surface():
        calls.append(1)
        return default_surface_graph(224)

    rng = np.random.default_rng(0)
    uv, rgb = rng.random((2, 40, 2)), rng.random((2, 40, 3))
    valid = np.ones((2, 40), bool)
    valid[1, 20:] = False
    plain = completer_feed(completer_input_names(False, None), uv, rgb, valid, 224, surface)
    assert list(plain) == ["uv", "rgb", "valid"] and not calls
    assert plain["uv"].dtype == np.float32 and plain["valid"].dtype == np.bool_
    names = completer_input_names(True, SURFACE_FILL_INPUT)
    assert names == ("uv", "rgb", "valid", "fill", SURFACE_FILL_INPUT)
    full = completer_feed(names, uv, rgb, valid, 224, surface)
    assert calls and full[SURFACE_FILL_INPUT].shape == (2, 4, 224, 224)
    # each row from its own valid samples: the padded row equals that row alone
    alone = completer_feed(names, uv[1:, :20], rgb[1:, :20], valid[1:, :20], 224, surface)
    np.testing.assert_array_equal(full[SURFACE_FILL_INPUT][1], alone[SURFACE_FILL_INPUT][0])
    np.testing.assert_array_equal(full["fill"][1], alone["fill"][0])


def test_smoothing_holds_the_given_texels_and_tends_to_the_harmonic_fill():
    # a path of five texels (uneven spacing, so no ties), given at both ends: the harmonic
    # fill with 1 / length conductances is linear in the length along the path, and
    # averaging steps from the nearest fill go towards it
    along = np.array([0.0, 1.0, 2.1, 3.3, 4.6])
    points = np.stack([along, 0 * along, 0 * along], 1) * 1e-3
    graph = SurfaceGraph(points, np.arange(5), size=4, neighbours=1)
    ends = np.array([[0.0, 0, 0], [1.0, 1, 1]])
    nearest = graph.nearest(np.array([0, 4]), ends)
    np.testing.assert_allclose(nearest[0].reshape(-1)[:5], [0, 0, 0, 1, 1])
    metres = nearest[3].reshape(-1)[:5] * graph.pitch
    np.testing.assert_allclose(metres, np.array([0, 1, 2.1, 1.3, 0]) * 1e-3, atol=1e-9)
    smooth = graph.nearest(np.array([0, 4]), ends, smoothing=500)[0].reshape(-1)[:5]
    np.testing.assert_allclose(smooth, along / along[-1], atol=1e-3)
    few = graph.nearest(np.array([0, 4]), ends, smoothing=2)[0].reshape(-1)[:5]
    assert np.abs(few - smooth).sum() < np.abs(nearest[0].reshape(-1)[:5] - smooth).sum()


def _path_graph(along):
    points = np.stack([along, 0 * along, 0 * along], 1) * 1e-3
    return SurfaceGraph(points, np.arange(len(along)), size=4, neighbours=1)


def test_the_extension_converges_to_the_least_bending_fill():
    # a path given at both ends by two texels each, sloping up then down: the harmonic fill
    # is flat between the ends; the fill of least bending (a cubic in the path's length)
    # continues both slopes, so it rises above the ends in the middle
    along = np.array([0.0, 1.0, 2.1, 3.3, 4.6, 5.8, 6.9, 8.0])
    graph = _path_graph(along)
    index = np.array([0, 1, 6, 7])
    grey = np.array([0.2, 0.3, 0.3, 0.2])[:, None].repeat(3, 1)
    smooth = graph.nearest(index, grey, smoothing=500)[0].reshape(-1)[:8]
    np.testing.assert_allclose(smooth[2:6], 0.3, atol=1e-3)  # flat: harmonic
    out = graph.nearest(index, grey, smoothing=500, extension=50)
    bent = out[0].reshape(-1)[:8]
    np.testing.assert_allclose(out[1].reshape(-1)[:8], bent)  # grey stays grey
    np.testing.assert_allclose(bent[index], grey[:, 0])  # the given texels are held
    assert bent[2:6].min() > 0.3 + 1e-3
    # the reference: minimise x^T A x over the hidden texels, A = `bending`, by a dense solve
    a = graph.bending.toarray()
    hidden = np.setdiff1d(np.arange(8), index)
    x = np.zeros(8)
    x[index] = grey[:, 0]
    x[hidden] = np.linalg.solve(a[np.ix_(hidden, hidden)], -a[np.ix_(hidden, index)] @ x[index])
    np.testing.assert_allclose(bent, x, atol=1e-5)
    # early steps move the hidden texels from the start towards it, never past the limit
    few = graph.nearest(index, grey, smoothing=500, extension=1)[0].reshape(-1)[:8]
    assert np.abs(few - x).sum() < np.abs(smooth - x).sum()


def test_the_extension_scales_colour_by_the_luminance_and_stays_in_range():
    along = np.array([0.0, 1.0, 2.1, 3.3, 4.6, 5.8, 6.9, 8.0])
    graph = _path_graph(along)
    index = np.array([0, 1, 6, 7])
    skin = np.array([[0.8, 0.5, 0.4], [0.95, 0.6, 0.5], [0.95, 0.6, 0.5], [0.8, 0.5, 0.4]])
    plain = graph.nearest(index, skin, smoothing=20)[:3].reshape(3, -1)[:, :8]
    out = graph.nearest(index, skin, smoothing=20, extension=50)[:3].reshape(3, -1)[:, :8]
    assert out.max() <= 1.0 and out.min() >= 0.0
    hidden = [2, 3, 4, 5]
    ratio = out[:, hidden] / plain[:, hidden]
    unclipped = out[:, hidden].max(0) < 1.0
    np.testing.assert_allclose(ratio[:, unclipped], ratio[:1, unclipped].repeat(3, 0), rtol=1e-5)
    # a graph none of whose texels is given is left grey; one wholly given is unchanged
    np.testing.assert_allclose(graph.nearest(np.array([9]), skin[:1], 20, 50)[:3], 0.5)
    everything = np.arange(8)
    colours = np.linspace(0.1, 0.9, 24).reshape(8, 3)
    np.testing.assert_allclose(
        graph.nearest(everything, colours, 20, 50)[:3].reshape(3, -1)[:, :8], colours.T, rtol=1e-6
    )


def test_a_graph_is_fed_the_surface_fill_steps_it_was_trained_on():
    import json

    from export.onnx_export import completer_metadata
    from handtex.completer_inputs import graph_surface_steps
    from handtex.surface_fill import (
        SURFACE_EXTENDED_INPUT,
        SURFACE_EXTENSION,
        SURFACE_SMOOTHING,
        SurfaceSteps,
    )
    from training.texture.completer import CompleterConfig, TextureCompleter

    # a graph exported before the steps were options: the defaults its input's name implies
    assert SurfaceSteps.of_graph(SURFACE_EXTENDED_INPUT) == SurfaceSteps(
        SURFACE_SMOOTHING, SURFACE_EXTENSION
    )
    old = {"handtex.completer_config": json.dumps({"surface_extend": True})}
    assert SurfaceSteps.of_graph(SURFACE_FILL_INPUT, old) == SurfaceSteps(SURFACE_SMOOTHING, 0)
    # a model trained on fewer steps names them in its exported metadata, and the graph's
    # declared inputs with that metadata give the model's own steps back
    for extend in (True, False):
        config = CompleterConfig(
            fill="nearest",
            surface_fill=4,
            surface_size=112,
            surface_extend=extend,
            surface_smoothing=5,
            surface_extension=30,
        )
        model = TextureCompleter(config)
        meta = completer_metadata(config)
        assert graph_surface_steps(model.input_names, meta) == model.surface_steps
        assert model.surface_steps == SurfaceSteps(5, 30 if extend else 0)
    assert graph_surface_steps(("uv", "rgb", "valid", "fill"), meta) is None
    assert TextureCompleter(CompleterConfig(fill="nearest")).surface_steps is None


def test_the_feed_makes_the_surface_fill_by_the_steps_given():
    from handtex.surface_fill import SURFACE_EXTENDED_INPUT, SurfaceSteps

    graph = default_surface_graph(112)
    rng = np.random.default_rng(4)
    uv, rgb = rng.random((1, 300, 2)), rng.random((1, 300, 3))
    valid = np.ones((1, 300), bool)
    names = completer_input_names(True, SURFACE_EXTENDED_INPUT)
    fills = {
        steps: completer_feed(names, uv, rgb, valid, 224, lambda: graph, steps)[
            SURFACE_EXTENDED_INPUT
        ]
        for steps in (None, SurfaceSteps(20, 50), SurfaceSteps(5, 30))
    }
    np.testing.assert_array_equal(fills[None], fills[SurfaceSteps(20, 50)])
    assert not np.array_equal(fills[SurfaceSteps(5, 30)], fills[None])
    from handtex.texture_fill import texel_means

    want = graph.nearest(*texel_means(uv[0], rgb[0], 112), 5, 30)
    np.testing.assert_array_equal(fills[SurfaceSteps(5, 30)][0], want)


def test_a_graph_naming_bad_steps_is_refused_with_a_reason():
    from handtex.surface_fill import SURFACE_EXTENDED_INPUT, SurfaceSteps

    for config in ("[1, 2]", "not json", '{"surface_smoothing": -1}', '{"surface_extension": 2.5}'):
        with pytest.raises(ValueError):
            SurfaceSteps.of_graph(SURFACE_EXTENDED_INPUT, {"handtex.completer_config": config})
