"""The API through httpx (FastAPI's TestClient) on tiny models: the JSON contract, GLB, the
texture endpoint, health/readiness/info/metrics, the API key, and every bad input of
issue 7 item 3 with its status code and message, the server serving on after each."""

import base64
import io
import json
import time
from pathlib import Path

import numpy as np
import pytest
from _service_models import tiny_model_dir
from fastapi.testclient import TestClient
from PIL import Image
from test_service_images import bomb_png, encode, gradient, noise

from service.app import create_app
from service.config import Settings

DATA = Path(__file__).parent / "data"
PHOTO = (DATA / "hand.jpg").read_bytes()
BBOX = ",".join(str(v) for v in json.loads((DATA / "hand.json").read_text())["bbox"])
META = json.loads((DATA / "hand.json").read_text())
CONTRACT_KEYS = [
    "side",
    "image_size",
    "bbox",
    "vertices",
    "faces",
    "uv",
    "faces_uv",
    "joints_3d",
    "keypoints_2d",
    "landmarks_2d",
    "presence",
    "handedness_score",
    "detection_score",
    "fit",
    "camera",
    "mano",
    "texture_samples",
    "lighting",
    "texture_png",
    "albedo_png",
    "overlay_png",
    "timings_ms",
]
HANDS_KEYS = ["image_size", "hands", "overlay_png", "timings_ms"]
BLANK = encode(Image.fromarray(np.full((480, 640, 3), 200, np.uint8)), "PNG")


def started(settings: Settings) -> TestClient:
    client = TestClient(create_app(settings))
    client.__enter__()
    deadline = time.monotonic() + 60
    while client.get("/readyz").status_code != 200:
        assert time.monotonic() < deadline, client.get("/readyz").json()
        time.sleep(0.02)
    return client


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return tiny_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def client(model_dir):
    c = started(Settings(model_dir=model_dir))
    yield c
    c.__exit__(None, None, None)


@pytest.fixture(scope="module")
def limited(model_dir):
    """Small limits, so that the 413s are cheap to provoke."""
    c = started(
        Settings(model_dir=model_dir, max_bytes=100_000, max_pixels=400_000, max_samples=50)
    )
    yield c
    c.__exit__(None, None, None)


@pytest.fixture(scope="module")
def keyed(model_dir):
    c = started(Settings(model_dir=model_dir, api_key="s3cret-key"))
    yield c
    c.__exit__(None, None, None)


def post_photo(client, data=PHOTO, filename="hand.jpg", mime="image/jpeg", **fields):
    return client.post("/reconstruct", files={"image": (filename, data, mime)}, data=fields)


def png_of(b64: str) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(b64))))


def samples(n=20, seed=0):
    rng = np.random.default_rng(seed)
    return {"uv": rng.random((n, 2)).tolist(), "rgb": rng.random((n, 3)).tolist()}


# -- what works ------------------------------------------------------------------------------


def test_the_overlay_and_texture_pngs_are_the_pipelines_images(client, model_dir):
    # The overlay's PNG starts on the photo's rows before the hands are drawn, the texture's
    # while the overlay is drawn: the bytes must still be exactly the finished images.
    from handtex.runtime.images import decode_image
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline

    photo = decode_image(PHOTO, 10**8)
    box = np.array([float(v) for v in BBOX.split(",")])
    pipe = Pipeline(load_models(model_dir))
    for hands in ("one", "all"):
        want = pipe.reconstruct_hands(photo, "auto", box, hands)
        body = post_photo(client, bbox=BBOX, hands=hands).json()
        np.testing.assert_array_equal(png_of(body["overlay_png"]), want.overlay)
        hand = body if hands == "one" else body["hands"][0]
        np.testing.assert_array_equal(
            png_of(hand["texture_png"]), np.round(want.hands[0].texture * 255).astype(np.uint8)
        )


