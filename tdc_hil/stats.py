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


def error_metrics(errors: Sequence[float] | np.ndarray) -> dict[str, Any]:
    e = np.abs(np.asarray(errors, dtype=float))
    if e.size == 0:
        return {"max_abs_error_rad": None, "mean_abs_error_rad": None, "rms_error_rad": None}
    return {
        "max_abs_error_rad": float(e.max()),
        "mean_abs_error_rad": float(e.mean()),
        "rms_error_rad": float(np.sqrt(np.mean(e * e))),
    }
