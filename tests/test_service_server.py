"""The service as users run it: `python -m service` in its own process on 127.0.0.1 (random
free port) with torch made unimportable, and the import graph of `service` without torch."""

import json
import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from bench.service import BLOCK_TORCH, LiveServer, free_port
from tests._service_models import tiny_model_dir

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
SERVICE_MODULES = [
    "service",
    "service.app",
    "service.config",
    "handtex.runtime.encode",
    "service.errors",
    "handtex.runtime.glb",
    "handtex.runtime.images",
    "service.limits",
    "service.metrics",
    "handtex.runtime.models",
    "handtex.runtime.pipeline",
    "service.schemas",
    "service.demo",
    "service.healthcheck",
    "service.__main__",
]


def test_service_never_imports_torch(tmp_path_factory):
    model_dir = tiny_model_dir(tmp_path_factory)
    # Import every module, build the app, load and warm up the models and run a request:
    # a torch import anywhere on that path would raise.
    code = (
        BLOCK_TORCH
        + f"""
import importlib
for name in {SERVICE_MODULES!r}:
    importlib.import_module(name)
from fastapi.testclient import TestClient
from service.app import create_app
from service.config import Settings
app = create_app(Settings(model_dir={str(model_dir)!r}))
app.state.service.load()
assert app.state.service.ready.is_set(), app.state.service.error
client = TestClient(app)
with open({str(DATA / "hand.jpg")!r}, "rb") as f:
    r = client.post("/reconstruct", files={{"image": f}}, data={{"format": "glb"}})
assert r.status_code == 200, r.text
assert "torch" not in sys.modules, "torch was imported"
assert not [m for m in sys.modules if m.startswith("torch.")]
"""
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]


def test_the_blocker_blocks():
    code = BLOCK_TORCH + "import torch\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode != 0 and "blocked" in result.stderr


def test_serve_extra_has_no_torch():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    serve = project["optional-dependencies"]["serve"]
    assert serve and not [d for d in serve if d.lower().startswith("torch")]
    assert not [d for d in project["dependencies"] if d.lower().startswith("torch")]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with LiveServer(tiny_model_dir(tmp_path_factory), {"HANDTEX_THREADS": "1"}) as live:
        yield live


def test_live_server_reconstructs(server):
    assert server.url.startswith("http://127.0.0.1:")
    meta = json.loads((DATA / "hand.json").read_text())
    with httpx.Client(base_url=server.url, timeout=60) as http:
        assert http.get("/healthz").json() == {"status": "ok"}
        assert http.get("/readyz").json() == {"status": "ready"}
        r = http.post(
            "/reconstruct",
            files={"image": ("hand.jpg", (DATA / "hand.jpg").read_bytes(), "image/jpeg")},
            data={"bbox": ",".join(map(str, meta["bbox"])), "side": "right"},
        )
        assert r.status_code == 200, r.text
        body = r.json()
        assert len(body["vertices"]) == 1609 and body["texture_png"] and body["overlay_png"]
        r = http.post("/complete-texture", json={"uv": [[0.5, 0.5]], "rgb": [[0.2, 0.3, 0.4]]})
        assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
        r = http.post("/reconstruct", files={"image": ("x.gif", b"GIF89a....")})
        assert r.status_code == 415
        assert http.get("/healthz").status_code == 200
        assert "handtex_requests_total" in http.get("/metrics").text
        assert http.get("/").status_code == 200  # the demo page


def test_healthcheck_command(server, tmp_path):
    env = {**os.environ, "HANDTEX_PORT": str(server.port), "HANDTEX_HOST": "0.0.0.0"}
    ok = subprocess.run([sys.executable, "-m", "service.healthcheck"], env=env, cwd=ROOT)
    assert ok.returncode == 0
    env["HANDTEX_PORT"] = str(free_port())  # nothing listens there
    down = subprocess.run(
        [sys.executable, "-m", "service.healthcheck"],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert down.returncode == 1 and "readyz" in down.stderr


def test_cli_help_and_missing_models(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "service", "--help"], capture_output=True, text=True, cwd=ROOT
    )
    assert out.returncode == 0 and "HANDTEX_MODEL_DIR" in out.stdout
    out = subprocess.run(
        [sys.executable, "-m", "service", "--model-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 2 and "regressor.onnx not found" in out.stderr


def test_cli_check(tmp_path_factory):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "service",
            "--check",
            "--model-dir",
            str(tiny_model_dir(tmp_path_factory)),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["asset"]["num_vertices"] == 1609
