# HandTex images. The default (last) stage, `serve`, is the service: a slim Python, the
# `serve` extra only (no torch), the committed ONNX models, a non-root user and a
# HEALTHCHECK on /readyz:
#     docker build -t handtex . && docker run -p 8000:8000 handtex
# `train` (docker build --target train, or `docker compose --profile train`) adds the
# `train` and `export` extras (torch from PyPI, CUDA build) for training and export.
# Both install from the committed lock (requirements-*.txt, `make lock`): every package pinned and
# checked against its hash, then the project itself with nothing more from the registries.
# There is no Docker engine in CI: .ci/serve_smoke replays the serve stage's COPY, RUN pip
# and CMD steps in a fresh venv and probes the running service, so keep those steps plain.

FROM python:3.11-slim AS train
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY requirements-train-cuda.txt ./
RUN pip install --require-hashes -r requirements-train-cuda.txt
COPY pyproject.toml README.md ./
COPY handtex handtex
COPY training training
COPY export export
COPY bench bench
COPY service service
COPY configs configs
COPY models models
RUN pip install --no-deps --no-build-isolation .
ENTRYPOINT ["python", "-m", "training.run"]
CMD ["--config", "configs/a100.yaml"]

FROM python:3.11-slim AS serve
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    HANDTEX_HOST=0.0.0.0 HANDTEX_PORT=8000 HANDTEX_MODEL_DIR=/app/models
WORKDIR /app
COPY requirements-serve.txt ./
RUN pip install --require-hashes -r requirements-serve.txt
COPY pyproject.toml README.md ./
COPY handtex handtex
COPY service service
RUN pip install --no-deps --no-build-isolation .
RUN useradd --create-home --uid 10001 handtex
COPY models/regressor.onnx models/texture_completer.onnx models/keypoint_regressor.onnx \
     models/texture_completer.samples_part.onnx models/texture_completer.fills_part.onnx \
     models/fit_correction.npz \
     models/MODEL_CARD.md models/
COPY models/mediapipe models/mediapipe/
USER handtex
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-m", "service.healthcheck"]
CMD ["python", "-m", "service"]
