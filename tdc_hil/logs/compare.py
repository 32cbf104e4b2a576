"""``tdc-hil compare``: several runs side by side -- error, torque and timing figures.

Every figure is computed from the tick table of each log, never from its ``summary`` metadata, so a
truncated log (a killed writer: ``summary`` never written) compares as well as a finished one, over
the ticks it kept. The table is :func:`tdc_hil.study.tables.render_compare`, the plot (the chapter's
Fig. 12) :func:`tdc_hil.study.figures.plot_compare`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from tdc_hil.errors import LogFileError, UserError
from tdc_hil.logs import ticks
from tdc_hil.logs.metrics import error_metrics, error_unit, percentiles_us
from tdc_hil.logs.reader import RunLog, read_log

REQUIRED_COLUMNS = (ticks.TIME, ticks.ERROR, ticks.LATENESS, ticks.RTT)


def _column(log: RunLog, name: str) -> np.ndarray:
    if not log.has(name):
        raise LogFileError(f"{log.path}: the tick table has no {name!r} column")
    return log.column(name)


def read_runs(paths: Sequence[str], frames: bool = False) -> list[RunLog]:
    """The logs to compare, each checked to have the columns a comparison needs."""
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
    """Every commanded torque of a run, all joints' in one array."""
    try:
        return log.torques().ravel(order="F")
    except KeyError:
        raise LogFileError(f"{log.path}: the tick table has no torque column") from None


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_figures(log: RunLog) -> dict[str, Any]:
    """The comparison figures of one run, from its tick table."""
    error = _column(log, ticks.ERROR)
    torque = torques(log)
    rtt = _column(log, ticks.RTT)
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
        lateness = percentiles_us(_column(log, ticks.LATENESS))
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
        "damaged": log.damaged,
        "ticks_missing": log.missing_ticks(),
    }


def compare_runs(paths: list[str]) -> dict[str, Any]:
    """Read each log and return ``{"runs": [figures of each run, in the order given]}``."""
    return {"runs": [run_figures(log) for log in read_runs(paths)]}
