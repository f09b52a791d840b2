"""Named engine configurations: the measured steps from the old renders to the realistic ones.

`PRESETS` maps a name to `SynthConfig` overrides; `ABLATION` lists them in the order the
realism benchmark (`python -m bench realism`) adds them, each row the previous one plus one
change, so every change is measured on its own. "baseline" reproduces the renders from before
the realism work byte for byte (every new effect is off and draws nothing from the rng).
"""

from __future__ import annotations

import dataclasses

from training.synth.camera_effects import CameraEffects
from training.synth.engine import SynthConfig
from training.synth.lighting import LightingModel

# Every realism knob at its "off" value: the engine as it was before them.
BASELINE: dict = {}

PRESETS: dict[str, dict] = {
    "baseline": BASELINE,
    "+views": {"view": "photo", "egocentric_prob": 0.15},
    "+forearm": {"forearm": True},
    "+seam_fill": {"seam_fill": True},
    "+lighting": {"lighting": LightingModel()},
    "+backgrounds": {"photo_like_backgrounds": 0.8},
    # Gloves, tattoos and paint as often as photos of hands show them, not as often as the
    # texture prior needs them (the skin model's own rates stay for the texture warm-up).
    "+skin": {"skin_corner_cases": {"glove": 0.015, "tattoo": 0.015, "paint": 0.01}},
    "+camera": {"camera": CameraEffects()},
    # Photos frame a hand larger than the old engine did: realhands-dev's keypoint boxes are
    # 0.39 / 0.50 / 0.96 (10/50/90 %) of the photo's shorter side.
    "+framing": {"hand_fraction": (0.3, 1.0)},
    # Fewer hands with every joint uniform in its limits (the prior's 40 %): photographed
    # hands hold things, point, spread or rest; independent random joints are rare.
    "+poses": {"pose_mode_probs": (0.1, 0.55, 0.35)},
}
# Each step adds to the one before it.
for _before, _name in zip(list(PRESETS), list(PRESETS)[1:], strict=False):
    PRESETS[_name] = {**PRESETS[_before], **PRESETS[_name]}
ABLATION: tuple[str, ...] = tuple(PRESETS)


def preset(name: str, **overrides) -> SynthConfig:
    """The `SynthConfig` of preset `name`, with `overrides` (e.g. count) on top."""
    if name not in PRESETS:
        raise KeyError(f"unknown engine preset {name!r}; known: {', '.join(PRESETS)}")
    return dataclasses.replace(SynthConfig(), **{**PRESETS[name], **overrides})
