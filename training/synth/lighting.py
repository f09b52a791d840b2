"""Lighting a rendered hand the way a room or the sky does: an environment, a key light with
a soft shadow, skin's soft terminator and its sheen, and the hand's shadow on what is behind.

`LightingModel` holds the ranges. `draw_light(rng, model, background)` draws one scene's
light (always the same draws in the same order); `shade(...)` turns per-pixel albedo,
normals and camera-frame positions into colour:

- environment: hemisphere ambient from "up" (about the image's up, tilted) to the ground,
  coloured by the background's own mean colour (the room lights the hand);
- key light: a direction above and towards the camera, warm to cool, with "wrap" diffuse
  (light reaching a little past the terminator, reddened: skin scatters under the surface)
  and a Blinn-Phong sheen;
- soft shadow: the key light's shadow map of the whole mesh (hand and forearm) rasterized
  orthographically along the light, compared per pixel, then blurred, so fingers shade each
  other and the palm;
- drop shadow: the silhouette, offset along the light's image direction and blurred,
  darkens the background (a hand held near a wall or a table).

Camera frame: OpenCV (x right, y down, z forward); the camera is at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from training.render import interpolate, rasterize

SHADOW_MAP = 256  # shadow-map side, pixels
SHADOW_BIAS = 0.004  # m: a surface does not shadow itself


@dataclass(frozen=True)
class LightingModel:
    """Ranges (low, high), uniform.

    ambient: environment intensity; sky_ground: how much brighter "up" is than "down";
    environment_tint: share of the background's mean colour in the environment's colour;
    key: key light intensity; warmth: key light colour from cool (-1) to warm (+1);
    wrap: diffuse wrap past the terminator; specular / shininess: the sheen;
    shadow: how dark the key light's shadow is; shadow_blur: its softness (fraction of the
    hand's image size); drop_shadow_prob / drop_shadow: the chance and darkness of the
    hand's shadow on the background. exposure: the light falling on the hand (its median
    irradiance) that the camera's metering exposes for, as phones meter on the subject
    (None: no metering): the hand's light is scaled to it, so a dim key light does not
    leave a black hand in a well exposed room.
    """

    ambient: tuple[float, float] = (0.25, 0.55)
    sky_ground: tuple[float, float] = (0.1, 0.5)
    environment_tint: tuple[float, float] = (0.2, 0.6)
    key: tuple[float, float] = (0.45, 0.95)
    warmth: tuple[float, float] = (-0.6, 1.0)
    wrap: tuple[float, float] = (0.1, 0.45)
    specular: tuple[float, float] = (0.02, 0.14)
    shininess: tuple[float, float] = (6.0, 30.0)
    shadow: tuple[float, float] = (0.5, 0.9)
    shadow_blur: tuple[float, float] = (0.005, 0.03)
    drop_shadow_prob: float = 0.4
    drop_shadow: tuple[float, float] = (0.15, 0.45)
    exposure: tuple[float, float] | None = (0.7, 1.1)


@dataclass
class Light:
    """One scene's light, camera frame: `to_light` (3,) unit, `up` (3,) unit, colours (3,)."""

    to_light: np.ndarray
    up: np.ndarray
    key_rgb: np.ndarray
    sky_rgb: np.ndarray
    ground_rgb: np.ndarray
    wrap: float
    specular: float
    shininess: float
    shadow: float
    shadow_blur: float
    drop_shadow: float
    drop_offset: float
    exposure: float | None = None


def draw_light(rng: np.random.Generator, m: LightingModel, background: np.ndarray) -> Light:
    """One scene's light; `background` (H, W, 3) gives the environment its colour."""
    up = np.array([0.0, -1.0, 0.0]) + rng.normal(0.0, 0.3, 3)
    up /= np.linalg.norm(up)
    d = rng.normal(size=3) + up * rng.uniform(0.3, 1.2) + np.array([0.0, 0.0, -0.6])
    to_light = d / np.linalg.norm(d)
    warmth = rng.uniform(*m.warmth)
    key_rgb = rng.uniform(*m.key) * (1.0 + np.array([0.12, 0.0, -0.18]) * warmth)
    env = background.reshape(-1, 3).mean(0)
    env = env / max(env.mean(), 1e-3)  # its hue, not its brightness
    t = rng.uniform(*m.environment_tint)
    env = (1 - t) + t * env
    amb, contrast = rng.uniform(*m.ambient), rng.uniform(*m.sky_ground)
    drop = rng.uniform(*m.drop_shadow) if rng.random() < m.drop_shadow_prob else 0.0
    return Light(
        to_light=to_light,
        up=up,
        key_rgb=key_rgb,
        sky_rgb=amb * (1 + contrast) * env,
        ground_rgb=amb * (1 - contrast) * env,
        wrap=rng.uniform(*m.wrap),
        specular=rng.uniform(*m.specular),
        shininess=rng.uniform(*m.shininess),
        shadow=rng.uniform(*m.shadow),
        shadow_blur=rng.uniform(*m.shadow_blur),
        drop_shadow=drop,
        drop_offset=rng.uniform(0.02, 0.08),
        exposure=None if m.exposure is None else rng.uniform(*m.exposure),
    )


