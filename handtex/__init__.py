"""HandTex numpy core: hand assets, cameras and crops, rasterization, UV sampling, metrics.

Everything in this package imports without torch; the service depends only on it.
"""

from handtex.assets import HandAsset, load_asset

__all__ = ["HandAsset", "load_asset"]
__version__ = "0.1.0"
