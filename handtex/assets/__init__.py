"""Hand assets: the committed open hand (Anny) and builders for user-supplied MANO files.

`load_asset()` is all run-time code needs; the builders (`python -m handtex.assets`)
need the optional `assets` extra and are run once, offline.
"""

from handtex.assets.format import DEFAULT_ASSET, UV_MASK_SIZE, HandAsset, load_asset, make_asset

__all__ = ["DEFAULT_ASSET", "UV_MASK_SIZE", "HandAsset", "load_asset", "make_asset"]
