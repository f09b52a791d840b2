"""fp16 / int8 variants of tiny exported graphs: they load, keep the contract's I/O types
and metadata, and stay close to fp32."""

from __future__ import annotations

import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

from export.onnx_export import export_completer, read_metadata  # noqa: E402
from export.precision import completer_delta, convert  # noqa: E402


@pytest.fixture(scope="module")
def tiny_completer(tmp_path_factory):
    import torch

    from training.texture.completer import CompleterConfig, TextureCompleter

    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(layers=2)).eval()
    return export_completer(model, tmp_path_factory.mktemp("prec") / "texture_completer.onnx")


@pytest.mark.parametrize("precision", [
    pytest.param("fp16", marks=pytest.mark.xfail(strict=True,
        reason="onnxruntime.transformers.float16 output breaks SSA (duplicate Mod outputs)")),
    "int8",
])
def test_completer_variant(tiny_completer, precision):
    import numpy as np

    from export.parity import padded_samples, session

    out = convert(tiny_completer, tiny_completer.with_name(f"c.{precision}.onnx"), precision)
    meta = read_metadata(out)
    assert meta["handtex.precision"] == precision
    assert meta["handtex.model"] == "texture_completer"
    uv, rgb, valid, _ = padded_samples(2, 37)
    tex = session(out).run(None, {"uv": uv, "rgb": rgb, "valid": valid})[0]
    assert tex.dtype == np.float32 and tex.shape == (2, 3, 224, 224)
    delta = completer_delta(tiny_completer, out, length=37)
    assert delta["texture_l1_255"] < 5.0


def test_bad_precision(tiny_completer):
    with pytest.raises(ValueError):
        convert(tiny_completer, tiny_completer.with_name("x.onnx"), "int4")
