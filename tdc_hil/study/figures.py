"""The report's figures, in the look of the chapter's (Figs. 4, 6, 7, 12 and a contact figure).

Built with matplotlib's object API only (:class:`~matplotlib.figure.Figure` and the Agg canvas):
no pyplot, no window, no global state, so they render headless and in parallel. Each builder takes
the cases of one experiment (objects with ``log``, ``label``, ``controller``, ``value`` and
``exp``) and returns the Figure; :func:`save` writes it as PNG. Every axes gets labelled axes with
units and a legend.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tdc_hil.errors import UserError, output_file
from tdc_hil.logs import ticks as tick
from tdc_hil.logs.compare import read_runs
from tdc_hil.logs.reader import RunLog
from tdc_hil.study.measures import cooperation_phases, impedance_error_norm
from tdc_hil.study.naming import law_label

if TYPE_CHECKING:   # matplotlib is imported when a figure is drawn: `tdc-hil run` must not pay for it
    from matplotlib.figure import Figure

LINE_STYLES = ("-", "--", "-.", ":")
# the chapter's Fig. 12: dotted PID, dashed PID with AFC, solid TDCIVF
LAW_STYLES: dict[str, Any] = {"pid": ":", "afc": "--", "ifbic": "-.", "tdcivf": "-", "lugre": (0, (5, 1, 1, 1))}
DPI = 110


def new_figure(figsize: tuple[float, float]) -> Figure:
    """An empty figure (constrained layout) on matplotlib's object API; matplotlib loads here."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def save(fig: Figure, path: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)


def finish(ax: Any) -> None:
    """An axes done: the grid and the legend."""
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize="small")


def _finish_time(*axes: Any) -> None:
    """Axes whose x is time: the label, the grid and the legend."""
    for ax in axes:
        ax.set_xlabel("time [s]")
        finish(ax)


def _col(case: Any, name: str) -> np.ndarray:
    return case.log.column(name) if case.log.has(name) else np.full(case.log.ticks.shape[0], np.nan)


def errors_figure(cases: Sequence[Any], title: str) -> Figure:
    """Tracking error against time, every case overlaid (Figs. 4a, 4b and 6)."""
    fig = new_figure((8.0, 4.5))
    ax = fig.add_subplot()
    for i, c in enumerate(cases):
        ax.plot(_col(c, tick.TIME), _col(c, tick.ERROR), linestyle=LINE_STYLES[i % len(LINE_STYLES)], color=f"C{i % 10}",
                linewidth=1.1, label=c.label)
    ax.axhline(0.0, color="black", linewidth=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"tracking error $\theta_d - \theta$ [rad]")
    ax.set_title(title)
    finish(ax)
    return fig


def metrics_figure(cases: Sequence[Any], title: str, xlabel: str) -> Figure:
    """Maximum and mean absolute error against the swept parameter, one line per law (Figs. 4c, 4d); a
    law that lacks the parameter (a reference case) as a horizontal line."""
    fig = new_figure((9.0, 4.0))
    ax_max, ax_mean = fig.subplots(1, 2)
    laws = list(dict.fromkeys(c.controller for c in cases))
    for i, law in enumerate(laws):
        mine = sorted((c for c in cases if c.controller == law and isinstance(c.value, (int, float))),
                      key=lambda c: float(c.value))
        refs = [c for c in cases if c.controller == law and getattr(c, "reference", False)]
        x = [float(c.value) for c in mine]
        for ax, key in ((ax_max, "max_abs_error_rad"), (ax_mean, "mean_abs_error_rad")):
            y = [c.metrics.get(key) if c.metrics.get(key) is not None else np.nan for c in mine]
            if mine:
                ax.plot(x, y, marker="os^d"[i % 4], linestyle="-", color=f"C{i % 10}", label=law_label(law))
            for r in refs:
                level = r.metrics.get(key)
                if level is not None:
                    ax.axhline(level, color=f"C{i % 10}", linestyle=LAW_STYLES.get(law, "--"), linewidth=1.2,
                               label=f"{law_label(law)} (reference)")
    ax_max.set_ylabel(r"max $|\theta_d - \theta|$ [rad]")
    ax_mean.set_ylabel(r"mean $|\theta_d - \theta|$ [rad]")
    ax_max.set_title("maximum absolute error")
    ax_mean.set_title("mean absolute error")
    for ax in (ax_max, ax_mean):
        ax.set_xlabel(xlabel)
        ax.set_ylim(bottom=0.0)
        finish(ax)
    fig.suptitle(title)
    return fig


