"""MANO -> HandAsset builder and the UV sources, on MANO-layout fixtures of random arrays."""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import pytest
from _mano_fixture import (
    _Py2Pickler,
    cylindrical_uvs,
    random_mano_dict,
    tube_hand_mesh,
    write_html_uvs,
    write_mano_pickle,
    write_py2_pickle,
    write_uv_obj,
)

from handtex.assets.build_mano import (
    add_arguments,
    build_mano_asset,
    main,
    parents_from_kintree,
    run,
)
from handtex.assets.format import load_asset
from handtex.assets.safe_pickle import UnsafePickleError
from handtex.assets.uv_sources import (
    fit_uvs_to_unit_square,
    read_obj,
    uv_positive_fraction,
    uvs_from_xatlas,
)
from handtex.mesh import outward_winding, signed_volume
from handtex.skeleton import MANO_FINGERTIP_VERTEX_IDS, MANO_PARENTS


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A MANO pickle plus OBJ / HTML UV files for its mesh (UVs: a cylindrical unwrap)."""
    d = tmp_path_factory.mktemp("mano")
    mano, data = write_mano_pickle(d / "MANO_RIGHT.pkl")
    uvs, faces_uv = cylindrical_uvs(*tube_hand_mesh())
    faces = data["f"].astype(np.int64)
    return {
        "dir": d,
        "mano": mano,
        "data": data,
        "uvs": uvs,
        "faces_uv": faces_uv,
        "obj": write_uv_obj(d / "mano_uv.obj", data["v_template"], faces, uvs, faces_uv),
        "obj_shuffled": write_uv_obj(
            d / "shuffled.obj", data["v_template"], faces, uvs, faces_uv, np.random.default_rng(3)
        ),
        "html": write_html_uvs(d / "uvs_right.pkl", uvs, faces_uv),
        "html_vt_ft": write_html_uvs(d / "uvs_vt.pkl", uvs, faces_uv, keys=("vt", "ft")),
    }


def corner_uvs(faces, uvs, faces_uv):
    """{(sorted face vertices, vertex): uv} - a layout's meaning, independent of face order."""
    out = {}
    for tri, tri_uv in zip(faces, faces_uv, strict=True):
        key = tuple(sorted(tri.tolist()))
        for v, t in zip(tri, tri_uv, strict=True):
            out[(key, int(v))] = tuple(np.round(uvs[t], 5))
    return out


@pytest.mark.parametrize("source", ["obj", "obj_shuffled", "html", "html_vt_ft", "auto"])
def test_every_uv_source_gives_a_valid_asset(files, source):
    uv_source = "auto" if source == "auto" else files[source]
    asset = build_mano_asset(files["mano"], uv_source)  # HandAsset validates itself
    assert asset.num_vertices == 778 and asset.num_faces == 1538
    assert asset.uvs.min() >= 0.0 and asset.uvs.max() <= 1.0
    # filled to the margin on the longer axis, v-up charts (CCW in UV for CCW faces)
    assert np.isclose(asset.uvs.min(0).min(), 0.02, atol=1e-5)
    assert np.isclose(asset.uvs.max(0).max(), 0.98, atol=1e-5)
    assert uv_positive_fraction(asset.uvs, asset.faces_uv) > 0.9
    assert asset.uv_mask.mean() > 0.3
    assert asset.posedirs.shape == (778, 3, 135)
    np.testing.assert_array_equal(asset.tip_vertex_ids, MANO_FINGERTIP_VERTEX_IDS)
    prov = asset.provenance
    assert prov["source_file"] == "MANO_RIGHT.pkl" and len(prov["source_sha256"]) == 64
    assert "do not redistribute" in prov["license"]
    kinds = {"obj": "obj", "obj_shuffled": "obj", "auto": "xatlas"}
    assert prov["uv_source"]["kind"] == kinds.get(source, "html_pickle")
    assert "hands_mean" in prov["pose_space"]
    assert len(json.dumps(prov)) < 4000  # provenance stays JSON-small


