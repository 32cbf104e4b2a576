"""Run TDCIVF on a CAN bus against a spawned simulated drive process, then open the log: the frames
as python-can Messages, decoded with the project's DBC by cantools, and the run's timing.

    python examples/bus_log.py --bus vcan0                      # SocketCAN (Linux, vcan or a real can0)
    python examples/bus_log.py --bus udp_multicast:239.74.163.9 # where there is no CAN (a private netns!)
"""

import argparse
import collections
from pathlib import Path

import cantools

import tdc_hil

CONFIGS = Path(__file__).resolve().parent.parent / "configs"     # the repository's

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--bus", default="vcan0", help="bus spec: vcan0, INTERFACE:CHANNEL")
parser.add_argument("--out", default="logs", help="directory for the MCAP log")
parser.add_argument("--duration", type=float, default=2.0, help="seconds of the trajectory")
parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
args = parser.parse_args()

result = tdc_hil.run(None, "tdcivf", bus=args.bus, out=args.out,
                     overrides=[f"experiment.duration={args.duration}", *args.set]).raise_for_fault()["tdcivf"]
log = tdc_hil.open_log(result.mcap)
print(log)
print(f"rtt p50 {result.timing.rtt_us.p50} us, p99 {result.timing.rtt_us.p99} us; "
      f"bus load {result.bus_load.measured_pct} %; lost replies {result.timing.lost_replies}")

db = cantools.database.load_file(CONFIGS / "tdc_hil.dbc")         # the frame map, as CAN tools read it
counts: collections.Counter[str] = collections.Counter()
messages = log.messages()
for msg in messages:
    counts[db.get_message_by_frame_id(msg.arbitration_id).name] += 1
first = next(m for m in messages if not m.is_rx)
print(f"{len(messages)} frames on {first.channel}: " + ", ".join(f"{n} {c}" for n, c in sorted(counts.items())))
print("first command:", db.decode_message(first.arbitration_id, first.data))
