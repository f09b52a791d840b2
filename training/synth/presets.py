"""Named engine configurations: the measured steps from the old renders to the realistic ones.

`PRESETS` maps a name to `SynthConfig` overrides; `ABLATION` lists them in the order the
realism benchmark (`python -m bench realism`) adds them, each row the previous one plus one
change, so every change is measured on its own. "baseline" reproduces the renders from before
the realism work byte for byte (every new effect is off and draws nothing from the rng); the
last row is `SynthConfig()`, the engine's default. `VARIANTS` are further named
configurations outside that chain (measured beside it, e.g. a held object with every hand).
"""

from __future__ import annotations

import dataclasses

from training.config import ConfigKeyError
from training.synth.engine import SynthConfig

# The realistic values are `SynthConfig`'s defaults; each step turns some of them on.
_REALISTIC = SynthConfig()

# Every realism knob at its "off" value: the engine as it was before them.
BASELINE: dict = {
    "view": "uniform",
    "egocentric_prob": 0.35,
    "forearm": False,
    "seam_fill": False,
    "lighting": None,
    "photo_like_backgrounds": 0.0,
    "skin_corner_cases": None,
    "camera": None,
    "hand_fraction": (0.12, 0.6),
    "pose_mode_probs": None,
    "held_object_prob": 0.0,
}

STEPS: dict[str, tuple[str, ...]] = {
    "+views": ("view",),
    "+forearm": ("forearm",),
    "+seam_fill": ("seam_fill",),
    "+lighting": ("lighting",),
    "+backgrounds": ("photo_like_backgrounds",),
    # Gloves, tattoos and paint as often as photos of hands show them, not as often as the
    # texture prior needs them (the skin model's own rates stay for the texture warm-up).
    "+skin": ("skin_corner_cases",),
    "+camera": ("camera",),
    # Photos frame a hand larger than the old engine did: realhands-dev's keypoint boxes are
    # 0.39 / 0.50 / 0.96 (10/50/90 %) of the photo's shorter side.
    "+framing": ("hand_fraction",),
    # No hands with every joint uniform in its limits (the prior's 40 %): photographed hands
    # hold things, point, spread or rest; independent random joints are rare. (Decided on
    # the calibration seed, 150 renders: 10 % uniform 0.675, none 0.726 PCK@0.10.)
    "+poses": ("pose_mode_probs",),
    # Photos of hands are mostly taken by someone else: fewer egocentric views (one's own hand
    # seen from behind the wrist, fingers away).
    "+third_person": ("egocentric_prob",),
}

# Each step adds to the one before it; the last is the engine's default.
PRESETS: dict[str, dict] = {"baseline": BASELINE}
for _name, _fields in STEPS.items():
    PRESETS[_name] = {**list(PRESETS.values())[-1], **{f: getattr(_REALISTIC, f) for f in _fields}}
ABLATION: tuple[str, ...] = tuple(PRESETS)

# Not steps of the ablation: what one change does at its extreme, beside the default.
# Held objects stay off in the default: MediaPipe reads a hand behind a cup or a phone worse
# (bench/results/realism.md), so even a quarter of the renders with one takes the default's
# PCK@0.10 below the 0.70 it must keep; these measure them beside it.
VARIANTS: dict[str, dict] = {
    # A quarter of the hands with an object (in the grasp, or a quarter of those in front).
    "+held_objects": {**PRESETS[ABLATION[-1]], "held_object_prob": 0.25},
    # Every hand with one.
    "+held_objects_all": {**PRESETS[ABLATION[-1]], "held_object_prob": 1.0},
    # The pose prior's ranges about the straight finger, not the asset's curled rest pose
    # (handtex.pose_prior): open hands straight, fingers that may hyperextend a little.
    "+straight_fingers": {**PRESETS[ABLATION[-1]], "pose_neutral": "straight"},
    # Every hand holding one, none in front.
    "+held_objects_grasp": {
        **PRESETS[ABLATION[-1]],
        "held_object_prob": 1.0,
        "held_object_front": 0.0,
    },
}


def preset(name: str | None, **overrides) -> SynthConfig:
    """The `SynthConfig` of preset `name` (None: the engine's defaults), with `overrides`
    (e.g. count) on top. An unknown name raises `ConfigKeyError` (a KeyError whose `str()`
    is the message, so a CLI can print it as it is)."""
    if name is None:
        return dataclasses.replace(SynthConfig(), **overrides)
    known = {**PRESETS, **VARIANTS}
    if name not in known:
        raise ConfigKeyError(f"unknown engine preset {name!r}; known: {', '.join(known)}")
    return dataclasses.replace(SynthConfig(), **{**known[name], **overrides})