def test_joints_and_shape_space_follow_the_regressor(files):
    d = files["data"]
    asset = build_mano_asset(files["mano"], files["html"])
    jreg = d["J_regressor"].toarray()
    offset = (jreg @ d["v_template"])[0]
    np.testing.assert_allclose(asset.provenance["mano_wrist_offset"], offset, atol=1e-12)
    np.testing.assert_allclose(asset.joints, jreg @ d["v_template"] - offset, atol=1e-6)
    np.testing.assert_allclose(asset.vertices, d["v_template"] - offset, atol=1e-6)
    np.testing.assert_allclose(asset.joints[0], 0.0, atol=1e-7)
    expected_jsd = np.einsum("jv,vdk->jdk", jreg, d["shapedirs"].x)
    np.testing.assert_allclose(asset.joint_shapedirs, expected_jsd, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(asset.shapedirs, d["shapedirs"].x, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(asset.lbs_weights, d["weights"], atol=1e-6)
    np.testing.assert_array_equal(asset.parents, MANO_PARENTS)


def test_saved_asset_loads_back_identically(files, tmp_path):
    asset = build_mano_asset(files["mano"], files["obj"])
    loaded = load_asset(asset.save(tmp_path / "mano_right.npz"))
    assert loaded.sha256 == asset.sha256
    assert loaded.provenance == asset.provenance
    assert loaded.name == "mano_right"


def test_obj_with_shuffled_faces_maps_the_same_corners(files):
    plain = build_mano_asset(files["mano"], files["obj"])
    shuffled = build_mano_asset(files["mano"], files["obj_shuffled"])
    np.testing.assert_array_equal(shuffled.faces, plain.faces)  # MANO's face order is kept
    np.testing.assert_allclose(
        shuffled.uvs[shuffled.faces_uv], plain.uvs[plain.faces_uv], atol=1e-7
    )
    expected = fit_uvs_to_unit_square(files["uvs"])[files["faces_uv"]]
    np.testing.assert_allclose(plain.uvs[plain.faces_uv], expected, atol=1e-5)


def test_clockwise_mano_faces_are_flipped_with_their_uvs(files, tmp_path):
    data = random_mano_dict(reverse_winding=True)
    mano = write_py2_pickle(data, tmp_path / "cw.pkl")
    html = write_html_uvs(tmp_path / "uvs_cw.pkl", files["uvs"], files["faces_uv"][:, ::-1])
    flipped = build_mano_asset(mano, html)
    reference = build_mano_asset(files["mano"], files["html"])
    assert flipped.provenance["faces_flipped"] and not reference.provenance["faces_flipped"]
    assert signed_volume(flipped.vertices, flipped.faces) > 0
    assert corner_uvs(flipped.faces, flipped.uvs, flipped.faces_uv) == corner_uvs(
        reference.faces, reference.uvs, reference.faces_uv
    )
    auto = build_mano_asset(mano, "auto")  # the unwrap is made for the outward faces
    assert uv_positive_fraction(auto.uvs, auto.faces_uv) > 0.9


def test_wrong_kinematic_tree_is_refused(tmp_path):
    parents = MANO_PARENTS.copy()
    parents[13] = 4  # thumb hanging off the middle finger
    mano, _ = write_mano_pickle(tmp_path / "bad.pkl", parents=parents)
    with pytest.raises(ValueError, match="is not MANO's right-hand tree"):
        build_mano_asset(mano, "auto")


def test_obj_with_wrong_vertex_count_is_refused(files, tmp_path):
    d = files["data"]
    faces = d["f"].astype(np.int64)
    extra = np.vstack([d["v_template"], [[0.0, 0.0, 0.0]]])
    obj = write_uv_obj(tmp_path / "bad.obj", extra, faces, files["uvs"], files["faces_uv"])
    with pytest.raises(ValueError, match="OBJ has 779 vertices .* mesh has 778"):
        build_mano_asset(files["mano"], obj)


def test_obj_in_another_vertex_order_is_refused(files, tmp_path):
    d = files["data"]
    perm = np.random.default_rng(0).permutation(778)
    faces = np.argsort(perm)[d["f"].astype(np.int64)]
    obj = write_uv_obj(
        tmp_path / "perm.obj", d["v_template"][perm], faces, files["uvs"], files["faces_uv"]
    )
    with pytest.raises(ValueError, match="not in this mesh's vertex order"):
        build_mano_asset(files["mano"], obj)


def test_tampered_mano_file_is_refused(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    data = random_mano_dict()
    data["hands_mean"] = Evil()
    with (tmp_path / "evil.pkl").open("wb") as fh:
        _Py2Pickler(fh, protocol=2).dump(data)
    with pytest.raises(UnsafePickleError, match="system"):
        build_mano_asset(tmp_path / "evil.pkl", "auto")
    assert not marker.exists()
    assert "chumpy" not in sys.modules


def test_missing_keys_are_named(tmp_path):
    data = random_mano_dict()
    del data["J_regressor"]
    with pytest.raises(ValueError, match=r"missing keys \['J_regressor'\]"):
        build_mano_asset(write_py2_pickle(data, tmp_path / "m.pkl"))


def test_cli_writes_an_asset_and_registers_as_subcommand(files, tmp_path, capsys):
    out = tmp_path / "cli.npz"
    assert main(["--mano", str(files["mano"]), "--uvs", str(files["html"]), "--out", str(out)]) == 0
    assert load_asset(out).provenance["uv_source"]["kind"] == "html_pickle"
    assert "do not redistribute" in capsys.readouterr().out

    root = argparse.ArgumentParser(prog="python -m handtex.assets")
    sub = root.add_subparsers(dest="command", required=True)
    add_arguments(sub.add_parser("build-mano"))
    args = root.parse_args(
        ["build-mano", "--mano", str(files["mano"]), "--out", str(tmp_path / "s.npz")]
    )
    assert args.uvs == "auto"
    assert run(args).exists()
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "MANO" in capsys.readouterr().out


# --- pieces -----------------------------------------------------------------------------


def test_fit_uvs_to_unit_square_keeps_aspect_and_centres():
    uvs = np.array([[0.36, 0.01], [0.55, 0.01], [0.36, 0.11]])  # wider than tall, like Anny's
    out = fit_uvs_to_unit_square(uvs, margin=0.05)
    np.testing.assert_allclose(out[:, 0].min(), 0.05)
    np.testing.assert_allclose(out[:, 0].max(), 0.95)
    height = out[:, 1].max() - out[:, 1].min()
    np.testing.assert_allclose(height, 0.9 * 0.10 / 0.19)
    np.testing.assert_allclose((out[:, 1].min() + out[:, 1].max()) / 2, 0.5)
    with pytest.raises(ValueError, match="same point"):
        fit_uvs_to_unit_square(np.ones((3, 2)))


def test_xatlas_unwrap_keeps_face_order_on_a_small_mesh():
    from _meshes import icosphere

    vertices, faces = icosphere(freq=4)
    layout = uvs_from_xatlas(vertices, faces)
    assert layout.faces_uv.shape == faces.shape
    assert layout.uvs.min() >= 0 and layout.uvs.max() <= 1
    assert layout.positive_fraction > 0.5
    # mirrored input winding: the unwrap is re-oriented to stay v-up for those faces
    assert uvs_from_xatlas(vertices, faces[:, ::-1]).positive_fraction > 0.5


def test_read_obj_handles_polygons_and_negative_indices(tmp_path):
    obj = tmp_path / "quad.obj"
    obj.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "f -4/-4 -3/-3 -2/-2 -1/-1\n"
    )
    verts, faces, uvs, faces_uv = read_obj(obj)
    assert verts.shape == (4, 3) and uvs.shape == (4, 2)
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(faces_uv, faces)
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1//1 2//1 3//1\n")
    with pytest.raises(ValueError, match="no vt index"):
        read_obj(obj)


def test_signed_volume_of_an_open_mesh_is_placement_independent():
    verts, faces = tube_hand_mesh()
    vol = signed_volume(verts, faces)
    assert vol > 0
    np.testing.assert_allclose(signed_volume(verts + [5.0, -3.0, 2.0], faces), vol, rtol=1e-6)
    assert signed_volume(verts, faces[:, ::-1]) == pytest.approx(-vol)
    fixed, flipped = outward_winding(verts, faces[:, ::-1])
    assert flipped and signed_volume(verts, fixed) == pytest.approx(vol)


def test_parents_from_kintree_reads_the_uint_root():
    table = np.stack([np.where(MANO_PARENTS < 0, 2**32 - 1, MANO_PARENTS), np.arange(16)])
    np.testing.assert_array_equal(parents_from_kintree(table.astype(np.uint32)), MANO_PARENTS)
    shuffled = table[:, np.random.default_rng(0).permutation(16)]
    np.testing.assert_array_equal(parents_from_kintree(shuffled), MANO_PARENTS)
