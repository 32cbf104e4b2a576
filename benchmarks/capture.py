"""A third node that records what it hears: ``python -m benchmarks.capture BUS SECONDS OUT.json [--idle S]``.

python-can directly (not tdc-hil's port; only its receive buffer enlarged as the port's is):
``[[timestamp, id, data_hex], ...]`` with the interface's own receive timestamps (udp_multicast: the
kernel's, SO_TIMESTAMPNS; SocketCAN: the kernel's). It stops
after SECONDS, or ``--idle`` seconds after the last frame once it has heard one. It writes a line on
stdout once its bus is open, so that a caller can start the sender after it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import can

from tdc_hil.wire.ports import enlarge_receive_buffer


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.capture")
    ap.add_argument("bus", help="INTERFACE:CHANNEL, e.g. udp_multicast:239.74.163.5")
    ap.add_argument("seconds", type=float)
    ap.add_argument("out")
    ap.add_argument("--idle", type=float, default=1.0)
    args = ap.parse_args(argv)
    interface, channel = args.bus.split(":", 1)
    bus = can.Bus(interface=interface, channel=channel)
    enlarge_receive_buffer(bus)     # udp_multicast: 4 MiB (the default drops frames while this is not run)
    heard: list[list[object]] = []
    print("capturing", flush=True)
    end = time.monotonic() + args.seconds
    last = None
    try:
        while time.monotonic() < end:
            msg = bus.recv(0.05)
            now = time.monotonic()
            if msg is None:
                if last is not None and now - last > args.idle:
                    break
                continue
            last = now
            heard.append([msg.timestamp, msg.arbitration_id, bytes(msg.data).hex()])
    finally:
        bus.shutdown()
    with open(args.out, "w") as f:
        json.dump(heard, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