def test_the_door_answers_what_the_core_encodes(client, model_dir):
    # The HTTP door sequences the core's steps itself (to deflate PNGs between them): its
    # body is the core's plain sequence, encoded, but for the timings and for how the PNGs
    # are deflated (in parts there: the same pixels, other bytes).
    from handtex.runtime.encode import TopologyCache, hands_json, png_bytes, reconstruction_json
    from handtex.runtime.images import decode_image
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline

    photo = decode_image(PHOTO, 10**8)
    box = np.array([float(v) for v in BBOX.split(",")])
    pipe = Pipeline(load_models(model_dir))
    for hands in ("one", "all"):
        want = pipe.reconstruct_hands(photo, "auto", box, hands)
        textures = [png_bytes(r.texture) for r in want.hands]
        if hands == "one":
            text = reconstruction_json(
                want.hands[0], TopologyCache(), textures[0], png_bytes(want.overlay), {}
            )
        else:
            text = hands_json(want, TopologyCache(), textures, png_bytes(want.overlay), {})
        body = post_photo(client, bbox=BBOX, hands=hands).json()
        expected = json.loads(text)
        for d in (body, expected, *body.get("hands", []), *expected.get("hands", [])):
            d.pop("timings_ms", None)
            for key in ("overlay_png", "texture_png"):
                d[key] = png_of(d[key]).tolist() if d.get(key) else d.get(key)
        assert body == expected


@pytest.mark.parametrize("reach", [0.0, -0.5])
def test_an_overlay_png_started_on_a_wrong_guess_of_the_hands_rows_is_still_exact(
    client, model_dir, monkeypatch, reach
):
    # The photo's rows are deflated before the fit on a guess of where the mesh will be
    # drawn (`Pipeline.expected_rows`); a guess that is too small (the mesh reaches past the
    # keypoints' box, or the box shrinks to nothing) re-encodes the rows it missed.
    import handtex.runtime.pipeline
    from handtex.runtime.images import decode_image
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline

    monkeypatch.setattr(handtex.runtime.pipeline, "MESH_REACH", reach)
    photo = decode_image(PHOTO, 10**8)
    want = Pipeline(load_models(model_dir)).reconstruct_hands(photo, "auto", None, "one")
    guess = Pipeline.expected_rows([want.hands[0].hand], (640, 480), 480)
    drawn = Pipeline.drawn_rows([r.view for r in want.hands])
    assert guess[0] > drawn[0] or guess[1] < drawn[1]  # the guess misses rows it draws on
    body = post_photo(client).json()
    np.testing.assert_array_equal(png_of(body["overlay_png"]), want.overlay)


def test_reconstruct_json_contract(client):
    r = post_photo(client, bbox=BBOX)
    assert r.status_code == 200, r.text
    body = r.json()
    assert list(body) == CONTRACT_KEYS
    assert body["side"] == "right" and body["image_size"] == [640, 480]
    assert np.allclose(body["bbox"], [float(v) for v in BBOX.split(",")])
    v, f = np.array(body["vertices"]), np.array(body["faces"])
    assert v.shape == (1609, 3) and f.shape == (3196, 3) and f.max() == 1608
    assert np.array(body["uv"]).shape[1] == 2
    assert np.array(body["faces_uv"]).shape == (3196, 3)
    assert np.array(body["joints_3d"]).shape == (21, 3)
    assert np.array(body["keypoints_2d"]).shape == (21, 2)
    cam = body["camera"]
    assert cam["principal_point"] == [320.0, 240.0] and len(cam["translation"]) == 3
    assert cam["focal_length"][0] == pytest.approx(5000 / 256 * 640)
    assert v[:, 2].min() > 0  # in front of the camera
    mano = body["mano"]
    assert [len(mano[k]) for k in ("global_orient", "hand_pose", "betas")] == [3, 45, 10]
    assert png_of(body["texture_png"]).shape == (224, 224, 3)
    assert png_of(body["overlay_png"]).shape == (480, 640, 3)
    assert body["texture_samples"] > 100
    stages = body["timings_ms"]
    assert {
        "decode",
        "frontend",
        "landmark_network",
        "fit",
        "completer",
        "keep_observed",
        "overlay",
        "encode",
        "total",
    } <= set(stages)
    assert "palm_detector" not in stages  # the box was given: no detector
    assert "regressor" not in stages  # HANDTEX_MESH=fit (the default): the mesh is fitted
    assert stages["total"] >= stages["fit"] > 0
    assert "fit;dur=" in r.headers["server-timing"]
    # The landmark network reads the hand in the box (a synthetic render, hand.json's truth).
    landmarks = np.array(body["landmarks_2d"])
    error = np.linalg.norm(landmarks - np.array(META["keypoints_2d"])[:, :2], axis=1)
    assert landmarks.shape == (21, 2) and np.median(error) < 0.1 * 127  # box side 127 px
    assert body["presence"] > 0.5 and body["handedness_score"] > 0.5  # side auto: right
    assert body["detection_score"] is None
    # The mesh is fitted to those landmarks: its keypoints meet them.
    fit = body["fit"]
    assert fit["residual_px_after"] < fit["residual_px_before"] and fit["iterations"] >= 1
    mesh_to_landmarks = np.linalg.norm(np.array(body["keypoints_2d"]) - landmarks, axis=1)
    assert np.median(mesh_to_landmarks) < 0.05 * 127
    assert np.isclose(np.mean(mesh_to_landmarks), fit["residual_px_after"], rtol=0.05)


