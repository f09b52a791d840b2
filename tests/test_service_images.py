"""handtex.runtime.images: what photos decode to, and which are refused with which status."""

import io
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from handtex.runtime.errors import BadInput, TooLarge, UnsupportedImage
from handtex.runtime.images import decode_image

MAX_PIXELS = 50_000_000


def encode(image: Image.Image, fmt: str, **kwargs) -> bytes:
    buffer = io.BytesIO()
    image.save(buffer, format=fmt, **kwargs)
    return buffer.getvalue()


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def raw_png(width: int, height: int, bit_depth: int, colour_type: int, rows: bytes) -> bytes:
    """A PNG written by hand (for what Pillow cannot write: 16-bit RGB, bombs)."""
    header = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + png_chunk(b"IHDR", header)
        + png_chunk(b"IDAT", rows)
        + png_chunk(b"IEND", b"")
    )


def bomb_png(width: int, height: int) -> bytes:
    """A 1-bit grayscale PNG of width x height zeros: tens of KB that decode to gigapixels."""
    row = b"\x00" * (1 + (width + 7) // 8)
    packer = zlib.compressobj(9)
    data = b"".join(packer.compress(row) for _ in range(height)) + packer.flush()
    return raw_png(width, height, 1, 0, data)


def gradient(width=48, height=32) -> np.ndarray:
    x = np.linspace(0, 255, width)[None, :, None]
    y = np.linspace(0, 255, height)[:, None, None]
    return np.concatenate(
        [
            np.broadcast_to(x, (height, width, 1)),
            np.broadcast_to(y, (height, width, 1)),
            np.full((height, width, 1), 90.0),
        ],
        -1,
    ).astype(np.uint8)


def noise(width: int, height: int) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8)


@pytest.mark.parametrize("fmt", ["PNG", "JPEG", "WEBP"])
def test_accepted_formats_decode_to_rgb8(fmt):
    rgb = gradient()
    out = decode_image(encode(Image.fromarray(rgb), fmt, quality=95), MAX_PIXELS)
    assert out.shape == (32, 48, 3) and out.dtype == np.uint8
    tolerance = 0 if fmt == "PNG" else 12
    assert np.abs(out.astype(int) - rgb).max() <= tolerance


def test_grayscale_is_replicated():
    grey = gradient()[..., 0]
    out = decode_image(encode(Image.fromarray(grey), "PNG"), MAX_PIXELS)
    assert out.shape == (32, 48, 3)
    assert (out == grey[..., None]).all()


def test_rgba_is_composited_over_white():
    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[..., 0] = 200
    rgba[:2, :, 3] = 255  # top half opaque red, bottom half fully transparent
    out = decode_image(encode(Image.fromarray(rgba, "RGBA"), "PNG"), MAX_PIXELS)
    assert (out[:2] == [200, 0, 0]).all()
    assert (out[2:] == 255).all()


def test_palette_with_transparency():
    image = Image.fromarray(gradient()).convert("P")
    image.info["transparency"] = 0
    out = decode_image(encode(image, "PNG", transparency=0), MAX_PIXELS)
    assert out.shape == (32, 48, 3)


def test_16bit_grayscale_is_scaled_not_clipped():
    values = np.array([[0, 257, 32896, 65535]], np.uint16)
    out = decode_image(encode(Image.fromarray(values), "PNG"), MAX_PIXELS)
    assert out[0, :, 0].tolist() == [0, 1, 128, 255]


def test_16bit_rgb_png():
    pixels = np.array([[[65535, 0, 32896]]], ">u2")
    rows = zlib.compress(b"\x00" + pixels.tobytes())
    out = decode_image(raw_png(1, 1, 16, 2, rows), MAX_PIXELS)
    assert np.abs(out[0, 0].astype(int) - [255, 0, 128]).max() <= 1


def test_exif_orientation_is_applied():
    rgb = gradient(48, 32)
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90 CW to display"
    data = encode(Image.fromarray(rgb), "JPEG", exif=exif, quality=95)
    out = decode_image(data, MAX_PIXELS)
    assert out.shape == (48, 32, 3)
    # Displayed upright, the photo's left column (x = 0, dark red) is now the top row.
    assert np.abs(out[0].astype(int) - np.rot90(rgb, -1)[0]).max() <= 12


@pytest.mark.parametrize(
    "data, words",
    [
        (b"", "empty"),
        (b"not an image at all", "JPEG, PNG or WebP"),
        (encode(Image.fromarray(gradient()), "GIF"), "GIF images are not supported"),
        (encode(Image.fromarray(gradient()), "BMP"), "BMP images are not supported"),
        (encode(Image.fromarray(gradient()), "TIFF"), "TIFF images are not supported"),
        (encode(Image.fromarray(gradient()), "PNG")[:80], "truncated or corrupt"),
        (encode(Image.fromarray(noise(300, 300)), "JPEG")[:20_000], "truncated"),
    ],
    ids=["empty", "garbage", "gif", "bmp", "tiff", "truncated-png", "truncated-jpeg"],
)
def test_refused(data, words):
    with pytest.raises(UnsupportedImage) as err:  # the HTTP door answers it with a 415
        decode_image(data, MAX_PIXELS)
    assert words in err.value.reason


def test_too_many_pixels_is_too_large_before_decoding():
    data = encode(Image.fromarray(gradient(400, 300)), "PNG")
    with pytest.raises(TooLarge) as err:  # the HTTP door answers it with a 413
        decode_image(data, max_pixels=100_000)
    assert isinstance(err.value, BadInput)
    assert "400x300" in err.value.reason and "HANDTEX_MAX_PIXELS" in err.value.reason


@pytest.mark.parametrize("size", [(10_000, 6_000), (40_000, 40_000)], ids=["60MP", "1.6GP"])
def test_decompression_bomb_is_too_large(size):
    data = bomb_png(*size)
    assert len(data) < 300_000  # small on the wire...
    with pytest.raises(TooLarge):  # ...refused before it is gigabytes in memory
        decode_image(data, MAX_PIXELS)


@pytest.mark.parametrize(
    "options",
    [{"quality": 95}, {"quality": 60, "subsampling": 2}, {"quality": 80, "progressive": True}],
)
def test_plain_jpegs_decode_to_pillows_pixels(options):
    # The fast path (simplejpeg: an upright RGB JPEG with its end marker) against Pillow.
    from handtex.runtime.images import _decode_plain_jpeg, open_image

    for size in ((48, 64), (33, 17)):
        data = encode(Image.fromarray(noise(*size)), "JPEG", **options)
        assert data.endswith(b"\xff\xd9")
        assert _decode_plain_jpeg(data, open_image(data, 10**8)) is not None  # taken
        want = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
        got = decode_image(data, 10**8)
        assert got.shape == want.shape and got.dtype == np.uint8
        np.testing.assert_array_equal(got, want)
