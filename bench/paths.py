"""How a benchmark names the files it writes in its report."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def shown_path(path: Path) -> str:
    """`path` relative to the repository when it lies inside it (bench/results/..., as the
    committed reports show it), else absolute: a scratch `--output /tmp/x` must not fail
    after the measuring is done."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)