def light_basis(to_light: np.ndarray) -> np.ndarray:
    """(3, 3) rows e1, e2, to_light: an orthonormal frame looking along the light."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(to_light[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(to_light, helper)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(to_light, e1), to_light])


def shadow_mask(
    verts: torch.Tensor,
    faces: torch.Tensor,
    points: torch.Tensor,
    mask: torch.Tensor,
    to_light: np.ndarray,
) -> torch.Tensor:
    """(H, W) float 1 where the key light is blocked, from an orthographic shadow map.

    Args:
        verts: (1, V, 3) camera-frame mesh; faces: (F, 3).
        points: (H, W, 3) camera-frame surface position at each pixel; mask: (H, W) bool.
    """
    basis = torch.as_tensor(light_basis(to_light), dtype=verts.dtype)
    lv = verts[0] @ basis.T  # (V, 3): e1, e2, height towards the light
    lo, hi = lv[:, :2].min(0).values, lv[:, :2].max(0).values
    scale = (SHADOW_MAP - 2) / (hi - lo).max().clamp_min(1e-6)
    # Depth = distance from the light, offset far from 0 so the rasterizer's perspective
    # correction (1/z) is nearly linear, as an orthographic map needs.
    far = 10.0
    screen = torch.stack(
        [(lv[:, 0] - lo[0]) * scale + 1, (lv[:, 1] - lo[1]) * scale + 1, far - lv[:, 2]], -1
    )[None]
    frags = rasterize(screen, faces, (SHADOW_MAP, SHADOW_MAP))
    depth = torch.where(frags.mask[0], frags.depth[0], torch.full_like(frags.depth[0], 1e9))
    lp = points @ basis.T
    x = ((lp[..., 0] - lo[0]) * scale + 1).long().clamp(0, SHADOW_MAP - 1)
    y = ((lp[..., 1] - lo[1]) * scale + 1).long().clamp(0, SHADOW_MAP - 1)
    occluder = depth[y, x]
    return ((far - lp[..., 2]) > occluder + SHADOW_BIAS).float() * mask.float()


def shade(
    light: Light,
    albedo: torch.Tensor,
    normals: torch.Tensor,
    points: torch.Tensor,
    mask: torch.Tensor,
    shadow: torch.Tensor,
    hand_px: float,
) -> torch.Tensor:
    """(H, W, 3) lit colour (not clipped) from albedo (H, W, 3), unit normals (H, W, 3),
    camera-frame points (H, W, 3), the hard shadow (H, W) and the hand's size in pixels."""
    f = lambda a: torch.as_tensor(np.asarray(a), dtype=albedo.dtype)  # noqa: E731
    sigma = max(light.shadow_blur * hand_px, 0.5)
    soft = cv2.GaussianBlur(shadow.numpy(), (0, 0), sigma)
    lit = 1.0 - light.shadow * torch.from_numpy(soft).clamp(0, 1)
    n_l = normals @ f(light.to_light)
    hemi = 0.5 + 0.5 * (normals @ f(light.up))
    ambient = hemi[..., None] * f(light.sky_rgb) + (1 - hemi[..., None]) * f(light.ground_rgb)
    w = light.wrap
    diffuse = ((n_l + w) / (1 + w)).clamp_min(0.0)
    # The wrapped band past the terminator is light scattered through skin: redder.
    band = (diffuse - n_l.clamp_min(0.0)).clamp_min(0.0)
    key = n_l.clamp_min(0.0)[..., None] + band[..., None] * f([1.0, 0.55, 0.45])
    key = key * (lit[..., None] * f(light.key_rgb))
    view = -torch.nn.functional.normalize(points, dim=-1)
    half = torch.nn.functional.normalize(view + f(light.to_light), dim=-1)
    spec = (normals * half).sum(-1).clamp_min(0.0) ** light.shininess
    spec = light.specular * spec * (n_l > 0).to(albedo.dtype) * lit
    rgb = albedo * (ambient + key) + spec[..., None] * f(light.key_rgb)
    return torch.where(mask[..., None], rgb, torch.zeros_like(rgb))


def drop_shadow(
    light: Light, background: np.ndarray, alpha: np.ndarray, hand_px: float
) -> np.ndarray:
    """The background (H, W, 3) darkened by the hand's offset, blurred silhouette (H, W)."""
    if light.drop_shadow <= 0.0:
        return background
    d = light.to_light[:2]
    d = -d / max(np.linalg.norm(d), 1e-6) * light.drop_offset * 4 * hand_px
    shifted = cv2.warpAffine(
        alpha.astype(np.float32),
        np.float32([[1, 0, d[0]], [0, 1, d[1]]]),
        (alpha.shape[1], alpha.shape[0]),
    )
    soft = cv2.GaussianBlur(shifted, (0, 0), max(0.06 * hand_px, 1.0))
    return background * (1.0 - light.drop_shadow * soft[..., None])


def surface_points(verts: torch.Tensor, faces: torch.Tensor, frags) -> torch.Tensor:
    """(H, W, 3) camera-frame position of the visible surface at each pixel."""
    return interpolate(verts, frags.face_id, frags.bary, faces)[0]


def metering_gain(
    light: Light, rgb: torch.Tensor, albedo: torch.Tensor, mask: torch.Tensor
) -> float:
    """The exposure gain that brings the hand's median irradiance (lit colour over albedo,
    on the (H, W) `mask`) to `light.exposure`; 1 without metering. Kept in [0.5, 3]."""
    if light.exposure is None or not bool(mask.any()):
        return 1.0
    irradiance = rgb[mask].sum(-1) / albedo[mask].sum(-1).clamp_min(1e-3)
    return float(np.clip(light.exposure / max(float(irradiance.median()), 1e-3), 0.5, 3.0))
