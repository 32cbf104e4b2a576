"""The only door to the wire: bus specs, and the one place a python-can ``Bus`` is opened.

Bus specs (``--bus``):

* ``vcan0``, ``can0``, ``slcan0`` ... -- a bare name is a SocketCAN interface;
* ``INTERFACE:CHANNEL`` -- any python-can interface: ``virtual:bench``, ``udp_multicast:239.74.163.2``,
  ``pcan:PCAN_USBBUS1``, ``socketcan:vcan0``; python-can's usual configuration (``~/can.ini``,
  ``CAN_*`` environment variables) supplies the rest (bitrate...);
* no spec -- the embedded bench: the drive runs in-process on python-can's ``virtual`` bus.

:class:`BusPort` is what the controller and the drive hold: ``send(id, data)`` and
``recv(timeout) -> (id, data, timestamp) | None``. Every frame sent or received is handed to the
port's listeners (the MCAP logger is one). Nothing else in the project imports ``can``, except
:mod:`tdc_hil.canfile` for python-can's log-file readers and writers.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from .errors import BusError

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
_embedded_class: type[can.BusABC] | None = None


def _embedded_bus_class() -> type[can.BusABC]:
    """python-can's virtual bus, minus a deepcopy and a locking queue per frame.

    The embedded bench sends about four frames per tick; python-can's ``VirtualBus.send`` deep-copies
    every message for every receiver and hands it over through a ``queue.Queue``, which together cost
    about 30 % of a lockstep tick (cProfile of a 6000-tick run). This subclass keeps the virtual bus
    (its channel registry, receive path and semantics) but gives each receiver a fresh ``Message``
    built from the sent one and uses ``queue.SimpleQueue``. Only BusPort sends on it, and BusPort never
    touches a message after sending it, so the first receiver is handed the sent message itself.
    """
    global _embedded_class
    if _embedded_class is not None:
        return _embedded_class
    import queue

    from can.interfaces.virtual import VirtualBus, channels_lock

    class EmbeddedVirtualBus(VirtualBus):  # type: ignore[misc]
        def __init__(self, channel: str, **kwargs: Any) -> None:
            super().__init__(channel=channel, **kwargs)
            with channels_lock:
                fast: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
                self.channel[self.channel.index(self.queue)] = fast
                self.queue = fast  # type: ignore[assignment]

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            """Like VirtualBus.send; the sent message itself goes to the first receiver, copies to others."""
            self._check_if_open()
            ts = time.time()
            first = True
            for q in self.channel:
                if q is self.queue and not self.receive_own_messages:
                    continue
                if first:
                    out, first = msg, False
                else:
                    out = can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                      is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                      is_error_frame=msg.is_error_frame, dlc=msg.dlc, check=False)
                out.timestamp = ts
                out.channel = self.channel_id
                out.is_rx = q is not self.queue
                q.put(out)

        def recv(self, timeout: float | None = None) -> can.Message | None:
            """The queue, without BusABC.recv's filter and logging layers (this bus has no filters)."""
            self._check_if_open()
            try:
                if timeout == 0.0:
                    if self.queue.empty():
                        return None
                    return self.queue.get_nowait()  # type: ignore[no-any-return]
                return self.queue.get(True, timeout)  # type: ignore[no-any-return]
            except queue.Empty:
                return None

    _embedded_class = EmbeddedVirtualBus
    return _embedded_class


def open_embedded(channel: str) -> BusPort:
    """One end of the embedded bench's in-process bus (see :func:`_embedded_bus_class`)."""
    raw = _embedded_bus_class()(channel)
    return BusPort(raw, BusSpec("virtual", channel, ""))


def embedded_channel() -> str:
    """A virtual channel name no other bench in this process uses."""
    return f"tdc-hil-embedded-{os.getpid()}-{next(_embedded_counter)}"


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
