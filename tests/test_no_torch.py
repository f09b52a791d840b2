"""`handtex` (what the service uses) must import and load assets without torch."""

import subprocess
import sys

CODE = """
import sys
import handtex, handtex.camera, handtex.mirror, handtex.skeleton, handtex.uv
import handtex.raster, handtex.back_project, handtex.hand_layer, handtex.pose_prior, handtex.fit
asset = handtex.load_asset()
assert asset.num_vertices > 0
assert sys.modules.get('torch') is None, 'handtex imported torch'
"""


def test_handtex_imports_without_torch():
    # Block torch outright, so an import anywhere would fail loudly.
    blocker = "import sys; sys.modules['torch'] = None\n"
    result = subprocess.run([sys.executable, "-c", blocker + CODE], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def _imported_packages(path) -> set[str]:
    """Top-level packages a Python file imports (absolute imports, at any depth)."""
    import ast

    source = path.read_text()
    try:
        tree = ast.parse(source, str(path))
    except SystemError:
        # "AST constructor recursion depth mismatch": CPython's AST builder can be left with
        # a stale recursion count by an earlier failed conversion elsewhere in the process
        # (CPython gh-106905); seen once in a full run here, on 3.11.7. The source is fine.
        tree = ast.parse(source, str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_import_direction():
    """ARCHITECTURE.md section 1: service -> handtex and export -> training -> handtex;
    handtex imports neither, and the service never imports training, export or torch (even
    lazily, inside a function: the AST walk sees every import statement). handtex's asset
    builders may import torch lazily (Anny is a torch model); plain imports are the test above.
    """
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    forbidden = {
        "handtex": {"training", "export", "service", "bench"},
        "service": {"training", "export", "bench", "torch"},
    }
    offenders = []
    for package, banned in forbidden.items():
        for path in sorted((root / package).rglob("*.py")):
            bad = _imported_packages(path) & banned
            if bad:
                offenders.append(f"{path.relative_to(root)} imports {', '.join(sorted(bad))}")
    assert not offenders, offenders
