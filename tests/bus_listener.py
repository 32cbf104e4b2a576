"""Record every frame on a bus for a while: ``python tests/bus_listener.py BUS SECONDS OUT.json``.

A passive third node (python-can directly); writes ``[[timestamp, id, data_hex], ...]`` when SECONDS
have passed or when it is sent SIGTERM, whichever is first.

``python tests/bus_listener.py BUS SECONDS --until-EVENT`` instead waits for one event and exits 0
when it comes, 1 if SECONDS pass first:

* ``--until-ticking``: a drive answers a cyclic command with its torque on (an encoder frame, state
  ENABLED): the run is under way;
* ``--until-heartbeat``: a drive's heartbeat: the drive is up and listening;
* ``--until-two-drives``: heartbeats of one drive node whose counters do not follow one another
  (each drive counts its own from 0): two processes answer for that node;
* ``--until-quiet``: no drive has answered a command (an encoder frame) for a second: a drive that
  fell behind on a loaded host has worked off the commands queued for it.

A test that provokes a fault mid-run waits for one of these, not for a fixed sleep that a loaded host
can outlast before the process it waits for has even started.
"""

from __future__ import annotations

import json
import signal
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
    if sys.argv[3].startswith("--until-"):
        try:
            return 0 if _until(sys.argv[3], bus, end) else 1
        finally:
            bus.shutdown()
    out = []
    stopped = []
    signal.signal(signal.SIGTERM, lambda *_: stopped.append(True))
    try:
        while time.monotonic() < end and not stopped:
            msg = bus.recv(0.05)
            if msg is not None:
                out.append([time.time(), msg.arbitration_id, bytes(msg.data).hex()])
    finally:
        bus.shutdown()
    with open(sys.argv[3], "w") as f:
        json.dump(out, f)
    return 0


def _until(event: str, bus: can.BusABC, end: float) -> bool:
    from tdc_hil.wire.frames import Codec, DriveState, Encoder, Heartbeat, NodeKind

    if event not in ("--until-ticking", "--until-heartbeat", "--until-two-drives", "--until-quiet"):
        raise SystemExit(f"bus_listener: unknown {event}")
    codec = Codec()
    last_counter: dict[int, int] = {}
    answered = time.monotonic()
    while time.monotonic() < end:
        msg = bus.recv(0.05)
        if event == "--until-quiet" and time.monotonic() - answered >= 1.0:
            return True
        if msg is None:
            continue
        try:
            value = codec.decode(msg.arbitration_id, bytes(msg.data))
        except Exception:  # noqa: BLE001 - a listener hears frames of every kind
            continue
        if event == "--until-quiet":
            if isinstance(value, Encoder):
                answered = time.monotonic()
        elif event == "--until-ticking":
            if isinstance(value, Encoder) and value.state == DriveState.ENABLED:
                return True
        elif isinstance(value, Heartbeat) and value.kind == NodeKind.DRIVE:
            if event == "--until-heartbeat":
                return True
            before = last_counter.get(value.node)
            if before is not None and value.counter != (before + 1) & 0xFF:
                return True
            last_counter[value.node] = value.counter
    return False

if __name__ == "__main__":
    sys.exit(main())
