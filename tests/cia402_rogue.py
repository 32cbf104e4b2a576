"""A third node that misbehaves on a CANopen bus: ``python tests/cia402_rogue.py BUS SECONDS [RATE] [SEED]``.

It sends what the cia402 profile must count and never apply (tests/test_cia402_hil.py): PDOs of our
nodes with a length other than their mapping's (malformed and short: TPDOs to the controller, RPDO1
to the drive), SYNCs of a second producer (no counter, counter 0, a counter above 240, too long:
none of which follows the master's counter 1-240), and well-formed PDOs of nodes that are not ours.
It never sends NMT, SDO or a PDO of the right length on our ids: those a CANopen node cannot tell
from its master's, on any bus.
"""

from __future__ import annotations

import random
import sys
import time

import can

from tdc_hil.host.netns import namespace_is_isolated
from tdc_hil.wire.ports import parse_bus_spec

MAPPED = {0x181: 6, 0x281: 8, 0x190: 6, 0x290: 6, 0x201: 6}   # our PDOs and the lengths they must have
OTHERS = (0x182, 0x185, 0x18F, 0x282, 0x203, 0x303, 0x195, 0x295, 0x391)


def main() -> int:
    spec = parse_bus_spec(sys.argv[1])
    seconds = float(sys.argv[2])
    rate = float(sys.argv[3]) if len(sys.argv) > 3 else 3000.0
    rng = random.Random(int(sys.argv[4]) if len(sys.argv) > 4 else 11)
    if spec.interface == "udp_multicast" and not namespace_is_isolated():
        print("cia402_rogue: refusing multicast outside a private namespace", file=sys.stderr)
        return 2
    bus = can.Bus(interface=spec.interface, channel=spec.channel)
    sent = {"malformed": 0, "sync": 0, "other": 0}
    end = time.monotonic() + seconds
    nxt = time.monotonic()
    try:
        while time.monotonic() < end:
            while bus.recv(0.0) is not None:       # read what the bench sends, to keep our queue empty
                pass
            kind = rng.randrange(3)
            if kind == 0:
                fid, want = rng.choice(list(MAPPED.items()))
                n = rng.choice([k for k in range(9) if k != want])
                data, what = bytes(rng.randrange(256) for _ in range(n)), "malformed"
            elif kind == 1:
                fid, what = 0x080, "sync"
                data = rng.choice((b"", b"\x00", bytes((rng.randrange(241, 256),)), bytes(rng.randrange(2, 9))))
            else:
                fid, what = rng.choice(OTHERS), "other"
                data = bytes(rng.randrange(256) for _ in range(rng.choice((6, 8))))
            bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            sent[what] += 1
            nxt += 1.0 / rate
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        bus.shutdown()
    print(f"cia402_rogue: sent {sent}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