def test_regressor_mesh_mode(model_dir):
    c = started(Settings(model_dir=model_dir, mesh="regressor"))
    try:
        body = post_photo(c, bbox=BBOX, include="none").json()
        assert body["fit"] is None and "regressor" in body["timings_ms"]
        assert np.array(body["landmarks_2d"]).shape == (21, 2)  # the front end still runs
        assert c.get("/v1/info").json()["mesh"] == "regressor"
    finally:
        c.__exit__(None, None, None)


def test_reconstruct_finds_the_hand_without_a_box(client):
    body = post_photo(client, include="none").json()
    assert list(body) == CONTRACT_KEYS and body["side"] == "right"
    assert 0.5 < body["detection_score"] <= 1 and "palm_detector" in body["timings_ms"]
    # The box reported is the box of the landmark keypoints, around the true hand.
    box, truth = np.array(body["bbox"]), np.array(META["bbox"])
    assert np.allclose(box, [*np.min(body["landmarks_2d"], 0), *np.max(body["landmarks_2d"], 0)])
    overlap = np.minimum(box[2:], truth[2:]) - np.maximum(box[:2], truth[:2])
    inter = np.prod(np.clip(overlap, 0, None))
    union = np.prod(box[2:] - box[:2]) + np.prod(truth[2:] - truth[:2]) - inter
    assert inter / union > 0.6


def test_reconstruct_all_hands(client):
    r = post_photo(client, hands="all")
    assert r.status_code == 200, r.text
    body = r.json()
    assert list(body) == HANDS_KEYS and body["image_size"] == [640, 480]
    assert len(body["hands"]) == 1
    hand = body["hands"][0]
    assert list(hand) == CONTRACT_KEYS and hand["overlay_png"] is None and hand["texture_png"]
    assert {"fit", "completer", "total"} <= set(hand["timings_ms"])
    assert png_of(body["overlay_png"]).shape == (480, 640, 3)
    assert {"palm_detector", "landmark_network", "fit", "encode", "total"} <= set(
        body["timings_ms"]
    )
    # A photo with no hand: an empty list, not an error.
    body = post_photo(client, BLANK, "blank.png", "image/png", hands="all").json()
    assert body["hands"] == [] and body["image_size"] == [640, 480]
    assert png_of(body["overlay_png"]).shape == (480, 640, 3)  # the photo itself


def test_given_side_overrides_handedness(client):
    body = post_photo(client, bbox=BBOX, side="left", include="none").json()
    assert body["side"] == "left" and body["handedness_score"] < 0.5  # the network: right
    right = post_photo(client, bbox=BBOX, side="right", include="none").json()
    assert body["handedness_score"] == pytest.approx(1 - right["handedness_score"], abs=1e-5)
    assert body["landmarks_2d"] == right["landmarks_2d"]  # the side does not change them


def test_reconstruct_include_and_side(client):
    body = post_photo(client, bbox=BBOX, include="texture", side="left").json()
    assert body["side"] == "left" and body["overlay_png"] is None and body["texture_png"]
    body = post_photo(client, include="none").json()
    assert body["texture_samples"] == 0
    assert body["texture_png"] is None and body["overlay_png"] is None
    assert "completer" not in body["timings_ms"]
    body = post_photo(client, include="overlay").json()
    assert body["texture_png"] is None and body["overlay_png"]
    body = post_photo(client, include="").json()  # an empty form field is an absent one
    assert body["texture_png"] and body["overlay_png"]


