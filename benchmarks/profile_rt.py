"""Where a realtime run's controller spends its time: ``python -m benchmarks.profile_rt [--seconds 8]``.

Runs ``tdc-hil run --mode realtime`` over udp_multicast (in a private namespace) under py-spy
(``pip install -e '.[profile]'``), sampling idle time too, and prints the share of samples per
innermost frame: waiting for the deadline (sleep, spin), waiting for the reply (select), and the
loop's own work. A loop that is idle most of the time but still late is late because the machine
wakes it late, not because of its work; the C floor in ``python -m benchmarks`` says by how much.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.profile_rt", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--controller", default="tdcivf")
    args = ap.parse_args(argv)
    spy = shutil.which("py-spy", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    if spy is None:
        print("py-spy is not installed: pip install -e '.[profile]'", file=sys.stderr)
        return 2
    from tdc_hil.host.netns import isolated_command

    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "profile.txt")
        cmd = [spy, "record", "--idle", "-r", "500", "-f", "raw", "-o", raw, "--", sys.executable, "-m", "tdc_hil",
               "run", "-c", args.controller, "--bus", "udp_multicast:239.74.163.2", "--mode", "realtime", "--no-log",
               "--set", f"experiment.duration={args.seconds}", "--set", "drive.watchdog_periods=1000",
               "--set", "runtime.max_missed_replies=100000"]
        proc = subprocess.run(isolated_command(cmd), cwd=ROOT, capture_output=True, text=True)
        if proc.returncode != 0 or not os.path.exists(raw):
            print(proc.stderr[-2000:], file=sys.stderr)
            return 1
        leaf: Counter[str] = Counter()
        total = 0
        for line in Path(raw).read_text().splitlines():
            stack, _, samples = line.rpartition(" ")
            if not samples.isdigit():
                continue
            leaf[stack.split(";")[-1]] += int(samples)
            total += int(samples)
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
    print(f"{total} samples at 500 Hz of the controller process over a {args.seconds:g} s realtime run:")
    for name, count in buckets.most_common():
        print(f"  {100 * count / total:5.1f} %  {name}")
    print("innermost frames:")
    for frame, count in leaf.most_common(8):
        print(f"  {100 * count / total:5.1f} %  {frame}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
