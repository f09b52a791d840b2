"""Synthetic hands: priors, textures and the image engine (deterministic per seed and index)."""
