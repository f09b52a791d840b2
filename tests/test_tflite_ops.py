"""The converter ops the body networks (pose detector, pose landmarks, hand re-crop) need:
DENSIFY (sparse weights, folded), DEPTH_TO_SPACE and STRIDED_SLICE, each against numpy on a
tiny hand-made graph (and against LiteRT when it is installed), and what is still refused.

The whole networks' parity with their `.tflite` originals is tests/test_mediapipe_body_models.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_mediapipe_models import TinyTFLite

from handtex.assets import build_mediapipe as bm
from handtex.assets.tflite_onnx import UnsupportedTFLite, densify

pytest.importorskip("onnxruntime")


# -- DENSIFY: TFLite's sparse storage, expanded in numpy --------------------------------------


def _csr_last_axis(dense: np.ndarray) -> tuple[np.ndarray, list[tuple]]:
    """`dense` stored as TFLite stores the pose detector's 1x1 kernels: every axis dense but
    the last, which is CSR. Returns (values, dims)."""
    rows = dense.reshape(-1, dense.shape[-1])
    segments, indices, values = [0], [], []
    for row in rows:
        nz = np.flatnonzero(row)
        indices.extend(nz)
        values.extend(row[nz])
        segments.append(len(indices))
    dims = [("dense", d, None, None) for d in dense.shape[:-1]]
    dims.append(("csr", 0, np.array(segments), np.array(indices)))
    return np.array(values, dense.dtype), dims


def test_densify_csr_last_axis_matches_numpy():
    rng = np.random.default_rng(0)
    dense = rng.normal(size=(6, 1, 1, 10)).astype(np.float16)
    dense[rng.random(dense.shape) < 0.6] = 0
    dense[2] = 0  # an empty row: its segment is empty
    values, dims = _csr_last_axis(dense)
    out = densify(values, dense.shape, [0, 1, 2, 3], [], dims)
    assert out.dtype == np.float16
    np.testing.assert_array_equal(out, dense)


def test_densify_blocked_and_reordered():
    """A (4, 6) matrix in 1 x 2 blocks (block map [1]), CSR over block columns, each block
    stored dense: expanded dims (row, block column, column in block)."""
    rng = np.random.default_rng(1)
    dense = rng.normal(size=(4, 6)).astype(np.float32)
    blocks = dense.reshape(4, 3, 2)
    keep = rng.random((4, 3)) < 0.5
    blocks[~keep] = 0
    segments, indices, values = [0], [], []
    for r in range(4):
        for c in np.flatnonzero(keep[r]):
            indices.append(c)
            values.extend(blocks[r, c])
        segments.append(len(indices))
    dims = [
        ("dense", 4, None, None),
        ("csr", 0, np.array(segments), np.array(indices)),
        ("dense", 2, None, None),
    ]
    out = densify(np.array(values, np.float32), (4, 6), [0, 1, 2], [1], dims)
    np.testing.assert_array_equal(out, blocks.reshape(4, 6))
    # The same values traversed column-block first: a transposed storage order.
    t_segments, t_indices, t_values = [0], [], []
    for c in range(3):
        for r in np.flatnonzero(keep[:, c]):
            t_indices.append(r)
            t_values.extend(blocks[r, c])
        t_segments.append(len(t_indices))
    dims = [
        ("dense", 3, None, None),
        ("csr", 0, np.array(t_segments), np.array(t_indices)),
        ("dense", 2, None, None),
    ]
    out = densify(np.array(t_values, np.float32), (4, 6), [1, 0, 2], [1], dims)
    np.testing.assert_array_equal(out, blocks.reshape(4, 6))


def test_densify_refuses_a_count_mismatch():
    dense = np.eye(3, dtype=np.float32)
    values, dims = _csr_last_axis(dense)
    with pytest.raises(UnsupportedTFLite):
        densify(values[:-1], dense.shape, [0, 1], [], dims)


# -- DEPTH_TO_SPACE and STRIDED_SLICE on tiny graphs ---------------------------------------


def _convert_and_run(m: TinyTFLite, out: int, images: np.ndarray) -> np.ndarray:
    pytest.importorskip("tflite")
    pytest.importorskip("onnx")
    from handtex.assets.tflite_onnx import OutputSpec, convert_tflite

    data = m.finish([0], [out])
    shape = m.tensors[out][0]
    model = convert_tflite(data, [OutputSpec(f"t{out}", "y", ("B", *shape[1:]), "")])
    (ours,) = bm.onnx_session(model.SerializeToString()).run(None, {"image": images})
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError:
        return ours
    interp = Interpreter(model_content=data)
    interp.allocate_tensors()
    for i, image in enumerate(images):  # batch 1 graph: one image at a time
        interp.set_tensor(interp.get_input_details()[0]["index"], image[None] / np.float32(255))
        interp.invoke()
        ref = interp.get_tensor(interp.get_output_details()[0]["index"])
        np.testing.assert_allclose(ours[i : i + 1], ref, rtol=1e-5, atol=1e-5)
    return ours


def _depth_to_space_reference(x: np.ndarray, block: int) -> np.ndarray:
    """TF's DepthToSpace on NHWC: output (h * b + i, w * b + j, c) = input (h, w, (i * b + j)
    * C + c)."""
    n, h, w, c = x.shape
    out_c = c // (block * block)
    y = x.reshape(n, h, w, block, block, out_c).transpose(0, 1, 3, 2, 4, 5)
    return y.reshape(n, h * block, w * block, out_c)


def test_depth_to_space_matches_tf_rule():
    """After a 1x1 conv (so the input is in the converter's NCHW layout) and before a conv
    (so it is read back in it), as in the pose detector's decoder."""
    rng = np.random.default_rng(2)
    m = TinyTFLite()
    x = m.tensor([1, 3, 4, 3])
    w = m.const(rng.normal(size=(8, 1, 1, 3)))
    conv = m.op(
        "CONV_2D",
        [x, w, m.const(np.zeros(8))],
        [1, 3, 4, 8],
        "Conv2DOptions",
        Padding=1,
        StrideH=1,
        StrideW=1,
    )
    out = m.op("DEPTH_TO_SPACE", [conv], [1, 6, 8, 2], "DepthToSpaceOptions", BlockSize=2)
    images = rng.integers(0, 256, (3, 3, 4, 3), dtype=np.uint8)
    ours = _convert_and_run(m, out, images)
    weights = m.tensors[w][1].reshape(8, 3)
    expected = _depth_to_space_reference((images / np.float32(255)) @ weights.T, 2)
    np.testing.assert_allclose(ours, expected, rtol=1e-5, atol=1e-5)


def _strided_slice(m, x, out_shape, begin, end, strides, **masks) -> int:
    consts = [m.const(np.array(v)) for v in (begin, end, strides)]
    return m.op("STRIDED_SLICE", [x, *consts], out_shape, "StridedSliceOptions", **masks)


@pytest.mark.parametrize(
    ("begin", "end", "strides", "masks", "expected"),
    [
        # hand_recrop's channel_padding: the first half of the channels
        ([0, 0, 0, 0], [1, 5, 6, 4], [1, 1, 1, 1], {}, np.s_[:, :, :, :4]),
        # spatial steps, begin and end masks
        ([0, 1, 0, 2], [1, 5, 6, 8], [1, 2, 3, 1], {"BeginMask": 0b0100}, np.s_[:, 1::2, ::3, 2:]),
        ([0, 0, 0, 0], [1, -1, 4, 0], [1, 1, 1, 1], {"EndMask": 0b1000}, np.s_[:, :-1, :4, :]),
    ],
)
def test_strided_slice_matches_numpy(begin, end, strides, masks, expected):
    rng = np.random.default_rng(3)
    m = TinyTFLite()
    x = m.tensor([1, 5, 6, 8])
    reference = np.zeros((1, 5, 6, 8))[expected]
    out = _strided_slice(m, x, list(reference.shape), begin, end, strides, **masks)
    images = rng.integers(0, 256, (2, 5, 6, 8), dtype=np.uint8)
    ours = _convert_and_run(m, out, images)
    np.testing.assert_allclose(ours, (images / np.float32(255))[expected], rtol=1e-6)


def test_strided_slice_shrink_axis():
    rng = np.random.default_rng(4)
    m = TinyTFLite()
    x = m.tensor([1, 5, 6, 8])
    out = _strided_slice(m, x, [1, 6, 8], [0, 2, 0, 0], [1, 3, 6, 8], [1, 1, 1, 1])
    m.ops[-1][4]["ShrinkAxisMask"] = 0b0010  # row 2 only, the axis dropped
    images = rng.integers(0, 256, (2, 5, 6, 8), dtype=np.uint8)
    ours = _convert_and_run(m, out, images)
    np.testing.assert_allclose(ours, (images / np.float32(255))[:, 2], rtol=1e-6)


@pytest.mark.parametrize(
    ("begin", "end", "strides", "masks", "why"),
    [
        ([0, 0, 0, 0], [1, 5, 6, 8], [1, 1, 1, 1], {"EllipsisMask": 1}, "ellipsis"),
        ([0, 0, 0, 0], [1, 5, 6, 8], [1, -1, 1, 1], {}, "negative stride"),
        ([1, 0, 0, 0], [2, 5, 6, 8], [1, 1, 1, 1], {}, "batch axis"),
    ],
)
def test_strided_slice_refuses_what_it_cannot_map(begin, end, strides, masks, why):
    pytest.importorskip("tflite")
    pytest.importorskip("onnx")
    from handtex.assets.tflite_onnx import OutputSpec, convert_tflite

    m = TinyTFLite()
    x = m.tensor([1, 5, 6, 8])
    out = _strided_slice(m, x, [1, 5, 6, 8], begin, end, strides, **masks)
    data = m.finish([0], [out])
    with pytest.raises(UnsupportedTFLite, match="STRIDED_SLICE"):
        convert_tflite(data, [OutputSpec(f"t{out}", "y", ("B", 5, 6, 8), "")])


def test_an_unknown_op_is_still_refused_by_name():
    pytest.importorskip("tflite")
    pytest.importorskip("onnx")
    from handtex.assets.tflite_onnx import OutputSpec, convert_tflite

    m = TinyTFLite()
    x = m.tensor([1, 4, 4, 2])
    out = m.op("SPACE_TO_DEPTH", [x], [1, 2, 2, 8], "SpaceToDepthOptions", BlockSize=2)
    with pytest.raises(UnsupportedTFLite, match="SPACE_TO_DEPTH"):
        convert_tflite(m.finish([0], [out]), [OutputSpec(f"t{out}", "y", ("B", 2, 2, 8), "")])


def test_unused_outputs_are_pruned_and_must_be_named():
    """The pose landmark network's segmentation and heatmap branches are left out this way:
    the kept output is unchanged, the other branch's nodes and weights are gone, and a
    TFLite output neither mapped nor named unused is still an error."""
    pytest.importorskip("tflite")
    onnx = pytest.importorskip("onnx")
    from handtex.assets.tflite_onnx import OutputSpec, convert_tflite

    rng = np.random.default_rng(5)
    m = TinyTFLite()
    x = m.tensor([1, 4, 4, 3])
    kept = m.op("LOGISTIC", [x], [1, 4, 4, 3])
    w = m.const(rng.normal(size=(5, 1, 1, 3)))
    branch = m.op(
        "CONV_2D",
        [x, w, m.const(np.zeros(5))],
        [1, 4, 4, 5],
        "Conv2DOptions",
        Padding=1,
        StrideH=1,
        StrideW=1,
    )
    data = m.finish([0], [kept, branch])
    spec = [OutputSpec(f"t{kept}", "y", ("B", 4, 4, 3), "")]
    with pytest.raises(ValueError, match="unmapped"):
        convert_tflite(data, spec)
    with pytest.raises(ValueError, match="unknown"):
        convert_tflite(data, spec, unused_outputs=[f"t{branch}", "no_such_output"])
    full = convert_tflite(data, [*spec, OutputSpec(f"t{branch}", "z", ("B", 4, 4, 5), "")])
    pruned = convert_tflite(data, spec, unused_outputs=[f"t{branch}"])
    assert "Conv" in {n.op_type for n in full.graph.node}
    assert "Conv" not in {n.op_type for n in pruned.graph.node}
    assert len(pruned.graph.initializer) < len(full.graph.initializer)
    onnx.checker.check_model(pruned, full_check=True)
    images = rng.integers(0, 256, (2, 4, 4, 3), dtype=np.uint8)
    (a, _) = bm.onnx_session(full.SerializeToString()).run(None, {"image": images})
    (b,) = bm.onnx_session(pruned.SerializeToString()).run(None, {"image": images})
    np.testing.assert_array_equal(a, b)
