"""Real-time process set-up, shared by the controller and the drive process.

``setup_realtime`` asks for SCHED_FIFO, locks memory (mlockall) and pins the CPU when permitted and
returns one note per thing it could not do, so the caller can say so once; ``current_scheduling`` and
``restore_scheduling`` put a process that runs a realtime loop and goes on (the API in a notebook, a
test session, a sweep) back as it was: left at SCHED_FIFO, every process it starts inherits the
policy, and one busy child then starves the machine's other work on that CPU. ``gc_held`` keeps the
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
from dataclasses import dataclass

MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class Scheduling:
    """A thread's scheduling policy and priority, the process's CPUs, and whether its memory is locked."""

    policy: int
    priority: int
    cpus: frozenset[int]
    locked: bool


def _memory_locked() -> bool:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmLck:"):
                    return int(line.split()[1]) > 0
    except OSError:
        pass
    return False


def current_scheduling() -> Scheduling:
    return Scheduling(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                      frozenset(os.sched_getaffinity(0)), _memory_locked())


def is_realtime() -> bool:
    """Whether this process runs under a real-time policy (SCHED_FIFO or SCHED_RR)."""
    return os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)


def restore_scheduling(saved: Scheduling) -> None:
    """Back to ``saved`` (what :func:`setup_realtime` changed; nothing it could not change)."""
    try:
        if (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) != (saved.policy, saved.priority):
            os.sched_setscheduler(0, saved.policy, os.sched_param(saved.priority))
        if frozenset(os.sched_getaffinity(0)) != saved.cpus:
            os.sched_setaffinity(0, saved.cpus)
    except OSError:
        pass
    if not saved.locked and _memory_locked():
        try:
            ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).munlockall()
        except OSError:
            pass


def setup_realtime(priority: int, cpu: int | None) -> list[str]:
    """Memory locked, then SCHED_FIFO ``priority`` (nothing of either when 0), then pinned to ``cpu``.

    In that order: mlockall faults in the whole process (40 ms for a process that has imported the
    replay, here) and holds its CPU in the kernel meanwhile; at SCHED_FIFO nothing of the normal class
    would run there for as long."""
    notes: list[str] = []
    if priority > 0:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                notes.append(f"mlockall failed ({os.strerror(ctypes.get_errno())}); memory may page")
        except OSError as exc:
            notes.append(f"mlockall unavailable ({exc})")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            notes.append(f"SCHED_FIFO {priority} not permitted ({exc.__class__.__name__}: {exc}); running SCHED_OTHER")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as exc:
            notes.append(f"cannot pin to CPU {cpu} ({exc})")
    return notes


@contextmanager
def gc_held() -> Iterator[None]:
    """The garbage collector off (and existing objects frozen) for the duration of a loop.

    Before it, the young generations only are collected (the set-up's garbage, well under a
    millisecond): a full collection (about 22 ms of a tdc-hil process's heap, a sixth of a 6 s
    embedded lockstep run's loop) buys the loop nothing, since nothing is collected during it, and the
    old generation is the collector's own business again once the loop is over."""
    was = gc.isenabled()
    gc.collect(1)
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was:
            gc.enable()
