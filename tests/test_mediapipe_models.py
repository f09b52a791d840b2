"""The committed MediaPipe graphs (models/mediapipe/) and the converter that makes them.

Fast tests run on the committed graphs alone: contract (names, shapes, dtypes), metadata,
hashes against provenance.json, batch agreement, and a known crop that reads as a hand
(tests/data/hand.jpg, our synthetic render). Parity tests compare every output with the
`.tflite` originals through LiteRT and rebuild the graphs byte for byte; they need the pinned
wheel (`make venv` downloads it into .venv/wheels/, or set HANDTEX_MEDIAPIPE_WHEEL to the
wheel or its folder) and skip with the reason otherwise.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from handtex.assets import build_mediapipe as bm
from handtex.assets.tflite_onnx import same_padding
from handtex.onnx_format import ONNX_OPSET

ort = pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = ROOT / "models" / "mediapipe"
DATA = ROOT / "tests" / "data"
MODELS = {m.name: m for m in bm.MODELS}
# Every committed front-end graph: the hand networks and MediaPipe Holistic's body networks
# (tests/test_mediapipe_body_models.py tests what is the body networks' own).
ALL_MODELS = {m.name: m for m in (*bm.MODELS, *bm.BODY_MODELS)}

# Max |diff| against LiteRT, per output. Measured (models/mediapipe/README.md): 1.4e-3, 3.4e-4,
# 2.2e-4 px, 1.4e-7, 3.2e-6, 4.4e-7 m, i.e. ~1e-5 of each output's range: float32 summation
# order (MLAS vs XNNPACK). The bounds leave 4x or more for other CPUs' kernels and stay far
# below what a real conversion error gives (pixels, whole logits, probabilities off by 0.1).
PARITY_TOLERANCE = {
    "box_regressors": 1e-2,  # 192-px units (values up to ~170)
    "score_logits": 2e-3,  # logits up to ~45
    "landmarks": 2e-3,  # crop pixels (values up to 224)
    "presence": 1e-5,
    "handedness": 1e-4,
    "world_landmarks": 1e-5,  # metres (values up to ~0.1)
}


def session(model: bm.MediaPipeModel):
    return bm.onnx_session(str(MODELS_DIR / model.onnx_file), threads=2)


def run(model: bm.MediaPipeModel, images: np.ndarray) -> dict[str, np.ndarray]:
    names = [o.name for o in model.outputs]
    return dict(zip(names, session(model).run(names, {"image": images}), strict=True))


def hand_crop(size: int = 224, scale: float = 1.4) -> tuple[np.ndarray, np.ndarray]:
    """tests/data/hand.jpg's right hand as MediaPipe crops it: a square 1.4x its box, turned
    upright (wrist below the fingers: the render's fingers point right, so 90 degrees
    counter-clockwise). Returns the crop uint8 (size, size, 3) and the annotated keypoints in
    crop pixels (21, 2)."""
    meta = json.loads((DATA / "hand.json").read_text())
    x1, y1, x2, y2 = meta["bbox"]
    side = scale * max(x2 - x1, y2 - y1)
    x0, y0 = (x1 + x2 - side) / 2, (y1 + y2 - side) / 2
    image = Image.open(DATA / "hand.jpg").convert("RGB")
    box = (x0, y0, x0 + side, y0 + side)
    crop = np.asarray(image.transform((size, size), Image.Transform.EXTENT, box, Image.BILINEAR))
    keypoints = (np.asarray(meta["keypoints_2d"]) - [x0, y0]) * (size / side)
    # np.rot90 (counter-clockwise): a point (x, y) goes to (y, size - x)
    upright = np.stack([keypoints[:, 1], size - keypoints[:, 0]], axis=1)
    return np.ascontiguousarray(np.rot90(crop, 1)), upright


def letterboxed_photo(size: int = 192) -> tuple[np.ndarray, float, int]:
    """tests/data/hand.jpg fitted into size x size (aspect kept, black bars top and bottom),
    as MediaPipe feeds its palm detector. Returns (image, scale, top offset)."""
    image = Image.open(DATA / "hand.jpg").convert("RGB")
    scale = size / max(image.size)
    w, h = round(image.width * scale), round(image.height * scale)
    out = np.zeros((size, size, 3), np.uint8)
    top = (size - h) // 2
    out[top : top + h, :w] = np.asarray(image.resize((w, h), Image.BILINEAR))
    return out, scale, top


def find_wheel() -> Path | None:
    env = os.environ.get("HANDTEX_MEDIAPIPE_WHEEL")
    candidates = [Path(env)] if env else []
    candidates += [Path(sys.prefix) / "wheels", ROOT / ".venv" / "wheels"]
    for path in candidates:
        if path.is_file():
            return path
        if path.is_dir():
            try:
                return bm.find_wheel(path)
            except FileNotFoundError:
                continue
    return None


@pytest.fixture(scope="module")
def wheel() -> Path:
    path = find_wheel()
    if path is None:
        pytest.skip(
            f"no {bm.WHEEL_REQUIREMENT} wheel: run `make venv` (it downloads it into "
            ".venv/wheels/) or set HANDTEX_MEDIAPIPE_WHEEL to the wheel or its folder"
        )
    return path


# -- the committed graphs -------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL_MODELS)
def test_graph_contract(name):
    model = ALL_MODELS[name]
    sess = session(model)
    (inp,) = sess.get_inputs()
    size = model.input_size
    assert (inp.name, inp.type, inp.shape) == ("image", "tensor(uint8)", ["B", size, size, 3])
    outs = [(o.name, o.type, o.shape) for o in sess.get_outputs()]
    assert outs == [(o.name, "tensor(float)", list(o.shape)) for o in model.outputs]
    results = run(model, np.zeros((2, size, size, 3), np.uint8))
    for spec in model.outputs:
        assert results[spec.name].shape == (2, *spec.shape[1:]), spec.name
        assert np.isfinite(results[spec.name]).all()


@pytest.mark.parametrize("name", ALL_MODELS)
def test_graph_checker_opset_and_metadata(name):
    onnx = pytest.importorskip("onnx")
    model = ALL_MODELS[name]
    proto = onnx.load(str(MODELS_DIR / model.onnx_file))
    onnx.checker.check_model(proto, full_check=True)
    assert [(o.domain, o.version) for o in proto.opset_import] == [("", ONNX_OPSET)]
    # fp32 weights only: the wheel's fp16 constants are widened at conversion
    assert {t.data_type for t in proto.graph.initializer} <= {
        onnx.TensorProto.FLOAT,
        onnx.TensorProto.INT64,
    }
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta["handtex.model"] == model.name
    assert meta["handtex.source"] == "mediapipe==0.10.21" == bm.WHEEL_REQUIREMENT
    assert meta["handtex.source_path"] == model.wheel_path
    assert meta["handtex.source_sha256"] == model.sha256
    assert meta["handtex.converter"] == "handtex.assets.tflite_onnx"
    assert meta["handtex.license"] == "Apache-2.0"
    assert meta["handtex.input_size"] == str(model.input_size)
    assert json.loads(meta["handtex.input_range"]) == list(model.input_range)
    assert list(json.loads(meta["handtex.outputs"])) == [o.name for o in model.outputs]
    assert meta["handtex.source_wheel"].startswith("mediapipe-0.10.21-")


def test_hashes_match_provenance_and_licence():
    prov = json.loads((MODELS_DIR / "provenance.json").read_text())
    assert prov["source"]["requirement"] == bm.WHEEL_REQUIREMENT
    for name, model in ALL_MODELS.items():
        entry = prov["models"][name]
        assert entry["source_sha256"] == model.sha256
        data = (MODELS_DIR / entry["onnx"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["onnx_sha256"], f"{name} changed"
    licence = (MODELS_DIR / "LICENSE").read_bytes()
    assert hashlib.sha256(licence).hexdigest() == prov["source"]["license_sha256"]
    assert licence.lstrip().startswith(b"Apache License")
    readme = (MODELS_DIR / "README.md").read_text()
    for entry in prov["models"].values():  # the README's hash table is today's
        assert entry["onnx_sha256"] in readme and entry["source_sha256"] in readme


@pytest.mark.parametrize("name", MODELS)
def test_batch_of_three_agrees_with_three_single_runs(name):
    model = MODELS[name]
    images = bm.parity_inputs(model.input_size)[[0, 5, 9]]
    batched = run(model, images)
    for i in range(3):
        single = run(model, images[i : i + 1])
        for key, value in single.items():
            np.testing.assert_allclose(batched[key][i : i + 1], value, rtol=0, atol=1e-4)


def test_known_crop_gives_a_hand():
    crop, keypoints = hand_crop()
    rng = np.random.default_rng(0)
    blank = np.zeros_like(crop)
    grey = np.full_like(crop, 128)
    noise = rng.integers(0, 256, crop.shape, dtype=np.uint8)
    mirrored = np.ascontiguousarray(crop[:, ::-1])
    out = run(bm.HAND_LANDMARKS, np.stack([crop, mirrored, blank, grey, noise]))
    presence = out["presence"]
    assert presence[0] > 0.9 and presence[1] > 0.9, presence  # measured 0.98, 0.98
    assert presence[2:].max() < 0.1, presence  # measured <= 0.007
    # No handedness check here: on this synthetic render the output says little (0.79 for
    # the right hand, 0.69 for its mirror image, 0.57 for black). Its meaning, P(right hand
    # as seen), was checked on real right hands (models/mediapipe/README.md).
    # keypoints where the render put them: mean error 2.4 % of the crop side measured
    error = np.linalg.norm(out["landmarks"][0, :, :2] - keypoints, axis=1)
    assert error.mean() < 0.05 * 224, error
    span = np.ptp(out["world_landmarks"][0], axis=0)  # an adult hand: ~8-20 cm across
    assert 0.05 < span[:2].max() < 0.25, span


def test_palm_detector_finds_the_hand():
    photo, scale, top = letterboxed_photo()
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, photo.shape, dtype=np.uint8)
    out = run(bm.PALM_DETECTOR, np.stack([photo, np.zeros_like(photo), noise]))
    scores = 1 / (1 + np.exp(-np.clip(out["score_logits"], -100, 100)))
    assert scores[0].max() > 0.5 and scores[1:].max() < 0.2, scores.max(axis=1)
    # The best anchor's box centre lies on the hand. Anchor order (README): 24 x 24 cells x 2
    # at stride 8, then 12 x 12 cells x 6 at stride 16, centres at (col + 0.5) / grid.
    best = int(scores[0].argmax())
    grid, per_cell, index = (24, 2, best) if best < 1152 else (12, 6, best - 1152)
    row, col = divmod(index // per_cell, grid)
    anchor = np.array([(col + 0.5) / grid, (row + 0.5) / grid]) * 192
    centre = anchor + out["box_regressors"][0, best, :2]  # x before y
    centre_in_photo = (centre - [0, top]) / scale
    x1, y1, x2, y2 = json.loads((DATA / "hand.json").read_text())["bbox"]
    assert x1 <= centre_in_photo[0] <= x2 and y1 <= centre_in_photo[1] <= y2, centre_in_photo


# -- the builder and the converter, without the wheel ---------------------------------------


def test_checksum_mismatch_is_refused(tmp_path):
    fake = tmp_path / "mediapipe-0.10.21-py3-none-any.whl"
    with zipfile.ZipFile(fake, "w") as zf:
        zf.writestr(bm.HAND_LANDMARKS.wheel_path, b"not the model")
    with pytest.raises(bm.ChecksumMismatch) as err:
        bm.read_tflite(fake, bm.HAND_LANDMARKS)
    message = str(err.value)
    assert bm.HAND_LANDMARKS.sha256 in message
    assert hashlib.sha256(b"not the model").hexdigest() in message


def _same_padding_reference(n: int, k: int, s: int, d: int) -> tuple[int, int]:
    """TF's SAME rule by search: the least total padding whose VALID output has ceil(n / s)
    samples, the odd pixel at the end."""
    want, span = -(-n // s), (k - 1) * d + 1
    total = next(p for p in range(span + s) if (n + p - span) // s + 1 >= want)
    return total // 2, total - total // 2


@pytest.mark.parametrize("n", [1, 2, 5, 7, 12, 96, 97, 192, 224])
def test_same_padding_matches_tf_rule(n):
    for k in (1, 2, 3, 5):
        for s in (1, 2, 3):
            for d in (1, 2):
                assert same_padding(n, k, s, d) == _same_padding_reference(n, k, s, d)
    assert same_padding(96, 5, 2) == (1, 2)  # the palm detector's stride-2 5x5: asymmetric


def test_parity_inputs_are_fixed():
    a, b = bm.parity_inputs(64), bm.parity_inputs(64)
    assert a.dtype == np.uint8 and a.shape == (10, 64, 64, 3)
    np.testing.assert_array_equal(a, b)
    assert a[5].max() == 0 and a[6].min() == 255  # black, white


def test_cli_help_works_without_the_extras():
    import subprocess

    code = (
        "import sys; sys.modules['onnx'] = sys.modules['tflite'] = None\n"
        "from handtex.assets.__main__ import main; main(['build-mediapipe', '--help'])"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "sha256" in result.stdout and "--wheel" in result.stdout


# -- against the wheel ----------------------------------------------------------------------


def test_rebuild_from_the_wheel_is_byte_identical(wheel, tmp_path):
    pytest.importorskip("tflite")
    pytest.importorskip("onnx")
    prov = bm.build(wheel, tmp_path)
    committed = json.loads((MODELS_DIR / "provenance.json").read_text())
    for name, entry in prov["models"].items():
        assert entry["onnx_sha256"] == committed["models"][name]["onnx_sha256"], name
    assert (tmp_path / "LICENSE").read_bytes() == (MODELS_DIR / "LICENSE").read_bytes()


@pytest.mark.parametrize("name", MODELS)
def test_parity_with_litert(wheel, name):
    pytest.importorskip("ai_edge_litert")
    model = MODELS[name]
    images = bm.parity_inputs(model.input_size)
    real = hand_crop(model.input_size)[0] if model is bm.HAND_LANDMARKS else letterboxed_photo()[0]
    images = np.concatenate([images, real[None]])
    ours = run(model, images)
    ref = bm.litert_outputs(bm.read_tflite(wheel, model), images, model)
    for key, value in ref.items():
        diff = float(np.abs(ours[key] - value).max())
        assert diff < PARITY_TOLERANCE[key], f"{name}.{key}: max |diff| {diff:.2e}"


# -- the converter on tiny hand-made TFLite graphs, against LiteRT ---------------------------
# Cases MediaPipe's two graphs do not cover (depth multiplier, dilation, odd sizes, every
# resize mode, reductions, channel concat, reshape and dense layers from 4D, broadcast
# constants), written with the `tflite` schema's own builder functions.


class TinyTFLite:
    """A one-subgraph float32 TFLite model, built tensor by tensor and op by op."""

    def __init__(self):
        self.tensors: list[tuple[list[int], np.ndarray | None]] = []
        self.ops: list[tuple[int, list[int], list[int], str | None, dict]] = []

    def tensor(self, shape, data=None) -> int:
        if data is not None:
            data = np.ascontiguousarray(data, dtype=np.int32 if data.dtype.kind == "i" else None)
        self.tensors.append((list(shape), data))
        return len(self.tensors) - 1

    def const(self, value) -> int:
        value = np.asarray(value)
        value = value.astype(np.int32 if value.dtype.kind == "i" else np.float32)
        return self.tensor(value.shape, value)

    def op(self, name: str, inputs, out_shape, options: str | None = None, **fields) -> int:
        out = self.tensor(out_shape)
        self.ops.append((name, list(inputs), [out], options, fields))
        return out

    def finish(self, inputs: list[int], outputs: list[int]) -> bytes:
        import flatbuffers
        import tflite

        b = flatbuffers.Builder(1024)

        def vector(offsets: list[int]) -> int:
            b.StartVector(4, len(offsets), 4)
            for off in reversed(offsets):
                b.PrependUOffsetTRelative(off)
            return b.EndVector()

        ints = lambda xs: b.CreateNumpyVector(np.asarray(xs, dtype=np.int32))  # noqa: E731
        buffers = [(tflite.BufferStart(b), tflite.BufferEnd(b))[1]]  # buffer 0: empty
        tensors = []
        for i, (shape, data) in enumerate(self.tensors):
            buffer = 0
            if data is not None:
                raw = b.CreateNumpyVector(np.frombuffer(data.tobytes(), dtype=np.uint8))
                tflite.BufferStart(b)
                tflite.BufferAddData(b, raw)
                buffers.append(tflite.BufferEnd(b))
                buffer = len(buffers) - 1
            name, shape_vec = b.CreateString(f"t{i}"), ints(shape)
            tflite.TensorStart(b)
            tflite.TensorAddShape(b, shape_vec)
            tflite.TensorAddType(b, 2 if data is not None and data.dtype == np.int32 else 0)
            tflite.TensorAddBuffer(b, buffer)
            tflite.TensorAddName(b, name)
            tensors.append(tflite.TensorEnd(b))
        names = sorted({op[0] for op in self.ops})
        codes = []
        for name in names:
            code = getattr(tflite.BuiltinOperator, name)
            tflite.OperatorCodeStart(b)
            tflite.OperatorCodeAddDeprecatedBuiltinCode(b, min(code, 127))
            tflite.OperatorCodeAddBuiltinCode(b, code)
            tflite.OperatorCodeAddVersion(b, 1)
            codes.append(tflite.OperatorCodeEnd(b))
        operators = []
        for name, ins, outs, options, fields in self.ops:
            opts = None
            if options is not None:
                getattr(tflite, f"{options}Start")(b)
                for field, value in fields.items():
                    getattr(tflite, f"{options}Add{field}")(b, value)
                opts = getattr(tflite, f"{options}End")(b)
            in_vec, out_vec = ints(ins), ints(outs)
            tflite.OperatorStart(b)
            tflite.OperatorAddOpcodeIndex(b, names.index(name))
            tflite.OperatorAddInputs(b, in_vec)
            tflite.OperatorAddOutputs(b, out_vec)
            if opts is not None:
                tflite.OperatorAddBuiltinOptionsType(b, getattr(tflite.BuiltinOptions, options))
                tflite.OperatorAddBuiltinOptions(b, opts)
            operators.append(tflite.OperatorEnd(b))
        t_vec, o_vec = vector(tensors), vector(operators)
        i_vec, out_vec = ints(inputs), ints(outputs)
        tflite.SubGraphStart(b)
        tflite.SubGraphAddTensors(b, t_vec)
        tflite.SubGraphAddOperators(b, o_vec)
        tflite.SubGraphAddInputs(b, i_vec)
        tflite.SubGraphAddOutputs(b, out_vec)
        subgraph = tflite.SubGraphEnd(b)
        code_vec, sub_vec, buf_vec = vector(codes), vector([subgraph]), vector(buffers)
        tflite.ModelStart(b)
        tflite.ModelAddVersion(b, 3)
        tflite.ModelAddOperatorCodes(b, code_vec)
        tflite.ModelAddSubgraphs(b, sub_vec)
        tflite.ModelAddBuffers(b, buf_vec)
        b.Finish(tflite.ModelEnd(b), file_identifier=b"TFL3")
        return bytes(b.Output())


SAME, VALID = 0, 1
RELU6 = 3


def _conv_case(m: TinyTFLite, rng) -> int:
    x = m.tensor([1, 7, 8, 3])
    w = m.const(rng.normal(size=(4, 3, 3, 3)))
    y = m.op(
        "CONV_2D",
        [x, w, m.const(rng.normal(size=4))],
        [1, 4, 4, 4],
        "Conv2DOptions",
        Padding=SAME,
        StrideH=2,
        StrideW=2,
        FusedActivationFunction=RELU6,
    )
    d = m.const(rng.normal(size=(1, 3, 3, 8)))
    return m.op(
        "DEPTHWISE_CONV_2D",
        [y, d, m.const(rng.normal(size=8))],
        [1, 4, 4, 8],
        "DepthwiseConv2DOptions",
        Padding=SAME,
        StrideH=1,
        StrideW=1,
        DepthMultiplier=2,
        DilationHFactor=2,
        DilationWFactor=2,
    )


def _pool_pad_case(m: TinyTFLite, rng) -> int:
    x = m.tensor([1, 9, 7, 2])
    p = m.op(
        "MAX_POOL_2D",
        [x],
        [1, 5, 4, 2],
        "Pool2DOptions",
        Padding=SAME,
        StrideH=2,
        StrideW=2,
        FilterHeight=3,
        FilterWidth=3,
    )
    a = m.op(
        "AVERAGE_POOL_2D",
        [p],
        [1, 5, 4, 2],
        "Pool2DOptions",
        Padding=SAME,
        StrideH=1,
        StrideW=1,
        FilterHeight=3,
        FilterWidth=2,
    )
    pads = m.const(np.array([[0, 0], [1, 2], [0, 1], [1, 3]]))
    return m.op("PAD", [a, pads], [1, 8, 5, 6], "PadOptions")


def _resize_case(mode: str, out_hw=(9, 11)):
    def build(m: TinyTFLite, rng) -> int:
        x = m.tensor([1, 5, 6, 2])
        flags = {"AlignCorners": mode == "align_corners", "HalfPixelCenters": mode == "half"}
        return m.op(
            "RESIZE_BILINEAR",
            [x, m.const(np.array(out_hw))],
            [1, *out_hw, 2],
            "ResizeBilinearOptions",
            **flags,
        )

    return build


def _concat_reshape_dense_case(m: TinyTFLite, rng) -> int:
    x = m.tensor([1, 4, 5, 3])
    w = m.const(rng.normal(size=(2, 1, 1, 3)))
    b = m.const(np.zeros(2))  # LiteRT's CONV_2D insists on a bias
    c = m.op(
        "CONV_2D", [x, w, b], [1, 4, 5, 2], "Conv2DOptions", Padding=VALID, StrideH=1, StrideW=1
    )
    cat = m.op("CONCATENATION", [x, c], [1, 4, 5, 5], "ConcatenationOptions", Axis=-1)
    biased = m.op("ADD", [cat, m.const(rng.normal(size=5))], [1, 4, 5, 5], "AddOptions")
    scaled = m.op("MUL", [m.const(rng.normal(size=(1, 5))), biased], [1, 4, 5, 5], "MulOptions")
    flat = m.op("RESHAPE", [scaled, m.const(np.array([1, -1]))], [1, 100])
    fc = m.const(rng.normal(size=(6, 100)))
    dense = m.op(
        "FULLY_CONNECTED", [flat, fc, m.const(rng.normal(size=6))], [1, 6], "FullyConnectedOptions"
    )
    return m.op("LOGISTIC", [dense], [1, 6])


def _mean_case(keep: bool, axes):
    def build(m: TinyTFLite, rng) -> int:
        x = m.tensor([1, 4, 5, 6])
        out = [1, 1, 1, 6] if (keep and axes == [1, 2]) else ([1, 4, 5, 1] if keep else None)
        out = out or [d for i, d in enumerate([1, 4, 5, 6]) if i not in axes]
        return m.op("MEAN", [x, m.const(np.array(axes))], out, "ReducerOptions", KeepDims=keep)

    return build


def _prelu_channel_pad_case(m: TinyTFLite, rng) -> int:
    """PReLU with per-channel slopes of both signs and above 1 (MediaPipe's palm detector has
    -1.09 to 3.07) on values of both signs, then zero channels padded after and before."""
    x = m.tensor([1, 6, 5, 3])
    centred = m.op("ADD", [x, m.const(np.full(3, -0.5))], [1, 6, 5, 3], "AddOptions")
    slope = m.const(np.array([[[-1.0, 0.25, 3.0]]]))
    act = m.op("PRELU", [centred, slope], [1, 6, 5, 3])
    pads = m.const(np.array([[0, 0], [0, 0], [0, 0], [2, 3]]))
    return m.op("PAD", [act, pads], [1, 6, 5, 8], "PadOptions")


TINY_CASES = {
    "conv_same_stride2_then_depthwise_x2_dilated": _conv_case,
    "prelu_per_channel_then_channel_pad": _prelu_channel_pad_case,
    "maxpool_avgpool_same_then_pad": _pool_pad_case,
    "resize_align_corners": _resize_case("align_corners"),
    "resize_half_pixel": _resize_case("half"),
    "resize_asymmetric": _resize_case("asymmetric"),
    "resize_half_pixel_x2_constant_scales": _resize_case("half", (10, 12)),
    "resize_asymmetric_x2_x3_constant_scales": _resize_case("asymmetric", (10, 18)),
    "concat_channels_add_mul_reshape_dense": _concat_reshape_dense_case,
    "mean_hw_keepdims": _mean_case(True, [1, 2]),
    "mean_channels": _mean_case(False, [3]),
    "mean_channels_keepdims": _mean_case(True, [3]),
    "mean_h_and_c": _mean_case(False, [1, 3]),
}


@pytest.mark.parametrize("case", TINY_CASES)
def test_converter_on_tiny_graphs_matches_litert(case):
    pytest.importorskip("tflite")
    pytest.importorskip("onnx")
    litert = pytest.importorskip("ai_edge_litert.interpreter")
    from handtex.assets.tflite_onnx import OutputSpec, convert_tflite

    rng = np.random.default_rng(sum(map(ord, case)))
    m = TinyTFLite()
    out = TINY_CASES[case](m, rng)
    data = m.finish([0], [out])
    out_shape = m.tensors[out][0]
    model = convert_tflite(data, [OutputSpec(f"t{out}", "y", ("B", *out_shape[1:]), "")])
    images = rng.integers(0, 256, (3, *m.tensors[0][0][1:]), dtype=np.uint8)
    (ours,) = bm.onnx_session(model.SerializeToString()).run(None, {"image": images})
    interp = litert.Interpreter(model_content=data)
    interp.allocate_tensors()
    for i, image in enumerate(images):  # the TFLite graph is batch 1: one image at a time
        interp.set_tensor(interp.get_input_details()[0]["index"], image[None] / np.float32(255))
        interp.invoke()
        ref = interp.get_tensor(interp.get_output_details()[0]["index"])
        np.testing.assert_allclose(ours[i : i + 1], ref, rtol=1e-5, atol=1e-5, err_msg=case)


def test_nchwc_friendly_prelu_and_pad_agree_with_the_plain_form():
    """Converter version 2's PReLU (two 1x1 depthwise convs) and channel padding (a 1x1
    identity conv) give version 1's element-wise graph's values, and leave no Pad or Neg for
    onnxruntime's layout pass to stop at."""
    pytest.importorskip("tflite")
    pytest.importorskip("onnx")
    from handtex.assets.tflite_onnx import OutputSpec, convert_tflite

    rng = np.random.default_rng(7)
    m = TinyTFLite()
    out = _prelu_channel_pad_case(m, rng)
    data = m.finish([0], [out])
    spec = [OutputSpec(f"t{out}", "y", ("B", 6, 5, 8), "")]
    plain = convert_tflite(data, spec, nchwc_friendly=False)
    friendly = convert_tflite(data, spec)
    ops = {n.op_type for n in friendly.graph.node}
    assert not ops & {"Pad", "Neg", "Sub"}, ops
    assert {"Pad", "Neg"} <= {n.op_type for n in plain.graph.node}
    images = rng.integers(0, 256, (4, 6, 5, 3), dtype=np.uint8)
    (a,) = bm.onnx_session(plain.SerializeToString()).run(None, {"image": images})
    (b,) = bm.onnx_session(friendly.SerializeToString()).run(None, {"image": images})
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6)
    assert (a[..., :2] == 0).all() and (a[..., -3:] == 0).all()  # the padded channels