def test_reconstruct_albedo_and_lighting_on_request(client, model_dir):
    from handtex.runtime.images import decode_image
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline

    body = post_photo(client, bbox=BBOX).json()  # the default: texture and overlay
    assert body["albedo_png"] is None and body["lighting"] is None
    body = post_photo(client, bbox=BBOX, include="texture,ALBEDO").json()
    assert body["overlay_png"] is None and body["texture_png"]
    assert body["lighting"]["model"] == "sh2_grey" and len(body["lighting"]["coefficients"]) == 9
    assert body["lighting"]["samples"] > 0
    # The PNG is the core's albedo, and asking for it leaves the texture as it was.
    photo = decode_image(PHOTO, 10**8)
    box = np.array([float(v) for v in BBOX.split(",")])
    want = Pipeline(load_models(model_dir)).reconstruct_hands(photo, "auto", box, albedo=True)
    rec = want.hands[0]
    np.testing.assert_array_equal(
        png_of(body["albedo_png"]), np.round(rec.albedo * 255).astype(np.uint8)
    )
    np.testing.assert_array_equal(
        png_of(body["texture_png"]), np.round(rec.texture * 255).astype(np.uint8)
    )
    assert body["lighting"] == rec.lighting.to_json()
    # Only the albedo: the texture is computed but not sent.
    body = post_photo(client, bbox=BBOX, include="albedo").json()
    assert body["texture_png"] is None and body["albedo_png"] and body["lighting"]
    body = post_photo(client, bbox=BBOX, include="albedo", hands="all").json()
    assert body["hands"][0]["albedo_png"] and body["overlay_png"] is None


def test_reconstruct_glb(client):
    r = post_photo(client, bbox=BBOX, format="glb")
    assert r.status_code == 200
    assert r.headers["content-type"] == "model/gltf-binary"
    assert r.content[:4] == b"glTF"
    assert 'filename="hand.glb"' in r.headers["content-disposition"]


def test_reconstruct_glb_all_hands(client):
    import trimesh

    r = post_photo(client, hands="all", format="glb")
    assert r.status_code == 200 and 'filename="hands.glb"' in r.headers["content-disposition"]
    scene = trimesh.load(io.BytesIO(r.content), file_type="glb")
    assert list(scene.geometry) == ["hand_0_right"]
    r = post_photo(client, BLANK, "blank.png", "image/png", hands="all", format="glb")
    assert r.status_code == 422 and "no hand found" in r.json()["detail"]


@pytest.mark.parametrize(
    "name, data, mime",
    [
        ("grey.png", encode(Image.fromarray(gradient(64, 48)[..., 0]), "PNG"), "image/png"),
        (
            "rgba.png",
            encode(
                Image.fromarray(
                    np.dstack([gradient(64, 48), np.full((48, 64), 128, np.uint8)]), "RGBA"
                ),
                "PNG",
            ),
            "image/png",
        ),
        (
            "deep.png",
            encode(Image.fromarray(gradient(64, 48)[..., 0].astype(np.uint16) * 257), "PNG"),
            "image/png",
        ),
        ("photo.webp", encode(Image.fromarray(gradient(64, 48)), "WEBP"), "image/webp"),
        ("any.bin", PHOTO, "application/octet-stream"),  # the bytes decide, not the label
    ],
    ids=["grayscale", "rgba", "16-bit", "webp", "mislabelled-jpeg"],
)
def test_valid_image_kinds(client, name, data, mime):
    r = post_photo(client, data, name, mime, include="none", hands="all")
    assert r.status_code == 200, r.text
    assert r.json()["image_size"][0] in (64, 640)


def test_exif_rotated_photo(client):
    exif = Image.Exif()
    exif[0x0112] = 6
    data = encode(Image.fromarray(gradient(64, 48)), "JPEG", exif=exif)
    body = post_photo(client, data, include="none", hands="all").json()
    assert body["image_size"] == [48, 64]  # as displayed, not as stored


def test_complete_texture_png_and_json(client):
    r = client.post("/complete-texture", json=samples())
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert np.asarray(Image.open(io.BytesIO(r.content))).shape == (224, 224, 3)
    body = client.post("/complete-texture", json={**samples(), "format": "json"}).json()
    assert body["size"] == 224 and body["samples"] == 20
    assert png_of(body["texture_png"]).shape == (224, 224, 3)
    assert body["timings_ms"]["total"] >= body["timings_ms"]["completer"]
    # 0-255 input is the same texture as the 0-1 input it scales to.
    s = samples()
    eight_bit = {
        "uv": s["uv"],
        "rgb": (np.array(s["rgb"]) * 255).tolist(),
        "format": "json",
        "rgb_range": "0-255",
    }
    other = client.post("/complete-texture", json=eight_bit).json()
    assert np.abs(png_of(other["texture_png"]).astype(int) - png_of(body["texture_png"])).max() <= 1


