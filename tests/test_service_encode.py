"""handtex.runtime.encode's own PNG writer: what Pillow (an independent decoder) reads back is the
image, bit for bit, for every colour type, size and content, and floats are quantised."""

import base64
import io
import json
import zlib

import numpy as np
import pytest
from PIL import Image

from handtex.runtime.encode import (
    PNG_PART_BYTES,
    NonFiniteError,
    PendingPNG,
    TopologyCache,
    adler32_combine,
    png_bytes,
    png_many,
    png_start,
    reconstruction_json,
    server_timing,
)
from handtex.runtime.pipeline import Reconstruction


def decoded(data: bytes) -> np.ndarray:
    img = Image.open(io.BytesIO(data))
    img.load()
    return np.asarray(img)


@pytest.mark.parametrize(
    "shape", [(1, 1, 3), (7, 5, 3), (48, 64, 3), (33, 17, 4), (20, 30), (20, 30, 1)]
)
def test_png_round_trips_random_and_smooth_images(shape):
    rng = np.random.default_rng(sum(shape))
    noisy = rng.integers(0, 256, shape, dtype=np.uint8)
    smooth = (np.linspace(0, 255, int(np.prod(shape))).reshape(shape)).astype(np.uint8)
    for image in (noisy, smooth):
        back = decoded(png_bytes(image))
        np.testing.assert_array_equal(back.reshape(image.shape), image)
    mode = {3: "RGB", 4: "RGBA"}.get(shape[-1] if len(shape) == 3 else 1, "L")
    assert Image.open(io.BytesIO(png_bytes(noisy))).mode == mode


def test_png_deflated_in_parts_is_one_valid_zlib_stream():
    # > 3 x PNG_PART_BYTES of filtered rows: several parts, sync-flushed then joined.
    rng = np.random.default_rng(5)
    image = np.repeat(rng.integers(0, 256, (700, 1, 3), dtype=np.uint8), 1000, axis=1)
    image[::7] = rng.integers(0, 256, image[::7].shape, dtype=np.uint8)
    assert image.size > 3 * PNG_PART_BYTES
    data = png_bytes(image)
    np.testing.assert_array_equal(decoded(data), image)
    start = data.index(b"IDAT") + 4
    length = int.from_bytes(data[start - 8 : start - 4], "big")
    raw = zlib.decompress(data[start : start + length])  # checks the stream's Adler-32 too
    assert len(raw) == image.shape[0] * (1 + image.shape[1] * 3)


def test_png_of_floats_rounds_and_clips_to_8_bit():
    image = np.array([[[0.0, 0.5, 1.0], [-0.2, 1.7, 0.25]]])
    np.testing.assert_array_equal(decoded(png_bytes(image)), [[[0, 128, 255], [0, 255, 64]]])


def test_png_many_keeps_order_and_nones():
    a = np.zeros((4, 4, 3), np.uint8)
    b = np.full((2, 3, 3), 200, np.uint8)
    out = png_many([a, None, b])
    assert out[1] is None
    np.testing.assert_array_equal(decoded(out[0]), a)
    np.testing.assert_array_equal(decoded(out[2]), b)


def _hand(**over) -> Reconstruction:
    rng = np.random.default_rng(0)
    fields = dict(
        side="right",
        image_size=(64, 48),
        bbox=np.array([1.23456, 2.0, 30.0, 40.0]),
        vertices=rng.normal(size=(5, 3)),
        faces=np.array([[0, 1, 2], [2, 3, 4]]),
        uvs=rng.random((6, 2)),
        faces_uv=np.array([[0, 1, 2], [3, 4, 5]]),
        joints=rng.normal(size=(21, 3)),
        keypoints_2d=rng.random((21, 2)) * 50,
        focal_length=(100.0, 100.0),
        principal_point=(32.0, 24.0),
        translation=np.array([0.0, 0.0, 0.5]),
        global_orient=np.zeros(3),
        hand_pose=np.zeros((15, 3)),
        betas=np.zeros(10),
    )
    fields.update(over)
    return Reconstruction(**fields)


def test_reconstruction_json_rounds_and_keeps_the_contracts_key_order():
    rec = _hand()
    body = json.loads(reconstruction_json(rec, TopologyCache(), b"png", None, {"fit": 1.5}))
    assert list(body)[:5] == ["side", "image_size", "bbox", "vertices", "faces"]
    assert list(body)[-1] == "timings_ms" and body["timings_ms"] == {"fit": 1.5}
    assert body["bbox"][0] == 1.235  # pixels to a thousandth
    np.testing.assert_allclose(body["vertices"], rec.vertices, atol=5e-7)
    assert body["faces"] == [[0, 1, 2], [2, 3, 4]] and body["texture_png"] == "cG5n"
    assert body["overlay_png"] is None and body["landmarks_2d"] is None


def test_timings_are_read_after_the_rest_of_the_body_is_written():
    order = []

    class WatchedPNG(PendingPNG):  # the texture's PNG, awaited while the hand is written
        def result(self) -> bytes:
            order.append("texture")
            return super().result()

    def timings():
        order.append("timings")
        return {"encode": 2.0}

    texture = WatchedPNG(np.zeros((4, 4, 3), np.uint8))
    body = json.loads(reconstruction_json(_hand(), TopologyCache(), texture, None, timings))
    assert order == ["texture", "timings"] and body["timings_ms"] == {"encode": 2.0}
    assert decoded(base64.b64decode(body["texture_png"])).shape == (4, 4, 3)


