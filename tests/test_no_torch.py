"""`handtex` (what the service uses) must import and load assets without torch; the direction
of every import is tests/test_import_rules.py."""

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
