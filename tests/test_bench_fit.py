"""`python -m bench fit` records the command that reproduces its results."""

from __future__ import annotations

import argparse
import shlex

import pytest

from bench.fit import add_arguments, command_line


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(argv)


def test_the_recorded_command_reproduces_every_option():
    argv = [
        "--count", "300", "--seed", "777", "--renders", "150", "--render-seed", "3000041",
        "--render-preset", "+straight_fingers", "--model-dir", "/tmp/m", "--sigma-3d", "0.01",
        "--output", "scratch",
    ]  # fmt: skip
    args = _parse(argv)
    command = command_line(args)
    assert command.startswith("python -m bench fit ")
    assert _parse(shlex.split(command)[4:]) == args
    for option in ("--render-seed 3000041", "--model-dir /tmp/m", "--output scratch"):
        assert option in command


def test_the_defaults_record_the_held_out_and_nothing_else():
    assert command_line(_parse([])) == (
        "python -m bench fit --count 1000 --seed 123 --start keypoint_regressor"
    )
    reported = ["--renders", "200", "--real-root", "../shared/realhands-dev"]
    assert command_line(_parse(reported)) == (
        "python -m bench fit --count 1000 --seed 123 --start keypoint_regressor --renders 200 "
        "--real-root ../shared/realhands-dev"
    )  # the command of bench/results/fit.md


def test_a_render_preset_is_checked_before_any_work(tmp_path):
    from bench.fit import run

    out = ["--count", "1", "--output", str(tmp_path / "fit")]
    with pytest.raises(SystemExit, match="add --renders N"):
        run(_parse(["--render-preset", "+straight_fingers", *out]))
    with pytest.raises(SystemExit, match="--render-preset: unknown engine preset 'nope'; known"):
        run(_parse(["--renders", "2", "--render-preset", "nope", *out]))
    assert not list(tmp_path.iterdir())  # nothing written
