"""The OpenAPI document says what the validation enforces (service.schemas): the bbox and
include patterns accept exactly what the routes' parsers accept, the request schemas carry the
sizes, ranges, enums and this server's sample limit, and every documented error example is a
message the service really sends for the request named beside it."""

import re

import numpy as np
import pytest
from _service_models import tiny_model_dir
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from test_service_app import BLANK, PHOTO, started
from test_service_images import bomb_png, encode, gradient

from service.app import create_app, parse_bbox, parse_include
from service.config import Settings
from service.errors import RequestError
from service.schemas import BBOX_PATTERN, ERROR_EXAMPLES, INCLUDE_PATTERN, Problem

FUZZ = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def accepted(parse, text: str) -> bool:
    try:
        parse(text)
    except RequestError as err:
        assert err.status == 422 and err.message
        return False
    return True


# -- the patterns are the parsers -------------------------------------------------------------

# Spellings of a number: ones the pattern admits, and ones only float() reads.
BBOX_NUMBERS = st.sampled_from(["1", "25.5", ".5", "5.", "-0", "+3", "1E+05", " 7 ", "\u20037"]) | (
    st.sampled_from(["1_0", "1e100", "\u0661", "0.5_5", "9" * 20])
)
BBOX_SEPARATORS = st.sampled_from([",", ";", ", ", " ,", ":"])
BBOX_TEXT = st.builds(
    lambda first, rest: first + "".join(sep + number for sep, number in rest),
    BBOX_NUMBERS,
    st.lists(st.tuples(BBOX_SEPARATORS, BBOX_NUMBERS), min_size=3, max_size=3),
) | st.text(alphabet="0123456789.,;+-eE _\t", max_size=20)


@FUZZ
@given(st.from_regex(BBOX_PATTERN))
def test_every_bbox_the_pattern_admits_parses(text):
    box = parse_bbox(text)
    assert box is None or (box.shape == (4,) and np.isfinite(box).all())


@FUZZ
@given(BBOX_TEXT)
def test_bbox_parser_accepts_exactly_the_pattern(text):
    assert accepted(parse_bbox, text) == bool(re.search(BBOX_PATTERN, text)), text


INCLUDE_TEXT = st.lists(
    st.sampled_from(["texture", "Overlay", "TEXTURE", "none", "NoNe", "mesh", "text", ","])
    | st.sampled_from([" ", "\t", "\u3000", ",,", "overlay", "nones", "x"]),
    max_size=6,
).map("".join)


@FUZZ
@given(st.from_regex(INCLUDE_PATTERN) | INCLUDE_TEXT)
def test_include_parser_accepts_exactly_the_pattern(text):
    assert accepted(parse_include, text) == bool(re.search(INCLUDE_PATTERN, text)), text


def test_include_pattern_examples():
    for text in ["texture,overlay", " Overlay , texture ", "none", "NONE,", "texture,,", ""]:
        assert re.search(INCLUDE_PATTERN, text), text
    for text in ["none,texture", "mesh", "textures", "texture overlay", "texture;overlay"]:
        assert not re.search(INCLUDE_PATTERN, text), text


def test_bbox_parser_refuses_what_only_float_reads():
    for text in ["1_0,2,30,40", "1e100,2,30,40", "\u0661,2,30,40", "1,2,30,40,"]:
        with pytest.raises(RequestError):
            parse_bbox(text)
    assert parse_bbox(" 338 ; 166.5,465,245.8E0 ").tolist() == [338, 166.5, 465, 245.8]


# -- the document -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def spec():
    return create_app(Settings(max_samples=50)).openapi()


def test_complete_texture_schema_states_the_checks(spec):
    body = spec["components"]["schemas"]["CompleteTextureRequest"]
    uv, rgb = body["properties"]["uv"], body["properties"]["rgb"]
    assert (uv["minItems"], uv["maxItems"]) == (1, 50)  # this server's HANDTEX_MAX_SAMPLES
    assert (rgb["minItems"], rgb["maxItems"]) == (1, 50)
    assert uv["items"] | {"items": None} == {
        "type": "array",
        "minItems": 2,
        "maxItems": 2,
        "items": None,
    }
    assert uv["items"]["items"] == {"type": "number", "minimum": 0, "maximum": 1}
    assert (rgb["items"]["minItems"], rgb["items"]["maxItems"]) == (3, 3)
    assert rgb["items"]["items"] == {"type": "number", "minimum": 0, "maximum": 255}
    # rgb_range "0-1", which is also what an absent rgb_range means, caps rgb at 1.
    assert body["if"] == {"properties": {"rgb_range": {"const": "0-1"}}}
    assert body["then"]["properties"]["rgb"]["items"]["items"] == {"maximum": 1}
    assert body["properties"]["rgb_range"]["enum"] == ["0-1", "0-255"]
    assert body["properties"]["format"]["enum"] == ["png", "json"]
    assert "one per uv" in rgb["description"]
    default = create_app(Settings()).openapi()["components"]["schemas"]["CompleteTextureRequest"]
    assert default["properties"]["uv"]["maxItems"] == Settings().max_samples


