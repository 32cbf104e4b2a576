"""Real-time process set-up, shared by the controller and the drive process.

``setup_realtime`` asks for SCHED_FIFO, locks memory (mlockall) and pins the CPU when permitted and
returns one note per thing it could not do, so the caller can say so once. ``gc_held`` keeps the
garbage collector out of a loop. (The absolute-deadline wait is the loop's clock:
:class:`tdc_hil.loop.clock.PerfClock`.)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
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
