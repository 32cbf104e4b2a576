"""Clocks for the loop: ``now()`` and ``sleep_until(t)``, injected so the loop runs on a fake clock in
tests the way the drive does.

:class:`PerfClock` is the real one: ``time.perf_counter`` seconds; it sleeps until ``spin`` seconds
before a deadline, then spins (absolute deadlines: the loop asks for ``start + k L``, never
``sleep(L)``). :class:`FakeClock` is time that moves only when told: sleeping to a deadline jumps to
it, and a test can make every reading advance by a step (a loop that costs time) or inject a stall.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """What the loop needs of time."""

    def now(self) -> float:
        """Seconds on a monotonic scale."""

    def sleep_until(self, deadline: float) -> float:
        """Return no earlier than ``deadline``; the time it returned."""


class PerfClock:
    """``time.perf_counter``, sleeping until ``spin`` s before a deadline and spinning the rest."""

    def __init__(self, spin: float = 0.0) -> None:
        self.spin = spin
        self.now = time.perf_counter  # an attribute, not a method: one C call in the hot path

    def sleep_until(self, deadline: float) -> float:
        clock = time.perf_counter
        remaining = deadline - clock() - self.spin
        if remaining > 0:
            time.sleep(remaining)
        now = clock()
        while now < deadline:
            now = clock()
        return now


class FakeClock:
    """Simulated time: ``now()`` advances by ``step`` each reading; ``sleep_until`` jumps to the
    deadline (or stays, when time is already past it); :meth:`stall` moves time on by itself."""

    def __init__(self, start: float = 0.0, step: float = 0.0) -> None:
        self.t = start
        self.step = step

    def now(self) -> float:
        self.t += self.step
        return self.t

    def sleep_until(self, deadline: float) -> float:
        if deadline > self.t:
            self.t = deadline
        return self.t

    def stall(self, seconds: float) -> None:
        self.t += seconds
