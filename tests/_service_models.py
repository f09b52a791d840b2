"""Tiny ONNX models for the service tests, exported once per test session (needs torch; the
service under test never imports it).

The regressor is the `tiny` preset with random weights, except that its head's output layers
are zeroed: every prediction is then the mean hand (rest pose, zero betas) at a camera that
frames it like a HaMeR crop does (hand spanning half the crop, centred), so the mesh lands
inside the photo and the texture and overlay paths have pixels to work with. The completer
is a small random `TextureCompleter`.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

_LOCK = threading.Lock()
_CACHE: dict[str, Path] = {}
TINY_COMPLETER = dict(embed_exp=4, layers=2, heads=2, decoder_channels=[16, 16, 8, 8, 4])


def framing_camera(vertices: np.ndarray, rescale: float = 2.0) -> np.ndarray:
    """(s, tx, ty) that puts the rest hand's box in the middle half of the crop."""
    lo, hi = vertices.min(0), vertices.max(0)
    scale = 2.0 / (rescale * float((hi - lo)[:2].max()))
    centre = (lo + hi)[:2] / 2.0
    return np.array([scale, -centre[0], -centre[1]], np.float32)


def mean_hand_regressor(preset: str = "tiny", seed: int = 0):
    """A `Regressor` whose every output is the framed mean hand (module docstring)."""
    import torch

    from handtex.assets import load_asset
    from training.models.regressor import Regressor

    torch.manual_seed(seed)
    model = Regressor(preset).eval()
    with torch.no_grad():
        for layer in (model.head.dec_pose, model.head.dec_betas, model.head.dec_cam):
            layer.weight.zero_()
            layer.bias.zero_()
        model.head.init_cam.copy_(torch.from_numpy(framing_camera(load_asset().vertices))[None])
    return model


def export_models(out: Path, preset: str = "tiny", completer_checkpoint: Path | None = None):
    """Write regressor.onnx and texture_completer.onnx into `out`; returns `out`."""
    import torch

    from export.onnx_export import export_completer, export_regressor, provenance
    from training.texture.completer import CompleterConfig, TextureCompleter

    out.mkdir(parents=True, exist_ok=True)
    note = {"preset": preset, "note": "random weights, head zeroed: the framed mean hand"}
    export_regressor(
        mean_hand_regressor(preset), out / "regressor.onnx", prov=provenance(None, note)
    )
    if completer_checkpoint is None:
        torch.manual_seed(0)
        completer = TextureCompleter(CompleterConfig(**TINY_COMPLETER)).eval()
    else:
        from training.stages.warmup import load_completer

        completer = load_completer(completer_checkpoint)
    export_completer(completer, out / "texture_completer.onnx")
    return out


def tiny_model_dir(tmp_path_factory) -> Path:
    """The session's tiny model folder (exported on first use; shared by every test file)."""
    with _LOCK:
        if "tiny" not in _CACHE:
            _CACHE["tiny"] = export_models(tmp_path_factory.mktemp("service_models"))
        return _CACHE["tiny"]