def ivf_figure(cases: Sequence[Any], title: str) -> Figure:
    """Target-dynamics injection torque and IVF torque against time, one row per case (Fig. 7)."""
    n = len(cases)
    fig = new_figure((10.0, 2.6 * n + 0.6))
    axes = np.atleast_2d(fig.subplots(n, 2, sharex=True, squeeze=False))
    letters = "abcdefghijklmnopqrstuvwxyz"
    for i, c in enumerate(cases):
        ax_inj, ax_ivf = axes[i]
        t = _col(c, tick.TIME)
        ax_inj.plot(t, _col(c, "injection_torque"), color="C0", linewidth=1.0, label=f"injection, {c.label}")
        ax_ivf.plot(t, _col(c, "ivf_torque"), color="C3", linewidth=1.0, label=f"IVF, {c.label}")
        ax_inj.set_ylabel(r"$\bar{M}u$ [Nm]")
        ax_ivf.set_ylabel(r"$\bar{M}\Gamma(\dot\theta_{ideal}-\dot\theta)$ [Nm]")
        ax_inj.set_title(f"({letters[(2 * i) % 26]}) target dynamics injection torque, {c.label}", fontsize="medium")
        ax_ivf.set_title(f"({letters[(2 * i + 1) % 26]}) ideal velocity feedback torque, {c.label}", fontsize="medium")
        if i:
            ax_ivf.sharey(axes[0][1])  # the same scale: the IVF's idleness without Coulomb friction shows
        _finish_time(ax_inj, ax_ivf)
    fig.suptitle(title)
    return fig


def trajectory_figure(cases: Sequence[Any], title: str) -> Figure:
    """The chapter's Fig. 12: (a) the desired trajectory and the measured positions, (b) the tracking
    errors; laws told apart by line style (dotted PID, dashed PID + AFC, solid TDCIVF), the desired
    trajectory drawn once per experiment. ``tdc-hil compare --plot`` and the sweep report both draw it."""
    fig = new_figure((8.0, 6.5))
    ax_pos, ax_err = fig.subplots(2, 1, sharex=True)
    experiments = list(dict.fromkeys(c.experiment for c in cases))
    for name in experiments:
        first = next(c for c in cases if c.experiment == name)
        label = "desired" if len(experiments) == 1 else f"desired ({name})"
        ax_pos.plot(_col(first, tick.TIME), _col(first, tick.DESIRED), color="black", linewidth=1.6, alpha=0.5, label=label,
                    zorder=1)
    used: set[Any] = set()
    for i, c in enumerate(cases):
        style = LAW_STYLES.get(c.controller, LINE_STYLES[i % len(LINE_STYLES)])
        if style in used:  # the same law twice: still told apart
            style = next((s for s in LINE_STYLES if s not in used), style)
        used.add(style)
        t = _col(c, tick.TIME)
        ax_pos.plot(t, _col(c, tick.POSITION), linestyle=style, color=f"C{i % 10}", linewidth=1.1, label=c.label, zorder=2)
        ax_err.plot(t, _col(c, tick.ERROR), linestyle=style, color=f"C{i % 10}", linewidth=1.1, label=c.label)
    ax_err.axhline(0.0, color="black", linewidth=0.5)
    ax_pos.set_ylabel("position [rad]")
    ax_err.set_ylabel("tracking error [rad]")
    ax_pos.set_title("(a) desired trajectory and measured position")
    ax_err.set_title("(b) comparison of tracking performance")
    _finish_time(ax_pos, ax_err)
    fig.suptitle(title)
    return fig


@dataclass(frozen=True)
class LogCase:
    """A log drawn on its own (``compare --plot``): what the figure builders need of a case."""

    log: RunLog
    label: str

    @property
    def controller(self) -> str:
        return self.log.controller

    @property
    def experiment(self) -> str:
        return self.log.experiment


