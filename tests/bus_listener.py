"""Record every frame on a bus for a while: ``python tests/bus_listener.py BUS SECONDS OUT.json``.

A passive third node (python-can directly); writes ``[[timestamp, id, data_hex], ...]``.
"""

from __future__ import annotations

import json
import sys
import time

import can

from tdc_hil.host.netns import namespace_is_isolated
from tdc_hil.wire.ports import parse_bus_spec


def main() -> int:
    spec = parse_bus_spec(sys.argv[1])
    if spec.interface == "udp_multicast" and not namespace_is_isolated():
        print("bus_listener: refusing multicast outside a private namespace", file=sys.stderr)
        return 2
    bus = can.Bus(interface=spec.interface, channel=spec.channel)
    end = time.monotonic() + float(sys.argv[2])
    out = []
    try:
        while time.monotonic() < end:
            msg = bus.recv(0.05)
            if msg is not None:
                out.append([time.time(), msg.arbitration_id, bytes(msg.data).hex()])
    finally:
        bus.shutdown()
    with open(sys.argv[3], "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
