"""Uploaded photos -> (H, W, 3) uint8 RGB arrays, refusing what should be refused.

Accepted: JPEG, PNG and WebP (`ACCEPTED_FORMATS`). The pixel count is checked from the
header, before any pixel is decoded, so a decompression bomb costs nothing. Then the photo
is turned the way a person sees it (EXIF orientation applied) and converted to 8-bit RGB:
grayscale is replicated, 16-bit is scaled (65535 -> 255, not clipped), palette is expanded,
CMYK converted, and transparency is composited over white, as an image viewer shows it.
Refusals are `TooLarge` (too many bytes or pixels) or `UnsupportedImage` (not a JPEG, PNG
or WebP, corrupt or truncated), with a reason that says what to send instead.
"""

from __future__ import annotations

import io
import warnings

import numpy as np
from PIL import Image, ImageOps

from handtex.runtime.errors import TooLarge, UnsupportedImage

ACCEPTED_FORMATS = ("JPEG", "PNG", "WEBP")
ACCEPTED_TEXT = "JPEG, PNG or WebP"
_SIXTEEN_BIT = {"I;16", "I;16B", "I;16L", "I;16N"}
_ALPHA = {"RGBA", "LA", "PA", "La", "RGBa"}
EXIF_ORIENTATION = 0x0112  # the EXIF tag; 1 = upright


def too_large_message(size: int | None, limit: int, what: str = "request body") -> str:
    """What to say about `what` of `size` bytes (None: not known, only that it is over)."""
    got = f"{size / 1e6:.1f} MB" if size is not None else "larger than that"
    return (
        f"{what} is {got}; the limit is {limit / 1e6:g} MB (HANDTEX_MAX_BYTES): "
        "send a smaller (e.g. JPEG-compressed or downscaled) image"
    )


def _megapixels(pixels: int) -> str:
    return f"{pixels / 1e6:.1f} MP"


def open_image(data: bytes, max_pixels: int) -> Image.Image:
    """Identify `data` and check its size from the header, without decoding pixels.

    Raises:
        UnsupportedImage: not a JPEG/PNG/WebP. TooLarge: more than `max_pixels` pixels.
    """
    if not data:
        raise UnsupportedImage(f"the image file is empty; send a {ACCEPTED_TEXT} file")
    try:
        with warnings.catch_warnings():
            # Our own limit is checked below; Pillow's warning would only be noise.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError as err:
        raise TooLarge(
            f"the image is too large to decode ({err}); the limit is {_megapixels(max_pixels)}"
        ) from err
    except Exception as err:  # noqa: BLE001 - whatever Pillow trips on, the bytes are bad
        raise UnsupportedImage(
            f"could not read the upload as an image; send a {ACCEPTED_TEXT} file"
        ) from err
    if image.format not in ACCEPTED_FORMATS:
        raise UnsupportedImage(
            f"{image.format or 'this'} images are not supported; send a {ACCEPTED_TEXT} file"
        )
    width, height = image.size
    if width < 1 or height < 1:
        raise UnsupportedImage(f"the image has no pixels ({width}x{height})")
    if width * height > max_pixels:
        raise TooLarge(
            f"the image is {width}x{height} ({_megapixels(width * height)}); the limit is "
            f"{_megapixels(max_pixels)} (HANDTEX_MAX_PIXELS): downscale it or crop the hand",
        )
    return image


def to_rgb8(image: Image.Image) -> np.ndarray:
    """A decoded Pillow image in any mode -> (H, W, 3) uint8 RGB (see the module docstring)."""
    mode = image.mode
    if mode in _SIXTEEN_BIT or mode in ("I", "F"):
        values = np.asarray(image).astype(np.float64)
        # 16-bit data arrives as I;16 or as 32-bit I holding 0..65535; scale, do not clip.
        if mode in _SIXTEEN_BIT or (mode == "I" and values.max(initial=0) > 255):
            values = values / 257.0
        grey = np.clip(np.round(values), 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=-1)
    if mode == "P" and "transparency" in image.info:
        image = image.convert("RGBA")
    elif mode in ("LA", "La", "PA"):
        image = image.convert("RGBA")
    if image.mode in _ALPHA:
        image = image.convert("RGBA")
        white = Image.new("RGBA", image.size, (255, 255, 255, 255))
        image = Image.alpha_composite(white, image)
    # An RGB photo (most JPEGs) is read as it is: `convert` would copy it for nothing.
    return np.asarray(image if image.mode == "RGB" else image.convert("RGB"))


def decode_image(data: bytes, max_pixels: int) -> np.ndarray:
    """Bytes of a JPEG/PNG/WebP -> (H, W, 3) uint8 RGB as the photo is meant to be seen.

    Raises:
        TooLarge (too many pixels) or UnsupportedImage (unsupported, corrupt or truncated).
    """
    image = open_image(data, max_pixels)
    plain = _decode_plain_jpeg(data, image)
    if plain is not None:
        return plain
    try:
        image.load()
        if _turned(image):  # exif_transpose would copy an upright photo for nothing
            image = ImageOps.exif_transpose(image)
        return to_rgb8(image)
    except Image.DecompressionBombError as err:
        raise TooLarge(f"the image is too large to decode: {err}") from err
    except Exception as err:  # noqa: BLE001 - a decoder failing on user bytes is bad input
        raise UnsupportedImage(
            f"the {image.format} file is truncated or corrupt ({err}); send a complete "
            f"{ACCEPTED_TEXT} file",
        ) from err


def _decode_plain_jpeg(data: bytes, image: Image.Image) -> np.ndarray | None:
    """The common upload, an upright 8-bit RGB JPEG that ends with its EOI marker, decoded
    by libjpeg-turbo (simplejpeg) straight into an array: 0.5 ms for 640 x 480 here, against
    1.2 for OpenCV's imdecode and 2.3 for Pillow's decode and copy (the same pixels). None
    for anything else: other modes, turned photos and files without their end marker
    (truncated, which Pillow then refuses with a 415) go through Pillow."""
    if image.format != "JPEG" or image.mode != "RGB" or not data.endswith(b"\xff\xd9"):
        return None
    if _turned(image):  # simplejpeg reads the pixels as stored: EXIF orientation is not its
        return None
    import simplejpeg

    try:
        out = simplejpeg.decode_jpeg(data, colorspace="RGB")
    except ValueError:  # its decoder refuses the file: Pillow says why
        return None
    return out if out.shape == (image.height, image.width, 3) else None


def _turned(image: Image.Image) -> bool:
    """Whether the photo's EXIF orientation says it is to be turned to be seen upright."""
    return image.getexif().get(EXIF_ORIENTATION, 1) != 1
