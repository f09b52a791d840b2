# Two entry points a newcomer needs: `make test` (install + tests) and `make run` (serve the
# committed models on 127.0.0.1:8000). torch is installed first for the tests, pinned to
# the local CPU wheel, so that nothing later pulls a multi-GB CUDA build; the service gets
# its own environment with the `serve` extra only: no torch at all.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH ?= torch==2.13.0
SERVE_VENV ?= .venv-serve
SERVE_BIN := $(SERVE_VENV)/bin
# The pinned MediaPipe wheel (35 MB) that models/mediapipe/ is converted from: fetched once
# into $(VENV)/wheels for the parity tests against its .tflite originals
# (tests/test_mediapipe_models.py; they skip without it, or take $HANDTEX_MEDIAPIPE_WHEEL).
MEDIAPIPE ?= mediapipe==0.10.21
WHEELS := $(VENV)/wheels

.PHONY: test lint venv run serve-venv serve-smoke clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/pip install -q $(TORCH)
	$(BIN)/pip install -q -e '.[train,dev]'
	ls $(WHEELS)/$(subst ==,-,$(MEDIAPIPE))-*.whl >/dev/null 2>&1 || \
		$(BIN)/pip download -q --no-deps --only-binary=:all: '$(MEDIAPIPE)' -d $(WHEELS)
	touch $@

venv: $(VENV)/.installed-test

test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	sh scripts/install_browser.sh
	$(BIN)/python -m pytest

lint: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

$(SERVE_BIN)/python:
	$(PY) -m venv $(SERVE_VENV)
	$(SERVE_BIN)/pip install -q --upgrade pip

$(SERVE_VENV)/.installed-serve: $(SERVE_BIN)/python pyproject.toml
	$(SERVE_BIN)/pip install -q -e '.[serve]'
	touch $@

serve-venv: $(SERVE_VENV)/.installed-serve

# Settings come from the environment: HANDTEX_HOST, HANDTEX_PORT, HANDTEX_MODEL_DIR,
# HANDTEX_THREADS, HANDTEX_API_KEY, ... (`$(SERVE_BIN)/python -m service --help`).
run: $(SERVE_VENV)/.installed-serve
	$(SERVE_BIN)/python -m service

# The Dockerfile's install and start steps in a fresh venv, probed over HTTP (CI runs it).
serve-smoke:
	.ci/serve_smoke

clean:
	rm -rf $(VENV) $(SERVE_VENV) build *.egg-info
