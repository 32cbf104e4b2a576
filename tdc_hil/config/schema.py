"""Validate plain mappings (from YAML) into frozen dataclasses, once, at the boundary.

Every field of a config dataclass may carry ``metadata`` with bounds:

* ``gt`` / ``ge`` / ``lt`` / ``le``: numeric bounds;
* ``unit`` and ``doc``: used in messages and generated documentation.

Supported field types: ``bool``, ``int``, ``float`` (an int is accepted), ``str``, ``Literal``,
``Optional[X]``, ``tuple[X, ...]`` / ``tuple[X, Y]``, ``list[X]``, ``dict[str, X]``, nested config
dataclasses, and unions of dataclasses that each declare a ``kind: Literal[...]`` field (dispatched on
``kind``). Unknown keys, wrong types and values out of bounds raise :class:`ConfigError` naming the
file and the dotted key path; nothing else escapes.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

from tdc_hil.errors import ConfigError

T = TypeVar("T")

_MISSING = dataclasses.MISSING


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not key.isprintable() or not key or any(c in key for c in ".[] "):
        return f"{path}[{key!r}]"
    return f"{path}.{key}" if path else key


class Loader:
    """Carries the file name so every message can name file and key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, message: str) -> ConfigError:
        where = f"{self.source}: {path}" if path else self.source
        return ConfigError(f"{where}: {message}")

    # -- entry point -------------------------------------------------------------------------
    def load(self, cls: type[T], data: Any, path: str = "") -> T:
        return self._value(cls, data, path)  # type: ignore[no-any-return]

    # -- per type ----------------------------------------------------------------------------
    def _value(self, tp: Any, value: Any, path: str, meta: Any = None) -> Any:
        origin = get_origin(tp)
        if tp is Any:
            return value
        if origin in (Union, types.UnionType):
            return self._union(tp, value, path, meta)
        if origin is Literal:
            choices = get_args(tp)
            if value not in choices or isinstance(value, bool) != isinstance(choices[0], bool):
                allowed = ", ".join(repr(c) for c in choices)
                raise self.fail(path, f"must be one of {allowed}, got {value!r}")
            return value
        if dataclasses.is_dataclass(tp):
            return self._dataclass(tp, value, path)
        if origin is tuple:
            return self._tuple(tp, value, path, meta)
        if origin is list:
            if not isinstance(value, list):
                raise self.fail(path, f"must be a list, got {_describe(value)}")
            (item,) = get_args(tp)
            return [self._value(item, v, _join(path, i), meta) for i, v in enumerate(value)]
        if origin is dict:
            if not isinstance(value, dict):
                raise self.fail(path, f"must be a mapping, got {_describe(value)}")
            _, item = get_args(tp)
            out = {}
            for k, v in value.items():
                if not isinstance(k, str):
                    raise self.fail(path, f"keys must be strings, got {k!r}")
                out[k] = self._value(item, v, _join(path, k), meta)
            return out
        if tp is bool:
            if not isinstance(value, bool):
                raise self.fail(path, f"must be true or false, got {_describe(value)}")
            return value
        if tp is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(path, f"must be an integer, got {_describe(value)}")
            self._bounds(value, path, meta)
            return value
        if tp is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.fail(path, f"must be a number, got {_describe(value)}")
            value = float(value)
            if not math.isfinite(value):
                raise self.fail(path, f"must be finite, got {value}")
            self._bounds(value, path, meta)
            return value
        if tp is str:
            if not isinstance(value, str):
                raise self.fail(path, f"must be a string, got {_describe(value)}")
            return value
        raise TypeError(f"schema: unsupported field type {tp!r} at {path}")  # a bug in a config class

    def _union(self, tp: Any, value: Any, path: str, meta: Any) -> Any:
        args = [a for a in get_args(tp) if a is not type(None)]
        optional = len(args) < len(get_args(tp))
        if value is None:
            if optional:
                return None
            raise self.fail(path, "must not be null")
        if len(args) == 1:
            return self._value(args[0], value, path, meta)
        if all(dataclasses.is_dataclass(a) for a in args):
            if not isinstance(value, dict):
                raise self.fail(path, f"must be a mapping, got {_describe(value)}")
            kinds = {}
            for a in args:
                hints = typing.get_type_hints(a)
                for kind in get_args(hints["kind"]):
                    kinds[kind] = a
            # no kind: the first member of the union (so files written before a union existed still load)
            kind = value.get("kind", get_args(typing.get_type_hints(args[0])["kind"])[0])
            if not isinstance(kind, str) or kind not in kinds:
                allowed = ", ".join(repr(k) for k in kinds)
                raise self.fail(_join(path, "kind"), f"must be one of {allowed}, got {kind!r}")
            return self._dataclass(kinds[kind], value, path)
        tuples = [a for a in args if get_origin(a) is tuple]
        scalars = [a for a in args if a in (float, int)]
        if len(tuples) == 1 and len(scalars) == 1 and len(args) == 2:
            # a scalar for every joint, or one value per joint
            return self._value(tuples[0] if isinstance(value, list) else scalars[0], value, path, meta)
        raise TypeError(f"schema: unsupported union {tp!r} at {path}")

    def _tuple(self, tp: Any, value: Any, path: str, meta: Any) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise self.fail(path, f"must be a list, got {_describe(value)}")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(self._value(args[0], v, _join(path, i), meta) for i, v in enumerate(value))
        if len(value) != len(args):
            raise self.fail(path, f"must have {len(args)} items, got {len(value)}")
        return tuple(self._value(a, v, _join(path, i), meta) for i, (a, v) in enumerate(zip(args, value, strict=True)))

    def _bounds(self, value: float, path: str, meta: Any) -> None:
        if not meta:
            return
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        if "gt" in meta and not value > meta["gt"]:
            raise self.fail(path, f"must be > {meta['gt']}{unit}, got {value}")
        if "ge" in meta and not value >= meta["ge"]:
            raise self.fail(path, f"must be >= {meta['ge']}{unit}, got {value}")
        if "lt" in meta and not value < meta["lt"]:
            raise self.fail(path, f"must be < {meta['lt']}{unit}, got {value}")
        if "le" in meta and not value <= meta["le"]:
            raise self.fail(path, f"must be <= {meta['le']}{unit}, got {value}")

    def _dataclass(self, cls: Any, value: Any, path: str) -> Any:
        if not isinstance(value, dict):
            raise self.fail(path, f"must be a mapping, got {_describe(value)}")
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        for key in value:
            if key not in fields:
                known = ", ".join(sorted(fields))
                raise self.fail(_join(path, str(key)), f"unknown key (known keys: {known})")
        kwargs = {}
        for name, f in fields.items():
            sub = _join(path, name)
            if name in value:
                kwargs[name] = self._value(hints[name], value[name], sub, f.metadata)
            elif f.default is _MISSING and f.default_factory is _MISSING:
                raise self.fail(sub, "is required")
        try:
            obj = cls(**kwargs)
        except ValueError as exc:  # cross-field checks in __post_init__
            raise self.fail(path, str(exc)) from exc
        return obj


