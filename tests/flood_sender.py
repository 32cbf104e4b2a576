"""Random frames on every id, the bench's own included: random lengths and payloads, seeded.

    python tests/flood_sender.py BUS SECONDS [RATE_PER_S] [SEED]

About 8000 frames a second is what a 1 Mbit/s classic bus carries at its full rate. It talks
python-can directly (it must be able to send anything).
"""

from __future__ import annotations

import random
import sys
import time

import can

from tdc_hil.host.netns import namespace_is_isolated
from tdc_hil.wire.ports import parse_bus_spec


def main() -> int:
    spec = parse_bus_spec(sys.argv[1])
    seconds = float(sys.argv[2])
    rate = float(sys.argv[3]) if len(sys.argv) > 3 else 8000.0
    rng = random.Random(int(sys.argv[4]) if len(sys.argv) > 4 else 1)
    if spec.interface == "udp_multicast" and not namespace_is_isolated():
        print("flood_sender: refusing multicast outside a private namespace", file=sys.stderr)
        return 2
    bus = can.Bus(interface=spec.interface, channel=spec.channel)
    sent = 0
    period = 1.0 / rate
    end = time.monotonic() + seconds
    nxt = time.monotonic()
    try:
        while time.monotonic() < end:
            msg = can.Message(arbitration_id=rng.randrange(0x800), is_extended_id=False,
                              data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))))
            bus.send(msg)
            sent += 1
            while bus.recv(0.0) is not None:   # keep our receive queue empty
                pass
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        bus.shutdown()
    print(f"flood_sender: sent {sent} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
