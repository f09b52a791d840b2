"""Import an official HaMeR-format Lightning checkpoint into a `Regressor`.

HaMeR's `hamer.ckpt` holds `state_dict` with `backbone.*` (its ViT, ViTPose names)
and `mano_head.*` (`MANOTransformerDecoderHead`) next to keys the regressor does not
need: `mano.*` (smplx MANO buffers; our hand layer comes from the asset instead),
`discriminator.*` (the adversarial pose prior, training only), loss modules and
Lightning's bookkeeping. Every checkpoint key ends up either loaded into the model
(`HamerImportReport.used`) or listed with the reason it was not (`.unused`); a key in
the backbone/head namespaces with no mapping, a model tensor the checkpoint lacks,
or any shape mismatch raises `HamerCheckpointError` saying what differs.

Name mapping (HaMeR -> ours): backbone names are kept, except `backbone.pos_embed`
(1, 1 + N, D), whose class-token slot ViTPose adds to every patch (`pos[:, 1:] +
pos[:, :1]`), is folded into our (1, N, D). The head's
`transformer.transformer.layers.i.{0,1,2}.{norm,fn}` (self-attention, cross-attention,
MLP) become `head.layers.i.{self,cross,mlp}_*`; `decpose/decshape/deccam` become
`head.dec_pose/dec_betas/dec_cam`; the mean parameters `init_*` keep their names.

Loading uses `torch.load(weights_only=True)`: no code from the file runs. Lightning
pickles non-tensor metadata too (HaMeR's `hyper_parameters` hold a yacs `CfgNode`);
such globals are replaced by inert placeholders (plain ordered dicts) and named in the
report, as they carry nothing the weights need.

Use the model with a MANO asset (`handtex.assets.build_mano`): HaMeR regresses MANO
parameters and its camera refers to MANO's frame (see `training.models.regressor`).
"""

from __future__ import annotations

import logging
import pickle
import re
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import torch

from handtex.assets import HandAsset
from training.models.regressor import Regressor, RegressorPreset

__all__ = [
    "HamerCheckpointError",
    "HamerImportReport",
    "import_hamer_state_dict",
    "load_hamer_checkpoint",
    "load_lightning_checkpoint",
    "map_hamer_key",
]

log = logging.getLogger(__name__)

IMPORTED_PREFIXES = ("backbone.", "mano_head.")
POS_EMBED_KEY = "backbone.pos_embed"
# Model state the checkpoint does not provide by design: the asset gives these.
ASSET_STATE_PREFIXES = ("hand.", "frame_offset")

_LAYER = r"mano_head\.transformer\.transformer\.layers\.(\d+)\."
_WB = r"(weight|bias)"
# (HaMeR key pattern, our key template), matched with re.fullmatch.
KEY_RULES: tuple[tuple[str, str], ...] = (
    (r"backbone\.pos_embed", "backbone.pos_embed"),
    (r"backbone\.patch_embed\.proj\." + _WB, r"backbone.patch_embed.proj.\1"),
    (
        r"backbone\.blocks\.(\d+)\.(norm1|norm2|attn\.qkv|attn\.proj|mlp\.fc1|mlp\.fc2)\." + _WB,
        r"backbone.blocks.\1.\2.\3",
    ),
    (r"backbone\.last_norm\." + _WB, r"backbone.last_norm.\1"),
    (r"mano_head\.transformer\.to_token_embedding\." + _WB, r"head.token_embed.\1"),
    (r"mano_head\.transformer\.pos_embedding", "head.query_pos"),
    (_LAYER + r"0\.norm\." + _WB, r"head.layers.\1.self_norm.\2"),
    (_LAYER + r"0\.fn\.to_qkv\.weight", r"head.layers.\1.self_attn.qkv.weight"),
    (_LAYER + r"0\.fn\.to_out\.0\." + _WB, r"head.layers.\1.self_attn.proj.\2"),
    (_LAYER + r"1\.norm\." + _WB, r"head.layers.\1.cross_norm.\2"),
    (_LAYER + r"1\.fn\.to_q\.weight", r"head.layers.\1.cross_attn.q.weight"),
    (_LAYER + r"1\.fn\.to_kv\.weight", r"head.layers.\1.cross_attn.kv.weight"),
    (_LAYER + r"1\.fn\.to_out\.0\." + _WB, r"head.layers.\1.cross_attn.proj.\2"),
    (_LAYER + r"2\.norm\." + _WB, r"head.layers.\1.mlp_norm.\2"),
    (_LAYER + r"2\.fn\.net\.0\." + _WB, r"head.layers.\1.mlp.fc1.\2"),
    (_LAYER + r"2\.fn\.net\.3\." + _WB, r"head.layers.\1.mlp.fc2.\2"),
    (r"mano_head\.decpose\." + _WB, r"head.dec_pose.\1"),
    (r"mano_head\.decshape\." + _WB, r"head.dec_betas.\1"),
    (r"mano_head\.deccam\." + _WB, r"head.dec_cam.\1"),
    (r"mano_head\.init_(hand_pose|betas|cam)", r"head.init_\1"),
)
# Why checkpoint keys outside the imported namespaces are not used (first match wins).
UNUSED_REASONS: tuple[tuple[str, str], ...] = (
    ("mano.", "MANO layer state: the regressor's hand layer is built from the asset"),
    ("discriminator.", "adversarial pose/shape prior: a training-time module"),
    ("keypoint_3d_loss.", "loss module state"),
    ("keypoint_2d_loss.", "loss module state"),
    ("mano_parameter_loss.", "loss module state"),
    ("initialized", "Lightning ActNorm-initialisation flag"),
)


