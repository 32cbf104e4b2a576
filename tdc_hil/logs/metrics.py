"""The figures a run is judged by: tracking error and timing percentiles (numpy on whole arrays, after
the loop, never inside it).

They are typed values (:class:`TrackingError`, :class:`Percentiles`) with one JSON form each; the
JSON keeps the unit in the key (``max_abs_error_rad`` or ``max_abs_error_m``) so that a document
read without this code still says what it measures.
"""

from __future__ import annotations

import math
from array import array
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


class LogHistogram:
    """Counts of positive durations in logarithmic buckets (the mapping of DDSketch: bucket k holds
    ``(v_min gamma^(k-1), v_min gamma^k]``), so a quantile is known to a relative ``accuracy`` in a
    memory that does not grow with the number of samples (28 000 buckets cover 1 ns to 1000 s at
    0.05 %). Recorded a chunk at a time with numpy."""

    def __init__(self, accuracy: float = 5e-4, v_min: float = 1e-9, v_max: float = 1e3) -> None:
        self.gamma = (1.0 + accuracy) / (1.0 - accuracy)
        self.log_gamma = math.log(self.gamma)
        self.v_min = v_min
        self.size = int(math.ceil(math.log(v_max / v_min) / self.log_gamma)) + 2
        self.counts = np.zeros(self.size, dtype=np.int64)

    def record(self, values: np.ndarray) -> None:
        v = values[np.isfinite(values)]
        keys = np.zeros(v.size, dtype=np.int64)
        above = v > self.v_min
        keys[above] = np.ceil(np.log(v[above] / self.v_min) / self.log_gamma).astype(np.int64)
        np.clip(keys, 0, self.size - 1, out=keys)
        self.counts += np.bincount(keys, minlength=self.size)

    def quantile(self, q: float) -> float | None:
        total = int(self.counts.sum())
        if total == 0:
            return None
        rank = q * (total - 1)
        k = int(np.searchsorted(np.cumsum(self.counts), rank, side="right"))
        if k == 0:
            return 0.0
        return self.v_min * 2.0 * self.gamma ** k / (self.gamma + 1.0)   # the bucket's centre


def _significant(x: float, digits: int = 4) -> float:
    return 0.0 if x == 0.0 else round(x, digits - 1 - int(math.floor(math.log10(abs(x)))))


@dataclass(frozen=True)
class RunFigures:
    """What a run's ticks add up to (see :class:`RunningFigures`)."""

    ticks: int
    abs_error: TrackingError
    lateness_us: Percentiles
    rtt_us: Percentiles
    missed_deadlines: int
    lost: int                     # ticks whose reply did not come in time (rtt NaN)
    first_lateness: float
    last_lateness: float
    exact: bool                   # every sample was kept (else p50/p99 to 0.05 %, four digits)


class RunningFigures:
    """A run's per-tick error, lateness and round trip, summarised in bounded memory.

    Up to ``EXACT_TICKS`` ticks every sample is kept and the figures are exactly those of
    :meth:`TrackingError.of` and :meth:`Percentiles.of` on the whole run (every run of the chapter is
    far shorter). A longer run (a soak) folds its samples, a ``CHUNK`` at a time, into running sums
    (max, mean and RMS of |error|: exact but for the rounding of the sums), counts, and
    :class:`LogHistogram` s (p50 and p99 of lateness and round trip to 0.05 %, given to four
    significant digits; their max stays exact). :meth:`fold` does that work, a chunk a call: the loop
    calls it after a tick's work, where it has time to spare.
    """

    CHUNK = 4096
    EXACT_TICKS = 1 << 16

    def __init__(self, period: float, unit: str = "rad") -> None:
        self.period = period
        self.unit = unit
        self.ticks = 0
        self._error, self._lateness, self._rtt = array("d"), array("d"), array("d")
        self._kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._streaming = False
        self._first_lateness: float | None = None
        self._last_lateness = 0.0
        self._abs_max = 0.0
        self._abs_sum = self._sq_sum = 0.0
        self._late_max = self._rtt_max = -math.inf
        self._lost = self._missed = 0
        self._late_hist = LogHistogram()
        self._rtt_hist = LogHistogram()

    def add(self, error: float, lateness: float, rtt: float) -> None:
        self._error.append(error)
        self._lateness.append(lateness)
        self._rtt.append(rtt)

    def fold(self) -> None:
        """A full chunk out of the per-tick buffers; when streaming, one kept chunk folded."""
        if len(self._error) >= self.CHUNK:
            self._keep()
        if self._kept and (self._streaming or self.ticks > self.EXACT_TICKS):
            self._streaming = True
            self._fold(*self._kept.pop(0))

    def _keep(self) -> None:
        if not len(self._error):
            return
        chunk = (np.frombuffer(self._error).copy(), np.frombuffer(self._lateness).copy(),
                 np.frombuffer(self._rtt).copy())
        if self._first_lateness is None:
            self._first_lateness = float(chunk[1][0])
        self._last_lateness = float(chunk[1][-1])
        self.ticks += chunk[0].size
        self._kept.append(chunk)
        self._error, self._lateness, self._rtt = array("d"), array("d"), array("d")

    def _fold(self, error: np.ndarray, lateness: np.ndarray, rtt: np.ndarray) -> None:
        e = np.abs(error)
        self._abs_max = max(self._abs_max, float(e.max()))
        self._abs_sum += float(e.sum())
        self._sq_sum += float((e * e).sum())
        self._late_max = max(self._late_max, float(lateness.max()))
        self._missed += int((lateness >= self.period).sum())
        finite = rtt[np.isfinite(rtt)]
        if finite.size:
            self._rtt_max = max(self._rtt_max, float(finite.max()))
        self._lost += int(rtt.size - finite.size)
        self._late_hist.record(lateness)
        self._rtt_hist.record(finite)

    def finish(self, realtime: bool) -> RunFigures:
        """The run's figures (lateness only in realtime: lockstep has no deadlines)."""
        self._keep()
        first = self._first_lateness or 0.0
        if not self._streaming:
            if self._kept:
                error, lateness, rtt = (np.concatenate([c[i] for c in self._kept]) for i in range(3))
            else:
                error = lateness = rtt = np.zeros(0)
            return RunFigures(self.ticks, TrackingError.of(error, self.unit),
                              Percentiles.of(lateness) if realtime else Percentiles(), Percentiles.of(rtt),
                              int((lateness >= self.period).sum()) if realtime else 0, int(np.isnan(rtt).sum()),
                              first, self._last_lateness, True)
        while self._kept:
            self._fold(*self._kept.pop(0))
        n = self.ticks

        def us(x: float | None) -> float | None:
            return None if x is None else _significant(x * 1e6)

        late = Percentiles(us(self._late_hist.quantile(0.5)), us(self._late_hist.quantile(0.99)),
                           round(self._late_max * 1e6, 2))
        rtt_p = Percentiles(us(self._rtt_hist.quantile(0.5)), us(self._rtt_hist.quantile(0.99)),
                            round(self._rtt_max * 1e6, 2) if math.isfinite(self._rtt_max) else None)
        tracking = TrackingError(self._abs_max, self._abs_sum / n, math.sqrt(self._sq_sum / n), self.unit)
        return RunFigures(n, tracking, late if realtime else Percentiles(), rtt_p,
                          self._missed if realtime else 0, self._lost, first, self._last_lateness, False)
