"""Dotted paths into an experiment: the one walker for ``--set KEY=VALUE``, sweep parameters and
report labels.

A path names a setting of the experiment schema (``plant.coulomb``, ``controllers.tdcivf.gamma``);
``controller.KEY`` is shorthand for ``controllers.<name>.KEY`` of every selected controller that
has that key (a sweep case resolves it for its own law). Overrides are applied to the raw mapping
before validation, so an override is checked exactly like the file.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from tdc_hil.config.experiment import CONTROLLER_NAMES, Experiment
from tdc_hil.config.schema import field_at
from tdc_hil.config.yamlsafe import safe_load
from tdc_hil.errors import ConfigError

CONTROLLER_SHORTHAND = "controller"


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, value); the value is read as YAML (``1e3``, ``null``, ``[0, 1]``...)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE")
    key, _, raw = text.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {text!r}: bad key path")
    try:
        value = safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {text!r}: value is not valid YAML") from exc
    return key, value


def for_controller(path: str, controller: str) -> list[str]:
    """``path`` as schema parts for one law: ``controller.KEY`` -> ``controllers.<controller>.KEY``."""
    parts = path.split(".")
    if parts[0] == CONTROLLER_SHORTHAND:
        return ["controllers", controller, *parts[1:]]
    return parts


def exists(parts: Sequence[str]) -> bool:
    try:
        field_at(Experiment, list(parts))
    except KeyError:
        return False
    return True


def resolve(path: str, selected: Sequence[str] = ()) -> list[list[str]]:
    """Every schema path ``path`` stands for: itself, or for ``controller.KEY`` one path per selected
    controller (all known ones when none is selected) that has ``KEY``. A path the schema does not
    have is a :class:`ConfigError`."""
    parts = path.split(".")
    if parts[0] == CONTROLLER_SHORTHAND:
        if len(parts) < 2:
            raise ConfigError(f"--set {path}: controller.KEY needs a key")
        names = tuple(selected) or CONTROLLER_NAMES
        found = [p for p in (for_controller(path, name) for name in names) if exists(p)]
        if not found:
            raise ConfigError(f"--set {path}: no selected controller ({', '.join(names)}) has a setting "
                              f"{'.'.join(parts[1:])!r}")
        return found
    try:
        field_at(Experiment, parts)
    except KeyError as exc:
        raise ConfigError(f"--set {path}: no such setting ({exc.args[0]} does not exist)") from None
    return [parts]


def value_at(mapping: Mapping[str, Any], parts: Sequence[str]) -> Any:
    """The value at ``parts`` in a plain (resolved) config, or None where the path is absent."""
    node: Any = mapping
    for part in parts:
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def set_at(mapping: dict[str, Any], parts: Sequence[str], value: Any, label: str) -> None:
    """Set ``parts`` to ``value`` in a plain mapping, creating the sections on the way."""
    node = mapping
    for part in parts[:-1]:
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {label}: {part} is not a mapping")
        node = nxt
    node[parts[-1]] = value


def unit_of(path: str, controller: str) -> str:
    """The unit the schema gives a setting (``Nm`` for ``plant.coulomb``), or ''."""
    try:
        _, meta = field_at(Experiment, for_controller(path, controller))
    except KeyError:
        return ""
    return str(meta.get("unit", ""))


def apply_overrides(raw: dict[str, Any], overrides: list[tuple[str, Any]],
                    selected: tuple[str, ...] = ()) -> dict[str, Any]:
    """A copy of ``raw`` with every override applied; a path the schema does not have is an error."""
    out = copy.deepcopy(raw)
    for key, value in overrides:
        for parts in resolve(key, selected):
            set_at(out, parts, value, f"{key}={value!r}")
    return out