def test_health_ready_info_metrics(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json() == {"status": "ready"}
    info = client.get("/v1/info").json()
    assert info["ready"] and info["limits"] == {
        "max_bytes": 20_000_000,
        "max_pixels": 50_000_000,
        "max_samples": 100_000,
    }
    models = info["models"]
    assert models["asset"]["num_vertices"] == 1609 and models["crop_size"] == 256
    assert models["regressor"]["metadata"]["model"] == "regressor"
    for name, size in (("palm_detector", 192), ("hand_landmarks", 224)):
        assert models[name]["inputs"]["image"][1:] == [size, size, 3]
        assert models[name]["metadata"]["license"] == "Apache-2.0"
    assert len(models["texture_completer"]["sha256"]) == 64
    post_photo(client, b"junk")
    text = client.get("/metrics").text
    assert 'handtex_requests_total{endpoint="/reconstruct",method="POST",status="200"}' in text
    assert 'handtex_errors_total{endpoint="/reconstruct",status="415"}' in text
    assert 'handtex_request_duration_seconds_bucket{endpoint="/reconstruct"' in text
    assert 'handtex_stage_duration_seconds_count{stage="fit"}' in text
    assert "handtex_models_ready 1.0" in text
    client.get("/no/such/page")
    assert 'endpoint="other"' in client.get("/metrics").text


def test_openapi_documents_the_contract(client):
    spec = client.get("/openapi.json").json()
    assert {
        "/reconstruct",
        "/complete-texture",
        "/healthz",
        "/readyz",
        "/v1/info",
        "/metrics",
    } <= set(spec["paths"])
    props = spec["components"]["schemas"]["ReconstructResponse"]["properties"]
    assert set(CONTRACT_KEYS) <= set(props)
    assert client.get("/docs").status_code == 200


def test_demo_page_is_mounted(client):
    assert client.get("/").status_code == 200


def test_not_ready_is_503(tmp_path):
    with TestClient(create_app(Settings(model_dir=tmp_path))) as c:  # no models there
        time.sleep(0.2)
        r = c.get("/readyz")
        assert r.status_code == 503 and "regressor.onnx" in r.json()["detail"]
        r = post_photo(c)
        assert r.status_code == 503 and "python -m export" in r.json()["detail"]
        assert c.get("/healthz").status_code == 200


# -- bad input: status code and a message that says what to fix ------------------------------

TOO_LARGE_PHOTO = encode(Image.fromarray(noise(400, 300)), "PNG")  # ~360 kB, 120 kP
BAD_PHOTOS = [
    ({"data": b"\x89PNG\r\n\x1a\n garbage"}, 415, "could not read the upload as an image"),
    ({"data": b""}, 415, "empty"),
    (
        {"data": encode(Image.fromarray(gradient()), "GIF"), "mime": "image/gif"},
        415,
        "GIF images are not supported; send a JPEG, PNG or WebP",
    ),
    ({"data": PHOTO[: len(PHOTO) // 2]}, 415, "truncated or corrupt"),
    ({"data": bomb_png(10_000, 6_000)}, 413, "10000x6000 (60.0 MP); the limit is 50.0 MP"),
    ({"data": bomb_png(40_000, 40_000)}, 413, "too large"),
    ({"bbox": "abc"}, 422, "bbox: expected 4 comma-separated numbers x1,y1,x2,y2, got 'abc'"),
    ({"bbox": "1,2,3"}, 422, "expected 4 comma-separated numbers"),
    ({"bbox": "1,2,3,4,5"}, 422, "expected 4 comma-separated numbers"),
    ({"bbox": "10,nan,50,60"}, 422, "bbox: expected 4 finite numbers x1,y1,x2,y2"),
    ({"bbox": "10,10,inf,60"}, 422, "bbox: expected 4 finite numbers x1,y1,x2,y2"),
    ({"bbox": "50,50,40,60"}, 422, "x2 must exceed x1"),
    ({"bbox": "5000,5000,5100,5100"}, 422, "lies outside the 640x480 image"),
    ({"bbox": "-1e9,-1e9,1e9,1e9"}, 422, "larger than the 640x480 image"),
    ({"bbox": "100_0,10,200,100"}, 422, "bbox: write the numbers as plain decimals"),
    ({"bbox": "10,10,200,1e100"}, 422, "bbox: write the numbers as plain decimals"),
    ({"side": "middle"}, 422, "side: Input should be 'auto', 'right' or 'left', got 'middle'"),
    ({"side": "Right "}, 422, "side: Input should be 'auto', 'right' or 'left', got 'Right '"),
    ({"hands": "two"}, 422, "hands: Input should be 'one' or 'all', got 'two'"),
    ({"data": BLANK}, 422, "no hand found in the 640x480 photo; send a photo where a hand"),
    (
        {"data": encode(Image.fromarray(np.zeros((1, 1, 3), np.uint8)), "PNG")},
        422,
        "no hand found in the 1x1 photo",
    ),
    ({"data": BLANK, "bbox": "700,10,800,100"}, 422, "lies outside the 640x480 image"),
    ({"include": "texture,mesh"}, 422, "include: unknown item(s) 'mesh'"),
    ({"include": "none,texture"}, 422, "include: unknown item(s) 'none'"),
    ({"format": "obj"}, 422, "format: Input should be 'json' or 'glb', got 'obj'"),
]


@pytest.mark.parametrize(
    "case, status, message", BAD_PHOTOS, ids=[f"{i}-{c[2][:24]}" for i, c in enumerate(BAD_PHOTOS)]
)
def test_bad_reconstruct_input(client, case, status, message):
    case = dict(case)
    data = case.pop("data", PHOTO)
    mime = case.pop("mime", "image/jpeg")
    r = post_photo(client, data, mime=mime, **case)
    assert r.status_code == status, r.text
    assert message in r.json()["detail"]
    assert post_photo(client, include="none").status_code == 200  # still serving


def test_missing_image_and_wrong_body(client):
    r = client.post("/reconstruct", data={"side": "left"})
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "image: required; send the photo as the multipart/form-data file field 'image'"
    )
    r = client.post("/reconstruct", json={"image": "x"})
    assert r.status_code == 422 and "image: required" in r.json()["detail"]


BAD_SAMPLES = [
    ({"uv": [], "rgb": []}, 422, "uv and rgb are empty; send at least one sample"),
    ({"uv": [[0.5, 0.5]], "rgb": []}, 422, "empty"),
    ({"uv": [[0.5, 0.5], [0.1, 0.1]], "rgb": [[1, 1, 1]]}, 422, "uv has 2 samples but rgb has 1"),
    ({"uv": [[0.5, 1.5]], "rgb": [[1, 1, 1]]}, 422, "uv[0] = [0.5, 1.5] is outside [0, 1]"),
    ({"uv": [[0.5, 0.5], [-0.1, 0.5]], "rgb": [[1, 1, 1]] * 2}, 422, "uv[1]"),
    ({"uv": [[0.5, 0.5]], "rgb": [[1, 2, 1]]}, 422, 'use rgb_range "0-255"'),
    ({"uv": [[0.5, 0.5]], "rgb": [[1, 256, 1]], "rgb_range": "0-255"}, 422, "outside [0, 255]"),
    ({"uv": [[0.5]], "rgb": [[1, 1, 1]]}, 422, "uv[0]: expected 2 numbers, got 1"),
    ({"uv": [[0.5, 0.5]], "rgb": [[1, 1]]}, 422, "rgb[0]: expected 3 numbers, got 2"),
    ({"uv": [[0.5, "a"]], "rgb": [[1, 1, 1]]}, 422, "uv.0.1: Input should be a valid number"),
    ({"uv": "nope", "rgb": [[1, 1, 1]]}, 422, "uv: Input should be a valid list"),
    # JSON numbers only, as the schema says: no "0.5" strings, no booleans.
    ({"uv": [["0.5", 0.5]], "rgb": [[1, 1, 1]]}, 422, "uv.0.0: Input should be a valid number"),
    ({"uv": [[0.5, 0.5]], "rgb": [[1, True, 1]]}, 422, "rgb.0.1: Input should be a valid number"),
    ({"rgb": [[1, 1, 1]]}, 422, "uv: required"),
    (
        {"uv": [[0.5, 0.5]], "rgb": [[1, 1, 1]], "rgb_range": "0-100"},
        422,
        "rgb_range: Input should be '0-1' or '0-255'",
    ),
    ({"uv": [[0.5, 0.5]], "rgb": [[1, 1, 1]], "format": "jpeg"}, 422, "format:"),
]


@pytest.mark.parametrize(
    "body, status, message",
    BAD_SAMPLES,
    ids=[f"{i}-{c[2][:24]}" for i, c in enumerate(BAD_SAMPLES)],
)
def test_bad_complete_texture_input(client, body, status, message):
    r = client.post("/complete-texture", json=body)
    assert r.status_code == status, r.text
    assert message in r.json()["detail"]
    assert client.post("/complete-texture", json=samples()).status_code == 200


@pytest.mark.parametrize(
    "raw, message",
    [
        (b'{"uv": [[NaN, 0.5]], "rgb": [[1, 1, 1]]}', "uv[0]: NaN or infinity"),
        (b'{"uv": [[0.5, 0.5]], "rgb": [[1, Infinity, 1]]}', "rgb[0]: NaN or infinity"),
        (b'{"uv": [[0.5, 1e999]], "rgb": [[1, 1, 1]]}', "uv[0]: NaN or infinity"),
        (b'{"uv": [[0.5, 0.5]', "JSON decode error"),
        (b"[1, 2, 3]", "send a JSON object"),
    ],
    ids=["nan", "infinity", "overflow", "truncated-json", "not-an-object"],
)
def test_non_finite_and_malformed_json(client, raw, message):
    r = client.post("/complete-texture", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert message in r.json()["detail"]


def test_limits_are_413(limited):
    r = post_photo(limited, TOO_LARGE_PHOTO, mime="image/png")
    assert r.status_code == 413
    assert "the limit is 0.1 MB (HANDTEX_MAX_BYTES)" in r.json()["detail"]
    big = encode(Image.fromarray(gradient(800, 600)), "PNG")  # small file, 480 kP
    r = post_photo(limited, big, mime="image/png")
    assert r.status_code == 413 and "HANDTEX_MAX_PIXELS" in r.json()["detail"]
    r = limited.post("/complete-texture", json=samples(51))
    assert r.status_code == 413
    assert r.json()["detail"] == "51 samples; the limit is 50 (HANDTEX_MAX_SAMPLES): subsample them"
    assert limited.post("/complete-texture", json=samples(50)).status_code == 200
    assert post_photo(limited, include="none").status_code == 200


def test_body_over_the_limit_is_refused_before_reading(limited):
    huge = b"x" * 1_300_000  # past max_bytes + the form allowance
    r = limited.post(
        "/complete-texture", content=huge, headers={"content-type": "application/json"}
    )
    assert r.status_code == 413 and "HANDTEX_MAX_BYTES" in r.json()["detail"]

    def chunks():  # no Content-Length: counted as it streams
        for _ in range(30):
            yield b"y" * 50_000

    r = limited.post(
        "/complete-texture", content=chunks(), headers={"content-type": "application/json"}
    )
    assert r.status_code == 413 and "HANDTEX_MAX_BYTES" in r.json()["detail"]
    assert limited.get("/healthz").status_code == 200


def test_api_key(keyed):
    r = post_photo(keyed, include="none")
    assert r.status_code == 401 and "missing API key" in r.json()["detail"]
    assert "X-API-Key" in r.json()["detail"]
    r = keyed.post(
        "/reconstruct",
        files={"image": ("a.jpg", PHOTO)},
        data={"include": ""},
        headers={"X-API-Key": "guess"},
    )
    assert r.status_code == 401 and "wrong API key" in r.json()["detail"]
    r = keyed.post("/complete-texture", json=samples())
    assert r.status_code == 401
    # 401 comes before looking at the body: no hints for someone without the key.
    r = keyed.post("/complete-texture", json={"uv": []})
    assert r.status_code == 401
    ok = keyed.post(
        "/reconstruct",
        files={"image": ("a.jpg", PHOTO)},
        data={"include": ""},
        headers={"X-API-Key": "s3cret-key"},
    )
    assert ok.status_code == 200
    bearer = keyed.post(
        "/complete-texture", json=samples(), headers={"Authorization": "Bearer s3cret-key"}
    )
    assert bearer.status_code == 200
    # Probes and metrics stay open (orchestrators call them without credentials).
    for path in ("/healthz", "/readyz", "/metrics", "/v1/info"):
        assert keyed.get(path).status_code == 200
    assert keyed.get("/v1/info").json()["api_key_required"] is True
