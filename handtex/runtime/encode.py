"""Results -> response bytes: PNG, base64, the /reconstruct JSON, Server-Timing headers.

Numbers are rounded to what they mean (vertices and translation to the micrometre, pixels
to a thousandth, angles and betas to 1e-6) so the JSON stays small; faces and UVs are the
same for every request of a side and their JSON text is built once (`TopologyCache`).
"""

from __future__ import annotations

import base64
import struct
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import orjson
from isal import isal_zlib

from handtex.runtime.pipeline import HandsResult, Reconstruction

# ISA-L's deflate (a zlib stream any PNG reader inflates) at its level 1: on a 640 x 480
# overlay 1.4 ms and 177 kB, against zlib's level 1 at 6.3 ms and 189 kB (this CPU).
PNG_COMPRESS_LEVEL = 1
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_FILTER_UP = 2  # each byte minus the byte above it (PNG spec, section 9)
PNG_COLOUR_TYPES = {1: 0, 3: 2, 4: 6}  # channels -> greyscale, RGB, RGBA
# Filtered bytes deflated per job at most: a 640 x 480 image is 2 parts, one per pool
# thread (in /reconstruct 64 and 128 kB parts encoded 0.3-0.7 ms slower, measured).
PNG_PART_BYTES = 1 << 19
# The rows a request waits for (the overlay's where the hands are drawn) go to both threads.
LATER_PARTS = 2
ZLIB_HEADER = b"\x78\x01"  # deflate, 32 KiB window, "fastest" (RFC 1950; 0x7801 % 31 == 0)


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    crc = isal_zlib.crc32(data, isal_zlib.crc32(tag))  # of tag + data, without copying data
    return b"".join((struct.pack(">I", len(data)), tag, data, struct.pack(">I", crc & 0xFFFFFFFF)))


def _to_8bit(values: np.ndarray) -> np.ndarray:
    """Floats in [0, 1] -> uint8, x 255 rounded to nearest (even on ties) and saturated."""
    import cv2  # 5x numpy's chain

    return cv2.convertScaleAbs(np.clip(values, 0.0, 1.0), alpha=255.0)


def _image_rows(image: np.ndarray) -> tuple[bytes, np.ndarray]:
    """An image -> its IHDR data and its rows (H, W C): uint8, or floats in [0, 1] that each
    part turns into 8 bits on the pool (`_filter_rows`), off the request's thread."""
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[..., None]
    height, width, channels = image.shape
    header = struct.pack(">IIBBBBB", width, height, 8, PNG_COLOUR_TYPES[channels], 0, 0, 0)
    return header, image.reshape(height, width * channels)


