"""schemathesis, the command-line tool a user would run, against the service as users run it
(`python -m service` on tiny models in its own process, bench.service.LiveServer), with every
check (`--checks all`): no 5xx; status codes, content types, headers and bodies as the OpenAPI
document says, 4xx bodies and hands=all included; what the document calls valid is accepted
and what it calls invalid is refused. tests/schemathesis_hooks.py (named by schemathesis.toml)
applies the rules JSON Schema cannot state to the valid requests.

Bounded: MAX_EXAMPLES cases per operation and phase, a fixed SEED and no example database (the
same cases every run; a failure prints the command that reproduces it), and TIMEOUT_S for the
run.
Nothing is excluded, with one exception: hypothesis' `too_slow` health check, which times how
long the fuzzer takes to draw /reconstruct's form (two regex patterns, ~50 ms a case here) and
on a loaded CI runner says something about the runner, not about the API.
"""

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from bench.service import LiveServer
from tests._service_models import tiny_model_dir

ROOT = Path(__file__).resolve().parents[1]
SEED = 27
MAX_EXAMPLES = 20
TIMEOUT_S = 300
MAX_SAMPLES = 64  # small, so that the maxItems boundary (and its 413) is cheap to send
OPERATIONS = {
    "POST /reconstruct",
    "POST /complete-texture",
    "GET /healthz",
    "GET /readyz",
    "GET /v1/info",
    "GET /metrics",
}


def schemathesis_command(url: str, report_dir: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "schemathesis.cli",
        "run",
        f"{url}/openapi.json",
        "--checks",
        "all",
        "--max-examples",
        str(MAX_EXAMPLES),
        "--seed",
        str(SEED),
        "--generation-database",
        "none",
        "--workers",
        "1",
        "--request-timeout",
        "60",
        "--suppress-health-check",
        "too_slow",
        "--no-color",
        "--report",
        "json",
        "--report-dir",
        str(report_dir),
    ]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The whole run, once: (exit code, output, JSON report, exchanges seen)."""
    out = tmp_path_factory.mktemp("schemathesis")
    env = {"HANDTEX_THREADS": "1", "HANDTEX_MAX_SAMPLES": str(MAX_SAMPLES)}
    with LiveServer(tiny_model_dir(tmp_path_factory), env) as server:
        log = out / "exchanges.jsonl"
        done = subprocess.run(
            schemathesis_command(server.url, out),
            cwd=ROOT,  # where schemathesis.toml is
            env={**os.environ, "HANDTEX_FUZZ_LOG": str(log)},
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        server_log = server.log()
    output = done.stdout + done.stderr + "\n-- server --\n" + server_log[-3000:]
    reports = list(out.glob("json-*.json"))
    assert len(reports) == 1 and log.is_file(), output[-6000:]
    exchanges = [json.loads(line) for line in log.read_text().splitlines()]
    return done.returncode, output, reports[0], exchanges


def test_schemathesis_finds_nothing(run):
    code, output, report, _ = run
    summary = json.loads(report.read_text())
    assert code == 0 and not summary["failures"] and not summary["errors"], output[-12000:]
    assert summary["operations"]["tested"] == summary["operations"]["total"] == len(OPERATIONS)
    assert set(summary["valid_rates"]) == OPERATIONS
    for phase in ("examples", "coverage", "fuzzing"):
        assert summary["phases"][phase]["status"] == "success", summary["phases"]
    assert summary["test_cases"]["generated"] >= 4 * MAX_EXAMPLES
    assert "Internal Server Error" not in output


def test_the_run_checked_every_kind_of_answer(run):
    """The answers whose conformance the run is there to check were sent and checked: each
    kind of /reconstruct body (hands=one, hands=all, GLB), each /complete-texture body, and
    4xx bodies. (The 401, 413, 415 and 503 bodies, which these cases do not reach: a 415 needs
    a non-photo that the hooks replace, are sent by tests/test_service_schemas.py, which
    compares each with the documented example and the Problem schema.)"""
    _, output, _, exchanges = run
    seen = Counter(
        (e["path"], e["status"], e["content_type"], e["hands"] if e["status"] == 200 else None)
        for e in exchanges
    )
    wanted = [
        ("/reconstruct", 200, "application/json", "one"),
        ("/reconstruct", 200, "application/json", "all"),
        ("/reconstruct", 422, "application/json", None),
        ("/complete-texture", 200, "image/png", None),
        ("/complete-texture", 200, "application/json", None),
        ("/complete-texture", 422, "application/json", None),
        ("/reconstruct", 405, "application/json", None),  # unsupported_method
    ]
    missing = [w for w in wanted if not seen[w]]
    assert not missing, (missing, seen)
    assert any(e["content_type"] == "model/gltf-binary" and e["status"] == 200 for e in exchanges)
    # Positive cases of /reconstruct are accepted (the hooks give them a photo of a hand).
    positive = [e for e in exchanges if e["path"] == "/reconstruct" and e["mode"] == "positive"]
    assert positive and all(e["status"] == 200 for e in positive), output[-3000:]