def log_labels(logs: Sequence[RunLog]) -> list[str]:
    """Each run's name in a legend: the law (with its experiment when several), the file when a law repeats."""
    several_experiments = len({log.experiment for log in logs}) > 1
    labels = [f"{log.controller} ({log.experiment})" if several_experiments else log.controller for log in logs]
    for i, label in enumerate(labels):
        if labels.count(label) > 1:
            labels[i] = f"{label} [{Path(logs[i].path).stem}]"
    return labels


def plot_compare(paths: Sequence[str], out_png: str) -> Figure:
    """``tdc-hil compare --plot``: :func:`trajectory_figure` of the runs, written as PNG to ``out_png``."""
    out = output_file(out_png)
    logs = read_runs(paths)
    cases = [LogCase(log, label) for log, label in zip(logs, log_labels(logs), strict=True)]
    title = f"{' vs '.join(c.label for c in cases)} -- {', '.join(dict.fromkeys(c.experiment for c in cases))}"
    fig = trajectory_figure(cases, title)
    try:
        save(fig, str(out))
    except (OSError, ValueError) as exc:
        raise UserError(f"{out_png}: cannot write the plot: {getattr(exc, 'strerror', None) or exc}") from exc
    return fig


def contact_figure(cases: Sequence[Any], title: str) -> Figure:
    """Position against the wall and interaction torque against time, one column per swept value."""
    values = list(dict.fromkeys(_key(c.value) for c in cases))
    cols = max(1, len(values))
    fig = new_figure((5.5 * cols, 6.5))
    axes = fig.subplots(2, cols, sharex=True, squeeze=False)
    for j, v in enumerate(values):
        ax_pos, ax_tau = axes[0][j], axes[1][j]
        mine = [c for c in cases if _key(c.value) == v]
        if mine:
            first = mine[0]
            t = _col(first, tick.TIME)
            ax_pos.plot(t, _col(first, tick.DESIRED), color="black", linestyle=":", linewidth=1.2,
                        label=r"desired $\theta_d$")
            wall = getattr(getattr(first.exp, "plant", None), "wall", None) if first.exp is not None else None
            if wall is not None:
                ax_pos.axhline(wall.position, color="grey", linestyle="--", linewidth=1.0,
                               label=rf"wall $\theta_e$ = {wall.position:g} rad")
        for i, c in enumerate(mine):
            style = LAW_STYLES.get(c.controller, LINE_STYLES[i % len(LINE_STYLES)])
            t = _col(c, tick.TIME)
            ax_pos.plot(t, _col(c, tick.POSITION), linestyle=style, color=f"C{i % 10}", linewidth=1.1,
                        label=law_label(c.controller))
            ax_tau.plot(t, _col(c, tick.INTERACTION), linestyle=style, color=f"C{i % 10}", linewidth=0.9,
                        label=rf"$\tau_s$ (F/T), {law_label(c.controller)}")
            kd = getattr(c, "kd", None)
            if kd is not None:
                predicted = -kd * (_col(c, tick.DESIRED) - _col(c, tick.POSITION))
                ax_tau.plot(t, predicted, color=f"C{i % 10}", linestyle=(0, (1, 1)), linewidth=0.8, alpha=0.7,
                            label=rf"$-K_d(\theta_d-\theta)$, {law_label(c.controller)}")
        shown = str(getattr(mine[0], "value_label", "")) if mine else ""
        where = f", {shown}" if shown else ""
        letters = "abcdefghijklmnopqrstuvwxyz"
        ax_pos.set_title(f"({letters[j % 26]}) position against the wall{where}", fontsize="medium")
        ax_tau.set_title(f"({letters[(cols + j) % 26]}) interaction torque{where}", fontsize="medium")
        ax_pos.set_ylabel(r"position $\theta$ [rad]")
        ax_tau.set_ylabel(r"interaction torque $\tau_s$ [Nm]")
        _finish_time(ax_pos, ax_tau)
    fig.suptitle(title)
    return fig


