"""Names and labels of a study: case names, values as they appear in them, laws and parameters as
the chapter writes them (plain text for tables, mathtext for figures)."""

from __future__ import annotations

import re
from typing import Any

from tdc_hil.config.paths import unit_of

SYMBOLS = {"plant.coulomb": r"$C_c$", "plant.viscous": r"$C_v$", "controller.gamma": r"$\Gamma$",
           "controller.mbar": r"$\bar{M}$"}

TEXT_SYMBOLS = {"plant.coulomb": "Cc", "plant.viscous": "Cv", "controller.gamma": "Gamma", "controller.mbar": "Mbar"}


def format_value(value: Any) -> str | None:
    """A sweep value as it appears in a case name (``20``, ``0.5``, ``1e-05``); None if not a scalar."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return value
    return None


def safe(text: str) -> str:
    """``text`` made safe as a file name: letters, digits and ``._=+-``, the rest ``-``."""
    return "".join(c if c.isalnum() or c in "._=+-" else "-" for c in text)


def case_name(parameter: str | None, value: Any, controller: str, index: int = 0) -> str:
    """``coulomb=20_ifbic``; ``tdcivf`` when there is no parameter; ``wall=v2_ifbic`` for a non-scalar."""
    if parameter is None:
        return safe(controller)
    key = parameter.split(".")[-1]
    shown = format_value(value)
    return safe(f"{key}={shown if shown is not None else f'v{index}'}_{controller}")


def reference_case_name(controller: str) -> str:
    """The one case of a law that lacks the swept ``controller.KEY``: ``pid_reference``."""
    return safe(f"{controller}_reference")


def law_label(name: str) -> str:
    return {"pid": "PID", "afc": "PID + AFC", "ifbic": "IFBIC", "tdcivf": "TDCIVF", "lugre": "PID + LuGre", "cartesian_ifbic": "Cartesian IFBIC",
            "cartesian_tdcivf": "Cartesian TDCIVF"}.get(name, name)

def value_label(parameter: str | None, value: Any, controller: str) -> str:
    """``$C_c$ = 20 Nm`` (mathtext for the figures); "" without a parameter or a value (a reference case)."""
    if parameter is None or value is None:
        return ""
    symbol = SYMBOLS.get(parameter, parameter.split(".")[-1])
    unit = unit_of(parameter, controller)
    shown = format_value(value) or str(value)
    return f"{symbol} = {shown}{' ' + unit if unit else ''}"

def axis_label(parameter: str, controller: str) -> str:
    unit = unit_of(parameter, controller) or "-"
    name = {"plant.coulomb": "Coulomb friction", "plant.viscous": "viscous friction",
            "controller.gamma": "IVF gain", "controller.mbar": "TDE inertia"}.get(parameter, parameter)
    return f"{name} {SYMBOLS.get(parameter, '')} [{unit}]".replace("  ", " ")

def figure_numbers(figure: str) -> set[int]:
    """The chapter's figure numbers a ``sweep.figure`` text names (``"Fig. 4b, 4c"`` -> {4})."""
    return {int(n) for n in re.findall(r"\d+", figure)}
