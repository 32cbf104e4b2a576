"""The robustness studies' figures: a figure against the swept parameter, one line per law, with
reference lines (laws without the parameter, predictions) and the points where a run went unstable.

matplotlib's object API only, the conventions of :mod:`tdc_hil.study.figures` (every axes labelled
with units, a legend).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tdc_hil.study.figures import LAW_STYLES, finish, new_figure
from tdc_hil.study.naming import law_label

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MARKERS = "os^dv<>"
LAW_ORDER = ("pid", "afc", "ifbic", "tdcivf", "lugre")


def law_color(controller: str, fallback: int = 0) -> str:
    """One colour per law in every study figure (and for its reference lines and predictions)."""
    return f"C{LAW_ORDER.index(controller)}" if controller in LAW_ORDER else f"C{(5 + fallback) % 10}"


@dataclass
class Series:
    """One law's (or one variant's) points: x, the figure, and which points were unstable."""

    label: str
    controller: str
    x: list[float]
    y: list[float]
    unstable: list[bool] = field(default_factory=list)
    color: str | None = None       # default: the law's (law_color)
    style: Any = None              # default: the law's line style


@dataclass(frozen=True)
class Mark:
    """A vertical (``axis="x"``) or horizontal (``"y"``) reference line."""

    value: float
    label: str
    axis: str = "x"
    style: Any = "--"
    color: str = "black"


def parameter_figure(panels: Sequence[tuple[str, Sequence[Series]]], xlabel: str, ylabels: Sequence[str],
                     title: str, marks: Sequence[Sequence[Mark]] = (), logy: bool = False,
                     logx: bool = False, symlogx: float | None = None) -> Figure:
    """One panel per (panel title, series); unstable points drawn as red crosses. ``symlogx``: a
    symmetric log x axis, linear below that value (for a sweep that starts at 0)."""
    fig = new_figure((5.2 * len(panels), 4.3))
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
    for k, (ax, (name, series)) in enumerate(zip(axes, panels)):
        crossed = False
        for i, s in enumerate(series):
            order = np.argsort(s.x)
            x, y = np.asarray(s.x)[order], np.asarray(s.y, dtype=float)[order]
            style = s.style if s.style is not None else LAW_STYLES.get(s.controller, "-")
            color = s.color or law_color(s.controller, i)
            ax.plot(x, y, marker=MARKERS[i % len(MARKERS)], markersize=4, linestyle=style, color=color,
                    label=s.label)
            if s.unstable:
                bad = np.asarray(s.unstable)[order]
                if bad.any():
                    ax.plot(x[bad], y[bad], linestyle="none", marker="x", markersize=9, color="red",
                            label="unstable" if not crossed else None)
                    crossed = True
        for m in marks[k] if k < len(marks) else ():
            if m.axis == "x":
                ax.axvline(m.value, color=m.color, linestyle=m.style, linewidth=1.0, label=m.label)
            else:
                ax.axhline(m.value, color=m.color, linestyle=m.style, linewidth=1.0, label=m.label)
        if logy:
            ax.set_yscale("log")
        if symlogx is not None:
            ax.set_xscale("symlog", linthresh=symlogx)
            ax.set_xlim(left=0.0)
        if logx:
            ax.set_xscale("log")
            ticks = sorted({float(v) for sr in series for v in sr.x})
            ax.set_xticks(ticks, [f"{v:g}" for v in ticks])
            ax.set_xticks([], minor=True)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabels[k] if k < len(ylabels) else ylabels[-1])
        ax.set_title(name, fontsize="medium")
        finish(ax)
    fig.suptitle(title)
    return fig


def unstable(case: dict[str, Any], clamp: float | None, noise: float | None = None) -> bool:
    """A run that went unstable: a fault, a command at the clamp, or (``noise``) a torque noise ratio
    above it (a loop whose oscillation a nonlinearity other than the clamp bounds: friction)."""
    if case.get("fault"):
        return True
    if clamp is not None and (case.get("peak_torque_nm") or 0.0) >= clamp * (1.0 - 1e-9):
        return True
    return noise is not None and (case.get("torque_noise_ratio") or 0.0) > noise


def law_series(cases: Sequence[dict[str, Any]], parameter: str, key: str, scale: float = 1.0,
               clamp: float | None = None, label_suffix: str = "",
               noise: float | None = None) -> tuple[list[Series], list[tuple[str, float]]]:
    """Sweep cases (``--json`` entries) as one series per law, and the reference cases as (label, y)."""
    series: dict[str, Series] = {}
    refs = []
    for c in cases:
        value = c.get(key)
        if value is None:
            continue
        if c.get("reference"):
            refs.append((f"{law_label(c['controller'])}{label_suffix} (no such gain)", float(value)))
            continue
        s = series.setdefault(c["controller"], Series(f"{law_label(c['controller'])}{label_suffix}", c["controller"],
                                                      [], []))
        s.x.append(float(c["params"][parameter]) * scale)
        s.y.append(float(value))
        s.unstable.append(unstable(c, clamp, noise))
    return list(series.values()), refs
