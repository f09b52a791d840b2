"""Dockerfile, compose.yaml, .dockerignore, the Makefile's `run` and CI's smoke script: parsed,
and everything they reference exists (there is no Docker engine to build with here)."""

import fnmatch
import importlib.machinery
import importlib.util
import os
from pathlib import Path

import pytest
import yaml

from handtex.runtime.settings import ENV_PREFIX
from service.config import Settings

ROOT = Path(__file__).resolve().parents[1]
# Committed by the lead separately from the code; until then their COPY may dangle.
NOT_YET_COMMITTED = {"models/regressor.onnx", "models/texture_completer.onnx"}


def _smoke_module():
    loader = importlib.machinery.SourceFileLoader("serve_smoke", str(ROOT / ".ci/serve_smoke"))
    spec = importlib.util.spec_from_loader("serve_smoke", loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


smoke = _smoke_module()
STAGES = smoke.stages(ROOT / "Dockerfile")


def _first(stage, word):
    return [rest for w, rest in STAGES[stage] if w == word]


def _dockerignored(path: str) -> bool:
    patterns = [
        p.strip()
        for p in (ROOT / ".dockerignore").read_text().splitlines()
        if p.strip() and not p.startswith("#")
    ]
    parts = Path(path).parts
    prefixes = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    return any(
        fnmatch.fnmatch(p, pat.removeprefix("**/")) or fnmatch.fnmatch(p, pat)
        for p in prefixes
        for pat in patterns
    )


def test_dockerfile_stages():
    assert list(STAGES) == ["train", "serve"]  # serve last: what `docker build .` makes
    for stage in STAGES.values():
        base = stage[0][1].split()[0]
        assert base.startswith("python:") and base.endswith("-slim"), base


def test_serve_stage_installs_the_locked_serve_set_only():
    runs = _first("serve", "RUN")
    installs = [r for r in runs if r.startswith("pip install")]
    assert installs == [
        "pip install --require-hashes -r requirements-serve.txt",
        "pip install --no-deps --no-build-isolation .",
    ]
    assert not any("torch" in r or "train" in r for r in runs)


def test_train_stage_installs_the_locked_cuda_set():
    installs = [r for r in _first("train", "RUN") if r.startswith("pip install")]
    assert installs == [
        "pip install --require-hashes -r requirements-train-cuda.txt",
        "pip install --no-deps --no-build-isolation .",
    ]


def test_serve_stage_runs_as_a_user_with_healthcheck_and_env():
    users = _first("serve", "USER")
    assert users and users[-1] not in ("root", "0")
    assert any(r.startswith("useradd") and users[-1] in r for r in _first("serve", "RUN"))
    (health,) = _first("serve", "HEALTHCHECK")
    assert smoke.exec_form(health[health.index("CMD") + 3 :].strip()) == [
        "python",
        "-m",
        "service.healthcheck",
    ]
    assert smoke.exec_form(_first("serve", "CMD")[-1]) == ["python", "-m", "service"]
    env = {}
    for rest in _first("serve", "ENV"):
        env.update(smoke.env_pairs(rest))
    assert env["HANDTEX_HOST"] == "0.0.0.0"  # reachable from outside the container
    assert _first("serve", "EXPOSE") == [env["HANDTEX_PORT"]]
    workdir = _first("serve", "WORKDIR")[-1]
    copied = [dest for _, dest in map(smoke.copy_args, _first("serve", "COPY"))]
    assert env["HANDTEX_MODEL_DIR"] == f"{workdir}/models" and "models/" in copied
    # The settings the image sets are settings the service reads.
    fields = {f"{ENV_PREFIX}{name.upper()}" for name in Settings.model_fields}
    assert {k for k in env if k.startswith(ENV_PREFIX)} <= fields


def test_every_copy_source_exists_and_is_in_the_build_context():
    missing = []
    for name, stage in STAGES.items():
        for rest in (r for w, r in stage if w == "COPY"):
            sources, _ = smoke.copy_args(rest)
            for src in sources:
                assert not _dockerignored(src), f"{name}: COPY {src} is excluded by .dockerignore"
                if not (ROOT / src).exists():
                    missing.append(src)
    assert set(missing) <= NOT_YET_COMMITTED, f"COPY sources missing: {missing}"
    # The package data the service needs at run time is inside what is copied.
    assert (ROOT / "handtex/assets/anny_right.npz").is_file()
    assert (ROOT / "service/static/index.html").is_file()


def test_compose_file():
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text())
    services = compose["services"]
    serve = services["handtex"]
    assert serve["build"] == {"context": ".", "target": "serve"}
    assert any(str(p).endswith(":8000") for p in serve["ports"])
    assert serve["healthcheck"]["test"] == ["CMD", "python", "-m", "service.healthcheck"]
    fields = {f"{ENV_PREFIX}{name.upper()}" for name in Settings.model_fields}
    assert set(serve["environment"]) <= fields
    train = services["train"]
    assert train["profiles"] == ["train"]
    assert train["build"]["target"] in STAGES
    devices = train["deploy"]["resources"]["reservations"]["devices"]
    assert any("gpu" in d["capabilities"] for d in devices)
    config = train["command"][train["command"].index("--config") + 1]
    assert (ROOT / config).is_file()
    for volume in train["volumes"]:
        host, container = volume.split(":")[:2]
        assert host.startswith("./") and container.startswith("/app/")


def test_compose_empty_variables_mean_defaults(monkeypatch):
    # compose passes `${HANDTEX_API_KEY:-}` through as an empty string when unset.
    for key in ("HANDTEX_API_KEY", "HANDTEX_THREADS", "HANDTEX_MAX_BYTES"):
        monkeypatch.setenv(key, "")
    s = Settings()
    assert s.api_key is None and s.threads is None and s.max_bytes == 20_000_000


def test_makefile_run_uses_its_own_torch_free_venv():
    text = (ROOT / "Makefile").read_text()
    recipe = text.split("\nrun:", 1)[1].split("\n\n", 1)[0]
    assert "$(SERVE_BIN)/python -m service" in recipe
    assert "SERVE_VENV ?= .venv-serve" in text
    install = text.split("$(SERVE_VENV)/.installed-serve:", 1)[1].split("\n\n", 1)[0]
    assert "$(SERVE_BIN)/$(LOCKED) requirements-serve.txt" in install
    assert "LOCKED := pip install -q --require-hashes -r" in text
    assert "torch" not in install.lower()


def test_ci_runs_the_smoke_and_it_is_executable():
    assert ".ci/serve_smoke" in (ROOT / ".ci/run").read_text()
    assert os.access(ROOT / ".ci/serve_smoke", os.X_OK)


def test_smoke_skips_without_models(monkeypatch, capsys):
    monkeypatch.setattr(smoke, "MODELS", ("models/no_such_model.onnx",))
    monkeypatch.delenv("HANDTEX_SMOKE_MODEL_DIR", raising=False)
    assert smoke.main([]) == 0
    assert "SKIPPED" in capsys.readouterr().out


@pytest.mark.parametrize(
    "line, pairs",
    [("A=1 B=two", {"A": "1", "B": "two"}), ('C="x y"', {"C": "x y"})],
)
def test_smoke_env_parser(line, pairs):
    assert smoke.env_pairs(line) == pairs
