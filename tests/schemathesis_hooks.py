"""schemathesis hooks: the rules JSON Schema cannot state, applied to the requests that the
OpenAPI document calls valid, so that `positive_data_acceptance` holds the service to them.

Loaded by schemathesis.toml (`hooks`), so both tests/test_service_fuzz.py and a person's
`schemathesis run` use them. Only positive cases are touched; negative ones go out as
generated and must be refused. Each rule is stated in the field's description:
- /complete-texture: `rgb` has as many items as `uv` (the shorter list is repeated to the
  longer one's length, so every item stays one the generator drew);
- /reconstruct: the photo shows a hand (with `hands=one` and no box, one must be found) and
  the box lies inside it: schemathesis' 1x1 sample images and random bytes cannot be a photo
  of a hand, so the image is tests/data/hand.jpg and a given box is that photo's hand box.

With `HANDTEX_FUZZ_LOG` set to a file, each exchange is appended to it as a JSON line (path,
mode, the form's hands/format, status, content type), so a test can tell which answers the
run saw and checked.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import schemathesis
from schemathesis.transport.serialization import Binary

DATA = Path(__file__).resolve().parent / "data"
PHOTO = (DATA / "hand.jpg").read_bytes()
PHOTO_BOX = ",".join(f"{v:g}" for v in json.loads((DATA / "hand.json").read_text())["bbox"])


def _positive(case) -> bool:
    return case.meta is not None and case.meta.generation.mode.is_positive


def _repeat_to(items: list, n: int) -> list:
    return [items[i % len(items)] for i in range(n)]


@schemathesis.hook
def map_case(context, case):
    """Generated cases (coverage and fuzzing phases)."""
    return _photo_rules(case)


@schemathesis.hook
def before_add_examples(context, examples):
    """The schema's own examples (examples phase), which `map_case` does not see."""
    examples[:] = [_photo_rules(case) for case in examples]


def _photo_rules(case):
    if not _positive(case) or not isinstance(case.body, dict):
        return case
    body = case.body
    if case.path == "/complete-texture":
        uv, rgb = body.get("uv"), body.get("rgb")
        if isinstance(uv, list) and isinstance(rgb, list) and uv and rgb:
            n = max(len(uv), len(rgb))
            body["uv"], body["rgb"] = _repeat_to(uv, n), _repeat_to(rgb, n)
    elif case.path == "/reconstruct":
        body["image"] = Binary(PHOTO)
        if isinstance(body.get("bbox"), str) and body["bbox"].strip():
            body["bbox"] = PHOTO_BOX
    return case


@schemathesis.hook
def after_call(context, case, response):
    log = os.environ.get("HANDTEX_FUZZ_LOG")
    if not log:
        return
    form = case.body if isinstance(case.body, dict) else {}
    line = {
        "method": case.method,
        "path": case.path,
        "mode": case.meta.generation.mode.value if case.meta is not None else None,
        "hands": form.get("hands") if isinstance(form.get("hands"), str) else None,
        "format": form.get("format") if isinstance(form.get("format"), str) else None,
        "status": response.status_code,
        "content_type": response.headers.get("content-type", [""])[0].split(";")[0],
    }
    with open(log, "a") as f:
        f.write(json.dumps(line) + "\n")
