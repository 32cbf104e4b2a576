"""The figures a run is judged by: tracking error and timing percentiles (numpy on whole arrays, after
the loop, never inside it).

They are typed values (:class:`TrackingError`, :class:`Percentiles`) with one JSON form each; the
JSON keeps the unit in the key (``max_abs_error_rad`` or ``max_abs_error_m``) so that a document
read without this code still says what it measures.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Percentiles:
    """p50 / p99 / max of a set of durations, in microseconds (None when there were none)."""

    p50: float | None = None
    p99: float | None = None
    max: float | None = None

    @classmethod
    def of(cls, samples_s: Sequence[float] | np.ndarray) -> Percentiles:
        """From durations in seconds; non-finite samples (a lost reply's rtt) are left out."""
        a = np.asarray(samples_s, dtype=float)
        a = a[np.isfinite(a)]
        if a.size == 0:
            return cls()
        p50, p99 = np.percentile(a, [50, 99])
        return cls(round(float(p50) * 1e6, 2), round(float(p99) * 1e6, 2), round(float(a.max()) * 1e6, 2))

    def as_json(self) -> dict[str, float | None]:
        return {"p50": self.p50, "p99": self.p99, "max": self.max}


def percentiles_us(samples_s: Sequence[float] | np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / max of durations given in seconds, in microseconds, as JSON."""
    return Percentiles.of(samples_s).as_json()


def error_unit(controller: str) -> str:
    """The unit of a law's tracking error: metres for the Cartesian laws, radians for joint-space ones."""
    return "m" if controller.startswith("cartesian") else "rad"


@dataclass(frozen=True)
class TrackingError:
    """max / mean / RMS of |error| over a run, in ``unit`` (rad or m); None for a run with no ticks."""

    max: float | None
    mean: float | None
    rms: float | None
    unit: str = "rad"

    @classmethod
    def of(cls, errors: Sequence[float] | np.ndarray, unit: str = "rad") -> TrackingError:
        e = np.abs(np.asarray(errors, dtype=float))
        if e.size == 0:
            return cls(None, None, None, unit)
        return cls(float(e.max()), float(e.mean()), float(np.sqrt(np.mean(e * e))), unit)

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> TrackingError:
        """From any document that carries the figures (a run's JSON, a sweep case, ``info``)."""
        unit = "m" if "max_abs_error_m" in doc else "rad"
        return cls(doc.get(f"max_abs_error_{unit}"), doc.get(f"mean_abs_error_{unit}"), doc.get(f"rms_error_{unit}"),
                   unit)

    def as_json(self) -> dict[str, float | None]:
        u = self.unit
        return {f"max_abs_error_{u}": self.max, f"mean_abs_error_{u}": self.mean, f"rms_error_{u}": self.rms}


def error_metrics(errors: Sequence[float] | np.ndarray, unit: str = "rad") -> dict[str, float | None]:
    """max / mean / RMS of |error| as JSON, keyed with the unit."""
    return TrackingError.of(errors, unit).as_json()
