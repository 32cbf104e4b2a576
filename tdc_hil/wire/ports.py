"""The only door to the wire: bus specs, and the one place a python-can ``Bus`` is opened.

Bus specs (``--bus``):

* ``vcan0``, ``can0``, ``slcan0`` ... -- a bare name is a SocketCAN interface;
* ``INTERFACE:CHANNEL`` -- any python-can interface: ``virtual:bench``, ``udp_multicast:239.74.163.2``,
  ``pcan:PCAN_USBBUS1``, ``socketcan:vcan0``; python-can's usual configuration (``~/can.ini``,
  ``CAN_*`` environment variables) supplies the rest (bitrate...);
* no spec -- the embedded bench: the drive runs in-process, on an in-process link
  (:class:`EmbeddedPort`: the one bus here that is not python-can, because it is the lockstep hot
  path; see there).

:class:`BusPort` is what the controller and the drive hold: ``send(id, data)`` and
``recv(timeout) -> (id, data, timestamp) | None``. Every frame sent or received is handed to the
port's listeners (the MCAP logger is one). Nothing else in the project imports ``can``, except
:mod:`tdc_hil.logs.canfile` for python-can's log-file readers and writers.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from tdc_hil.errors import BusError

VIRTUAL_INTERFACES = {"virtual", "udp_multicast"}

EFF_FLAG = 0x80000000  # SocketCAN's flags, carried in the id recv() returns
RTR_FLAG = 0x40000000
ERR_FLAG = 0x20000000

FrameListener = Callable[[float, int, bytes, bool], None]
"""listener(timestamp, arbitration_id, data, is_tx)"""


@dataclass(frozen=True)
class BusSpec:
    interface: str
    channel: str
    text: str
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def embedded(self) -> bool:
        return self.text == ""

    @property
    def is_virtual(self) -> bool:
        """True for buses that cannot reach a machine: virtual, udp_multicast and vcan."""
        if self.interface in VIRTUAL_INTERFACES:
            return True
        return self.interface == "socketcan" and self.channel.startswith("vcan")

    def __str__(self) -> str:
        return self.text or "embedded"


_SOCKETCAN_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,14}$")


def parse_bus_spec(text: str | None) -> BusSpec:
    """``None``/empty -> embedded; ``NAME`` -> SocketCAN; ``INTERFACE:CHANNEL`` -> that interface."""
    if not text:
        return BusSpec("virtual", "", "")
    if ":" in text:
        interface, _, channel = text.partition(":")
        if not interface or not channel:
            raise BusError(f"bus {text!r}: expected INTERFACE:CHANNEL (e.g. udp_multicast:239.74.163.2)")
        known = set(can.VALID_INTERFACES)
        if interface not in known:
            raise BusError(f"bus {text!r}: unknown python-can interface {interface!r} "
                           f"(known: {', '.join(sorted(known))})")
        return BusSpec(interface, channel, text)
    if not _SOCKETCAN_NAME.match(text):
        raise BusError(f"bus {text!r}: not a SocketCAN interface name nor INTERFACE:CHANNEL")
    return BusSpec("socketcan", text, text)


def namespace_is_isolated() -> bool:
    """True when this network namespace has no interface but loopback (multicast cannot leave)."""
    import socket

    try:
        names = [name for _, name in socket.if_nameindex()]  # this namespace's links (sysfs may not be)
    except OSError:
        return False
    return all(n == "lo" for n in names)


_embedded_counter = itertools.count()


def embedded_channel() -> str:
    """A virtual channel name no other bench in this process uses."""
    return f"tdc-hil-embedded-{os.getpid()}-{next(_embedded_counter)}"


def open_embedded(channel: str) -> BusPort:
    """One end of the embedded bench's in-process bus ``channel`` (see :class:`EmbeddedPort`)."""
    with _links_lock:
        link = _links.setdefault(channel, [])
    return EmbeddedPort(link, channel)


def open_bus(spec: BusSpec, *, channel_override: str | None = None, receive_own: bool = False) -> BusPort:
    """Open ``spec`` and wrap it; a bus that cannot be opened is a one-line :class:`BusError`."""
    channel = channel_override if channel_override is not None else spec.channel
    if spec.interface == "udp_multicast" and not namespace_is_isolated() \
            and os.environ.get("TDC_HIL_ALLOW_NETWORK_MULTICAST") != "1":
        raise BusError(
            f"bus {spec}: refusing udp_multicast in a network namespace with interfaces other than "
            "loopback (it would leave the machine); run inside `tdc-hil netns -- ...` or set "
            "TDC_HIL_ALLOW_NETWORK_MULTICAST=1 if a LAN-wide virtual bus is what you want")
    kwargs: dict[str, Any] = dict(spec.options)
    if spec.interface == "virtual":
        kwargs["receive_own_messages"] = receive_own
    try:
        raw = can.Bus(interface=spec.interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BusError(f"bus {spec}: cannot open {spec.interface} channel {channel!r}: {detail}") from exc
    if spec.interface == "udp_multicast":
        _enlarge_receive_buffer(raw)
    return BusPort(raw, spec, drop_own_echo=spec.interface == "udp_multicast")


UDP_RECEIVE_BUFFER = 4 << 20


def _enlarge_receive_buffer(raw: can.BusABC) -> None:
    """A 4 MiB socket receive buffer for udp_multicast (the kernel default drops frames under a flood).

    python-can does not expose the socket; this reaches into its multicast helper when it is there
    and leaves the default otherwise. SO_RCVBUFFORCE (root) passes net.core.rmem_max.
    """
    import socket

    sock = getattr(getattr(raw, "_multicast", None), "_socket", None)
    if not isinstance(sock, socket.socket):
        return
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, UDP_RECEIVE_BUFFER)
            return
        except OSError:
            continue


class BusPort:
    """A python-can bus seen as (id, data) frames, with listeners for every frame either way.

    udp_multicast delivers every datagram to its sender too; with ``drop_own_echo`` the port
    discards received frames whose id it has sent itself (which also hides another sender using
    one of our own ids -- on a bus with one master that is a bus error anyway).
    """

    def __init__(self, raw: can.BusABC, spec: BusSpec, drop_own_echo: bool = False) -> None:
        self._bus = raw
        self.spec = spec
        self.listeners: list[FrameListener] = []
        self._drop_own_echo = drop_own_echo
        self._sent_ids: set[int] = set()
        self._message = can.Message
        self.closed = False

    # -- sending ---------------------------------------------------------------------------
    def send(self, arbitration_id: int, data: bytes) -> float:
        """Send one classic frame; returns the send timestamp (time.time() seconds)."""
        msg = self._message(arbitration_id=arbitration_id, data=data, is_extended_id=False, check=False)
        try:
            self._bus.send(msg)
        except can.CanError as exc:
            raise BusError(f"bus {self.spec}: send failed: {exc}") from exc
        ts = time.time()
        if self._drop_own_echo:
            self._sent_ids.add(arbitration_id)
        for listener in self.listeners:
            listener(ts, arbitration_id, data, True)
        return ts

    # -- receiving -------------------------------------------------------------------------
    def recv(self, timeout: float | None) -> tuple[int, bytes, float] | None:
        """The next frame received, or None when ``timeout`` (s) passes first.

        The id carries SocketCAN's flag bits: ``EFF_FLAG`` for 29-bit ids, ``RTR_FLAG`` for remote
        frames, ``ERR_FLAG`` for error frames, so that nothing on the bus goes unseen (and none of
        them can be mistaken for a frame of our 11-bit map).
        """
        deadline = None if not timeout else time.monotonic() + timeout
        while True:
            try:
                msg = self._bus.recv(timeout)
            except can.CanError as exc:
                raise BusError(f"bus {self.spec}: receive failed: {exc}") from exc
            if msg is None:
                return None
            fid = msg.arbitration_id
            if msg.is_extended_id:
                fid |= EFF_FLAG
            if msg.is_remote_frame:
                fid |= RTR_FLAG
            if msg.is_error_frame:
                fid |= ERR_FLAG
            if not (self._drop_own_echo and fid in self._sent_ids):
                data = bytes(msg.data)
                ts = msg.timestamp
                for listener in self.listeners:
                    listener(ts, fid, data, False)
                return fid, data, ts
            if timeout == 0.0:
                continue  # an own echo was dropped: look at the next frame, still without waiting
            if deadline is not None:
                timeout = deadline - time.monotonic()
                if timeout <= 0:
                    return None

    def fileno(self) -> int:
        try:
            return int(self._bus.fileno())
        except (AttributeError, NotImplementedError, OSError):
            return -1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            with contextlib.suppress(can.CanError, OSError):
                self._bus.shutdown()

    def __enter__(self) -> BusPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_links: dict[str, list[queue.SimpleQueue[tuple[int, bytes, float]]]] = {}
_links_lock = threading.Lock()


class EmbeddedPort(BusPort):
    """A port on an in-process bus: every frame one port sends reaches every other port of the channel.

    Not python-can, on purpose: the embedded lockstep bench is the hot path (four frames a tick, at
    about 20 000 ticks per second), and python-can's virtual bus built a ``Message`` per frame and per
    receiver and went through ``BusABC``'s layers both ways: ``BusPort.send``/``recv`` and the bus below
    them were 25 % of a lockstep tick by cProfile of a 10 s run, 14 % with this link. Frames travel here as the
    ``(id, data, timestamp)`` tuples :meth:`BusPort.recv` returns, through ``queue.SimpleQueue``
    (thread-safe: the realtime embedded bench runs its drive in a thread). Same semantics as the
    virtual bus otherwise: the sender does not hear itself, every frame goes to the listeners.
    """

    def __init__(self, link: list[queue.SimpleQueue[tuple[int, bytes, float]]], channel: str) -> None:
        super().__init__(None, BusSpec("virtual", channel, ""))  # type: ignore[arg-type]  # no python-can bus below
        self._inbox: queue.SimpleQueue[tuple[int, bytes, float]] = queue.SimpleQueue()
        self._link = link
        with _links_lock:
            link.append(self._inbox)

    def send(self, arbitration_id: int, data: bytes) -> float:
        if self.closed:
            raise BusError(f"bus {self.spec}: send on a closed port")
        ts = time.time()
        frame = (arbitration_id, bytes(data), ts)
        inbox = self._inbox
        for q in self._link:
            if q is not inbox:
                q.put(frame)
        for listener in self.listeners:
            listener(ts, arbitration_id, frame[1], True)
        return ts

    def recv(self, timeout: float | None) -> tuple[int, bytes, float] | None:
        try:
            if timeout == 0.0:
                frame = self._inbox.get_nowait()
            else:
                frame = self._inbox.get(True, timeout)
        except queue.Empty:
            return None
        for listener in self.listeners:
            listener(frame[2], frame[0], frame[1], False)
        return frame

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            with _links_lock:
                if self._inbox in self._link:
                    self._link.remove(self._inbox)
                if not self._link:
                    for name, link in list(_links.items()):
                        if link is self._link:
                            del _links[name]
