"""``tdc-hil compare``: several runs side by side -- error, torque and timing figures, and a plot.

Every figure is computed from the tick table of each log, never from its ``summary`` metadata, so a
truncated log (a killed writer: ``summary`` never written) compares as well as a finished one, over
the ticks it kept. The plot follows the chapter's Fig. 12: desired and measured position on top,
tracking errors below, runs told apart by line style (dotted, dashed, solid -- PID, AFC and TDCIVF
in the paper's order).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tdc_hil.errors import LogFileError, UserError, output_file
from tdc_hil.logs.metrics import error_metrics, error_unit, percentiles_us, tracking
from tdc_hil.logs.reader import RunLog, read_log
from tdc_hil.study.tables import table

REQUIRED_COLUMNS = ("t", "error", "lateness", "rtt")
LINE_STYLES = (":", "--", "-")


def _column(log: RunLog, name: str) -> np.ndarray:
    if not log.has(name):
        raise LogFileError(f"{log.path}: the tick table has no {name!r} column")
    return log.column(name)


def _read(paths: Sequence[str], frames: bool = False) -> list[RunLog]:
    if isinstance(paths, str):  # a bare string would be compared character by character
        paths = [paths]
    if not paths:
        raise UserError("compare: no logs given")
    logs = [read_log(p, frames=frames) for p in paths]
    for log in logs:
        for name in REQUIRED_COLUMNS:
            _column(log, name)
    return logs


def torques(log: RunLog) -> np.ndarray:
    """Every commanded torque of a run (one joint: the ``torque`` column; n joints: ``torque_1..n``)."""
    if log.has("torque"):
        return log.column("torque")
    cols = [name for name in log.fields if name.startswith("torque_")]
    if not cols:
        raise LogFileError(f"{log.path}: the tick table has no torque column")
    return np.concatenate([log.column(c) for c in cols])


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_figures(log: RunLog) -> dict[str, Any]:
    """The comparison figures of one run, from its tick table."""
    error = _column(log, "error")
    torque = torques(log)
    rtt = _column(log, "rtt")
    mode = log.run.get("mode", "?")
    tq = torque[np.isfinite(torque)]
    rms_torque = _finite_or_none(float(np.sqrt(np.mean(tq * tq)))) if tq.size else None
    peak_ivf: float | None = None
    if log.has("ivf_torque"):
        ivf = log.column("ivf_torque")
        ivf = ivf[np.isfinite(ivf)]
        peak_ivf = float(np.abs(ivf).max()) if ivf.size else None
    # lateness is only measured against a deadline in realtime mode (the loop writes 0.0 otherwise);
    # like the run's own summary, report no figure rather than a row of zeros
    if mode == "realtime":
        lateness = percentiles_us(_column(log, "lateness"))
    else:
        lateness = {"p50": None, "p99": None, "max": None}
    return {
        "mcap": log.path,
        "controller": log.controller,
        "experiment": log.experiment,
        "ticks": int(log.ticks.shape[0]),
        **error_metrics(error, error_unit(log.controller)),
        "rms_torque_nm": rms_torque,
        "peak_ivf_torque_nm": peak_ivf,
        "timing": {
            "lateness_us": lateness,
            "rtt_us": percentiles_us(rtt),
            "lost_replies": int(np.isnan(rtt).sum()),
            "mode": mode,
        },
        "truncated": bool(log.truncated),
    }


def compare_runs(paths: list[str]) -> dict[str, Any]:
    """Read each log and return ``{"runs": [figures of each run, in the order given]}``."""
    return {"runs": [run_figures(log) for log in _read(paths)]}


def _fmt(v: Any, spec: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def render_compare(result: dict[str, Any]) -> str:
    """A text table of :func:`compare_runs`' result, units in the headers."""
    runs = result.get("runs", [])
    units = {tracking(r)[3] for r in runs}
    shared = units.pop() if len(units) == 1 else None   # one unit: in the headers; mixed: with each value
    u = f" [{shared}]" if shared else ""
    headers = ["controller", "experiment", "ticks", f"max|e|{u}", f"mean|e|{u}", f"rms e{u}",
               "rms tau [Nm]", "peak ivf [Nm]", "late p99 [us]", "rtt p50 [us]", "rtt p99 [us]",
               "lost", "mode", "truncated"]
    rows = []
    for r in runs:
        t = r["timing"]
        mx, mean, rms, unit = tracking(r)
        tail = "" if shared else f" {unit}"
        rows.append([r["controller"], r["experiment"], r["ticks"], f"{_fmt(mx, '.6f')}{tail}",
                     f"{_fmt(mean, '.6f')}{tail}", f"{_fmt(rms, '.6f')}{tail}",
                     _fmt(r["rms_torque_nm"], ".3f"), _fmt(r["peak_ivf_torque_nm"], ".3f"),
                     _fmt(t["lateness_us"]["p99"], ".1f"), _fmt(t["rtt_us"]["p50"], ".1f"),
                     _fmt(t["rtt_us"]["p99"], ".1f"), t["lost_replies"], t["mode"],
                     "yes" if r["truncated"] else "no"])
    out = table(headers, rows)
    if runs:
        out += "\nlogs:\n" + "\n".join(f"  {r['controller']}: {r['mcap']}" for r in runs)
    return out


