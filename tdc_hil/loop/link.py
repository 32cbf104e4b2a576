"""The controller's end of the bus: a port, the clock, and (on the embedded lockstep bench) the pump
that lets the in-process drive run.

With a pump the drive is serviced cooperatively: when nothing is waiting, the drive runs once and
whatever it answered is read; a reply the drive has not sent by then never comes (no waiting on a
clock). Without one, ``recv`` waits on the bus until the timeout.
"""

from __future__ import annotations

from collections.abc import Callable

from tdc_hil.loop.clock import Clock
from tdc_hil.wire.ports import Frame, Port

FrameHandler = Callable[[int, bytes], bool]
"""handle(id, data) -> True once what is awaited is complete"""


class Link:
    def __init__(self, port: Port, clock: Clock, pump: Callable[[], None] | None = None) -> None:
        self.port = port
        self.clock = clock
        self.pump = pump
        self.send = port.send

    def recv(self, timeout: float) -> Frame | None:
        """The next frame; with an embedded drive, let it run first when nothing is waiting."""
        pump = self.pump
        if pump is not None:
            frame = self.port.recv(0.0)
            if frame is None:
                pump()
                frame = self.port.recv(0.0)
            return frame
        return self.port.recv(timeout)

    def receive_until(self, until: float, handle: FrameHandler) -> float | None:
        """Hand every frame to ``handle`` until it says complete (returns the clock time then) or the
        clock passes ``until`` (returns None)."""
        clock = self.clock
        pump = self.pump
        if pump is not None:
            # embedded: the drive runs when the inbox is empty; nothing to wait for, no clock to read
            # (:meth:`recv` inlined: four frames a tick come through here)
            recv = self.port.recv
            while True:
                frame = recv(0.0)
                if frame is None:
                    pump()
                    frame = recv(0.0)
                    if frame is None:
                        return None
                if handle(frame[0], frame[1]):
                    return clock.now()
        while True:
            frame = self.port.recv(max(0.0, until - clock.now()))
            if frame is None:
                if clock.now() >= until:
                    return None
                continue
            if handle(frame[0], frame[1]):
                return clock.now()
