"""Dotted paths into a configuration: the one walker for ``--set KEY=VALUE``, sweep parameters and
reports.

``controller.KEY`` is shorthand for ``controllers.<name>.KEY`` of every selected controller that
has that key. Overrides are applied to the raw mapping before validation, so an override is
checked exactly like the file.
"""

from __future__ import annotations

import copy
from typing import Any

import yaml

from tdc_hil.config.experiment import CONTROLLER_NAMES, Experiment
from tdc_hil.config.schema import field_type
from tdc_hil.config.yamlsafe import safe_load
from tdc_hil.errors import ConfigError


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


def _set_path(raw: dict[str, Any], parts: list[str], value: Any, label: str) -> None:
    node = raw
    for part in parts[:-1]:
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {label}: {part} is not a mapping")
        node = nxt
    node[parts[-1]] = value


def apply_overrides(
    raw: dict[str, Any], overrides: list[tuple[str, Any]], selected: tuple[str, ...] = ()
) -> dict[str, Any]:
    """A copy of ``raw`` with every override applied; a path the schema does not have is an error."""
    out = copy.deepcopy(raw)
    for key, value in overrides:
        parts = key.split(".")
        label = f"{key}={value!r}"
        if parts[0] == "controller":
            if len(parts) < 2:
                raise ConfigError(f"--set {label}: controller.KEY needs a key")
            names = selected or CONTROLLER_NAMES
            targets = []
            for name in names:
                try:
                    field_type(Experiment, ["controllers", name, *parts[1:]])
                except KeyError:
                    continue
                targets.append(name)
            if not targets:
                raise ConfigError(
                    f"--set {key}: no selected controller ({', '.join(names)}) has a setting {'.'.join(parts[1:])!r}"
                )
            for name in targets:
                _set_path(out, ["controllers", name, *parts[1:]], value, label)
            continue
        try:
            field_type(Experiment, parts)
        except KeyError as exc:
            raise ConfigError(f"--set {key}: no such setting ({exc.args[0]} does not exist)") from None
        _set_path(out, parts, value, label)
    return out