def field_at(cls: Any, dotted: list[str]) -> tuple[Any, Mapping[str, Any]]:
    """The declared type and the field's metadata (bounds, unit, doc) at a dotted path below ``cls``;
    ``KeyError`` naming the first part that does not exist. The one walker of the schema: overrides,
    sweep parameters and report labels all go through it."""
    tp: Any = cls
    meta: Mapping[str, Any] = {}
    for i, part in enumerate(dotted):
        tp = _strip_optional(tp)
        if get_origin(tp) is dict:
            tp, meta = get_args(tp)[1], {}
            continue
        candidates = _dataclass_options(tp)
        if not candidates:
            raise KeyError(".".join(dotted[: i + 1]))
        for c in candidates:
            fields = {f.name: f for f in dataclasses.fields(c)}
            if part in fields:
                tp, meta = typing.get_type_hints(c)[part], fields[part].metadata
                break
        else:
            raise KeyError(".".join(dotted[: i + 1]))
    return tp, meta


def _strip_optional(tp: Any) -> Any:
    if get_origin(tp) in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def _dataclass_options(tp: Any) -> list[Any]:
    if dataclasses.is_dataclass(tp):
        return [tp]
    if get_origin(tp) in (Union, types.UnionType):
        return [a for a in get_args(tp) if dataclasses.is_dataclass(a)]
    return []


def to_plain(obj: Any) -> Any:
    """A frozen config back to plain mappings/lists (for YAML, JSON and MCAP metadata)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj
