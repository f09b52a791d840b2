"""A bounded load test on a live server: 200 requests from 8 concurrent clients, a mix of
good and bad ones, all answered as they should be, and resident memory that stops growing."""

import concurrent.futures as futures
import json
import os
from pathlib import Path

import httpx
import numpy as np
import pytest

from bench.service import LiveServer
from tests._service_models import tiny_model_dir

DATA = Path(__file__).parent / "data"
PHOTO = (DATA / "hand.jpg").read_bytes()
BBOX = ",".join(map(str, json.loads((DATA / "hand.json").read_text())["bbox"]))
REQUESTS, CLIENTS, ROUNDS = 200, 8, 5
RNG = np.random.default_rng(0)
SAMPLES = {"uv": RNG.random((2000, 2)).tolist(), "rgb": RNG.random((2000, 3)).tolist()}


def one(http: httpx.Client, i: int) -> tuple[int, int]:
    """Request i of the mix -> (expected status, got status)."""
    kind = i % 5
    if kind in (0, 1):  # the full reconstruction, right and left
        side = "right" if kind == 0 else "left"
        r = http.post(
            "/reconstruct",
            files={"image": ("h.jpg", PHOTO, "image/jpeg")},
            data={"bbox": BBOX, "side": side},
        )
        ok = r.status_code == 200 and len(r.json()["vertices"]) == 1609
        return 200, r.status_code if ok else -r.status_code
    if kind == 2:
        r = http.post("/complete-texture", json=SAMPLES)
        return 200, r.status_code
    if kind == 3:
        r = http.post("/reconstruct", files={"image": ("h.jpg", PHOTO[:5000], "image/jpeg")})
        return 415, r.status_code
    r = http.post("/complete-texture", json={"uv": [[0.5, 2.0]], "rgb": [[0, 0, 0]]})
    return 422, r.status_code


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with LiveServer(tiny_model_dir(tmp_path_factory)) as live:
        yield live


def test_load_200_requests_8_concurrent(server):
    clients = [httpx.Client(base_url=server.url, timeout=120) for _ in range(CLIENTS)]
    rss = [server.rss_bytes()]
    try:
        with futures.ThreadPoolExecutor(CLIENTS) as pool:
            per_round = REQUESTS // ROUNDS
            for r in range(ROUNDS):
                jobs = [
                    pool.submit(one, clients[i % CLIENTS], r * per_round + i)
                    for i in range(per_round)
                ]
                results = [job.result() for job in jobs]
                wrong = [(want, got) for want, got in results if want != got]
                assert not wrong, f"round {r}: {len(wrong)} unexpected answers, e.g. {wrong[:3]}"
                rss.append(server.rss_bytes())
    finally:
        for c in clients:
            c.close()
    mb = [x / 2**20 for x in rss]
    # Allocators and caches fill during the first two rounds (onnxruntime's arenas grow the
    # first times two requests' front-end passes coincide, in steps of a few MB); after them
    # memory must stay near level (seen: +2 to +8 MB over the last 120 requests). This only
    # catches a gross leak (> 200 kB per request); test_pipeline_does_not_leak below is the
    # fine, single-threaded check.
    assert mb[-1] - mb[2] < 25.0, f"RSS MB per round: {mb}"
    with httpx.Client(base_url=server.url) as http:
        assert http.get("/healthz").status_code == 200
        metrics = http.get("/metrics").text
    assert 'handtex_errors_total{endpoint="/reconstruct",status="500"}' not in metrics


def test_pipeline_does_not_leak(tmp_path_factory):
    """200 reconstructions (front end, regressor, texture, overlay) after 60 to warm up, in
    one thread: resident memory must not grow (seen: < 1 MB; 15 kB per call would be 3 MB)."""
    from PIL import Image

    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline

    def rss_mb() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    pipeline = Pipeline(load_models(tiny_model_dir(tmp_path_factory)))
    image = np.asarray(Image.open(DATA / "hand.jpg").convert("RGB"))
    box = np.array([float(v) for v in BBOX.split(",")])
    for i in range(260):
        if i == 60:
            start = rss_mb()
        pipeline.reconstruct_hands(image, "auto", box if i % 2 else None, "one")
    assert rss_mb() - start < 3.0, (start, rss_mb())
