"""Networks: the regressor (BaseNet: ViT backbone + HaMeR head + hand layer) and its parts.

`Regressor(preset, asset)` is the entry point; `training.models.hamer_checkpoint`
imports official HaMeR Lightning checkpoints into the `hamer-h` preset.
"""

from training.models.head import HandHead, HeadOutput
from training.models.regressor import (
    ONNX_INPUT_NAME,
    ONNX_OUTPUT_NAMES,
    PRESETS,
    ExportableRegressor,
    Regressor,
    RegressorOutput,
    RegressorPreset,
    get_preset,
)
from training.models.vit import ViT

__all__ = [
    "ONNX_INPUT_NAME",
    "ONNX_OUTPUT_NAMES",
    "PRESETS",
    "ExportableRegressor",
    "HandHead",
    "HeadOutput",
    "Regressor",
    "RegressorOutput",
    "RegressorPreset",
    "ViT",
    "get_preset",
]
