"""The command line that reproduces a CLI run, for the results and models it writes.

A result file records how it was made. Rebuilding that command by hand from a few options
drops the others (a non-default `--model-dir` or `--render-seed` made a scratch run look like
the reported one), so every CLI that records its command asks its own parser instead: each
option whose value differs from its default, plus the ones the reader should always see.
"""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Callable, Iterable


def reproducing_command(
    program: str,
    options: argparse.ArgumentParser | Callable[[argparse.ArgumentParser], None],
    args: argparse.Namespace,
    always: Iterable[str] = (),
) -> str:
    """`program` then the options of `options` that reproduce `args`, in the parser's order.

    An option is written when its value differs from its default, or when its dest is in
    `always` (e.g. a held-out set's size and seed, which a reader compares runs by). Flags
    (`store_true` and the like) are written bare, `--no-x` for a `BooleanOptionalAction`
    turned off; positionals come first (so an option of several values cannot take them
    in); every value is shell-quoted, so `shlex.split` of the result parses back to `args`.

    Args:
        program: how the CLI is started, e.g. "python -m bench fit".
        options: the CLI's parser, or the function that adds its options to one (a bench
            subcommand's `add_arguments`); its own options only, not a parent's.
        args: what `parser.parse_args` returned.
        always: dests written even at their defaults.
    """
    parser = options
    if not isinstance(parser, argparse.ArgumentParser):
        parser = argparse.ArgumentParser()
        options(parser)
    always = set(always)
    options: list[str] = []
    positionals: list[str] = []
    # argparse lists its actions only in `_actions`; it has no public accessor.
    for action in parser._actions:
        if isinstance(
            action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
        ):
            continue
        value = getattr(args, action.dest)
        values = [str(v) for v in value] if isinstance(value, (list, tuple)) else [str(value)]
        if not action.option_strings:
            positionals += values
            continue
        if value is None or (value == action.default and action.dest not in always):
            continue
        flag = next(
            (o for o in action.option_strings if o.startswith("--")), action.option_strings[0]
        )
        if isinstance(action, argparse.BooleanOptionalAction):  # --x / --no-x
            if value != action.default:
                options.append(flag if value else f"--no-{flag[2:]}")
        elif action.nargs == 0:  # a flag: its presence is the value
            if value != action.default:
                options.append(flag)
        else:
            options += [flag, *values]
    return " ".join([program, *(shlex.quote(p) for p in positionals + options)])
