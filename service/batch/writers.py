"""One image's results on disk: meshes, texture, overlay, and the JSON /reconstruct answers.

Files, for an item named `NAME` (its path under the input folder, without suffix):

- `NAME.json`: the body /reconstruct answers (`handtex.runtime.encode`; hands=one: one
  hand's object, hands=all: `{image_size, hands, overlay_png, timings_ms}`; no hand with
  hands=one: the 422's `{"detail": ...}`). `texture_png`/`overlay_png` are null, as with
  `include=none`, since the PNGs sit beside it, unless `--embed-images`; `lighting` is the
  lighting fitted to the hand's skin (`handtex.lighting`).
- per hand i: `NAME_hand{i}.glb` (`handtex.runtime.glb`), `NAME_hand{i}.obj` + `.mtl` referring to
  `NAME_hand{i}_texture.png`, the 224 x 224 UV texture (row 0 at v = 1), and with format
  `albedo`, `NAME_hand{i}_albedo.png`: that texture with the fitted lighting divided out.
- `NAME_overlay.png`: the photo (at the render scale) with every hand drawn on it.

Each file is written to a temporary name and renamed, and the image's JSON (or, when JSON is
not asked for, an empty `NAME.done`) is written last: a run killed half way leaves no
marker, and a rerun redoes that image and skips every image that has one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from handtex.runtime.encode import TopologyCache, hands_json, png_bytes, reconstruction_json
from handtex.runtime.glb import OPENCV_TO_GLTF, reconstruction_glb
from handtex.runtime.pipeline import HandsResult, Reconstruction

FORMATS = ("json", "glb", "obj", "texture", "overlay", "albedo")
OBJ_MATERIAL = "hand_skin"


def parse_formats(text: str) -> tuple[str, ...]:
    """Comma list of FORMATS ("all" = every one) -> the tuple, in FORMATS order.

    Raises:
        ValueError: an unknown format, with the known ones.
    """
    items = {p.strip().lower() for p in text.split(",") if p.strip()}
    if items == {"all"} or not items:
        return FORMATS
    unknown = sorted(items - set(FORMATS))
    if unknown:
        raise ValueError(
            f"--format: unknown {', '.join(unknown)}; choose from {','.join(FORMATS)} (or all)"
        )
    return tuple(f for f in FORMATS if f in items)


def write_atomic(path: Path, data: bytes) -> None:
    """`data` into `path` by a temporary file and a rename (no half-written file survives)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def marker_path(out: Path, name: str, formats: tuple[str, ...]) -> Path:
    """The file whose presence says the item is done (written last)."""
    return out / f"{name}.json" if "json" in formats else out / f"{name}.done"


def obj_text(rec: Reconstruction, mtl_name: str) -> str:
    """Wavefront OBJ of one hand with per-corner UVs (OBJ indexes positions and UVs apart,
    so no seam splitting), in glTF's frame like the GLB (x right, y up, z to the viewer)."""
    verts = np.asarray(rec.vertices, np.float64) @ OPENCV_TO_GLTF.T
    lines = [f"# HandTex hand ({rec.side}), metres", f"mtllib {mtl_name}", "o hand"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in np.asarray(rec.uvs, np.float64)]
    lines.append(f"usemtl {OBJ_MATERIAL}")
    faces, faces_uv = np.asarray(rec.faces) + 1, np.asarray(rec.faces_uv) + 1  # 1-based
    lines += [
        f"f {a}/{ta} {b}/{tb} {c}/{tc}"
        for (a, b, c), (ta, tb, tc) in zip(faces, faces_uv, strict=True)
    ]
    return "\n".join(lines) + "\n"


def mtl_text(texture_name: str) -> str:
    return (
        f"newmtl {OBJ_MATERIAL}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
        f"map_Kd {texture_name}\n"
    )


def write_hand(
    out: Path,
    stem: str,
    rec: Reconstruction,
    formats: tuple[str, ...],
    texture_png: bytes | None = None,
) -> list[Path]:
    """A hand's mesh files and texture as `out/stem.*`; returns the paths written."""
    written = []
    base = out / stem
    if rec.texture is None:
        return written
    if "texture" in formats or "obj" in formats:
        texture_png = texture_png or png_bytes(rec.texture)
        write_atomic(base.with_name(f"{base.name}_texture.png"), texture_png)
        written.append(base.with_name(f"{base.name}_texture.png"))
    if "albedo" in formats and rec.albedo is not None:
        path = base.with_name(f"{base.name}_albedo.png")
        write_atomic(path, png_bytes(rec.albedo))
        written.append(path)
    if "glb" in formats:
        glb = reconstruction_glb(rec.vertices, rec.faces, rec.uvs, rec.faces_uv, rec.texture)
        write_atomic(base.with_suffix(".glb"), glb)
        written.append(base.with_suffix(".glb"))
    if "obj" in formats:
        mtl = base.with_suffix(".mtl")
        write_atomic(mtl, mtl_text(f"{base.name}_texture.png").encode())
        write_atomic(base.with_suffix(".obj"), obj_text(rec, mtl.name).encode())
        written += [base.with_suffix(".obj"), mtl]
    return written


def write_image_results(
    out: Path,
    name: str,
    result: HandsResult,
    hands: str,
    formats: tuple[str, ...],
    cache: TopologyCache,
    timings_ms: dict[str, float],
    embed_images: bool = False,
) -> list[Path]:
    """Every file of one image (module docstring), the marker last; returns the paths."""
    written: list[Path] = []
    wanted = embed_images or "texture" in formats or "obj" in formats
    textures = [
        png_bytes(r.texture) if wanted and r.texture is not None else None for r in result.hands
    ]
    overlay = png_bytes(result.overlay) if result.overlay is not None else None
    for i, (rec, tex) in enumerate(zip(result.hands, textures, strict=True)):
        written += write_hand(out, f"{name}_hand{i}", rec, formats, tex)
    if "overlay" in formats and overlay is not None:
        path = out / f"{name}_overlay.png"
        write_atomic(path, overlay)
        written.append(path)
    marker = marker_path(out, name, formats)
    if "json" in formats:
        texs = textures if embed_images else [None] * len(textures)
        over = overlay if embed_images else None
        albedos = [
            png_bytes(r.albedo)
            if embed_images and "albedo" in formats and r.albedo is not None
            else None
            for r in result.hands
        ]
        if hands == "all":
            body = hands_json(result, cache, texs, over, timings_ms, albedos)
        else:
            body = reconstruction_json(
                result.hands[0], cache, texs[0], over, timings_ms, albedos[0]
            )
        write_atomic(marker, body)
    else:
        write_atomic(marker, b"")
    return [*written, marker]


def write_refusal(out: Path, name: str, detail: str, formats: tuple[str, ...]) -> Path:
    """What /reconstruct answers when it refuses an image (e.g. no hand with hands=one)."""
    marker = marker_path(out, name, formats)
    write_atomic(marker, json.dumps({"detail": detail}).encode() if "json" in formats else b"")
    return marker
