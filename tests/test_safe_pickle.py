"""The restricted unpickler: refuses code, reads MANO/HTML-shaped pickles without chumpy."""

from __future__ import annotations

import builtins
import functools
import io
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp
from _mano_fixture import FakeCh, _Py2Pickler, py2_pickle_bytes, write_py2_pickle

from handtex.assets.safe_pickle import SafeUnpickler, UnsafePickleError, safe_load, to_plain_arrays


class _Reduces:
    """Pickles as `func(*args)`: what a malicious file does."""

    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def _marker_attacks(marker):
    shell = f"touch {marker}"
    return {
        "os.system": _Reduces(os.system, shell),
        "builtins.eval": _Reduces(builtins.eval, f"open({str(marker)!r}, 'w').close()"),
        "builtins.exec": _Reduces(builtins.exec, f"open({str(marker)!r}, 'w').close()"),
        "subprocess.call": _Reduces(subprocess.call, ["touch", str(marker)]),
        "functools.partial": _Reduces(functools.partial, os.system, shell),
    }


@pytest.mark.parametrize(
    "attack",
    ["os.system", "builtins.eval", "builtins.exec", "subprocess.call", "functools.partial"],
)
def test_malicious_pickle_is_refused_before_running(tmp_path, attack):
    marker = tmp_path / "pwned"
    payload = {"v_template": np.zeros((2, 3)), "f": _marker_attacks(marker)[attack]}
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps(payload, protocol=2))
    with pytest.raises(UnsafePickleError, match="refused to load global") as err:
        safe_load(path)
    refused = {"os.system": "posix.system"}.get(attack, attack)  # os.system lives in posix
    assert f"global {refused}" in str(err.value)
    assert not marker.exists()


def test_attack_hidden_in_chumpy_state_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    path = write_py2_pickle(
        {"shapedirs": FakeCh(_Reduces(os.system, f"touch {marker}"))}, tmp_path / "m.pkl"
    )
    with pytest.raises(UnsafePickleError, match="system"):
        safe_load(path)
    assert not marker.exists()


@pytest.mark.parametrize(
    "module, name",
    [("numpy", "load"), ("builtins", "getattr"), ("torch._utils", "_rebuild_tensor_v2")],
)
def test_other_globals_are_refused_by_name(module, name):
    data = b"\x80\x02c" + f"{module}\n{name}\n".encode() + b"."
    with pytest.raises(UnsafePickleError, match=rf"{module}\.{name}"):
        SafeUnpickler(io.BytesIO(data)).load()


def test_non_latin1_codec_is_refused():
    data = b"\x80\x02c_codecs\nencode\nX\x02\x00\x00\x00abX\x03\x00\x00\x00hex\x86R."
    with pytest.raises(UnsafePickleError, match="encoding"):
        SafeUnpickler(io.BytesIO(data)).load()


def _legit_payload():
    rng = np.random.default_rng(0)
    dense = np.zeros((4, 6))
    dense[rng.integers(0, 4, 10), rng.integers(0, 6, 10)] = rng.random(10)
    return dense, {
        "v_template": rng.random((7, 3)),
        "f": rng.integers(0, 7, (5, 3)).astype(np.uint32),
        "flags": np.array([True, False]),
        "small": rng.random((2, 3, 4)).astype(np.float32),
        "J_regressor": sp.csc_matrix(dense),
        "csr": sp.csr_matrix(dense),
        "shapedirs": FakeCh(rng.random((7, 3, 10))),
        "bs_style": "lbs",
        "nested": [np.arange(3), (np.float64(1.5), 2)],
    }


@pytest.mark.parametrize("style", ["py2", "py3"])
def test_legit_mano_like_pickle_round_trips(tmp_path, style):
    dense, payload = _legit_payload()
    path = tmp_path / "m.pkl"
    if style == "py2":
        write_py2_pickle(payload, path)
    else:  # py3 pickles name numpy._core / scipy.sparse._csc; chumpy still needs the py2 writer
        payload["shapedirs"] = payload["shapedirs"].x
        path.write_bytes(pickle.dumps(payload, protocol=4))
    out = safe_load(path)
    for key in ("v_template", "f", "flags", "small"):
        np.testing.assert_array_equal(out[key], payload[key])
        assert out[key].dtype == payload[key].dtype
    np.testing.assert_array_equal(out["J_regressor"], dense)
    np.testing.assert_array_equal(out["csr"], dense)
    expected_sd = payload["shapedirs"]
    np.testing.assert_array_equal(out["shapedirs"], getattr(expected_sd, "x", expected_sd))
    assert out["bs_style"] == "lbs"
    np.testing.assert_array_equal(out["nested"][0], np.arange(3))
    assert out["nested"][1] == (1.5, 2)
    assert "chumpy" not in sys.modules


def test_protocol1_reconstructor_path_reads_chumpy():
    """Protocols 0-1 rebuild objects via copy_reg._reconstructor."""
    buf = io.BytesIO()
    _Py2Pickler(buf, protocol=1).dump({"x": FakeCh(np.arange(4.0))})
    assert b"copy_reg\n_reconstructor" in buf.getvalue()
    out = to_plain_arrays(SafeUnpickler(io.BytesIO(buf.getvalue())).load())
    np.testing.assert_array_equal(out["x"], np.arange(4.0))


def test_chumpy_expression_without_value_is_a_clear_error(tmp_path):
    ch = FakeCh(np.zeros(2))
    del ch.x
    path = write_py2_pickle({"shapedirs": ch}, tmp_path / "m.pkl")
    with pytest.raises(ValueError, match="chumpy.ch.Ch has no stored value 'x'"):
        safe_load(path)


def test_top_level_must_be_a_dict(tmp_path):
    path = tmp_path / "list.pkl"
    path.write_bytes(py2_pickle_bytes([np.zeros(2)]))
    with pytest.raises(ValueError, match="expected a pickled dict"):
        safe_load(path)