def test_reconstruct_schema_states_the_checks(spec):
    form = spec["components"]["schemas"]["Body_reconstruct_reconstruct_post"]["properties"]
    assert form["bbox"]["pattern"] == BBOX_PATTERN and form["bbox"]["type"] == "string"
    assert "inside" not in form["bbox"]["description"]  # the wording below is the rule
    assert "overlaps the photo" in form["bbox"]["description"]
    assert form["include"]["pattern"] == INCLUDE_PATTERN
    assert form["side"]["enum"] == ["auto", "right", "left"]
    assert form["hands"]["enum"] == ["one", "all"]
    assert form["format"]["enum"] == ["json", "glb"]
    assert form["image"]["format"] == "binary"


def test_every_route_documents_its_errors(spec):
    for path, statuses in ERROR_EXAMPLES.items():
        method = "get" if path == "/readyz" else "post"
        responses = spec["paths"][path][method]["responses"]
        for status, examples in statuses.items():
            entry = responses[str(status)]["content"]["application/json"]
            assert entry["schema"] == {"$ref": "#/components/schemas/Problem"}
            assert {k: v["value"] for k, v in entry["examples"].items()} == {
                k: {"detail": v} for k, v in examples.items()
            }
    problem = spec["components"]["schemas"]["Problem"]
    assert problem["required"] == ["detail"] and problem["additionalProperties"] is False
    assert "HTTPValidationError" not in spec["components"]["schemas"]  # FastAPI's own 422


# -- the examples are real --------------------------------------------------------------------

ONE_PIXEL = encode(Image.fromarray(np.zeros((1, 1, 3), np.uint8)), "PNG")
GIF = encode(Image.fromarray(gradient()), "GIF")


def photo(data: bytes, **fields):
    return {"files": {"image": ("photo", data)}, "data": fields}


# (path, status, example name) -> (which app, request keyword arguments)
TRIGGERS = {
    ("/reconstruct", 400, "no multipart boundary"): (
        "app",
        {"content": b"xx", "headers": {"content-type": "multipart/form-data"}},
    ),
    ("/reconstruct", 401, "no key"): ("keyed", photo(PHOTO)),
    ("/reconstruct", 413, "too many pixels"): ("app", photo(bomb_png(10_000, 6_000))),
    ("/reconstruct", 415, "a GIF"): ("app", photo(GIF)),
    ("/reconstruct", 422, "box outside the photo"): (
        "app",
        photo(ONE_PIXEL, bbox="120,80,360,330"),
    ),
    ("/reconstruct", 422, "no hand"): ("app", photo(BLANK)),
    ("/reconstruct", 422, "unknown side"): ("app", photo(PHOTO, side="middle")),
    ("/reconstruct", 422, "no image"): ("app", {"data": {"side": "left"}}),
    ("/reconstruct", 503, "loading"): ("loading", photo(PHOTO)),
    ("/complete-texture", 400, "bad Content-Length"): (
        "app",
        {"content": b"{}", "headers": {"content-type": "application/json", "content-length": "x"}},
    ),
    ("/complete-texture", 401, "no key"): ("keyed", {"json": {"uv": [[0, 0]], "rgb": [[0, 0, 0]]}}),
    ("/complete-texture", 413, "too many samples"): (
        "app",
        {"json": {"uv": [[0.5, 0.5]] * 100_001, "rgb": [[0, 0, 0]] * 100_001}},
    ),
    ("/complete-texture", 422, "lengths differ"): (
        "app",
        {"json": {"uv": [[0.5, 0.5], [0.25, 0.75]], "rgb": [[1, 1, 1]]}},
    ),
    ("/complete-texture", 422, "uv outside [0, 1]"): (
        "app",
        {"json": {"uv": [[0.5, 1.5]], "rgb": [[1, 1, 1]]}},
    ),
    ("/complete-texture", 422, "8-bit colours"): (
        "app",
        {"json": {"uv": [[0.5, 0.5]], "rgb": [[1, 2, 1]]}},
    ),
    ("/complete-texture", 503, "loading"): (
        "loading",
        {"json": {"uv": [[0, 0]], "rgb": [[0] * 3]}},
    ),
    ("/readyz", 503, "loading"): ("loading", {}),
}


@pytest.fixture(scope="module")
def clients(tmp_path_factory):
    model_dir = tiny_model_dir(tmp_path_factory)
    app = started(Settings(model_dir=model_dir))
    keyed = started(Settings(model_dir=model_dir, api_key="s3cret-key"))
    # Never started (no lifespan): the models are "still loading" for as long as it lives.
    loading = TestClient(create_app(Settings(model_dir=model_dir)))
    yield {"app": app, "keyed": keyed, "loading": loading}
    app.__exit__(None, None, None)
    keyed.__exit__(None, None, None)


def test_every_example_has_a_trigger():
    documented = {
        (path, status, name)
        for path, statuses in ERROR_EXAMPLES.items()
        for status, examples in statuses.items()
        for name in examples
    }
    assert documented == set(TRIGGERS)


@pytest.mark.parametrize("key", list(TRIGGERS), ids=[f"{p}-{s}-{n}" for p, s, n in TRIGGERS])
def test_documented_error_is_what_the_service_says(clients, key):
    path, status, name = key
    which, request = TRIGGERS[key]
    client = clients[which]
    if path == "/readyz":
        r = client.get(path)
    else:
        r = client.post(path, **request)
    assert r.status_code == status, r.text
    assert r.json() == {"detail": ERROR_EXAMPLES[path][status][name]}
    Problem.model_validate(r.json())
    if status == 503:
        assert r.headers["retry-after"] == "1"