class HamerCheckpointError(ValueError):
    """The checkpoint does not fit the model (missing/unknown keys, shape mismatches)."""


@dataclass
class HamerImportReport:
    """What an import did with every checkpoint key.

    Attributes:
        used: checkpoint key -> the model key it was loaded into.
        unused: checkpoint key -> why it was not loaded.
        lightning_keys: top-level checkpoint entries other than `state_dict` (ignored).
        placeholders: pickled globals replaced by inert placeholders when loading.
        notes: anything else worth knowing (e.g. the asset vs the checkpoint's MANO).
    """

    used: dict[str, str] = field(default_factory=dict)
    unused: dict[str, str] = field(default_factory=dict)
    lightning_keys: list[str] = field(default_factory=list)
    placeholders: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One line per unused key group, for logs."""
        groups: dict[str, int] = {}
        for reason in self.unused.values():
            groups[reason] = groups.get(reason, 0) + 1
        lines = [f"HaMeR import: {len(self.used)} tensors loaded, {len(self.unused)} unused"]
        lines += [f"  unused x{n}: {reason}" for reason, n in sorted(groups.items())]
        if self.lightning_keys:
            lines.append(f"  Lightning entries ignored: {', '.join(self.lightning_keys)}")
        if self.placeholders:
            lines.append(f"  placeholders for pickled globals: {', '.join(self.placeholders)}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def map_hamer_key(key: str) -> str | None:
    """HaMeR state_dict key -> our Regressor key, or None when it has no counterpart."""
    for pattern, template in KEY_RULES:
        m = re.fullmatch(pattern, key)
        if m:
            return m.expand(template)
    return None


def _unused_reason(key: str) -> str:
    for prefix, reason in UNUSED_REASONS:
        if key.startswith(prefix):
            return reason
    return "not part of HaMeR's backbone or MANO head"


def _placeholder(name: str) -> type:
    """An inert stand-in for the pickled global `name`: building or calling it, with any
    arguments, gives an empty OrderedDict (a type the weights-only unpickler can fill)."""

    def new(cls, *args, **kwargs):
        return OrderedDict()

    return type(f"Placeholder[{name}]", (), {"__new__": new})


def load_lightning_checkpoint(path: str | Path) -> tuple[dict, list[str]]:
    """`torch.load(weights_only=True)` of a Lightning checkpoint on the CPU.

    Returns the loaded object and the pickled globals that were replaced by inert
    placeholders (empty when the file only holds allowlisted types).
    """
    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True), []
    except pickle.UnpicklingError as err:
        names = sorted(torch.serialization.get_unsafe_globals_in_checkpoint(path))
        if not names:
            raise
        log.info("%s: pickled globals %s replaced by placeholders (%s)", path, names, err)
    stubs = [(_placeholder(n), n) for n in names]
    with torch.serialization.safe_globals(stubs):
        return torch.load(path, map_location="cpu", weights_only=True), names


def _model_tensors(model: Regressor) -> dict[str, torch.Tensor]:
    """Regressor state the checkpoint must provide (parameters and head buffers)."""
    state = model.state_dict()
    return {k: v for k, v in state.items() if not k.startswith(ASSET_STATE_PREFIXES)}


def _size_hint(state_dict: dict[str, torch.Tensor]) -> str:
    """The sizes one can read off HaMeR tensors, for error messages."""
    hints = []
    pos = state_dict.get(POS_EMBED_KEY)
    if pos is not None:
        hints.append(f"backbone embed_dim={pos.shape[-1]}, {pos.shape[1] - 1} patch tokens")
    blocks = {
        int(m.group(1)) for k in state_dict if (m := re.match(r"backbone\.blocks\.(\d+)\.", k))
    }
    if blocks:
        hints.append(f"depth={max(blocks) + 1}")
    layers = {int(m.group(1)) for k in state_dict if (m := re.match(_LAYER, k))}
    if layers:
        hints.append(f"head_depth={max(layers) + 1}")
    cam = state_dict.get("mano_head.deccam.weight")
    if cam is not None:
        hints.append(f"head_dim={cam.shape[-1]}")
    return ", ".join(hints) or "no recognisable HaMeR tensors"


def _convert(key: str, value: torch.Tensor) -> torch.Tensor:
    """The few tensors whose layout differs from ours."""
    if key == POS_EMBED_KEY:  # ViTPose adds the class-token slot to every patch
        return value[:, 1:] + value[:, :1]
    return value


def _mano_notes(state_dict: dict[str, torch.Tensor], model: Regressor) -> list[str]:
    """Compare the checkpoint's MANO template with the asset the model was built on."""
    template = state_dict.get("mano.v_template")
    if template is None:
        return []
    ours = (model.hand.v_template + model.frame_offset).to(template.dtype)
    if template.shape != ours.shape:
        return [
            f"the checkpoint's MANO has {template.shape[0]} vertices, the asset "
            f"'{model.hand.asset_name}' {ours.shape[0]}: HaMeR regresses MANO parameters, "
            "so use a MANO asset for its meshes and keypoints"
        ]
    gap = float((template - ours).abs().max())
    return [f"asset '{model.hand.asset_name}' vs the checkpoint's MANO template: max {gap:.2e} m"]


