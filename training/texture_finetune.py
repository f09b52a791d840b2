"""The pieces of texture-guided fine-tuning (paper sec. 3.3) that both regressors' stages use:
the image regressor's (`training.stages.finetune`) and the keypoint regressor's
(`training.keypoints.finetune`).

`FinetuneModel` holds the regressor and the completer in one checkpoint, `build_completer`
makes the variant's completer (H, H&M, H&M*, or none for the control) and `add_texture_term`
adds lambda_tex L_tex to a step's loss terms. `cfg` below is a `finetune` section
(`training.stages.finetune.Config`) and `tc` its `texture` section.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from torch import nn

from training.config import from_dict
from training.photometric import MeshTopology, texture_loss
from training.texture.completer import CompleterConfig, TextureCompleter

log = logging.getLogger(__name__)


def add_texture_term(
    terms: dict,
    image,
    verts_cam,
    k,
    completer,
    mesh: MeshTopology,
    tc,
    lambda_tex: float,
) -> dict:
    """`terms` with L_tex (`training.photometric.texture_loss`) as "tex" and lambda_tex L_tex
    added to "loss": the texture term of both regressors' fine-tunes."""
    tex = texture_loss(
        image,
        verts_cam,
        k,
        completer,
        mesh,
        max_samples=tc.max_samples,
        erode=tc.erode,
        soft_edges=tc.soft_edges,
    )
    terms["tex"] = tex.loss
    terms["loss"] = terms["loss"] + lambda_tex * tex.loss
    return terms


def resolve_input(value: str, run_dir: Path, stage: str, filename: str) -> Path:
    """`stage` (a sibling stage's output) or a path; a clear error when it does not exist."""
    path = run_dir.parent / stage / filename if value == stage else Path(value)
    if not path.exists():
        hint = f"run the `{stage}` stage first (or point at a file)"
        raise FileNotFoundError(f"finetune: {filename} not found at {path}: {hint}")
    return path


class FinetuneModel(nn.Module):
    """Regressor + completer in one module (one checkpoint); `train()` keeps the frozen parts
    in eval mode (no drop path in the backbone, no dropout in a frozen completer). A regressor
    without a `backbone` (the keypoint regressor) trains whole."""

    def __init__(
        self, regressor: nn.Module, completer: nn.Module | None, train_completer: bool
    ) -> None:
        super().__init__()
        self.regressor, self.completer, self.train_completer = regressor, completer, train_completer
        if getattr(regressor, "backbone", None) is not None:
            regressor.backbone.requires_grad_(False)
        if completer is not None:
            completer.requires_grad_(train_completer)

    def train(self, mode: bool = True) -> FinetuneModel:
        super().train(mode)
        if getattr(self.regressor, "backbone", None) is not None:
            self.regressor.backbone.eval()
        if self.completer is not None and not self.train_completer:
            self.completer.eval()
        return self


def build_completer(cfg, run_dir: Path) -> TextureCompleter | None:
    """The variant's completer (None for the control)."""
    if cfg.variant == "control":
        return None
    if cfg.variant == "H&M*":
        if cfg.completer:  # same architecture as the warmed-up one, when there is one
            try:
                path = resolve_input(cfg.completer, run_dir, "warmup", "completer.pt")
                state = torch.load(path, map_location="cpu", weights_only=False)
                return TextureCompleter(from_dict(CompleterConfig, state["completer"]))
            except FileNotFoundError:
                log.info("H&M*: no warmed-up completer to copy the architecture from")
        return TextureCompleter(cfg.completer_model)
    from training.stages.warmup import load_completer

    return load_completer(resolve_input(cfg.completer, run_dir, "warmup", "completer.pt"))
