"""Percentiles and timing summaries (numpy on whole arrays, after the loop, never inside it)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def percentiles_us(samples_s: Sequence[float] | np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / max of a set of durations given in seconds, in microseconds."""
    a = np.asarray(samples_s, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": round(float(p50) * 1e6, 2), "p99": round(float(p99) * 1e6, 2), "max": round(float(a.max()) * 1e6, 2)}


def error_unit(controller: str) -> str:
    """The unit of a law's tracking error: metres for the Cartesian laws, radians for joint-space ones."""
    return "m" if controller.startswith("cartesian") else "rad"


def error_metrics(errors: Sequence[float] | np.ndarray, unit: str = "rad") -> dict[str, Any]:
    """max / mean / RMS of |error|, keyed with the unit (``max_abs_error_rad`` or ``max_abs_error_m``)."""
    e = np.abs(np.asarray(errors, dtype=float))
    if e.size == 0:
        return {f"max_abs_error_{unit}": None, f"mean_abs_error_{unit}": None, f"rms_error_{unit}": None}
    return {
        f"max_abs_error_{unit}": float(e.max()),
        f"mean_abs_error_{unit}": float(e.mean()),
        f"rms_error_{unit}": float(np.sqrt(np.mean(e * e))),
    }


def tracking(metrics: dict[str, Any]) -> tuple[float | None, float | None, float | None, str]:
    """(max, mean, RMS, unit) of whichever tracking-error figures ``metrics`` carries."""
    unit = "m" if "max_abs_error_m" in metrics else "rad"
    return (metrics.get(f"max_abs_error_{unit}"), metrics.get(f"mean_abs_error_{unit}"),
            metrics.get(f"rms_error_{unit}"), unit)