@pytest.mark.parametrize("field", ["vertices", "keypoints_2d", "betas"])
def test_a_non_finite_number_fails_loudly_instead_of_writing_null(field):
    rec = _hand()
    getattr(rec, field).reshape(-1)[0] = np.nan
    with pytest.raises(NonFiniteError):
        reconstruction_json(rec, TopologyCache(), None, None, {})


def test_pending_pngs_give_the_body_the_finished_ones_give():
    rec, image = _hand(), np.full((8, 8, 3), 90, np.uint8)
    pending = png_start([image, None])
    assert pending[1] is None
    finished = reconstruction_json(rec, TopologyCache(), png_bytes(image), None, {})
    assert reconstruction_json(rec, TopologyCache(), pending[0], None, {}) == finished
    assert json.loads(finished)["texture_png"] == base64.b64encode(png_bytes(image)).decode()


def test_server_timing_header_round_trips_through_the_benchmarks_reader():
    from bench.service import server_timings

    class Response:
        headers = {"server-timing": server_timing({"decode": 1.234, "fit": 12.5, "total": 99.0})}

    assert server_timings(Response()) == {"decode": 1.23, "fit": 12.5, "total": 99.0}


@pytest.mark.parametrize(
    "later",
    [(0, 0), (5, 9), (0, 12), (10, 40), (0, 40), (39, 40), (0, 300), (100, 700), (650, 700)],
)
def test_a_png_started_before_some_rows_are_final_encodes_the_final_image(later):
    # The overlay's case: the photo's rows outside `later` are deflated at once, the rest
    # (where the hands get drawn) from the final image; small and multi-part images.
    rng = np.random.default_rng(sum(later))
    height = 40 if later[1] <= 40 else 700
    photo = np.repeat(rng.integers(0, 256, (height, 1, 3), dtype=np.uint8), 900, axis=1)
    final = photo.copy()
    r0, r1 = later
    final[r0:r1, 100:400] = rng.integers(0, 256, final[r0:r1, 100:400].shape, dtype=np.uint8)
    data = PendingPNG(photo, later=later).finish(final).result()
    np.testing.assert_array_equal(decoded(data), final)
    start = data.index(b"IDAT") + 4
    zlib.decompress(data[start : start + int.from_bytes(data[start - 8 : start - 4], "big")])


@pytest.mark.parametrize(
    "later, changed",
    [
        ((10, 20), (5, 25)),
        ((300, 400), (100, 650)),
        ((0, 0), (250, 260)),
        ((200, 300), (0, 700)),
        ((650, 700), (20, 30)),
    ],
)
def test_a_pending_png_whose_later_rows_were_a_short_guess_encodes_the_final_image(later, changed):
    # The service's overlay: `later` is guessed before the hands are fitted; the rows they
    # are drawn on may reach past it, and the parts that read those rows are redone.
    rng = np.random.default_rng(changed[0])
    photo = np.repeat(rng.integers(0, 256, (700, 1, 3), dtype=np.uint8), 900, axis=1)
    final = photo.copy()
    c0, c1 = changed
    final[c0:c1, 100:400] = rng.integers(0, 256, final[c0:c1, 100:400].shape, dtype=np.uint8)
    data = PendingPNG(photo, later=later).finish(final, changed=changed).result()
    np.testing.assert_array_equal(decoded(data), final)


@pytest.mark.parametrize(
    "later, narrow, changed",
    [
        ((100, 600), (300, 400), (300, 400)),
        ((100, 600), (0, 0), (0, 0)),
        ((100, 600), (100, 600), (150, 160)),
        ((0, 700), (650, 700), (650, 700)),
        ((100, 600), (300, 400), (250, 450)),  # the narrowed rows were a guess too: redone
    ],
)
def test_a_pending_png_narrowed_to_the_drawn_rows_encodes_the_final_image(later, narrow, changed):
    # The service's overlay: rows guessed from the keypoints, then narrowed to the hands'
    # windows once the meshes are placed, then drawn.
    rng = np.random.default_rng(narrow[0])
    photo = np.repeat(rng.integers(0, 256, (700, 1, 3), dtype=np.uint8), 900, axis=1)
    final = photo.copy()
    c0, c1 = changed
    final[c0:c1, 100:400] = rng.integers(0, 256, final[c0:c1, 100:400].shape, dtype=np.uint8)
    pending = PendingPNG(photo, later=later).narrow(narrow)
    np.testing.assert_array_equal(decoded(pending.finish(final, changed=changed).result()), final)


def test_a_float_image_of_several_parts_is_the_8_bit_image_the_whole_conversion_gives():
    # Each part turns its own rows (and the row above them) into 8 bits on the pool.
    rng = np.random.default_rng(12)
    image = rng.uniform(-0.2, 1.2, (700, 900, 3)).astype(np.float32)
    want = np.clip(np.rint(np.clip(image, 0.0, 1.0) * 255.0), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(decoded(png_bytes(image)), want)


def test_a_pending_png_without_its_final_rows_says_so():
    with pytest.raises(RuntimeError, match="finish"):
        PendingPNG(np.zeros((8, 8, 3), np.uint8), later=(2, 5)).result()


def test_adler32_combine_is_the_checksum_of_the_concatenation():
    rng = np.random.default_rng(2)
    for n1, n2 in ((0, 5), (7, 0), (1, 1), (4000, 70000), (300000, 123)):
        a, b = rng.bytes(n1), rng.bytes(n2)
        assert adler32_combine(zlib.adler32(a), zlib.adler32(b), n2) == zlib.adler32(a + b)
