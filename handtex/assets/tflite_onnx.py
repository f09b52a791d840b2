"""Convert a float TFLite graph (MediaPipe's hand networks) into an ONNX graph.

The job: read a `.tflite` flatbuffer (through the `tflite` schema package), fold its
constants (fp16 or int8 weights behind DEQUANTIZE become fp32 initializers) and write the
same computation as ONNX opset 17 nodes, with a uint8 image input and outputs named by what
they are. Written for the op set of MediaPipe's `palm_detection_full` and
`hand_landmark_full` (CONV_2D, DEPTHWISE_CONV_2D, PRELU, ADD, MAX_POOL_2D, PAD,
RESIZE_BILINEAR, RESHAPE, CONCATENATION, MEAN, FULLY_CONNECTED, LOGISTIC, DEQUANTIZE) plus a
few trivial element-wise ones, and for Holistic's body networks (`pose_detection`,
`pose_landmark_full`, `hand_recrop`) DENSIFY (sparse constants, folded dense at conversion:
`densify`), DEPTH_TO_SPACE and STRIDED_SLICE (constant bounds); any other op is refused with
its name, never guessed. Converter version 2 still: the new ops change no graph it made
before (the palm and landmark graphs rebuild byte for byte).

Convention: TFLite is NHWC, ONNX convolutions are NCHW. The image `[B, H, W, 3]` uint8 RGB is
scaled to the model's float range and transposed to NCHW once; every 4D tensor then stays
NCHW, and the layout-sensitive ops are remapped explicitly (PAD paddings, CONCATENATION and
MEAN axes, PRELU/ADD constants) or see the tensor transposed back to NHWC first (RESHAPE,
FULLY_CONNECTED, graph outputs), so every non-4D tensor and every output has TFLite's
layout. PRELU and channel PADs are written as 1x1 convolutions and integer resizes with
constant scales, which onnxruntime's CPU provider keeps in its own blocked layout (NCHWc), as
it keeps the convolutions around them.
TF's SAME padding is written as explicit, possibly asymmetric pads (`same_padding`). The
batch is the symbolic dimension `B`: reshapes take it from their input (-1 or 0), so one
call runs several crops.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from handtex.onnx_format import ONNX_IR_VERSION, ONNX_OPSET

CONVERTER_NAME = "handtex.assets.tflite_onnx"
# 2: PReLU, channel padding and integer resizes written to stay in onnxruntime's NCHWc layout.
CONVERTER_VERSION = "2"
NHWC_TO_NCHW = (0, 3, 1, 2)
NCHW_TO_NHWC = (0, 2, 3, 1)
# An NHWC axis -> the same axis of the NCHW tensor.
NHWC_AXIS_IN_NCHW = (0, 2, 3, 1)

# TFLite TensorType -> numpy dtype (the ones a float model's constants use).
_TFLITE_DTYPES = {
    0: np.float32,
    1: np.float16,
    2: np.int32,
    3: np.uint8,
    4: np.int64,
    9: np.int8,
}


@dataclass(frozen=True)
class OutputSpec:
    """One graph output: which TFLite output it is and what the ONNX graph calls it.

    `shape` is the ONNX output's shape with the batch first as "B" (e.g. `("B", 21, 3)`); the
    TFLite tensor (batch 1) is reshaped to it, so its element count per batch item must match.
    """

    tflite_name: str
    name: str
    shape: tuple[int | str, ...]
    doc: str


def same_padding(in_size: int, kernel: int, stride: int, dilation: int = 1) -> tuple[int, int]:
    """TF's SAME padding along one axis: (before, after) in pixels.

    The output has ceil(in / stride) samples; the total padding is what that needs, and TF
    puts the odd pixel *after* (unlike a symmetric ONNX `auto_pad` guess on stride 2).
    """
    out = -(-in_size // stride)
    effective = (kernel - 1) * dilation + 1
    total = max((out - 1) * stride + effective - in_size, 0)
    return total // 2, total - total // 2


class UnsupportedTFLite(ValueError):
    """The graph uses an op, option or tensor type this converter does not handle."""


def densify(
    values: np.ndarray,
    shape: Sequence[int],
    traversal_order: Sequence[int],
    block_map: Sequence[int],
    dims: Sequence[tuple],
) -> np.ndarray:
    """TFLite's sparse tensor storage expanded to the dense array (what DENSIFY computes).

    TFLite stores a sparse tensor as its non-zero values in traversal order over the
    "expanded" dimensions (the tensor's n dimensions, then one per block of `block_map`:
    block k splits dimension `block_map[k]`), each traversed dimension either dense (every
    index) or CSR (`segments[p]` .. `segments[p + 1]` of `indices` under parent position
    p), as TFLite's `FormatConverter` reads it.

    Args:
        values: the stored values, in storage order.
        shape: the dense tensor's shape.
        traversal_order: expanded dimension of each traversed level.
        block_map: the tensor dimension each block dimension splits.
        dims: per level, (format "dense" or "csr", dense size, segments, indices).
    """
    n = len(shape)
    if sorted(traversal_order) != list(range(n + len(block_map))) or len(dims) != len(
        traversal_order
    ):
        raise UnsupportedTFLite(f"sparsity: traversal order {list(traversal_order)}")
    positions = np.zeros(1, np.int64)
    levels: list[np.ndarray] = []  # each level's index, one row per stored element so far
    for fmt, size, segments, indices in dims:
        if fmt == "dense":
            count = len(positions)
            positions = (positions[:, None] * size + np.arange(size)).reshape(-1)
            levels = [np.repeat(level, size) for level in levels]
            levels.append(np.tile(np.arange(size), count))
        else:
            starts, stops = segments[positions], segments[positions + 1]
            counts = stops - starts
            parent = np.repeat(np.arange(len(positions)), counts)
            first = np.repeat(np.cumsum(counts) - counts, counts)
            positions = starts[parent] + np.arange(int(counts.sum())) - first
            levels = [level[parent] for level in levels]
            levels.append(indices[positions])
    if len(positions) != len(values):
        raise UnsupportedTFLite(f"sparsity: {len(values)} values for {len(positions)} places")
    expanded = [None] * len(traversal_order)
    for level, dim in zip(levels, traversal_order, strict=True):
        expanded[dim] = level
    index = [expanded[d] for d in range(n)]
    for k, dim in enumerate(block_map):
        block = dims[list(traversal_order).index(n + k)][1]
        index[dim] = index[dim] * block + expanded[n + k]
    dense = np.zeros(tuple(shape), values.dtype)
    dense[tuple(index)] = values
    return dense


def _op_names() -> dict[int, str]:
    import tflite

    ops = tflite.BuiltinOperator
    return {v: k for k, v in vars(ops).items() if not k.startswith("_") and isinstance(v, int)}


class _Converter:
    """One conversion: the TFLite subgraph 0 walked in order, ONNX nodes appended."""

    def __init__(self, tflite_bytes: bytes, nchwc_friendly: bool = True):
        import tflite

        self.tfl = tflite
        self.buf = tflite_bytes
        self.model = tflite.Model.GetRootAsModel(tflite_bytes, 0)
        if self.model.SubgraphsLength() != 1:
            raise UnsupportedTFLite("only single-subgraph models are supported")
        self.g = self.model.Subgraphs(0)
        self.op_names = _op_names()
        self.nodes: list = []
        self.initializers: list = []
        self.consts: dict[int, np.ndarray] = {}  # tensor index -> folded value
        self.onnx_name: dict[int, str] = {}  # tensor index -> ONNX value name
        self.layout: dict[int, str] = {}  # tensor index -> "NCHW" or "NHWC" (TFLite's)
        self._cache: dict[tuple, str] = {}
        self._counter = 0
        self.nchwc_friendly = nchwc_friendly

    # -- tensors -------------------------------------------------------------------------
    def shape(self, t: int) -> list[int]:
        tensor = self.g.Tensors(t)
        return [int(d) for d in tensor.ShapeAsNumpy()] if tensor.ShapeLength() else []

    def tensor_name(self, t: int) -> str:
        return self.g.Tensors(t).Name().decode()

    def buffer_value(self, t: int) -> np.ndarray | None:
        """The constant data stored for tensor t, or None when it is computed."""
        tensor = self.g.Tensors(t)
        buffer = self.model.Buffers(tensor.Buffer())
        if buffer.DataLength():
            raw = buffer.DataAsNumpy().tobytes()
        elif buffer.Offset() > 1:  # large models keep data after the flatbuffer
            raw = self.buf[buffer.Offset() : buffer.Offset() + buffer.Size()]
        else:
            return None
        if tensor.Type() not in _TFLITE_DTYPES:
            raise UnsupportedTFLite(f"tensor {self.tensor_name(t)!r}: type {tensor.Type()}")
        values = np.frombuffer(raw, dtype=_TFLITE_DTYPES[tensor.Type()])
        sparsity = tensor.Sparsity()
        if sparsity is not None:  # stored sparse (the weights a DENSIFY op expands)
            return densify(values, self.shape(t), *self.sparsity_format(sparsity))
        return values.reshape(self.shape(t))

    def sparsity_format(self, sparsity) -> tuple[list[int], list[int], list[tuple]]:
        """A tensor's `SparsityParameters` as `densify`'s arguments (after values and
        shape): traversal order, block map, and one (format, dense size, segments, indices)
        per traversed dimension."""
        tfl = self.tfl
        vectors = {
            tfl.SparseIndexVector.Int32Vector: tfl.Int32Vector,
            tfl.SparseIndexVector.Uint16Vector: tfl.Uint16Vector,
            tfl.SparseIndexVector.Uint8Vector: tfl.Uint8Vector,
        }

        def index_vector(kind: int, table) -> np.ndarray | None:
            if kind == tfl.SparseIndexVector.NONE or table is None:
                return None
            if kind not in vectors:
                raise UnsupportedTFLite(f"sparse index vector type {kind}")
            vector = vectors[kind]()
            vector.Init(table.Bytes, table.Pos)
            return np.asarray(vector.ValuesAsNumpy(), dtype=np.int64).reshape(-1)

        order = [int(d) for d in sparsity.TraversalOrderAsNumpy()]
        blocks = [int(d) for d in sparsity.BlockMapAsNumpy()] if sparsity.BlockMapLength() else []
        dims = []
        for i in range(sparsity.DimMetadataLength()):
            meta = sparsity.DimMetadata(i)
            if meta.Format() not in (tfl.DimensionType.DENSE, tfl.DimensionType.SPARSE_CSR):
                raise UnsupportedTFLite(f"sparse dimension format {meta.Format()}")
            sparse = meta.Format() == tfl.DimensionType.SPARSE_CSR
            dims.append(
                (
                    "csr" if sparse else "dense",
                    int(meta.DenseSize()),
                    index_vector(meta.ArraySegmentsType(), meta.ArraySegments())
                    if sparse
                    else None,
                    index_vector(meta.ArrayIndicesType(), meta.ArrayIndices()) if sparse else None,
                )
            )
        return order, blocks, dims

    def const(self, t: int) -> np.ndarray | None:
        if t in self.consts:
            return self.consts[t]
        return self.buffer_value(t)

    def fresh(self, prefix: str) -> str:
        self._counter += 1
        return f"{prefix}_{self._counter}"

    def add_initializer(self, value: np.ndarray, prefix: str = "c") -> str:
        from onnx import numpy_helper

        name = self.fresh(prefix)
        self.initializers.append(numpy_helper.from_array(np.ascontiguousarray(value), name))
        return name

    def const_input(self, t: int, transform: str = "", fn=None) -> str:
        """An initializer for constant tensor t (optionally transformed, cached per form)."""
        key = (t, transform)
        if key not in self._cache:
            value = self.const(t)
            if value is None:
                raise UnsupportedTFLite(f"{self.tensor_name(t)!r} must be a constant here")
            value = fn(value) if fn is not None else value
            if value.dtype in (np.float16, np.float64):
                value = value.astype(np.float32)
            self._cache[key] = self.add_initializer(value, f"w{t}")
        return self._cache[key]

    def scalar(self, value: float) -> str:
        """A float32 scalar initializer, one per value."""
        key = ("scalar", float(value))
        if key not in self._cache:
            self._cache[key] = self.add_initializer(np.float32(value), "k")
        return self._cache[key]

    def node(self, op_type: str, inputs: Sequence[str], output: str | None = None, **attrs) -> str:
        from onnx import helper

        output = output or self.fresh(op_type.lower())
        self.nodes.append(
            helper.make_node(op_type, list(inputs), [output], name=self.fresh(op_type), **attrs)
        )
        return output

    def value(self, t: int, layout: str) -> str:
        """ONNX name of computed tensor t in the asked layout ("NCHW" applies to 4D only)."""
        if t not in self.onnx_name:
            if self.const(t) is not None:
                raise UnsupportedTFLite(
                    f"constant {self.tensor_name(t)!r} used as an activation is not supported"
                )
            raise UnsupportedTFLite(f"tensor {self.tensor_name(t)!r} is used before it is made")
        have = self.layout[t]
        if have == layout or len(self.shape(t)) != 4:
            return self.onnx_name[t]
        key = (t, layout)
        if key not in self._cache:
            perm = NHWC_TO_NCHW if layout == "NCHW" else NCHW_TO_NHWC
            self._cache[key] = self.node("Transpose", [self.onnx_name[t]], perm=list(perm))
        return self._cache[key]

    def produce(self, t: int, name: str, layout: str) -> None:
        self.onnx_name[t] = name
        self.layout[t] = layout if len(self.shape(t)) == 4 else "NHWC"

    def aligned_const(self, t: int, rank_of_other: int, other_layout: str) -> str:
        """A constant operand broadcast against an activation, moved into its layout.

        NumPy broadcasting aligns trailing axes, so the constant is first padded on the left
        to the activation's rank; an NHWC 4D shape is then transposed like the activation.
        """
        value = self.const(t)
        if value is None:
            raise UnsupportedTFLite(f"{self.tensor_name(t)!r} must be a constant here")
        if rank_of_other == 4 and other_layout == "NCHW":

            def to_nchw(v: np.ndarray) -> np.ndarray:
                v = v.reshape((1,) * (4 - v.ndim) + v.shape)
                return v.transpose(NHWC_TO_NCHW)

            return self.const_input(t, "nchw", to_nchw)
        return self.const_input(t)

    # -- activations ---------------------------------------------------------------------
    def fused(self, name: str, activation: int) -> str:
        """Apply a TFLite fused activation (ActivationFunctionType) to an ONNX value."""
        if activation == 0:  # NONE
            return name
        if activation == 1:  # RELU
            return self.node("Relu", [name])
        if activation in (2, 3):  # RELU_N1_TO_1, RELU6
            lo, hi = (-1.0, 1.0) if activation == 2 else (0.0, 6.0)
            return self.node("Clip", [name, self.scalar(lo), self.scalar(hi)])
        if activation == 4:  # TANH
            return self.node("Tanh", [name])
        raise UnsupportedTFLite(f"fused activation {activation}")

    # -- ops -----------------------------------------------------------------------------
    def options(self, op, cls_name: str):
        table = op.BuiltinOptions()
        if table is None:
            return None
        opts = getattr(self.tfl, cls_name)()
        opts.Init(table.Bytes, table.Pos)
        return opts

    def spatial_pads(self, in_shape_nhwc, kernel, strides, dilations, padding) -> list[int]:
        """ONNX `pads` [top, left, bottom, right] for TFLite's SAME (0) or VALID (1)."""
        if padding == self.tfl.Padding.VALID:
            return [0, 0, 0, 0]
        top, bottom = same_padding(in_shape_nhwc[1], kernel[0], strides[0], dilations[0])
        left, right = same_padding(in_shape_nhwc[2], kernel[1], strides[1], dilations[1])
        return [top, left, bottom, right]

    def convert_conv(self, op, depthwise: bool) -> None:
        x, w, *rest = (int(i) for i in op.InputsAsNumpy())
        bias = rest[0] if rest and rest[0] >= 0 else None
        o = self.options(op, "DepthwiseConv2DOptions" if depthwise else "Conv2DOptions")
        strides = [o.StrideH(), o.StrideW()]
        dilations = [o.DilationHFactor(), o.DilationWFactor()]
        w_shape = self.shape(w)
        kernel = w_shape[1:3]
        if depthwise:
            # [1, KH, KW, C*M] -> [C*M, 1, KH, KW], one group per input channel: TFLite's
            # output channel c*M + m reads input channel c, as ONNX's grouped conv does.
            weights = self.const_input(w, "oihw", lambda v: v.transpose(3, 0, 1, 2))
            group = self.shape(x)[3]
        else:
            weights = self.const_input(w, "oihw", lambda v: v.transpose(0, 3, 1, 2))
            group = 1
        inputs = [self.value(x, "NCHW"), weights]
        if bias is not None:
            inputs.append(self.const_input(bias))
        out = self.node(
            "Conv",
            inputs,
            kernel_shape=kernel,
            strides=strides,
            dilations=dilations,
            pads=self.spatial_pads(self.shape(x), kernel, strides, dilations, o.Padding()),
            group=group,
        )
        self.finish(op, self.fused(out, o.FusedActivationFunction()), "NCHW")

    def convert_pool(self, op, onnx_op: str) -> None:
        x = int(op.Inputs(0))
        o = self.options(op, "Pool2DOptions")
        kernel = [o.FilterHeight(), o.FilterWidth()]
        strides = [o.StrideH(), o.StrideW()]
        attrs = {}
        if onnx_op == "AveragePool":
            attrs["count_include_pad"] = 0  # TF averages over the valid pixels only
        out = self.node(
            onnx_op,
            [self.value(x, "NCHW")],
            kernel_shape=kernel,
            strides=strides,
            pads=self.spatial_pads(self.shape(x), kernel, strides, [1, 1], o.Padding()),
            **attrs,
        )
        self.finish(op, self.fused(out, o.FusedActivationFunction()), "NCHW")

    def convert_binary(self, op, onnx_op: str, options: str) -> None:
        a, b = (int(i) for i in op.InputsAsNumpy())
        names, layout = [], "NCHW"
        activations = [t for t in (a, b) if self.const(t) is None]
        if not activations:
            raise UnsupportedTFLite(f"{onnx_op} of two constants is not folded")
        rank = max(len(self.shape(t)) for t in activations)
        if any(len(self.shape(t)) != rank for t in activations):
            # mixed-rank activations would need their own layout rule; none in our graphs
            raise UnsupportedTFLite(f"{onnx_op} of activations of different ranks")
        for t in (a, b):
            if self.const(t) is None:
                names.append(self.value(t, layout))
            else:
                names.append(self.aligned_const(t, rank, layout))
        o = self.options(op, options)
        act = o.FusedActivationFunction() if o is not None else 0
        self.finish(op, self.fused(self.node(onnx_op, names), act), layout)

    def convert_prelu(self, op) -> None:
        x, alpha = (int(i) for i in op.InputsAsNumpy())
        x_name = self.value(x, "NCHW")
        per_channel = self.per_channel(alpha, x)
        if self.nchwc_friendly and per_channel is not None:
            # prelu(x) = x + (1 - slope) * relu(-x), written as two 1x1 depthwise convolutions
            # (weights -1, then 1 - slope) and an Add: onnxruntime's CPU provider keeps all
            # three in its blocked NCHWc layout (the Relu and the Add fuse into the convs),
            # where the Relu/Neg/Mul/Sub form below made it convert the tensor out of NCHWc
            # and back around every PReLU (74 reorder nodes in the palm detector; 4 now).
            # Exact for x >= 0; for x < 0 float rounding only (bench/results/networks.md).
            channels = len(per_channel)
            negate = self.add_initializer(np.full((channels, 1, 1, 1), -1.0, np.float32), "neg")
            gain = self.add_initializer(
                (1.0 - per_channel).reshape(channels, 1, 1, 1).astype(np.float32), "prelu"
            )
            conv = {"kernel_shape": [1, 1], "group": channels}
            negative = self.node("Relu", [self.node("Conv", [x_name, negate], **conv)])
            out = self.node("Add", [self.node("Conv", [negative, gain], **conv), x_name])
            self.finish(op, out, "NCHW")
            return
        slope = self.aligned_const(alpha, len(self.shape(x)), "NCHW")
        # relu(x) - slope * relu(-x): bit-identical to PRelu (negation is exact, one of the two
        # terms is 0), and on onnxruntime's CPU provider much faster: its PRelu with a
        # per-channel slope was 40 % of the palm detector's time.
        positive = self.node("Relu", [x_name])
        negative = self.node("Relu", [self.node("Neg", [x_name])])
        out = self.node("Sub", [positive, self.node("Mul", [negative, slope])])
        self.finish(op, out, "NCHW")

    def per_channel(self, const: int, x: int) -> np.ndarray | None:
        """A constant that varies only along the channels of 4D NHWC activation x, as its
        (C,) vector; None for any other shape (or when x is not 4D)."""
        value = self.const(const)
        shape = self.shape(x)
        if value is None or len(shape) != 4 or value.ndim > 4:
            return None
        full = value.reshape((1,) * (4 - value.ndim) + value.shape)
        if full.shape[:3] != (1, 1, 1) or full.shape[3] not in (1, shape[3]):
            return None
        return np.broadcast_to(full.reshape(-1), (shape[3],)).astype(np.float64)

    def convert_pad(self, op) -> None:
        x, paddings = (int(i) for i in op.InputsAsNumpy()[:2])
        pads = np.asarray(self.const(paddings), dtype=np.int64)  # [rank, 2] NHWC order
        if (
            self.nchwc_friendly
            and len(self.shape(x)) == 4
            and not pads[:3].any()
            and (pads[3] >= 0).all()
        ):
            # Zero channels added to a residual (the palm detector's downsampling blocks):
            # a 1x1 convolution with identity weights between zero rows gives the same
            # tensor exactly (x * 1 plus zeros), and onnxruntime keeps it in NCHWc, where a Pad
            # node has it convert the tensor out of that layout and back.
            before, after = (int(p) for p in pads[3])
            channels = self.shape(x)[3]
            weights = np.zeros((before + channels + after, channels, 1, 1), np.float32)
            weights[before + np.arange(channels), np.arange(channels)] = 1.0
            w = self.add_initializer(weights, "padw")
            out = self.node("Conv", [self.value(x, "NCHW"), w], kernel_shape=[1, 1])
            self.finish(op, out, "NCHW")
            return
        if len(self.shape(x)) == 4:
            pads = pads[list(NHWC_TO_NCHW)]
        pads_name = self.add_initializer(np.concatenate([pads[:, 0], pads[:, 1]]), "pads")
        self.finish(op, self.node("Pad", [self.value(x, "NCHW"), pads_name]), "NCHW")

    def convert_resize_bilinear(self, op) -> None:
        x, size = (int(i) for i in op.InputsAsNumpy())
        o = self.options(op, "ResizeBilinearOptions")
        if o.AlignCorners():
            mode = "align_corners"
        elif o.HalfPixelCenters():
            # TF's half-pixel bilinear clamps source coordinates below 0 to 0, as
            # onnxruntime's linear Resize does; the parity tests pin it.
            mode = "half_pixel"
        else:
            mode = "asymmetric"
        x_name = self.value(x, "NCHW")
        in_hw = np.asarray(self.shape(x)[1:3], dtype=np.int64)
        out_hw = np.asarray(self.const(size), dtype=np.int64)
        if self.nchwc_friendly and (out_hw % in_hw == 0).all():
            # An integer zoom as constant scales: the same sampling grid as the sizes below
            # (out = in * scale exactly), and onnxruntime runs a Resize with constant scales
            # in NCHWc (its Upsample), where sizes computed from Shape keep it in NCHW.
            scales = np.concatenate([[1.0, 1.0], out_hw // in_hw]).astype(np.float32)
            inputs = [x_name, "", self.add_initializer(scales, "scales")]
        else:
            # sizes = [B, C] of the input + the constant [H, W]: the batch stays symbolic.
            shape = self.node("Shape", [x_name], end=2)
            hw = self.add_initializer(out_hw, "hw")
            inputs = [x_name, "", "", self.node("Concat", [shape, hw], axis=0)]
        out = self.node(
            "Resize",
            inputs,
            mode="linear",
            coordinate_transformation_mode=mode,
        )
        self.finish(op, out, "NCHW")

    def convert_reshape(self, op) -> None:
        inputs = [int(i) for i in op.InputsAsNumpy()]
        x = inputs[0]
        if len(inputs) > 1 and inputs[1] >= 0 and self.const(inputs[1]) is not None:
            new_shape = [int(d) for d in self.const(inputs[1])]
        else:
            new_shape = [int(d) for d in self.options(op, "ReshapeOptions").NewShapeAsNumpy()]
        in_shape = self.shape(x)
        if not in_shape or in_shape[0] != 1 or new_shape[0] not in (1, -1):
            # the batch rule below needs the batch leading on both sides
            raise UnsupportedTFLite(f"RESHAPE {in_shape} -> {new_shape}: batch not leading")
        new_shape[0] = 0  # ONNX 0: copy the input's (symbolic) batch
        if -1 not in new_shape[1:] and 0 in new_shape[1:]:
            raise UnsupportedTFLite("RESHAPE with a zero-sized dimension")
        shape_name = self.add_initializer(np.asarray(new_shape, dtype=np.int64), "shape")
        # The element order a reshape sees is TFLite's, so the input goes back to NHWC first.
        self.finish(op, self.node("Reshape", [self.value(x, "NHWC"), shape_name]), "NHWC")

    def convert_concat(self, op) -> None:
        inputs = [int(i) for i in op.InputsAsNumpy()]
        o = self.options(op, "ConcatenationOptions")
        rank = len(self.shape(inputs[0]))
        axis = o.Axis() % rank
        all_nchw = rank == 4 and all(
            self.const(t) is None and self.layout[t] == "NCHW" for t in inputs
        )
        layout = "NCHW" if all_nchw else "NHWC"
        if layout == "NCHW":
            axis = NHWC_AXIS_IN_NCHW[axis]
        names = [
            self.value(t, layout) if self.const(t) is None else self.const_input(t) for t in inputs
        ]
        out = self.node("Concat", names, axis=axis)
        self.finish(op, self.fused(out, o.FusedActivationFunction()), layout)

    def convert_mean(self, op) -> None:
        x, axes_t = (int(i) for i in op.InputsAsNumpy())
        keep = bool(self.options(op, "ReducerOptions").KeepDims())
        rank = len(self.shape(x))
        axes = sorted({int(a) % rank for a in np.atleast_1d(self.const(axes_t))})
        kept = [a for a in range(rank) if a not in axes]
        # Reducing the NCHW tensor gives TFLite's result when it stays 4D (keepdims) or when
        # the axes it keeps come in the same order in both layouts (e.g. a global pool,
        # [B, H, W, C] -> [B, C]); otherwise reduce the NHWC tensor.
        if (
            rank == 4
            and self.layout[x] == "NCHW"
            and (keep or kept == sorted(kept, key=lambda a: NHWC_AXIS_IN_NCHW[a]))
        ):
            x_name, layout = self.value(x, "NCHW"), "NCHW"
            axes = [NHWC_AXIS_IN_NCHW[a] for a in axes]
        else:
            x_name, layout = self.value(x, "NHWC"), "NHWC"
        out = self.node("ReduceMean", [x_name], axes=sorted(axes), keepdims=int(keep))
        self.finish(op, out, layout)

    def convert_fully_connected(self, op) -> None:
        x, w, *rest = (int(i) for i in op.InputsAsNumpy())
        bias = rest[0] if rest and rest[0] >= 0 else None
        o = self.options(op, "FullyConnectedOptions")
        if o.WeightsFormat() != 0:
            raise UnsupportedTFLite("FULLY_CONNECTED with shuffled weights")
        x_name = self.value(x, "NHWC")
        in_features = self.shape(w)[1]
        if len(self.shape(x)) != 2:
            if o.KeepNumDims():
                raise UnsupportedTFLite("FULLY_CONNECTED keep_num_dims on a rank > 2 input")
            flat = self.add_initializer(np.asarray([-1, in_features], dtype=np.int64), "shape")
            x_name = self.node("Reshape", [x_name, flat])
        inputs = [x_name, self.const_input(w)]
        if bias is not None:
            inputs.append(self.const_input(bias))
        out = self.node("Gemm", inputs, transB=1)  # y = x W^T + b, W is [out, in]
        self.finish(op, self.fused(out, o.FusedActivationFunction()), "NHWC")

    def convert_unary(self, op, onnx_op: str) -> None:
        x = int(op.Inputs(0))
        layout = self.layout[x]
        self.finish(op, self.node(onnx_op, [self.value(x, layout)]), layout)

    def convert_relu6(self, op) -> None:
        x = int(op.Inputs(0))
        layout = self.layout[x]
        self.finish(op, self.fused(self.value(x, layout), 3), layout)

    def fold_dequantize(self, op) -> None:
        """DEQUANTIZE of a constant becomes a float32 constant (no node)."""
        src, dst = int(op.Inputs(0)), int(op.Outputs(0))
        value = self.const(src)  # stored, or folded (a DENSIFY's output)
        if value is None:
            raise UnsupportedTFLite("DEQUANTIZE of an activation (a quantized model)")
        if value.dtype == np.float16:
            self.consts[dst] = value.astype(np.float32)
            return
        q = self.g.Tensors(src).Quantization()
        scale, zero = q.ScaleAsNumpy(), q.ZeroPointAsNumpy()
        axis = q.QuantizedDimension()
        bshape = [1] * value.ndim
        if np.size(scale) > 1:
            bshape[axis] = -1
        self.consts[dst] = (
            (value.astype(np.float32) - np.reshape(zero, bshape)) * np.reshape(scale, bshape)
        ).astype(np.float32)

    def fold_densify(self, op) -> None:
        """DENSIFY of a sparse constant becomes its dense constant (no node); `buffer_value`
        expands the sparse storage (`densify`)."""
        src, dst = int(op.Inputs(0)), int(op.Outputs(0))
        if self.g.Tensors(src).Sparsity() is None or self.const(src) is None:
            raise UnsupportedTFLite("DENSIFY of a tensor that is not a sparse constant")
        value = self.const(src)
        if list(value.shape) != self.shape(dst):
            raise UnsupportedTFLite(f"DENSIFY {list(value.shape)} -> {self.shape(dst)}")
        self.consts[dst] = value

    def convert_depth_to_space(self, op) -> None:
        # TF's DepthToSpace reads input channel (i * block + j) * C_out + c for output pixel
        # (h * block + i, w * block + j), channel c: ONNX's DCR mode on the NCHW tensor.
        x = int(op.Inputs(0))
        block = self.options(op, "DepthToSpaceOptions").BlockSize()
        if len(self.shape(x)) != 4 or block < 1:
            raise UnsupportedTFLite(f"DEPTH_TO_SPACE of {self.shape(x)}, block {block}")
        out = self.node("DepthToSpace", [self.value(x, "NCHW")], blocksize=block, mode="DCR")
        self.finish(op, out, "NCHW")

    def convert_strided_slice(self, op) -> None:
        """STRIDED_SLICE with constant begin, end and positive strides: an ONNX Slice (and a
        Squeeze for shrunk axes). Ellipsis, new axes, `offset` and slicing the batch are
        refused."""
        x, *bounds = (int(i) for i in op.InputsAsNumpy())
        values = [self.const(t) for t in bounds]
        if len(values) != 3 or any(v is None for v in values):
            raise UnsupportedTFLite("STRIDED_SLICE with computed begin, end or strides")
        begin, end, strides = (np.asarray(v, dtype=np.int64).reshape(-1) for v in values)
        o = self.options(op, "StridedSliceOptions")
        if o.EllipsisMask() or o.NewAxisMask() or o.Offset():
            raise UnsupportedTFLite("STRIDED_SLICE with an ellipsis, new axes or offset")
        shape = self.shape(x)
        rank = len(shape)
        if not len(begin) == len(end) == len(strides) == rank:
            raise UnsupportedTFLite(f"STRIDED_SLICE of {shape} with {len(begin)} bounds")
        slices = []  # (axis, start, stop, step) of each axis that is cut
        shrink = []
        for axis in range(rank):
            step = int(strides[axis])
            if step <= 0:
                raise UnsupportedTFLite("STRIDED_SLICE with a zero or negative stride")
            lo = None if o.BeginMask() >> axis & 1 else int(begin[axis])
            hi = None if o.EndMask() >> axis & 1 else int(end[axis])
            if o.ShrinkAxisMask() >> axis & 1:
                lo = int(begin[axis]) % shape[axis]  # one index, the axis dropped after
                hi, step = lo + 1, 1
                shrink.append(axis)
            start, stop, step = slice(lo, hi, step).indices(shape[axis])
            if (start, stop, step) == (0, shape[axis], 1):
                continue
            if axis == 0:
                raise UnsupportedTFLite("STRIDED_SLICE of the batch axis")
            slices.append((axis, start, stop, step))
        layout = "NCHW" if rank == 4 and not shrink and self.layout[x] == "NCHW" else "NHWC"
        name = self.value(x, layout)
        if slices:
            axes = [NHWC_AXIS_IN_NCHW[a] if layout == "NCHW" else a for a, *_ in slices]
            ints = lambda v: self.add_initializer(np.asarray(v, dtype=np.int64), "slice")  # noqa: E731
            name = self.node(
                "Slice",
                [
                    name,
                    ints([s[1] for s in slices]),
                    ints([s[2] for s in slices]),
                    ints(axes),
                    ints([s[3] for s in slices]),
                ],
            )
        if shrink:
            name = self.node("Squeeze", [name, self.add_initializer(np.asarray(shrink), "axes")])
        if not slices and not shrink:
            name = self.node("Identity", [name])
        self.finish(op, name, layout)

    def finish(self, op, name: str, layout: str) -> None:
        self.produce(int(op.Outputs(0)), name, layout)

    def convert_op(self, op) -> None:
        code = self.model.OperatorCodes(op.OpcodeIndex())
        # Schema 3 moved builtin codes past 127 into `builtin_code`; older files only fill
        # `deprecated_builtin_code`. The larger of the two is the real one in both cases.
        name = self.op_names.get(max(code.BuiltinCode(), code.DeprecatedBuiltinCode()), "?")
        if op.OutputsLength() != 1:
            raise UnsupportedTFLite(f"{name} with {op.OutputsLength()} outputs")
        handlers = {
            "DEQUANTIZE": self.fold_dequantize,
            "DENSIFY": self.fold_densify,
            "DEPTH_TO_SPACE": self.convert_depth_to_space,
            "STRIDED_SLICE": self.convert_strided_slice,
            "CONV_2D": lambda o: self.convert_conv(o, depthwise=False),
            "DEPTHWISE_CONV_2D": lambda o: self.convert_conv(o, depthwise=True),
            "MAX_POOL_2D": lambda o: self.convert_pool(o, "MaxPool"),
            "AVERAGE_POOL_2D": lambda o: self.convert_pool(o, "AveragePool"),
            "ADD": lambda o: self.convert_binary(o, "Add", "AddOptions"),
            "MUL": lambda o: self.convert_binary(o, "Mul", "MulOptions"),
            "PRELU": self.convert_prelu,
            "PAD": self.convert_pad,
            "RESIZE_BILINEAR": self.convert_resize_bilinear,
            "RESHAPE": self.convert_reshape,
            "CONCATENATION": self.convert_concat,
            "MEAN": self.convert_mean,
            "FULLY_CONNECTED": self.convert_fully_connected,
            "LOGISTIC": lambda o: self.convert_unary(o, "Sigmoid"),
            "TANH": lambda o: self.convert_unary(o, "Tanh"),
            "RELU": lambda o: self.convert_unary(o, "Relu"),
            "RELU6": self.convert_relu6,
        }
        if name not in handlers:
            raise UnsupportedTFLite(f"TFLite op {name} is not supported by {CONVERTER_NAME}")
        out = int(op.Outputs(0))
        if name not in ("DEQUANTIZE", "DENSIFY") and self.g.Tensors(out).Type() != 0:
            raise UnsupportedTFLite(f"{name} output {self.tensor_name(out)!r} is not float32")
        handlers[name](op)


TensorList = list[tuple[str, list[int]]]


def _prune(nodes: list, initializers: list, outputs: Sequence[OutputSpec]) -> tuple[list, list]:
    """The nodes (in order) and initializers the graph outputs need, walking back from them."""
    needed = {spec.name for spec in outputs}
    kept = []
    for node in reversed(nodes):
        if any(name in needed for name in node.output):
            kept.append(node)
            needed.update(name for name in node.input if name)
    return kept[::-1], [t for t in initializers if t.name in needed]


def tflite_io(tflite_bytes: bytes) -> tuple[TensorList, TensorList]:
    """The (name, shape) of a TFLite model's inputs and outputs, in the model's order."""
    conv = _Converter(tflite_bytes)
    ins = [(conv.tensor_name(int(t)), conv.shape(int(t))) for t in conv.g.InputsAsNumpy()]
    outs = [(conv.tensor_name(int(t)), conv.shape(int(t))) for t in conv.g.OutputsAsNumpy()]
    return ins, outs


def convert_tflite(
    tflite_bytes: bytes,
    outputs: Sequence[OutputSpec],
    *,
    input_name: str = "image",
    input_range: tuple[float, float] = (0.0, 1.0),
    graph_name: str = "converted",
    metadata: dict[str, str] | None = None,
    nchwc_friendly: bool = True,
    unused_outputs: Sequence[str] = (),
):
    """Convert a float TFLite image model to an `onnx.ModelProto` with a uint8 input.

    Args:
        tflite_bytes: the `.tflite` file's contents; one float32 input [1, H, W, C] NHWC.
        outputs: one `OutputSpec` per TFLite output (all of them, any order: the ONNX graph
            lists them in this order).
        input_name: the ONNX input, uint8 [B, H, W, C] (RGB for MediaPipe's models).
        input_range: the float range the model expects: pixel p becomes
            lo + p * (hi - lo) / 255, as MediaPipe's ImageToTensorCalculator maps it.
        metadata: written as the model's `metadata_props`.
        nchwc_friendly: write PReLU, channel padding and integer resizes as ops that
            onnxruntime's CPU provider keeps in its NCHWc layout (converter version 2); False
            gives version 1's graph, for measuring the difference.
        unused_outputs: TFLite outputs left out on purpose (named, so that none is dropped
            by mistake); the nodes and weights only they need are pruned (onnxruntime runs
            every node of a graph whatever outputs a call asks for).
    Returns:
        onnx.ModelProto, opset 17, fp32 weights, batch dimension "B"; `onnx.checker`-clean.
    """
    import onnx
    from onnx import TensorProto, helper

    conv = _Converter(tflite_bytes, nchwc_friendly)
    g = conv.g
    if g.InputsLength() != 1:
        raise UnsupportedTFLite("exactly one image input is supported")
    t_in = int(g.Inputs(0))
    in_shape = conv.shape(t_in)
    if len(in_shape) != 4 or in_shape[0] != 1 or g.Tensors(t_in).Type() != 0:
        raise UnsupportedTFLite(f"input {in_shape} is not a float32 [1, H, W, C] image")

    # uint8 NHWC -> the model's float range -> NCHW, once.
    lo, hi = input_range
    x = conv.node("Cast", [input_name], to=TensorProto.FLOAT)
    x = conv.node("Mul", [x, conv.add_initializer(np.float32((hi - lo) / 255.0), "scale")])
    if lo != 0.0:
        x = conv.node("Add", [x, conv.add_initializer(np.float32(lo), "offset")])
    x = conv.node("Transpose", [x], perm=list(NHWC_TO_NCHW))
    conv.produce(t_in, x, "NCHW")

    for i in range(g.OperatorsLength()):
        conv.convert_op(g.Operators(i))

    by_name = {conv.tensor_name(int(t)): int(t) for t in g.OutputsAsNumpy()}
    missing = set(by_name) - {s.tflite_name for s in outputs} - set(unused_outputs)
    unknown = ({s.tflite_name for s in outputs} | set(unused_outputs)) - set(by_name)
    if missing or unknown:
        raise ValueError(
            f"output specs: unmapped TFLite outputs {sorted(missing)}, "
            f"unknown names {sorted(unknown)}"
        )
    graph_outputs = []
    for spec in outputs:
        t = by_name[spec.tflite_name]
        per_item = int(np.prod(conv.shape(t)[1:]))
        if spec.shape[0] != "B" or int(np.prod(spec.shape[1:])) != per_item:
            raise ValueError(f"{spec.name}: shape {spec.shape} does not fit {conv.shape(t)}")
        target = conv.add_initializer(np.asarray([-1, *spec.shape[1:]], dtype=np.int64), "shape")
        conv.node("Reshape", [conv.value(t, "NHWC"), target], output=spec.name)
        graph_outputs.append(
            helper.make_tensor_value_info(spec.name, TensorProto.FLOAT, list(spec.shape), spec.doc)
        )

    if unused_outputs:
        conv.nodes, conv.initializers = _prune(conv.nodes, conv.initializers, outputs)
    graph_input = helper.make_tensor_value_info(
        input_name,
        TensorProto.UINT8,
        ["B", *in_shape[1:]],
        f"uint8 RGB [B, {in_shape[1]}, {in_shape[2]}, {in_shape[3]}]; scaled to "
        f"[{lo:g}, {hi:g}] inside the graph",
    )
    graph = helper.make_graph(
        conv.nodes, graph_name, [graph_input], graph_outputs, initializer=conv.initializers
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
        producer_name=CONVERTER_NAME,
        producer_version=CONVERTER_VERSION,
        ir_version=ONNX_IR_VERSION,
    )
    for key, value in (metadata or {}).items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model, full_check=True)
    return model
