"""The embedded bench's in-process link: every frame one port sends reaches every other port of its
channel, as ``(id, data, timestamp)`` tuples through a ``collections.deque`` per port.

Not python-can, on purpose: the embedded lockstep bench is the hot path (four frames a tick, at
about 20 000 ticks per second), and python-can's virtual bus built a ``Message`` per frame and per
receiver and went through ``BusABC``'s layers both ways: the port and the bus below it were 25 % of a
lockstep tick by cProfile of a 10 s run, 14 % with this link. A deque's append and popleft are atomic
(the realtime embedded bench runs its drive in a thread) and cost a third less than
``queue.SimpleQueue``'s put and get (whose argument parsing is most of their cost); a receiver that
waits is woken through its channel's condition, only when one is waiting. Same semantics as python-can's virtual bus
otherwise: the sender does not hear itself, every frame goes to the listeners.

Two fast paths of the lockstep bench, neither in :class:`~tdc_hil.wire.ports.Port`'s protocol (a
caller asks for them by type, and every other port goes on without): :meth:`EmbeddedPort.add_tap`
(a buffer the port appends every frame to itself, the bus-load meter's: a listener is a Python call
per frame, four a tick) and :meth:`EmbeddedPort.drain` (every waiting frame to a handler in one call,
not :meth:`EmbeddedPort.recv` per frame). Listeners (the MCAP log, the live view) hear every frame
as before; a tap sees the same frames.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping

from mypy_extensions import mypyc_attr

from tdc_hil.errors import BusFailure
from tdc_hil.wire.ports import BRS_FLAG, FD_FLAG, BusSpec, Frame, FrameListener

_links: dict[str, list[EmbeddedPort]] = {}
_wakers: dict[str, _Waker] = {}
_links_lock = threading.Lock()
_counter = itertools.count()
_time = time.time


def embedded_channel() -> str:
    """A channel name no other bench in this process uses."""
    return f"tdc-hil-embedded-{os.getpid()}-{next(_counter)}"


def open_embedded(channel: str, fd: bool = False) -> EmbeddedPort:
    """One end of the in-process bus ``channel`` (``fd``: a CAN FD bus; every port of a channel has the
    same format, so its frames go between them with bare ids and only the listeners see FD's flags)."""
    with _links_lock:
        link = _links.setdefault(channel, [])
        waker = _wakers.setdefault(channel, _Waker())
    return EmbeddedPort(link, channel, fd, waker)


class _Waker:
    """A channel's receivers that wait for a frame: a sender notifies them only when one is waiting
    (``waiting``, read without the lock: a receiver counts itself in under the lock before it looks at
    its inbox, so a frame appended before that is seen, and one appended after finds it counted)."""

    def __init__(self) -> None:
        self.cond = threading.Condition(threading.Lock())
        self.waiting = 0

    def wait_for(self, inbox: deque[Frame], timeout: float | None) -> bool:
        """Whether ``inbox`` has a frame within ``timeout`` seconds (None: however long it takes)."""
        cond = self.cond
        with cond:
            self.waiting += 1
            try:
                if timeout is None:
                    while not inbox:
                        cond.wait()
                    return True
                deadline = time.monotonic() + timeout
                while not inbox:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        return False
                    cond.wait(remaining)
                return True
            finally:
                self.waiting -= 1

    def wake(self) -> None:
        """Wake every receiver waiting (a frame was appended to its inbox)."""
        with self.cond:
            self.cond.notify_all()


def _connect(link: list[EmbeddedPort]) -> None:
    """Each port of ``link`` sends to the inboxes of the others (set when a port joins or leaves, so a
    send does not look for itself among them)."""
    for port in link:
        port._peers = tuple(other._inbox for other in link if other is not port)


@mypyc_attr(allow_interpreted_subclasses=True)   # a port of your own (tdc_hil.host.native)
class EmbeddedPort:
    """A :class:`~tdc_hil.wire.ports.Port` on an in-process bus."""

    def __init__(self, link: list[EmbeddedPort], channel: str, fd: bool = False, waker: _Waker | None = None) -> None:
        self.spec = BusSpec("virtual", channel, "")
        self.fd = fd
        self._flags = FD_FLAG | BRS_FLAG if fd else 0   # what the listeners see in each frame's id
        self.listeners: list[FrameListener] = []
        self._taps: tuple[Callable[[Frame], None], ...] = ()   # the taps' list.append, bound once
        self.closed = False
        self._inbox: deque[Frame] = deque()
        self._peers: tuple[deque[Frame], ...] = ()   # the other ports' inboxes
        self._waker = waker if waker is not None else _Waker()   # the channel's (shared by its ports)
        self._link = link
        with _links_lock:
            link.append(self)
            _connect(link)

    def send(self, arbitration_id: int, data: bytes | bytearray) -> float:
        """Send one frame to every other port of the channel (an FD port's listeners see FD_FLAG and
        BRS_FLAG in its id)."""
        if self.closed:
            raise BusFailure(f"bus {self.spec}: send on a closed port")
        ts = _time()
        # a copy of anything mutable (bytes() itself costs 0.1 us a frame); bytearray is in the
        # annotation because the compiled hot path checks it (tdc_hil.host.native)
        payload = data if isinstance(data, bytes) else bytes(data)
        frame = (arbitration_id, payload, ts)
        for q in self._peers:
            q.append(frame)
        waker = self._waker
        if waker.waiting:   # a receiver waits on the channel (the realtime embedded bench's drive thread)
            waker.wake()
        for tap in self._taps:   # list.append: a C call, where a listener is a Python one
            tap(frame)
        listeners = self.listeners
        if listeners:
            flags = self._flags
            for listener in listeners:
                listener(ts, arbitration_id | flags if flags else arbitration_id, payload, True)
        return ts

    def recv(self, timeout: float | None) -> Frame | None:
        """The next frame of the channel, or None when ``timeout`` passes first (0: do not wait)."""
        inbox = self._inbox
        if not inbox and (timeout == 0.0 or not self._waker.wait_for(inbox, timeout)):
            return None
        frame = inbox.popleft()   # (only this port takes from its inbox: one there stays there)
        for tap in self._taps:
            tap(frame)
        flags = self._flags
        for listener in self.listeners:
            listener(frame[2], frame[0] | flags if flags else frame[0], frame[1], False)
        return frame

    @property
    def flags(self) -> int:
        """The marks a listener sees in every id of this port (FD_FLAG | BRS_FLAG on an FD bus, else 0):
        what a tap's bare ids lack."""
        return self._flags

    def add_tap(self, buffer: list[Frame]) -> None:
        """From now on every frame this port sends or receives is appended to ``buffer`` as the
        ``(id, data, timestamp)`` tuple it travels as (the id bare: without :attr:`flags`), in the order
        its listeners hear them. For a consumer that only buffers (the bus-load meter: its
        :meth:`~tdc_hil.wire.busload.BusLoadMeter.tap`): no Python call per frame. The consumer takes
        frames out of ``buffer`` in place (the port keeps appending to this very list)."""
        self._taps = (*self._taps, buffer.append)

    def drain(self, handle: Callable[[int, bytes], object],
              by_id: Mapping[int, Callable[[int, bytes], object]] | None = None) -> bool | None:
        """Every frame waiting, as :meth:`recv` with timeout 0 would return them one by one (the taps
        and the listeners hear each first), to ``by_id[id]`` or else ``handle`` as ``(id, data)``, until
        one returns true: then True (the frames behind it stay waiting). False once the inbox is empty
        after a frame or more, None when nothing was waiting. (One Python call for a tick's frames:
        the embedded lockstep bench's receive path.)"""
        inbox = self._inbox
        if not inbox:
            return None
        get = inbox.popleft
        taps, listeners = self._taps, self.listeners
        if not (listeners or taps or by_id):   # nothing to hear the frames (the embedded drive's port)
            while True:
                frame = get()
                if handle(frame[0], frame[1]):
                    return True
                if not inbox:
                    return False
        if listeners or len(taps) != 1 or not by_id:
            # the general case, frame by frame as recv(0.0) hears them
            flags = self._flags
            while True:
                frame = get()
                for tap in taps:
                    tap(frame)
                fid, data, ts = frame
                for listener in listeners:
                    listener(ts, fid | flags if flags else fid, data, False)
                if (by_id.get(fid, handle) if by_id else handle)(fid, data):
                    return True
                if not inbox:
                    return False
        # one tap, no listener, handlers by id (the embedded lockstep bench with --no-log: every tick)
        tap, lookup = taps[0], by_id.get
        while True:
            frame = get()
            tap(frame)
            fid, data, _ = frame
            if lookup(fid, handle)(fid, data):
                return True
            if not inbox:
                return False

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            with _links_lock:
                if self in self._link:
                    self._link.remove(self)
                    _connect(self._link)
                self._peers = ()
                if not self._link:
                    for name, link in list(_links.items()):
                        if link is self._link:
                            del _links[name]
                            _wakers.pop(name, None)
