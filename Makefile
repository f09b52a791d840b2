# Two entry points a newcomer needs: `make test` (install + tests) and `make run` (serve the
# committed models on 127.0.0.1:8000). Every install comes from the committed lock,
# requirements-*.txt (each package pinned with its hashes; `make lock` refreshes it from the
# inputs in requirements/, see requirements/README.md): the CPU torch first, so that nothing
# later pulls a multi-GB CUDA build; the service gets its own environment with the `serve`
# set only: no torch at all.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SERVE_VENV ?= .venv-serve
SERVE_BIN := $(SERVE_VENV)/bin
LATEST_VENV ?= .venv-latest
MEDIAPIPE_VENV ?= .venv-mediapipe
# A locked set: pinned versions, every file checked against its hash.
LOCKED := pip install -q --require-hashes -r
# The project itself, once its locked dependencies are in: nothing more from the registries.
SELF := pip install -q --no-deps --no-build-isolation
# The pinned MediaPipe wheel (35 MB) that models/mediapipe/ is converted from: fetched once,
# hash-checked, for the parity tests against its .tflite originals
# (tests/test_mediapipe_models.py; they skip without it, or take $HANDTEX_MEDIAPIPE_WHEEL).
MEDIAPIPE_WHEEL = ls $(1)/wheels/mediapipe-*.whl >/dev/null 2>&1 || \
	$(1)/bin/pip download -q --no-deps --require-hashes -r requirements-mediapipe-wheel.txt \
	-d $(1)/wheels
# The lint step of every test run.
LINT = $(1)/ruff check . && $(1)/ruff format --check .

.PHONY: test test-latest lint lock venv venv-mediapipe run serve-venv serve-smoke clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(VENV)/.installed-test: $(BIN)/python pyproject.toml requirements-torch-cpu.txt requirements-test.txt
	$(BIN)/$(LOCKED) requirements-torch-cpu.txt
	$(BIN)/$(LOCKED) requirements-test.txt
	$(BIN)/$(SELF) -e .
	$(BIN)/pip check
	$(call MEDIAPIPE_WHEEL,$(VENV))
	touch $@

venv: $(VENV)/.installed-test

test: $(VENV)/.installed-test
	$(call LINT,$(BIN))
	sh scripts/install_browser.sh
	$(BIN)/python -m pytest

lint: $(VENV)/.installed-test
	$(call LINT,$(BIN))

# The same lint and suite against the newest releases that pyproject.toml allows, in a venv
# of its own, outside CI: run it before `make lock`, and weekly, so that drift shows up here
# and not on a newcomer's machine. torch stays the locked CPU build (the newest torch on PyPI
# is a CUDA build of several GB). What it resolved is left in $(LATEST_VENV)/resolved.txt;
# when it fails, see requirements/README.md.
test-latest:
	rm -rf $(LATEST_VENV)
	$(PY) -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/$(LOCKED) requirements-torch-cpu.txt
	$(LATEST_VENV)/bin/pip install -q --upgrade pip
	$(LATEST_VENV)/bin/pip install -q --upgrade --upgrade-strategy eager \
		-c requirements/torch-cpu.in -e '.[train,dev]'
	$(LATEST_VENV)/bin/pip list --format=freeze > $(LATEST_VENV)/resolved.txt
	$(call MEDIAPIPE_WHEEL,$(LATEST_VENV))
	$(call LINT,$(LATEST_VENV)/bin)
	sh scripts/install_browser.sh
	HANDTEX_MEDIAPIPE_WHEEL=$(LATEST_VENV)/wheels $(LATEST_VENV)/bin/python -m pytest

# Refresh the lock (needs the registries; uv, pinned here, resolves): after a change to
# pyproject.toml's requirements, or to take newer releases once `make test-latest` passes.
UV ?= uv==0.13.15
TORCH_WHEELS ?= /opt/wheels
COMPILE := $(BIN)/uv pip compile --quiet --generate-hashes --python-version 3.11 \
	--python-platform x86_64-manylinux_2_28 --index-strategy unsafe-best-match \
	--custom-compile-command 'make lock'
lock: $(BIN)/python
	$(BIN)/pip install -q '$(UV)'
	$(COMPILE) requirements/torch-cpu.in --find-links $(TORCH_WHEELS) --no-emit-find-links \
		-o requirements-torch-cpu.txt
	$(COMPILE) pyproject.toml requirements/build.in --extra train --extra dev \
		-c requirements-torch-cpu.txt -c requirements/constraints.in --find-links $(TORCH_WHEELS) --no-emit-find-links \
		-o requirements-test.txt
	$(COMPILE) pyproject.toml requirements/build.in --extra serve -c requirements-test.txt \
		-o requirements-serve.txt
	$(COMPILE) pyproject.toml requirements/build.in --extra train --extra export \
		-c requirements/torch-cuda.in -c requirements/constraints.in -o requirements-train-cuda.txt
	$(COMPILE) requirements/mediapipe-wheel.in --no-deps -o requirements-mediapipe-wheel.txt

$(SERVE_BIN)/python:
	$(PY) -m venv $(SERVE_VENV)

$(SERVE_VENV)/.installed-serve: $(SERVE_BIN)/python pyproject.toml requirements-serve.txt
	$(SERVE_BIN)/$(LOCKED) requirements-serve.txt
	$(SERVE_BIN)/$(SELF) -e .
	touch $@

serve-venv: $(SERVE_VENV)/.installed-serve

# MediaPipe Hands in its own runtime, the anchor `python -m bench service --photos` times
# /reconstruct against: the pinned wheel (hash-checked by `make venv`) with the dependencies
# it asks for, in a venv of its own (its protobuf, jax and opencv pins must not enter the
# project's lock); the bench runs it as a worker process.
$(MEDIAPIPE_VENV)/.installed: $(VENV)/.installed-test
	$(PY) -m venv $(MEDIAPIPE_VENV)
	$(MEDIAPIPE_VENV)/bin/pip install -q $(VENV)/wheels/mediapipe-*.whl
	touch $@

venv-mediapipe: $(MEDIAPIPE_VENV)/.installed

# Settings come from the environment: HANDTEX_HOST, HANDTEX_PORT, HANDTEX_MODEL_DIR,
# HANDTEX_THREADS, HANDTEX_API_KEY, ... (`$(SERVE_BIN)/python -m service --help`).
run: $(SERVE_VENV)/.installed-serve
	$(SERVE_BIN)/python -m service

# The Dockerfile's install and start steps in a fresh venv, probed over HTTP (CI runs it).
serve-smoke:
	.ci/serve_smoke

clean:
	rm -rf $(VENV) $(SERVE_VENV) $(LATEST_VENV) $(MEDIAPIPE_VENV) build *.egg-info