def import_hamer_state_dict(
    model: Regressor, checkpoint: dict[str, torch.Tensor] | dict
) -> HamerImportReport:
    """Load HaMeR's weights into `model` (in place) and say what happened to every key.

    Args:
        model: a Regressor whose sizes match the checkpoint (`hamer-h` for HaMeR's own).
        checkpoint: a Lightning checkpoint dict (with `state_dict`) or a bare state_dict.
    Raises:
        HamerCheckpointError: unknown backbone/head keys, missing model tensors, or any
            shape mismatch (the message lists them with the sizes read off the checkpoint).
    """
    report = HamerImportReport()
    if "state_dict" in checkpoint:
        state_dict = checkpoint["state_dict"]
        report.lightning_keys = sorted(k for k in checkpoint if k != "state_dict")
    else:
        state_dict = checkpoint
    targets = _model_tensors(model)
    loaded: dict[str, torch.Tensor] = {}
    unknown, mismatched = [], []
    for key, value in state_dict.items():
        ours = map_hamer_key(key)
        if ours is None:
            if key.startswith(IMPORTED_PREFIXES):
                unknown.append(key)
            else:
                report.unused[key] = _unused_reason(key)
            continue
        if ours not in targets:
            unknown.append(key)
            continue
        value = _convert(key, value)
        if tuple(value.shape) != tuple(targets[ours].shape):
            mismatched.append(
                f"{key} {tuple(state_dict[key].shape)} -> {ours} expects "
                f"{tuple(targets[ours].shape)}"
            )
            continue
        loaded[ours] = value
        report.used[key] = ours
    missing = sorted(set(targets) - set(loaded))
    problems = []
    if mismatched:
        problems.append("shape mismatches:\n    " + "\n    ".join(mismatched))
    if unknown:
        problems.append(
            f"{len(unknown)} backbone/head keys with no place in this model (e.g. {unknown[:3]})"
        )
    if not loaded and not mismatched:
        problems.append("no HaMeR backbone/head tensors found (is this a HaMeR checkpoint?)")
    elif missing:
        problems.append(
            f"{len(missing)} model tensors absent from the checkpoint (e.g. {missing[:3]})"
        )
    if problems:
        raise HamerCheckpointError(
            f"checkpoint does not fit regressor preset '{model.preset.name}' "
            f"(embed_dim={model.preset.embed_dim}, depth={model.preset.depth}, "
            f"head_dim={model.preset.head_dim}, head_depth={model.preset.head_depth}); "
            f"checkpoint has {_size_hint(state_dict)}:\n  " + "\n  ".join(problems)
        )
    with torch.no_grad():
        state = model.state_dict()
        for key, value in loaded.items():
            state[key].copy_(value.to(state[key].dtype))
    report.notes += _mano_notes(state_dict, model)
    log.info("%s", report.summary())
    return report


def load_hamer_checkpoint(
    path: str | Path,
    asset: HandAsset | str,
    preset: str | RegressorPreset = "hamer-h",
    native_frame: bool = True,
) -> tuple[Regressor, HamerImportReport]:
    """Build a Regressor on `asset` (a MANO asset for HaMeR) and load `path` into it.

    Returns the model in eval mode and the import report.
    """
    checkpoint, placeholders = load_lightning_checkpoint(path)
    model = Regressor(preset, asset, native_frame=native_frame)
    report = import_hamer_state_dict(model, checkpoint)
    report.placeholders = placeholders
    return model.eval(), report
