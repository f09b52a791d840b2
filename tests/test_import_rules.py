"""The direction of imports (ARCHITECTURE.md section 1), read from the source by `ast`.

`service -> core -> handtex`, the batch door -> core, `training -> core/handtex`,
`export -> training -> handtex`, `bench -> anything`. The core is `handtex.runtime`; the HTTP
door is `service` without `service.batch`, the batch door is `service.batch`. Every import
statement counts, also one inside a function (a lazy import is still a dependency). The tests
themselves may import anything.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("handtex", "service", "training", "export", "bench")
CORE = "handtex.runtime"
BATCH = "service.batch"
HTTP_LIBRARIES = ("fastapi", "starlette", "uvicorn", "multipart")


def module_name(path: Path) -> str:
    """`handtex/runtime/pipeline.py` -> `handtex.runtime.pipeline` (a package: its folder)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _parse(path: Path) -> ast.Module:
    source = path.read_text()
    try:
        return ast.parse(source, str(path))
    except SystemError:
        # "AST constructor recursion depth mismatch": CPython's AST builder can be left with
        # a stale recursion count by an earlier failed conversion elsewhere in the process
        # (CPython gh-106905); seen once in a full run here, on 3.11.7. The source is fine.
        return ast.parse(source, str(path))


def imported_names(path: Path) -> set[str]:
    """Dotted names a file imports, absolute imports at any depth; `from a.b import c` gives
    `a.b.c` when that is a module of the tree, else `a.b`."""
    names = set()
    for node in ast.walk(_parse(path)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                names.add(full if full in MODULES else node.module)
    return names


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = path
    return found


MODULES = _modules()


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def part_of(module: str) -> str:
    """Which part of the house a module belongs to."""
    if within(module, CORE):
        return "core"
    if within(module, BATCH):
        return "batch"
    return module.split(".")[0]


# What each part may not import: packages (and their subpackages) of the tree or libraries.
FORBIDDEN = {
    "handtex": ("training", "export", "service", "bench", CORE),
    "core": ("training", "export", "service", "bench", "torch", "argparse", *HTTP_LIBRARIES),
    "service": ("training", "export", "bench", "torch", BATCH),
    "batch": ("training", "export", "bench", "torch", *HTTP_LIBRARIES),
    "training": ("service", "bench"),
    "export": ("service", "bench"),
    "bench": (),
}


def rule_breaks(modules: dict[str, Path]) -> list[str]:
    """Every import in `modules` that a rule forbids, as "module imports name (rule)"."""
    breaks = []
    for module, path in sorted(modules.items()):
        part = part_of(module)
        for name in sorted(imported_names(path)):
            banned = [b for b in FORBIDDEN[part] if within(name, b)]
            # The batch door imports nothing of the HTTP door: of `service`, only itself.
            if part == "batch" and within(name, "service") and not within(name, BATCH):
                banned.append("the HTTP door")
            if banned:
                breaks.append(f"{module} imports {name} ({part} may not import {banned[0]})")
    return breaks


def import_circles(modules: dict[str, Path]) -> list[list[str]]:
    """The groups of modules of the tree that import each other, directly or not (Tarjan's
    strongly connected components of more than one module, or a module importing itself)."""
    graph = {
        m: sorted({n for n in imported_names(p) if n in modules and n != m})
        for m, p in modules.items()
    }
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            group = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                group.append(top)
                if top == node:
                    break
            if len(group) > 1:
                circles.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return circles


def test_every_part_imports_only_what_it_may():
    breaks = rule_breaks(MODULES)
    assert not breaks, "\n".join(breaks)


def test_no_import_circles():
    circles = import_circles(MODULES)
    assert not circles, "\n".join(" <-> ".join(c) for c in circles)


def test_the_rules_see_a_break(tmp_path):
    """The checks above find what they are for: a lazy import of the HTTP door inside the
    batch door, of the core from below it, and a circle of two modules."""
    door = tmp_path / "door.py"
    door.write_text("def f():\n    from service.app import create_app\n")
    low = tmp_path / "low.py"
    low.write_text("import handtex.runtime.pipeline\n")
    fake = {"service.batch.door": door, "handtex.low": low}
    breaks = rule_breaks(fake)
    assert breaks == [
        "handtex.low imports handtex.runtime.pipeline (handtex may not import handtex.runtime)",
        "service.batch.door imports service.app (batch may not import the HTTP door)",
    ]
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("from bench import b\n")
    b.write_text("def g():\n    import bench.a\n")
    global MODULES
    saved, MODULES = MODULES, {"bench.a": a, "bench.b": b}
    try:
        assert import_circles(MODULES) == [["bench.a", "bench.b"]]
    finally:
        MODULES = saved


def test_the_core_and_the_batch_door_import_without_torch_or_http():
    """Importing them for real, with torch and FastAPI blocked, so that an import the AST walk
    cannot see (e.g. through `importlib`) fails here too."""
    code = (
        "import sys\n"
        "for name in ('torch', 'fastapi', 'starlette'):\n"
        "    sys.modules[name] = None\n"
        "import handtex.runtime.pipeline, handtex.runtime.encode, handtex.runtime.glb\n"
        "import handtex.runtime.settings, handtex.runtime.real_photos\n"
        "import service.batch.__main__, service.batch.runner, service.batch.video\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr
