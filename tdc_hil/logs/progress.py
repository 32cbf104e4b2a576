"""Progress of long work on a terminal (tqdm, on stderr): the ticks of a run, the cases of a sweep or a
tuning run.

Shown only where a person watches: when the stream is a terminal and the command does not print
JSON (:func:`wanted`); silent otherwise, so logs, pipes and CI stay clean.

A run's bar (:class:`RunProgress`) is a tick sink beside the MCAP log: per tick it keeps three
numbers (ticks done, the worst lateness, the lost replies) and does nothing else; a daemon thread
redraws the bar from them :data:`RENDER_HZ` times a second, off the loop's path (the thread is
started before the loop takes its realtime priority, so it runs at the ordinary one).
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Sequence
from typing import Any, TextIO

from tdc_hil.logs.ticks import LATENESS, RTT

RENDER_HZ = 5.0


def on_terminal(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default stderr) is a terminal."""
    s = stream if stream is not None else sys.stderr
    try:
        return bool(s.isatty())
    except (AttributeError, ValueError):
        return False


def wanted(json_output: bool, forced: bool = False, stream: TextIO | None = None) -> bool:
    """Progress is shown on a terminal unless the command prints JSON; ``forced`` shows it anyway."""
    return forced or (not json_output and on_terminal(stream))


def _width(stream: TextIO) -> int:
    """The terminal's width; 0 when it has none (a pseudo-terminal nobody sized, a StringIO)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


def _bar(total: int, label: str, unit: str, stream: TextIO | None) -> Any:
    from tqdm import tqdm

    out = stream if stream is not None else sys.stderr
    sized = _width(out) > 0  # follow the terminal's size; 100 x 20 on one that says it has none
    return tqdm(total=total, desc=label, unit=unit, file=out, dynamic_ncols=sized, ncols=None if sized else 100,
                nrows=None if sized else 20,
                mininterval=0.0, smoothing=0.3, leave=True,
                bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {unit}s "
                           "[{elapsed}<{remaining}]{postfix}")


def _us(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms" if seconds >= 1e-3 else f"{seconds * 1e6:.0f} us"


class RunProgress:
    """One run's bar: ticks done of ``total``, time left, the worst lateness so far (realtime) and the
    replies lost so far. A tick sink: give it each finished row."""

    def __init__(self, label: str, total: int, fields: Sequence[str], realtime: bool,
                 stream: TextIO | None = None) -> None:
        self._lat = list(fields).index(LATENESS)
        self._rtt = list(fields).index(RTT)
        self.realtime = realtime
        self.done = 0
        self.worst = 0.0
        self.lost = 0
        self._bar = _bar(total, label, "tick", stream)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._redraw, name="run-progress", daemon=True)
        self._thread.start()

    def tick(self, row: tuple[float, ...]) -> None:
        self.done += 1
        late = row[self._lat]
        if late > self.worst:
            self.worst = late
        rtt = row[self._rtt]
        if rtt != rtt:  # NaN: the reply did not come
            self.lost += 1

    def _draw(self) -> None:
        bar = self._bar
        bar.update(self.done - bar.n)
        late = f"worst late {_us(self.worst)}, " if self.realtime else ""
        bar.set_postfix_str(f"{late}lost {self.lost}", refresh=False)
        bar.refresh()

    def _redraw(self) -> None:
        while not self._stop.wait(1.0 / RENDER_HZ):
            self._draw()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._draw()
        self._bar.close()


class CaseProgress:
    """A sweep's (or a tuning run's) bar: cases done of ``total``, time left, the ticks run, the worst
    lateness so far (once a realtime case reported one), the replies lost so far and the last case's
    status. ``enabled`` (default: the stream is a terminal) False makes it silent."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None, enabled: bool | None = None) -> None:
        self.total = total
        self.label = label
        self.done = 0
        self.ticks = 0
        self.worst: float | None = None
        self.lost = 0
        on = on_terminal(stream) if enabled is None else enabled
        self._bar = _bar(total, label, "case", stream) if on else None

    def case_done(self, name: str, status: str, detail: str = "", ticks: int = 0, worst_lateness: float | None = None,
                  lost: int = 0) -> None:
        """A case is done (run or found up to date): ``worst_lateness`` its worst lateness in seconds (None:
        lockstep, which has no deadlines), ``lost`` its lost replies."""
        self.done += 1
        self.ticks += ticks
        self.lost += lost
        if worst_lateness is not None and (self.worst is None or worst_lateness > self.worst):
            self.worst = worst_lateness
        if self._bar is not None:
            late = f", worst late {_us(self.worst)}" if self.worst is not None else ""
            self._bar.update(1)
            self._bar.set_postfix_str(f"{self.ticks} ticks{late}, lost {self.lost}; {name} {status}", refresh=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
