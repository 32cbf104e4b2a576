"""Real-time process set-up and the absolute-deadline wait.

``setup_realtime`` asks for SCHED_FIFO, locks memory (mlockall) and pins the CPU when permitted and
returns one note per thing it could not do, so the caller can say so once. ``DeadlineClock`` waits
for absolute deadlines (``deadline += period``, never ``sleep(period)``): it sleeps until ``spin``
seconds before the deadline, then spins on ``perf_counter``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

MCL_CURRENT, MCL_FUTURE = 1, 2


def setup_realtime(priority: int, cpu: int | None) -> list[str]:
    notes: list[str] = []
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            notes.append(f"SCHED_FIFO {priority} not permitted ({exc.__class__.__name__}: {exc}); running SCHED_OTHER")
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                notes.append(f"mlockall failed ({os.strerror(ctypes.get_errno())}); memory may page")
        except OSError as exc:
            notes.append(f"mlockall unavailable ({exc})")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as exc:
            notes.append(f"cannot pin to CPU {cpu} ({exc})")
    return notes


@contextmanager
def gc_held() -> Iterator[None]:
    """The garbage collector off (and existing objects frozen) for the duration of a loop."""
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was:
            gc.enable()


class DeadlineClock:
    """Absolute deadlines from ``start``: deadline k is ``start + k * period``."""

    def __init__(self, period: float, spin: float) -> None:
        self.period = period
        self.spin = spin
        self.start = time.perf_counter()

    def deadline(self, k: int) -> float:
        return self.start + k * self.period

    def wait_until(self, deadline: float) -> float:
        """Sleep, then spin, until ``deadline``; returns the time it returned (perf_counter s)."""
        now = time.perf_counter()
        remaining = deadline - now - self.spin
        if remaining > 0:
            time.sleep(remaining)
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        return now
