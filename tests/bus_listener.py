"""Record every frame on a bus for a while: ``python tests/bus_listener.py BUS SECONDS OUT.json``.

A passive third node (python-can directly); writes ``[[timestamp, id, data_hex], ...]``.

``python tests/bus_listener.py BUS SECONDS --until-ticking`` instead waits until it hears a drive
answer a cyclic command with its torque on (an encoder frame, state ENABLED): exit 0 then, 1 if
SECONDS pass first. A test that provokes a fault mid-run waits for this, not for a fixed sleep that a
loaded host can outlast before the run has even started.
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
    if sys.argv[3] == "--until-ticking":
        try:
            return 0 if _until_ticking(bus, end) else 1
        finally:
            bus.shutdown()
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


def _until_ticking(bus: can.BusABC, end: float) -> bool:
    from tdc_hil.wire.frames import Codec, DriveState, Encoder

    codec = Codec()
    while time.monotonic() < end:
        msg = bus.recv(0.05)
        if msg is None:
            continue
        try:
            value = codec.decode(msg.arbitration_id, bytes(msg.data))
        except Exception:  # noqa: BLE001 - a listener hears frames of every kind
            continue
        if isinstance(value, Encoder) and value.state == DriveState.ENABLED:
            return True
    return False


if __name__ == "__main__":
    sys.exit(main())
