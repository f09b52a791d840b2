"""Vertex normals point out of a closed CCW mesh, and out of the asset's hand."""

import numpy as np
import torch
from _meshes import icosphere

from handtex.assets import load_asset
from training.render.normals import vertex_normals


def test_sphere_normals_are_radial():
    verts, faces = icosphere(freq=3)
    v = torch.tensor(verts, dtype=torch.float64)[None]
    n = vertex_normals(v, torch.tensor(faces, dtype=torch.long))
    radial = torch.nn.functional.normalize(v, dim=-1)
    assert ((n * radial).sum(-1) > 0.99).all()


def test_hand_normals_point_away_from_the_bones():
    asset = load_asset()
    v = torch.tensor(asset.vertices)[None]
    n = vertex_normals(v, torch.tensor(asset.faces, dtype=torch.long))[0].numpy()
    # Each vertex's own joint lies inside the hand, behind its surface.
    owner = asset.joints[asset.lbs_weights.argmax(1)]
    outward = np.einsum("ij,ij->i", n, asset.vertices - owner)
    assert (outward > 0).mean() > 0.9
