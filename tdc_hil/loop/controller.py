"""The controller's loop: read -> update -> write, once per tick, against its drives through a profile.

One run = bring-up (the profile finds, checks and enables the drives), ``ticks`` control periods,
disable. Each tick k:

1. (realtime) wait for the absolute deadline ``start + k L`` on the clock; lateness is how late
   the tick actually started;
2. the law computes the torque from the newest measurement (the reply to command k-1);
3. the command goes out (clamped by the law; a non-finite torque is never sent);
4. the replies to command k are awaited until the reply timeout (realtime) or the lockstep timeout.

A reply that never comes leaves the measurement held (stale) for the next tick; too many in a row,
a drive fault, a non-finite torque or a bus that fails end the run safely: torque off, the record
returned with the fault's one line, every finished tick already handed to the sink.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from math import isfinite
from operator import attrgetter
from typing import Literal, Protocol

from mypy_extensions import mypyc_attr

from tdc_hil.config.experiment import Experiment
from tdc_hil.errors import BusFailure, LogFailure
from tdc_hil.host import rt
from tdc_hil.laws.base import ControlLaw, all_finite
from tdc_hil.logs.metrics import RunFigures, RunningFigures, error_unit
from tdc_hil.logs.ticks import ERROR, TickLayout
from tdc_hil.loop.clock import Clock
from tdc_hil.loop.measure import MeasurementSource
from tdc_hil.loop.profile import DriveProfile

Mode = Literal["realtime", "lockstep"]
STALL_FRACTION = 0.5  # of a period: a controller this late at a tick, or in its wait, was stalled itself


class TickSink(Protocol):
    """Where finished ticks go (the MCAP logger is one)."""

    def tick(self, row: tuple[float, ...]) -> None:
        """One finished tick: the values of the run's :class:`~tdc_hil.logs.ticks.TickLayout`, in order."""


class NullSink:
    def tick(self, row: tuple[float, ...]) -> None:
        pass


@dataclass
class LoopRecord:
    """What the summary needs of the ticks run, in bounded memory (the full rows went to the sink)."""

    figures: RunFigures
    started: float       # clock time of the first deadline
    ended: float         # clock time the last tick ended
    fault: str | None    # one line, "interrupted", or None for a run that finished
    lost_while_stalled: int = 0   # replies missed on ticks where the controller itself was stalled


@mypyc_attr(allow_interpreted_subclasses=True)   # a node of your own, instrumented (tdc_hil.host.native)
class ControllerNode:
    """Runs one law against its drives, through ``profile``, on ``clock``."""

    def __init__(self, exp: Experiment, law: ControlLaw, profile: DriveProfile, clock: Clock, mode: Mode,
                 sink: TickSink | None = None, stop_requested: Callable[[], bool] = lambda: False) -> None:
        self.exp = exp
        self.law = law
        self.profile = profile
        self.clock = clock
        self.mode = mode
        self.sink: TickSink = sink or NullSink()
        self.stop_requested = stop_requested
        self.joints = exp.plant.joints
        self.layout = TickLayout.for_law(law, self.joints)
        self.fields = self.layout.fields
        lever = exp.plant.sensor_lever
        self.lever_arm = 1.0 if lever is None else lever
        self.cartesian_force = lever is None      # the planar arm's sensor: a force, by its Jacobian
        self.notes: list[str] = []
        self.idle_work: list[Callable[[], None]] = []
        """Called after a tick's work is done: every tick in realtime (before the wait for the next
        deadline), every 16th in lockstep (the work is batches of thousands of ticks: the bus load's
        frames, the summary's chunks)."""

    def run(self, on_started: Callable[[], None] | None = None,
            on_ended: Callable[[], None] | None = None) -> LoopRecord:
        """Bring-up, the ticks, disable. ``on_started`` runs once the drives are enabled, just before
        the first tick (where per-tick CPU figures start counting), ``on_ended`` after the last tick,
        before the disable."""
        exp, law, profile, clock = self.exp, self.law, self.profile, self.clock
        realtime = self.mode == "realtime"
        period = exp.period
        reply_timeout = exp.runtime.reply_timeout if realtime else exp.runtime.lockstep_timeout
        max_missed = exp.max_missed_replies
        figures = RunningFigures(period, error_unit(law.name))
        add = figures.add
        stall = STALL_FRACTION * period
        lost_while_stalled = 0
        error_at = self.layout.index(ERROR)
        row = self.layout.row
        # no sink (--no-log, the tuner's and the studies' runs): the summary needs the error, not the row
        rows = not isinstance(self.sink, NullSink)
        error_of = attrgetter("error" if self.joints == 1 else "error_norm")
        measure = MeasurementSource(self.joints, self.lever_arm, cartesian=self.cartesian_force)
        sink = self.sink
        stop_requested = self.stop_requested
        command, await_reply, drive_fault = profile.command, profile.await_reply, profile.fault
        step, at, update = law.step, measure.at, measure.update
        idle = (*self.idle_work, figures.fold)
        fault: str | None = None
        missed_in_row = 0
        with rt.gc_held():
            profile.bring_up(self.stop_requested)
            if on_started is not None:
                on_started()
            law.reset()
            measure.update(profile.reply)
            stale = False
            # the first deadline follows the enable command by about one period (well inside the watchdog)
            start = clock.now() + (0.5 * period if realtime else 0.0)
            try:
                for k in range(exp.ticks):
                    if realtime:
                        deadline = start + k * period
                        lateness = clock.sleep_until(deadline) - deadline
                    else:
                        lateness = 0.0
                    t = k * period
                    m = at(t, stale)
                    torque = step(m)
                    if not (isfinite(torque) if isinstance(torque, float) else all_finite(torque)):
                        fault = f"controller computed a non-finite torque ({torque}) at t={t:.3f} s"
                        break
                    sent = command(torque)
                    got = await_reply(sent + reply_timeout)
                    reply = profile.reply
                    if reply.positions is not None:
                        rtt = (got if got is not None else clock.now()) - sent
                        stale = False
                        missed_in_row = 0
                    else:
                        rtt = math.nan
                        stale = True
                        missed_in_row += 1
                        # the controller's own stall, or the drive's? late at the tick, or woken late from
                        # the wait: the controller was not there to take the reply in time
                        if lateness > stall or clock.now() - (sent + reply_timeout) > stall:
                            lost_while_stalled += 1
                    update(reply)
                    if rows:
                        values = row(k, t, m, law, torque, lateness, rtt, profile.seq)
                        add(values[error_at], lateness, rtt)
                        sink.tick(values)
                    else:
                        add(error_of(law), lateness, rtt)
                    fault = drive_fault()
                    if fault is not None:
                        break
                    if missed_in_row >= max_missed:
                        fault = (f"drive node {exp.drive.node_id} lost: {missed_in_row} replies missed in a row "
                                 f"({missed_in_row * period * 1e3:.0f} ms) at t={t:.3f} s")
                        break
                    if stop_requested():
                        fault = "interrupted"
                        break
                    if realtime or not k & 15:   # lockstep: every 16th tick (the work comes in batches)
                        for work in idle:
                            work()
            except (BusFailure, LogFailure) as exc:   # the bus or the log is gone: end the run, torque off
                fault = str(exc)
            ended = clock.now()
            if on_ended is not None:
                on_ended()
        profile.disable()
        # a bus that failed cannot carry the torque-off either: the fault line already says so
        bus_gone = fault is not None and fault.startswith("bus ")
        self.notes.extend(n for n in profile.notes if not (bus_gone and n.startswith("disable command not confirmed")))
        return LoopRecord(figures.finish(realtime), start, ended, fault, lost_while_stalled)
