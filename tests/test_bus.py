"""The bus layer: specs, and the embedded bench's in-process link (EmbeddedPort)."""

from __future__ import annotations

import threading
import time

import pytest

from tdc_hil.errors import BenchFault, BusFailure, BusSpecError, UserError
from tdc_hil.wire.embedded import EmbeddedPort, embedded_channel, open_embedded
from tdc_hil.wire.ports import parse_bus_spec


def test_bus_specs() -> None:
    assert parse_bus_spec("vcan0").interface == "socketcan"
    spec = parse_bus_spec("udp_multicast:239.74.163.2")
    assert (spec.interface, spec.channel) == ("udp_multicast", "239.74.163.2")
    assert parse_bus_spec(None).embedded


def test_embedded_link_delivers_to_every_other_port_never_to_the_sender() -> None:
    channel = embedded_channel()
    a, b, c = (open_embedded(channel) for _ in range(3))
    seen: list[tuple[int, bytes, bool]] = []
    a.listeners.append(lambda ts, fid, data, tx: seen.append((fid, data, tx)))
    b.listeners.append(lambda ts, fid, data, tx: seen.append((fid, data, tx)))
    ts = a.send(0x201, bytearray(b"\x01\x02"))
    for port in (b, c):
        frame = port.recv(1.0)
        assert frame is not None and frame[:2] == (0x201, b"\x01\x02") and frame[2] == ts
        assert isinstance(frame[1], bytes)          # a copy: the sender's bytearray may change later
    assert a.recv(0.0) is None                      # the sender does not hear itself
    assert seen == [(0x201, b"\x01\x02", True), (0x201, b"\x01\x02", False)]
    for port in (a, b, c):
        port.close()


def test_embedded_link_timeouts_threads_and_close() -> None:
    channel = embedded_channel()
    a, b = open_embedded(channel), open_embedded(channel)
    t0 = time.monotonic()
    assert b.recv(0.05) is None and time.monotonic() - t0 >= 0.04   # waits, then gives up
    assert b.recv(0.0) is None                                     # does not wait at all

    def later() -> None:
        time.sleep(0.05)
        a.send(0x181, bytes(8))

    threading.Thread(target=later).start()
    frame = b.recv(5.0)                                            # woken by another thread's send
    assert frame is not None and frame[0] == 0x181
    b.close()
    a.send(0x181, bytes(8))                                        # a closed port is off the link
    with pytest.raises(BusFailure, match="closed") as failed:   # a failing bus mid-run is a bench fault
        b.send(0x201, bytes(8))
    assert isinstance(failed.value, BenchFault) and isinstance(failed.value, OSError)
    assert not isinstance(failed.value, UserError)
    other = open_embedded(embedded_channel())
    a.send(0x201, bytes(8))
    assert other.recv(0.0) is None                                 # channels are separate buses
    a.close()
    other.close()
    assert isinstance(a, EmbeddedPort) and a.fileno() == -1


def test_a_bad_bus_spec_is_a_user_error() -> None:
    for text in ("udp_multicast:", "nosuchinterface:x", "not a name"):
        with pytest.raises(BusSpecError) as bad:
            parse_bus_spec(text)
        assert isinstance(bad.value, UserError) and isinstance(bad.value, ValueError)
