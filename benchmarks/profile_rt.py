"""Where a realtime run's controller spends its time: ``python -m benchmarks.profile_rt [--seconds 8]``.

Runs ``tdc-hil run --mode realtime`` over udp_multicast (in a private namespace) under py-spy
(``pip install -e '.[profile]'``), sampling idle time too, and prints the share of samples per
innermost frame: waiting for the deadline (sleep, spin), waiting for the reply (select), and the
loop's own work. A loop that is idle most of the time but still late is late because the machine
wakes it late, not because of its work; the C floor in ``python -m benchmarks`` says by how much.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from benchmarks.spy import SpyError, print_shares, record


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.profile_rt", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--controller", default="tdcivf")
    args = ap.parse_args(argv)
    from tdc_hil.host.netns import isolated_command

    command = ["run", "-c", args.controller, "--bus", "udp_multicast:239.74.163.2", "--mode", "realtime", "--no-log",
               "--set", f"experiment.duration={args.seconds}", "--set", "drive.watchdog_periods=1000",
               "--set", "runtime.max_missed_replies=100000"]
    leaf: Counter[str] = Counter()
    total = 0
    try:
        for stack, samples in record(command, 500, idle=True, wrap=isolated_command):
            leaf[stack.split(";")[-1]] += samples
            total += samples
    except SpyError as exc:
        print(exc, file=sys.stderr)
        return exc.status
    buckets: Counter[str] = Counter()
    for frame, count in leaf.items():
        if "sleep_until" in frame:
            buckets["waiting for the deadline (sleep, then spin)"] += count
        elif "recv" in frame and "udp_multicast" in frame:
            buckets["waiting for the reply (select on the socket)"] += count
        elif "importlib" in frame or "Popen" in frame or "_bootstrap" in frame:
            buckets["start-up and shut-down (imports, the drive process)"] += count
        else:
            buckets["the loop's own work (law, codec, python-can, bookkeeping)"] += count
    print_shares(f"{total} samples at 500 Hz of the controller process over a {args.seconds:g} s realtime run:",
                 buckets, total)
    print_shares("innermost frames:", leaf, total, 8)
    return 0


if __name__ == "__main__":
    sys.exit(main())
