"""Several tick sinks as one: the MCAP log, the live view and the progress of a run, side by side.

The loop hands each finished tick to one sink (:class:`~tdc_hil.loop.controller.TickSink`); a
:class:`SinkSet` passes it on to each of its parts in turn, and those that hear frames too (the log,
the live view) are the run's frame listeners. The loop's cost is one call per part per tick.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol


class _Sink(Protocol):
    def tick(self, row: tuple[float, ...]) -> None: ...


FrameListener = Callable[[float, int, bytes, bool], None]
"""listener(timestamp, id, data, is_tx)"""


class SinkSet:
    """``parts`` as one tick sink; ``listeners`` hear every frame; ``pid`` is the MCAP writer's, if any."""

    def __init__(self, parts: Sequence[_Sink], listeners: Sequence[FrameListener] = (),
                 pid: int | None = None) -> None:
        self.parts = tuple(parts)
        self.listeners = tuple(listeners)
        self.pid = pid
        self._ticks = tuple(p.tick for p in self.parts)

    def tick(self, row: tuple[float, ...]) -> None:
        for tick in self._ticks:
            tick(row)
