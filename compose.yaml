# docker compose up              -> the service on http://127.0.0.1:8000 (demo page at /)
# docker compose --profile train run --rm train [--config configs/...]  -> training on GPUs
services:
  handtex:
    build:
      context: .
      target: serve
    image: handtex:latest
    ports:
      - "127.0.0.1:8000:8000"  # drop the 127.0.0.1 to serve other machines too
    # Passed through from the host; unset or empty means the service's default
    # (service/config.py; `python -m service --help`).
    environment:
      HANDTEX_THREADS: ${HANDTEX_THREADS:-}  # onnxruntime threads (default: all cores)
      HANDTEX_CONCURRENCY: ${HANDTEX_CONCURRENCY:-}  # requests computed at once (2)
      HANDTEX_SPINNING: ${HANDTEX_SPINNING:-}  # alone (faster when idle) or never (throughput)
      HANDTEX_MAX_BYTES: ${HANDTEX_MAX_BYTES:-}  # upload limit (20 MB)
      HANDTEX_MAX_PIXELS: ${HANDTEX_MAX_PIXELS:-}  # decoded image limit (50 MP)
      HANDTEX_MAX_SAMPLES: ${HANDTEX_MAX_SAMPLES:-}  # /complete-texture limit (100k)
      HANDTEX_API_KEY: ${HANDTEX_API_KEY:-}  # set it to require X-API-Key on the POSTs
      HANDTEX_LOG_LEVEL: ${HANDTEX_LOG_LEVEL:-}
    healthcheck:
      test: ["CMD", "python", "-m", "service.healthcheck"]
      interval: 15s
      timeout: 5s
      start_period: 60s
      retries: 3
    restart: unless-stopped

  train:
    profiles: ["train"]
    build:
      context: .
      target: train
    image: handtex-train:latest
    command: ["--config", "configs/a100.yaml"]
    volumes:
      - ./runs:/app/runs  # checkpoints and logs stay on the host
      - ./data:/app/data  # datasets (HaMeR shards, FreiHAND, ...); paths as in the config
    shm_size: 8gb  # DataLoader workers share batches through /dev/shm
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]
