"""`handtex.command_line.reproducing_command`: the recorded command parses back to the run."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from handtex.command_line import reproducing_command


def _options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("photos", nargs="+", type=Path)
    parser.add_argument("--count", type=int, default=10)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("-o", "--output", type=Path, default=Path("out"))
    parser.add_argument("--preset", default=None)
    parser.add_argument("--mode", choices=["a", "b"], default="a")
    parser.add_argument("--sizes", nargs="*", type=int, default=[])
    parser.add_argument("--fast", action="store_true")
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    parser.add_argument("--blend", action=argparse.BooleanOptionalAction, default=True)


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    _options(parser)
    return parser.parse_args(argv)


def test_every_non_default_option_is_recorded_and_parses_back():
    argv = [
        "--sizes", "3", "4", "--output", "my dir/run 1", "--fast", "--no-progress",
        "--preset", "+straight_fingers", "--mode", "b", "--no-blend", "a.jpg", "b c.jpg",
    ]  # fmt: skip
    args = _parse(argv)
    command = reproducing_command("python -m tool", _options, args)
    assert command.startswith("python -m tool a.jpg 'b c.jpg' ")
    assert _parse(shlex.split(command)[3:]) == args
    assert "--count" not in command and "--seed" not in command  # at their defaults
    assert "--output 'my dir/run 1'" in command  # the long form, quoted
    assert " --fast" in command and " --no-progress" in command  # flags bare
    assert " --no-blend" in command and " --blend" not in command


def test_defaults_give_the_program_the_positionals_and_the_options_always_shown():
    args = _parse(["a.jpg"])
    assert reproducing_command("python -m tool", _options, args) == "python -m tool a.jpg"
    shown = reproducing_command("python -m tool", _options, args, ("count", "seed", "preset"))
    assert shown == "python -m tool a.jpg --count 10 --seed 7"  # a None default stays out


def test_a_parser_works_as_well_as_its_options_function():
    parser = argparse.ArgumentParser()
    _options(parser)
    args = parser.parse_args(["x.png", "--count", "3"])
    assert reproducing_command("p", parser, args) == reproducing_command("p", _options, args)
    assert reproducing_command("p", parser, args) == "p x.png --count 3"