def _labels(logs: Sequence[RunLog]) -> list[str]:
    several_experiments = len({log.experiment for log in logs}) > 1
    labels = [f"{log.controller} ({log.experiment})" if several_experiments else log.controller for log in logs]
    for i, label in enumerate(labels):
        if labels.count(label) > 1:  # the same law twice: tell the runs apart by file name
            labels[i] = f"{label} [{Path(logs[i].path).stem}]"
    return labels


def plot_compare(paths: list[str], out_png: str) -> Any:
    """Plot the runs in the look of the chapter's Fig. 12 and save a PNG (dpi 120) to ``out_png``.

    Returns the matplotlib :class:`~matplotlib.figure.Figure` (already closed in pyplot, so it holds
    no window or memory in pyplot's registry; its axes can still be inspected).
    """
    out = output_file(out_png)
    logs = _read(paths)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = _labels(logs)
    fig, (ax_pos, ax_err) = plt.subplots(2, 1, sharex=True, figsize=(8.0, 6.5))
    try:
        # the desired trajectory once per experiment (once, in the usual case of one experiment)
        drawn: list[str] = []
        for log in logs:
            if log.experiment in drawn:
                continue
            drawn.append(log.experiment)
            name = "desired" if len({lg.experiment for lg in logs}) == 1 else f"desired ({log.experiment})"
            ax_pos.plot(log.column("t"), log.column("theta_d"), color="black", linewidth=1.2, label=name,
                        zorder=1)
        for i, (log, label) in enumerate(zip(logs, labels, strict=True)):
            style = LINE_STYLES[i % len(LINE_STYLES)]
            color = f"C{i % 10}"
            t = log.column("t")
            ax_pos.plot(t, log.column("theta"), linestyle=style, color=color, linewidth=1.2, label=label, zorder=2)
            ax_err.plot(t, log.column("error"), linestyle=style, color=color, linewidth=1.2, label=label)
        ax_err.axhline(0.0, color="black", linewidth=0.6)
        ax_pos.set_ylabel("position [rad]")
        ax_err.set_ylabel("tracking error [rad]")
        ax_err.set_xlabel("time [s]")
        ax_pos.set_title("(a) desired and measured position")
        ax_err.set_title("(b) tracking error")
        for ax in (ax_pos, ax_err):
            ax.grid(True, linewidth=0.4, alpha=0.5)
            ax.legend(loc="best", fontsize="small")
        experiments = ", ".join(drawn)
        fig.suptitle(f"{' vs '.join(labels)} -- {experiments}")
        fig.tight_layout()
        try:
            fig.savefig(out, dpi=120)
        except (OSError, ValueError) as exc:
            raise UserError(f"{out_png}: cannot write the plot: {getattr(exc, 'strerror', None) or exc}") from exc
    finally:
        plt.close(fig)
    return fig
