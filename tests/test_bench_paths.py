"""Benchmarks name their files relative to the repository, and a scratch output outside it
by its absolute path (a bench used to fail there, after its measuring was done)."""

from pathlib import Path

from bench.paths import ROOT, shown_path


def test_a_result_inside_the_repository_is_shown_relative_to_it():
    assert shown_path(ROOT / "bench" / "results" / "real_detected.png") == (
        "bench/results/real_detected.png"
    )


def test_a_scratch_result_outside_it_is_shown_by_its_absolute_path(tmp_path):
    path = tmp_path / "real_detected.png"
    assert shown_path(path) == str(path.resolve())
    assert Path(shown_path(path)).is_absolute()
