"""Restricted unpickling for MANO / HTML model files: arrays in, code execution out.

`pickle.load` runs whatever callable a file names, so a downloaded `MANO_RIGHT.pkl`
or `uvs_right.pkl` is only opened through `SafeUnpickler`, whose `find_class`
admits a closed list of globals: numpy array / dtype / scalar reconstruction,
SciPy sparse matrices and chumpy objects. The last two are replaced by inert
stand-ins that only record their pickled state, so neither SciPy's private
module layout nor chumpy (unmaintained, not installed) is needed; `safe_load`
then turns them into plain numpy arrays. Python-2 pickles (MANO's are) are read
with `encoding="latin1"`, which is what numpy needs for py2 array buffers.
Anything else (`os.system`, `builtins.eval`, `functools.partial`, torch tensors,
...) raises `UnsafePickleError` naming the refused global, before it is called.
"""

from __future__ import annotations

import _compat_pickle
import codecs
import importlib
import pickle
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ChumpyStandIn",
    "SafeUnpickler",
    "SparseStandIn",
    "UnsafePickleError",
    "safe_load",
    "to_plain_arrays",
]


class UnsafePickleError(pickle.UnpicklingError):
    """A pickle referenced a global outside the admitted list (nothing was called)."""


class _RecordingStandIn:
    """Base of the inert stand-ins: records constructor args and pickled state, runs nothing."""

    source_class: str = "?"

    def __new__(cls, *args: Any, **kwargs: Any) -> _RecordingStandIn:
        self = super().__new__(cls)
        self.args = args
        self.state: Any = None
        return self

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        # Objects with __slots__ pickle as (dict_state, slot_state); merge them.
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict):
            merged = dict(state[0] or {})
            merged.update(state[1])
            state = merged
        self.state = state

    def __repr__(self) -> str:
        keys = sorted(self.state) if isinstance(self.state, dict) else type(self.state).__name__
        return f"<stand-in for {self.source_class}: {keys}>"


class ChumpyStandIn(_RecordingStandIn):
    """Stands in for any `chumpy.*` class. A plain `chumpy.Ch` keeps its value in state['x']."""

    def to_array(self) -> np.ndarray:
        """The stored value as an ndarray; raises ValueError for unevaluated chumpy expressions."""
        state = self.state if isinstance(self.state, dict) else {}
        if "x" not in state:
            raise ValueError(
                f"pickled chumpy object {self.source_class} has no stored value 'x' (it is a "
                "chumpy expression, not a plain Ch array); re-save the file with chumpy "
                "evaluated to numpy (`np.asarray(obj)`)"
            )
        return np.asarray(to_plain_arrays(state["x"]))


class SparseStandIn(_RecordingStandIn):
    """Stands in for a SciPy sparse matrix (csc/csr/coo) of any SciPy version's layout."""

    def to_array(self) -> np.ndarray:
        """Densify from the pickled buffers with numpy alone; shape from `_shape` or `shape`."""
        state = self.state if isinstance(self.state, dict) else {}
        shape = state.get("_shape", state.get("shape"))
        if shape is None:
            raise ValueError(f"pickled {self.source_class} carries no shape")
        shape = tuple(int(s) for s in shape)
        data = np.asarray(state["data"])
        dense = np.zeros(shape, dtype=data.dtype)
        fmt = self.source_class.rsplit(".", 1)[-1][:3]
        if fmt in ("csc", "csr"):
            indptr = np.asarray(state["indptr"], dtype=np.int64)
            minor = np.asarray(state["indices"], dtype=np.int64)
            major = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
            rows, cols = (minor, major) if fmt == "csc" else (major, minor)
        elif fmt == "coo":
            rows = np.asarray(state["row"], dtype=np.int64)
            cols = np.asarray(state["col"], dtype=np.int64)
        else:
            raise ValueError(f"unsupported sparse format {self.source_class}")
        np.add.at(dense, (rows, cols), data)  # duplicates sum, as in SciPy
        return dense


