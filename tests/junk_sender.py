"""A third node that misbehaves: floods the bus with junk and re-sends copies of what it hears.

    python tests/junk_sender.py BUS SECONDS [RATE_PER_S] [SEED] [--ready FILE]

``--ready FILE``: FILE is created once the bus is open (and the sender listening), so that a run
started after it appears is heard from its first frame (a fixed sleep is outlasted by a loaded
host's start-up of this process).

Everything it sends is invalid or stale for the bench (bad dlc, unknown ids, other nodes, bad crc,
extended and remote frames, duplicates of frames already delivered), so a run with it must give
exactly the result of a run without it. It talks python-can directly because it must be able to
send what tdc-hil's own port never sends (extended and remote frames).
"""

from __future__ import annotations

import random
import sys
import time

import can

from tdc_hil.host.netns import namespace_is_isolated
from tdc_hil.wire.frames import Codec
from tdc_hil.wire.ports import parse_bus_spec


def main() -> int:
    args = sys.argv[1:]
    ready = None
    if "--ready" in args:
        at = args.index("--ready")
        ready = args[at + 1]
        del args[at:at + 2]
    spec = parse_bus_spec(args[0])
    seconds = float(args[1])
    rate = float(args[2]) if len(args) > 2 else 8000.0
    rng = random.Random(int(args[3]) if len(args) > 3 else 7)
    if spec.interface == "udp_multicast" and not namespace_is_isolated():
        print("junk_sender: refusing multicast outside a private namespace", file=sys.stderr)
        return 2
    bus = can.Bus(interface=spec.interface, channel=spec.channel)
    if ready is not None:
        open(ready, "w").close()
    codec = Codec()
    heard: list[can.Message] = []
    sent = 0
    end = time.monotonic() + seconds
    period = 1.0 / rate
    nxt = time.monotonic()
    try:
        while time.monotonic() < end:
            msg = bus.recv(0.0)
            while msg is not None:
                if msg.arbitration_id in (0x181, 0x201) and len(heard) < 64:
                    try:  # keep genuine frames of the bench (not our own junk echoed back)
                        codec.decode(msg.arbitration_id, bytes(msg.data))
                        heard.append(msg)
                    except Exception:  # noqa: BLE001 - junk is expected here
                        pass
                msg = bus.recv(0.0)
            kind = rng.randrange(9)
            if kind == 0:    # an id outside the map
                out = can.Message(arbitration_id=rng.choice((0x123, 0x7F0, 0x555, 0x000)), is_extended_id=False,
                                  data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))))
            elif kind == 1:  # our ids with a wrong dlc
                out = can.Message(arbitration_id=rng.choice((0x181, 0x201, 0x290, 0x081, 0x701)), is_extended_id=False,
                                  data=bytes(rng.randrange(256) for _ in range(rng.choice((0, 1, 5, 7)))))
            elif kind == 2:  # valid frames of other nodes
                fid, data = rng.choice((codec.torque_command(3, rng.randrange(65536), 50.0, 1),
                                        codec.encoder(5, rng.randrange(65536), 12345, 1),
                                        codec.ft_force(17, 1, 100.0, 100.0, 0.0),
                                        codec.heartbeat(9, 1, 1, 0, 0)))
                out = can.Message(arbitration_id=fid, data=data, is_extended_id=False)
            elif kind == 3:  # node 1's command and encoder with a broken crc
                fid, data = rng.choice((codec.torque_command(1, rng.randrange(65536), 200.0, 1),
                                        codec.encoder(1, rng.randrange(65536), 10**6, 1)))
                out = can.Message(arbitration_id=fid, data=data[:7] + bytes([data[7] ^ 0x5A]), is_extended_id=False)
            elif kind == 4:  # extended ids that alias ours in their low bits
                out = can.Message(arbitration_id=0x181 | (rng.randrange(1, 1 << 18) << 11), is_extended_id=True,
                                  data=bytes(8))
            elif kind == 5:  # remote frames for our ids
                out = can.Message(arbitration_id=0x181, is_remote_frame=True, is_extended_id=False, dlc=8)
            elif heard:      # duplicates of frames already delivered (stale or duplicate seqs)
                old = rng.choice(heard)
                out = can.Message(arbitration_id=old.arbitration_id, data=bytes(old.data), is_extended_id=False)
            else:
                continue
            bus.send(out)
            sent += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        bus.shutdown()
    encoders = sum(1 for m in heard if m.arbitration_id == 0x181)
    print(f"junk_sender: sent {sent} frames; kept {len(heard)} of the bench's to resend ({encoders} encoders)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
