"""Run configs: YAML (or JSON) files, dotted `key=value` overrides, typed stage sections.

A config is a mapping; `python -m training.run --config FILE a.b=3 c=[1,2]` sets nested keys.
Override values are parsed as YAML (so `3` is an int, `1e-3` a float, `[1, 2]` a list,
`true` a bool); a key must already exist (a typo is an error, not a silent new key), and its
value must keep the type it has (an int may widen to a float). Stage sections are then built
into dataclasses by `from_dict`, which rejects unknown fields and checks types again.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import types
import typing
from pathlib import Path
from typing import Any

import yaml


class ConfigKeyError(KeyError):
    """A key the config does not have (a typo); `str()` is the message itself, unquoted."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def unknown_key_message(key: str, known: list[str] | set[str], what: str = "unknown key") -> str:
    """`key` (full dotted path) refused, with the closest known name when one is close."""
    name = key.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(name, sorted(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"{key}: {what}{hint}; known here: {', '.join(sorted(known))}"


def load_config(path: str | Path) -> dict[str, Any]:
    """Read a .yaml/.yml or .json config into a dict."""
    path = Path(path)
    text = path.read_text()
    data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a config must be a mapping, got {type(data).__name__}")
    return data


def save_config(config: dict[str, Any], path: str | Path) -> None:
    """Write a resolved config as YAML (atomically: a reader never sees half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(config, sort_keys=False))
    tmp.replace(path)


def _check_type(key: str, old: Any, new: Any) -> Any:
    if old is None or new is None:
        return new
    if isinstance(old, bool) != isinstance(new, bool):
        raise TypeError(f"{key}: expected {type(old).__name__}, got {new!r}")
    if isinstance(old, float) and isinstance(new, int):
        return float(new)
    if not isinstance(new, type(old)):
        raise TypeError(f"{key}: expected {type(old).__name__}, got {new!r}")
    return new


def apply_overrides(config: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of `config` with each `dotted.key=value` applied (see module docstring)."""
    config = json.loads(json.dumps(config))  # deep copy of plain data
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not key=value")
        key, text = item.split("=", 1)
        value = yaml.safe_load(text)
        node = config
        parts = key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ConfigKeyError(f"override {key!r}: {part!r} is not a section of the config")
            node = node[part]
        if parts[-1] not in node:
            raise ConfigKeyError(
                "override " + unknown_key_message(key, set(node), "no such key in the config")
            )
        node[parts[-1]] = _check_type(key, node[parts[-1]], value)
    return config


def _build(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _build(args[0], value, where)
    if origin is list:
        (inner,) = typing.get_args(tp) or (Any,)
        if not isinstance(value, list | tuple):
            raise TypeError(f"{where}: expected a list, got {value!r}")
        return [_build(inner, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in (int, float, str, bool) and not (
        isinstance(value, tp) and (tp is bool or not isinstance(value, bool))
    ):
        raise TypeError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


def from_dict(cls: type, data: dict[str, Any] | None, where: str = "") -> Any:
    """Build dataclass `cls` from a (partial) dict: missing fields keep their defaults."""
    data = data or {}
    if not isinstance(data, dict):
        raise TypeError(f"{where or cls.__name__}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigKeyError(
            "; ".join(unknown_key_message(f"{where}.{k}" if where else k, names) for k in unknown)
        )
    kwargs = {k: _build(hints[k], v, f"{where}.{k}" if where else k) for k, v in data.items()}
    return cls(**kwargs)


def to_dict(obj: Any) -> dict[str, Any]:
    """A (nested) dataclass as plain YAML-able data."""
    return dataclasses.asdict(obj)