def cooperation_figure(cases: Sequence[Any], title: str) -> Figure:
    """Figs. 8 and 9: end-effector position (measured and desired) and the force the person applies (from
    the F/T frames), against time; one column per law."""
    fig = new_figure((5.5 * max(1, len(cases)), 6.5))
    axes = fig.subplots(2, max(1, len(cases)), sharex=True, squeeze=False)
    for j, c in enumerate(cases):
        ax_pos, ax_f = axes[0][j], axes[1][j]
        t = _col(c, tick.TIME)
        for axis, color in (("x", "C0"), ("y", "C1")):
            ax_pos.plot(t, _col(c, axis), color=color, linewidth=1.1, label=f"{axis} (encoders)")
            ax_pos.plot(t, _col(c, f"{axis}_d"), color=color, linestyle=":", linewidth=1.0, label=f"{axis}$_d$")
            ax_f.plot(t, _col(c, f"force_{axis}"), color=color, linewidth=0.8, label=f"$F_{{s,{axis}}}$ (F/T)")
        ax_pos.set_ylabel("end-effector position [m]")
        ax_f.set_ylabel("interaction force [N]")
        ax_pos.set_title(f"({'ab'[j % 2]}) {law_label(c.controller)}: position", fontsize="medium")
        ax_f.set_title(f"{law_label(c.controller)}: force", fontsize="medium")
        _finish_time(ax_pos, ax_f)
    fig.suptitle(title)
    return fig


def circle_figure(cases: Sequence[Any], title: str) -> Figure:
    """Fig. 10b: (a) the circle drawn in free space, desired and measured; (b) the tracking error."""
    fig = new_figure((11.0, 4.8))
    ax_xy, ax_err = fig.subplots(1, 2)
    for i, c in enumerate(cases):
        t = _col(c, tick.TIME)
        end = cooperation_phases(c.exp)["free"][1] if c.exp is not None else t[-1]
        free = t < end
        if i == 0:
            ax_xy.plot(_col(c, "x_d")[free], _col(c, "y_d")[free], color="black", linestyle=":", linewidth=1.2,
                       label="desired")
        style = LINE_STYLES[i % len(LINE_STYLES)]
        ax_xy.plot(_col(c, "x")[free], _col(c, "y")[free], color=f"C{i}", linestyle=style, linewidth=1.0,
                   label=law_label(c.controller))
        err = np.hypot(_col(c, "x_d") - _col(c, "x"), _col(c, "y_d") - _col(c, "y"))
        ax_err.plot(t[free], 1000.0 * err[free], color=f"C{i}", linestyle=style, linewidth=1.0,
                    label=law_label(c.controller))
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x [m]")
    ax_xy.set_ylabel("y [m]")
    ax_xy.set_title("(a) the circle in free space")
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel(r"tracking error $|x_d - x|$ [mm]")
    ax_err.set_title("(b) tracking error")
    for ax in (ax_xy, ax_err):
        finish(ax)
    fig.suptitle(title)
    return fig


def impedance_error_figure(cases: Sequence[Any], title: str) -> Figure:
    """Fig. 10d: the norm of the impedance error, averaged over 0.1 s, against time."""
    fig = new_figure((8.0, 4.5))
    ax = fig.add_subplot()
    for i, c in enumerate(cases):
        ax.plot(_col(c, tick.TIME), impedance_error_norm(c.log), color=f"C{i}", linestyle=LINE_STYLES[i % len(LINE_STYLES)],
                linewidth=1.0, label=law_label(c.controller))
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$|M_{xd}(\ddot x_d-\ddot x)+B_{xd}(\dot x_d-\dot x)+K_{xd}(x_d-x)+F_s|$ [N]")
    ax.set_title(title)
    finish(ax)
    return fig


def _key(value: Any) -> str:
    return repr(value)


def axes_problems(fig: Figure) -> list[str]:
    """What a figure lacks: an axes without an x or y label with a unit in brackets, or without a legend."""
    problems = []
    for k, ax in enumerate(fig.get_axes()):
        for which, text in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
            if not text or "[" not in text or "]" not in text:
                problems.append(f"axes {k}: {which} label {text!r} has no unit")
        if ax.get_legend() is None:
            problems.append(f"axes {k}: no legend")
    return problems
