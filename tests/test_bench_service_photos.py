"""bench service --photos: its command-line grammar, the rows' statistics and ratios, and its
report without MediaPipe (no server or photo needed)."""

from pathlib import Path

import pytest

from bench.service_photos import Sample, markdown, mediapipe_available, parse_server, summarise


def test_parse_server():
    assert parse_server("v2") == ("v2", {})
    assert parse_server("old:HANDTEX_FRONTEND_DIR=/tmp/a,HANDTEX_THREADS=1") == (
        "old",
        {"HANDTEX_FRONTEND_DIR": "/tmp/a", "HANDTEX_THREADS": "1"},
    )
    for bad in (":A=1", "x:A", "x:=1"):
        with pytest.raises(SystemExit):
            parse_server(bad)


def test_summarise_leaves_out_unanswered_and_pairs_ratios_by_photo():
    samples = [
        Sample("a", 30.0, True, {"total": 28.0, "fit": 10.0}),
        Sample("b", 90.0, True, {"total": 85.0, "fit": 20.0, "completer": 40.0}),
        Sample("c", 5.0, False, {"total": 4.0}),  # no hand found: not in the row
    ]
    row = summarise(samples, {"a": 10.0, "b": 30.0, "c": 99.0})
    assert (row["requests"], row["answered"], row["photos"]) == (3, 2, 2)
    assert row["p50_ms"] == 60.0
    assert row["stages_p50_ms"] == {"completer": 20.0, "fit": 15.0}  # absent counts as 0
    assert row["mediapipe_same_photos_p50_ms"] == 20.0  # a and b only
    assert row["ratio_p50_to_mediapipe"] == 3.0
    assert row["ratio_paired_median"] == 3.0  # 30/10 and 90/30
    assert "ratio_p50_to_mediapipe" not in summarise(samples, None)


def test_report_without_mediapipe_says_how_to_get_it(tmp_path):
    why = mediapipe_available(tmp_path / "no-python")
    assert "make venv-mediapipe" in why
    row = {"server": "s", "set": "dev", "include": "none", "box": "no box"}
    row |= summarise([Sample("a", 30.0, True, {"total": 28.0, "fit": 10.0})], None)
    text = markdown(
        {
            "machine": {"cpu": "x", "cores": 2, "loadavg_before": None},
            "command": "python -m bench service --photos d",
            "dev_photos": 1,
            "dev_photos_with_box": 0,
            "repeat": 1,
            "mediapipe": None,
            "mediapipe_missing": why,
            "rows": [row],
            "servers": {
                "s": {
                    "env": {},
                    "threads": None,
                    "concurrency": 2,
                    "onnxruntime": "1",
                    "frontend_sha256": {},
                    "rss_mb_after": 1,
                }
            },
            "notes": [],
        }
    )
    assert "MediaPipe Hands not timed" in text and "make venv-mediapipe" in text
    assert "| fit | 10.0 |" in text


def test_worker_imports_nothing_of_handtex():
    """The worker runs under the side venv, which has no HandTex dependencies."""
    source = (Path(__file__).resolve().parents[1] / "bench" / "mediapipe_worker.py").read_text()
    assert "import handtex" not in source and "from handtex" not in source
    assert "from bench" not in source