def _filter_rows(rows: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """PNG's "Up" filter of rows [lo, hi) of (H, W C) `rows` -> (hi - lo, 1 + W C): each byte
    minus the byte above it, modulo 256, as the spec says (above row 0: zeros)."""
    if rows.dtype != np.uint8:  # float rows: to 8 bits the ones this part reads
        start = max(0, lo - 1)
        return _filter_rows(_to_8bit(rows[start:hi]), lo - start, hi - start)
    out = np.empty((hi - lo, rows.shape[1] + 1), np.uint8)
    out[:, 0] = PNG_FILTER_UP
    if lo == 0:
        out[0, 1:] = rows[0]
        np.subtract(rows[1:hi], rows[: hi - 1], out=out[1:, 1:])
    else:
        np.subtract(rows[lo:hi], rows[lo - 1 : hi - 1], out=out[:, 1:])
    return out


def _deflate_rows(
    rows: np.ndarray, lo: int, hi: int, level: int, last: bool
) -> tuple[bytes, int, int]:
    """Rows [lo, hi) filtered and raw-deflated, on a pool thread -> (deflate, Adler-32,
    length). Every part but the last ends on a sync flush (byte-aligned, not final), so the
    parts concatenate into one valid deflate stream, as pigz does."""
    data = memoryview(_filter_rows(rows, lo, hi)).cast("B")
    packer = isal_zlib.compressobj(level, isal_zlib.DEFLATED, -15)  # -15: raw, no header
    out = packer.compress(data) + packer.flush(
        isal_zlib.Z_FINISH if last else isal_zlib.Z_SYNC_FLUSH
    )
    return out, isal_zlib.adler32(data), len(data)


ADLER_BASE = 65521  # RFC 1950: the largest prime below 2^16


def adler32_combine(first: int, second: int, second_length: int) -> int:
    """The Adler-32 of A + B from those of A and B and B's length (RFC 1950's sums: the
    running sum a restarts at 1 in B, so B's a and b shift by A's a - 1, b by it per byte)."""
    a1, b1 = first & 0xFFFF, first >> 16
    a2, b2 = second & 0xFFFF, second >> 16
    a = (a1 + a2 - 1) % ADLER_BASE
    b = (b1 + b2 + second_length * (a1 - 1)) % ADLER_BASE
    return (b << 16) | a


# ISA-L releases the GIL: parts of the texture and the overlay deflate side by side.
_PNG_POOL = ThreadPoolExecutor(max_workers=2, thread_name_prefix="handtex-png")


@dataclass
class _Part:
    """Filtered rows [lo, hi) of a pending PNG and their deflate job (None: not started)."""

    lo: int
    hi: int
    job: Future | None = None


class PendingPNG:
    """One image's PNG being filtered and deflated on the encode pool; `result()` waits for
    its bytes.

    `later` (r0, r1): rows of `image` that are not final yet (the service's overlay, whose
    rows away from the hands are the photo's: they deflate while the hands are fitted,
    textured and drawn). Everything else starts now; `narrow` starts more once the rows to
    come are known better, and `finish(final_image)` the rest, with any started part the
    final image changes after all. The pool reads the images' pixels as it goes: they must
    not change until `result()`.
    """

    def __init__(
        self,
        image: np.ndarray,
        compress_level: int = PNG_COMPRESS_LEVEL,
        later: tuple[int, int] | None = None,
    ) -> None:
        self._header, self._rows = _image_rows(image)
        self._level = compress_level
        self._height = height = len(self._rows)
        step = max(1, PNG_PART_BYTES // (self._rows.shape[1] + 1))  # rows per part
        self._later = self._waiting_rows(later)
        w0, w1 = self._later
        self._parts = [
            _Part(i, min(hi, i + step), None)
            for lo, hi in ((0, w0), (w0, w1), (w1, height))
            for i in range(lo, hi, step)
        ]
        for part in self._parts:
            if not w0 <= part.lo < w1:
                self._submit(part, self._rows)
        self._bytes: bytes | None = None

    def _waiting_rows(self, later: tuple[int, int] | None) -> tuple[int, int]:
        """Image rows [r0, r1) still to come -> the filtered rows that wait for them: filtered
        row r reads image rows r and r - 1, so [r0, r1 + 1); (H, H) when none."""
        if later is None or min(later[1], self._height) <= max(later[0], 0):
            return (self._height, self._height)
        return (max(0, later[0]), min(self._height, later[1] + 1))

    def _submit(self, part: _Part, rows: np.ndarray) -> None:
        part.job = _PNG_POOL.submit(
            _deflate_rows, rows, part.lo, part.hi, self._level, part.hi == self._height
        )

    def narrow(self, later: tuple[int, int]) -> PendingPNG:
        """The rows still to come are now known to be only `later` (r0, r1), within the first
        ones (the service's: the hands' windows once their meshes are placed): the waiting
        rows outside it start now. Returns self."""
        w0, w1 = self._waiting_rows(later)
        parts = []
        for part in self._parts:
            if part.job is not None:
                parts.append(part)
                continue
            cut0, cut1 = min(max(part.lo, w0), part.hi), max(min(part.hi, w1), part.lo)
            for lo, hi, wait in (
                (part.lo, cut0, False),
                (cut0, cut1, True),
                (cut1, part.hi, False),
            ):
                if hi > lo:
                    parts.append(_Part(lo, hi))
                    if not wait:
                        self._submit(parts[-1], self._rows)
        self._parts = parts
        return self

    def finish(self, image: np.ndarray, changed: tuple[int, int] | None = None) -> PendingPNG:
        """Give the final image (same shape) for the rows still to come; returns self.

        changed: the rows [c0, c1) where `image` may differ from the first image (default:
        `later`). A part already started that reads any of them is started again from
        `image`, so a `later` that was a guess (the service's, from the hands' keypoints)
        costs only the parts it missed when it was too small. The rows still to come are
        deflated in `LATER_PARTS` parts: the request waits for them, on both pool threads."""
        c0, c1 = self._later if changed is None else changed
        rows = _image_rows(image)[1]
        parts = []
        for part in self._parts:
            if part.job is None:  # waiting: split for the pool's threads
                size = max(1, -(-(part.hi - part.lo) // LATER_PARTS))
                for lo in range(part.lo, part.hi, size):
                    parts.append(_Part(lo, min(part.hi, lo + size)))
                    self._submit(parts[-1], rows)
                continue
            # part filters rows lo..hi-1, which read image rows lo-1..hi-1
            if c0 < c1 and max(0, part.lo - 1) < c1 and c0 < part.hi:
                self._submit(part, rows)
            parts.append(part)
        self._parts = parts
        return self

    def result(self) -> bytes:
        if self._bytes is None:
            if any(part.job is None for part in self._parts):
                raise RuntimeError("PendingPNG: finish(image) was not called for its rows")
            parts = [part.job.result() for part in self._parts]
            checksum = 1  # Adler-32 of nothing
            for _, adler, length in parts:
                checksum = adler32_combine(checksum, adler, length)
            stream = ZLIB_HEADER + b"".join(p[0] for p in parts) + struct.pack(">I", checksum)
            self._bytes = b"".join(
                (
                    PNG_SIGNATURE,
                    _png_chunk(b"IHDR", self._header),
                    _png_chunk(b"IDAT", stream),
                    _png_chunk(b"IEND", b""),
                )
            )
        return self._bytes


def png_start(
    images: list[np.ndarray | None], compress_level: int = PNG_COMPRESS_LEVEL
) -> list[PendingPNG | None]:
    """Start the PNG of each image, (H, W) or (H, W, 1|3|4) uint8 or float in [0, 1], 8-bit;
    None stays None. The caller can do other work (e.g. write the JSON around the images)
    before it asks for the bytes.

    Written here rather than by Pillow: every row is filtered with PNG's "Up" filter in one
    numpy subtraction and deflated by ISA-L (`PNG_COMPRESS_LEVEL`), in `PNG_PART_BYTES`
    parts on two threads. Pillow tries its filters row by row and deflates with zlib on one
    thread: for a 640 x 480 overlay 16 ms against 2 ms here (photos are smooth from row to
    row, so "Up" alone does well).
    """
    return [None if image is None else PendingPNG(image, compress_level) for image in images]


def png_many(
    images: list[np.ndarray | None], compress_level: int = PNG_COMPRESS_LEVEL
) -> list[bytes | None]:
    """PNG file bytes of each image (`png_start`), None staying None."""
    return [None if p is None else p.result() for p in png_start(images, compress_level)]


def png_bytes(image: np.ndarray, compress_level: int = PNG_COMPRESS_LEVEL) -> bytes:
    """`png_many` of one image."""
    return png_many([image], compress_level)[0]


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


class NonFiniteError(ValueError):
    """A NaN or infinity in a response: it would make invalid JSON (orjson writes null)."""


def _rounded(a, decimals: int) -> np.ndarray:
    """`a` as a C-contiguous float64 array rounded to `decimals` (orjson writes it directly)."""
    out = np.round(np.ascontiguousarray(a, np.float64), decimals)
    if not np.isfinite(out).all():
        raise NonFiniteError(f"a non-finite number in a {out.shape} array of the response")
    return out


def _dumps(obj) -> bytes:
    """JSON bytes; numpy arrays written by orjson (10x `json.dumps` of `tolist()` here)."""
    return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)


Timings = dict[str, float] | Callable[[], dict[str, float]]
Png = bytes | PendingPNG | None


def _timings(timings: Timings) -> dict[str, float]:
    # A callable is read last, once the rest of the body is written, so the stage timings it
    # returns can include the JSON's own encoding (`timings_ms` is the body's last key).
    return timings() if callable(timings) else timings


class TopologyCache:
    """JSON of faces, uv and faces_uv per side (they never change between requests)."""

    def __init__(self) -> None:
        self._text: dict[tuple[str, int], bytes] = {}

    def text(self, side: str, faces: np.ndarray, uvs: np.ndarray, faces_uv: np.ndarray) -> bytes:
        key = (side, id(faces))
        if key not in self._text:
            self._text[key] = _dumps(
                {
                    "faces": np.ascontiguousarray(faces, np.int64),
                    "uv": _rounded(uvs, 6),
                    "faces_uv": np.ascontiguousarray(faces_uv, np.int64),
                }
            )[1:-1]
        return self._text[key]


def _number(value: float, decimals: int) -> float:
    value = round(float(value), decimals)
    if not np.isfinite(value):
        raise NonFiniteError(f"a non-finite number ({value}) in the response")
    return value


def _optional(value: float | None, decimals: int = 6) -> float | None:
    return None if value is None else _number(value, decimals)


def handedness_score(rec: Reconstruction) -> float | None:
    """The landmark network's probability that `rec` is the side it was reconstructed as."""
    return None if rec.hand is None else float(rec.hand.side_score(rec.side))


def reconstruction_json(
    rec: Reconstruction,
    cache: TopologyCache,
    texture_png: Png,
    overlay_png: Png,
    timings_ms: Timings,
    albedo_png: Png = None,
) -> bytes:
    """The /reconstruct body (schemas.ReconstructResponse, keys in the contract's order).

    texture_png, overlay_png, albedo_png: PNG bytes, `PendingPNG`s (awaited once the rest is
    written) or None. timings_ms: the stage timings, or a callable giving them once all else
    is written.
    """
    body = _hand_text(rec, cache, texture_png, overlay_png, albedo_png)
    return b"".join((*body, b', "timings_ms": ', _dumps(_timings(timings_ms)), b"}"))


def hands_json(
    result: HandsResult,
    cache: TopologyCache,
    texture_pngs: list[Png],
    overlay_png: Png,
    timings_ms: Timings,
    albedo_pngs: list[Png] | None = None,
) -> bytes:
    """The /reconstruct body for hands=all (schemas.HandsResponse); `timings_ms` as in
    `reconstruction_json`; `albedo_pngs` one per hand, or None for none."""
    albedos = albedo_pngs if albedo_pngs is not None else [None] * len(result.hands)
    hands = [
        b"".join(
            (
                *_hand_text(rec, cache, tex, None, albedo),
                b', "timings_ms": ',
                _dumps(rec.timings_ms),
                b"}",
            )
        )
        for rec, tex, albedo in zip(result.hands, texture_pngs, albedos, strict=True)
    ]
    w, h = result.image_size
    head = f'{{"image_size": [{int(w)}, {int(h)}], "hands": ['.encode()
    return b"".join(
        (
            head,
            b", ".join(hands),
            b'], "overlay_png": ',
            *_png_json(overlay_png),
            b', "timings_ms": ',
            _dumps(_timings(timings_ms)),
            b"}",
        )
    )


def _hand_text(
    rec: Reconstruction,
    cache: TopologyCache,
    texture_png: Png,
    overlay_png: Png,
    albedo_png: Png = None,
) -> tuple[bytes, ...]:
    """One hand's JSON object up to, not including, its `timings_ms` and closing brace, in
    pieces: the caller joins the body once (each `+` of half a megabyte is a copy)."""
    hand = rec.hand
    head = {
        "side": rec.side,
        "image_size": [int(rec.image_size[0]), int(rec.image_size[1])],
        "bbox": _rounded(rec.bbox, 3),
        "vertices": _rounded(rec.vertices, 6),
    }
    tail = {
        "joints_3d": _rounded(rec.joints, 6),
        "keypoints_2d": _rounded(rec.keypoints_2d, 3),
        "landmarks_2d": _rounded(hand.keypoints, 3) if hand is not None else None,
        "presence": _optional(hand.presence) if hand is not None else None,
        "handedness_score": _optional(handedness_score(rec)),
        "detection_score": _optional(hand.detection_score) if hand is not None else None,
        "fit": None
        if rec.fit is None
        else {
            "residual_px_before": _number(rec.fit.residual_px_before, 3),
            "residual_px_after": _number(rec.fit.residual_px_after, 3),
            "iterations": int(rec.fit.iterations),
        },
        "camera": {
            "focal_length": _rounded(rec.focal_length, 3),
            "principal_point": _rounded(rec.principal_point, 3),
            "translation": _rounded(rec.translation, 6),
        },
        "mano": {
            "global_orient": _rounded(rec.global_orient.reshape(-1), 6),
            "hand_pose": _rounded(rec.hand_pose.reshape(-1), 6),
            "betas": _rounded(rec.betas.reshape(-1), 6),
        },
        "texture_samples": int(rec.texture_samples),
        "lighting": None if rec.lighting is None else rec.lighting.to_json(),
    }
    topology = cache.text(rec.side, rec.faces, rec.uvs, rec.faces_uv)
    # The images last: written while they deflate, the rest costs no time of its own.
    return (
        _dumps(head)[:-1],
        b", ",
        topology,
        b", ",
        _dumps(tail)[1:-1],
        b', "texture_png": ',
        *_png_json(texture_png),
        b', "albedo_png": ',
        *_png_json(albedo_png),
        b', "overlay_png": ',
        *_png_json(overlay_png),
    )


def _png_json(png: Png) -> tuple[bytes, ...]:
    """A PNG (bytes, pending, or None) as a JSON value, in pieces: its base64 string, or
    null."""
    if isinstance(png, PendingPNG):
        png = png.result()
    return (b"null",) if png is None else (b'"', base64.b64encode(png), b'"')


def server_timing(timings_ms: dict[str, float]) -> str:
    """A `Server-Timing` header value (browsers' devtools show it)."""
    return ", ".join(f"{name};dur={ms:.2f}" for name, ms in timings_ms.items())