def _numpy_attr(module: str, name: str) -> Any:
    """numpy>=2 moved numpy.core to numpy._core; py2-era files name the old path."""
    for candidate in (module.replace("numpy.core", "numpy._core"), module):
        try:
            return getattr(importlib.import_module(candidate), name)
        except (ImportError, AttributeError):
            continue
    raise UnsafePickleError(f"admitted global {module}.{name} is missing from this numpy")


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    """Python 3 pickles bytes at protocol <= 2 as `_codecs.encode(str, 'latin1')`; only that."""
    if not isinstance(text, str) or codecs.lookup(encoding).name != "iso8859-1":
        raise UnsafePickleError(f"refused _codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


def _reconstructor(cls: type, base: type, state: Any) -> Any:
    """`copyreg._reconstructor` (protocols 0-1), restricted to the stand-ins."""
    if not (isinstance(cls, type) and issubclass(cls, _RecordingStandIn)):
        raise UnsafePickleError(f"refused copyreg._reconstructor for {cls!r}")
    return cls()


_NUMPY_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
}
_SPARSE_MODULES = {
    "scipy.sparse",
    "scipy.sparse.csc",
    "scipy.sparse._csc",
    "scipy.sparse.csr",
    "scipy.sparse._csr",
    "scipy.sparse.coo",
    "scipy.sparse._coo",
    "scipy.sparse._arrays",
}
_SPARSE_CLASSES = {"csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array"}
# Harmless builtins that py2 pickles use for containers (py2 had no set opcode).
_BUILTINS = {"set": set, "frozenset": frozenset, "object": object, "slice": slice}
_STAND_IN_CACHE: dict[str, type] = {}


def _py3_name(module: str, name: str) -> tuple[str, str]:
    """Python 3 spelling of a py2 global (`__builtin__.eval` -> `builtins.eval`), for messages."""
    if (module, name) in _compat_pickle.NAME_MAPPING:
        return _compat_pickle.NAME_MAPPING[(module, name)]
    return _compat_pickle.IMPORT_MAPPING.get(module, module), name


def _stand_in(base: type, module: str, name: str) -> type:
    qualified = f"{module}.{name}"
    if qualified not in _STAND_IN_CACHE:
        _STAND_IN_CACHE[qualified] = type(name, (base,), {"source_class": qualified})
    return _STAND_IN_CACHE[qualified]


class SafeUnpickler(pickle.Unpickler):
    """`pickle.Unpickler` whose `find_class` admits only array, sparse and chumpy globals."""

    def __init__(self, file: Any) -> None:
        super().__init__(file, encoding="latin1")

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY_GLOBALS:
            return _numpy_attr(module, name)
        if module in _SPARSE_MODULES and name in _SPARSE_CLASSES:
            return _stand_in(SparseStandIn, module, name)
        if (module == "chumpy" or module.startswith("chumpy.")) and name.isidentifier():
            return _stand_in(ChumpyStandIn, module, name)
        if module in ("builtins", "__builtin__") and name in _BUILTINS:
            return _BUILTINS[name]
        if module == "_codecs" and name == "encode":
            return _latin1_encode
        if module in ("copyreg", "copy_reg") and name == "_reconstructor":
            return _reconstructor
        py3_module, py3_name = _py3_name(module, name)
        written = "" if (py3_module, py3_name) == (module, name) else f" (as {module}.{name})"
        raise UnsafePickleError(
            f"refused to load global {py3_module}.{py3_name}{written}: this file references "
            "code outside the arrays, SciPy sparse matrices and chumpy objects that MANO/HTML "
            "files contain"
        )


def to_plain_arrays(obj: Any) -> Any:
    """Recursively replace stand-ins by ndarrays inside dicts, lists and tuples."""
    if isinstance(obj, _RecordingStandIn):
        return obj.to_array()
    if isinstance(obj, dict):
        return {k: to_plain_arrays(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(to_plain_arrays(v) for v in obj)
    return obj


def safe_load(path: str | Path) -> dict:
    """Load a MANO/HTML-style pickle without executing code.

    Returns the top-level dict with every chumpy object and sparse matrix replaced
    by a dense ndarray (e.g. MANO's `J_regressor` (16, 778), `shapedirs` (778, 3, 10)).
    Raises UnsafePickleError for any refused global, ValueError if the top level is
    not a dict.
    """
    path = Path(path)
    with path.open("rb") as fh:
        obj = SafeUnpickler(fh).load()
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: expected a pickled dict, found {type(obj).__name__}")
    return to_plain_arrays(obj)
