"""A bounded schemathesis run over the OpenAPI schema: whatever it sends, no 5xx, and every
answer conforms to the documented status codes, content types and response schemas.

Bounded: `MAX_EXAMPLES` generated requests per operation (positive and negative data),
derandomised so a failure reproduces; the whole run takes a few seconds on tiny models.
"""

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from service.app import create_app
from service.config import Settings
from tests._service_models import tiny_model_dir

MAX_EXAMPLES = 150
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory):
    app = create_app(Settings(model_dir=tiny_model_dir(tmp_path_factory)))
    # The lifespan does not run under schemathesis' ASGI transport: load synchronously.
    app.state.service.load()
    assert app.state.service.ready.is_set(), app.state.service.error
    return app


OPERATIONS = [
    ("POST", "/reconstruct"),
    ("POST", "/complete-texture"),
    ("GET", "/healthz"),
    ("GET", "/readyz"),
    ("GET", "/v1/info"),
    ("GET", "/metrics"),
]


@pytest.fixture(scope="module")
def fuzz_schema(fuzz_app):
    return schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)


def test_every_operation_is_fuzzed(fuzz_schema):
    found = {(op.ok().method.upper(), op.ok().path) for op in fuzz_schema.get_all_operations()}
    assert found == set(OPERATIONS)


@pytest.mark.parametrize("method, path", OPERATIONS)
def test_no_server_errors(fuzz_schema, method, path):
    # schemathesis' own pytest plugin does not run under this pytest; drive hypothesis here.
    operation = fuzz_schema[path][method]
    modes = [GenerationMode.POSITIVE, GenerationMode.NEGATIVE]

    @given(
        case=operation.as_strategy(generation_mode=modes[0])
        | operation.as_strategy(generation_mode=modes[1])
    )
    @settings(
        max_examples=MAX_EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def fuzz(case):
        statuses.append(case.call_and_validate(checks=CHECKS).status_code)

    statuses: list[int] = []
    fuzz()
    # It did send requests (parameterless GETs have a single distinct case).
    assert len(statuses) >= (MAX_EXAMPLES // 2 if method == "POST" else 1)
    assert max(statuses) < 500
