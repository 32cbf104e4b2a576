"""Soak: ``python -m benchmarks.soak [--minutes 10] [--bus SPEC] [--controller NAME] [--json FILE]``.

A long realtime run (default 10 minutes, logging on) that reports ticks, missed deadlines, lost
replies, the worst lateness, and the resident memory of the controller and the drive at the start
and at the end (sampled from /proc every few seconds): what a bench must show before anyone leaves
it running overnight. On a terminal the run's progress bar shows as it goes. Not part of ``make test``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.__main__ import TIMING_RUN_LIMITS
from tdc_hil.host.procfs import children, cmdline, rss_kib

ROOT = Path(__file__).resolve().parent.parent
S4 = ROOT / "configs" / "experiments" / "paper_s4.yaml"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.soak", description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--bus", default="udp_multicast:239.74.163.2")
    ap.add_argument("--controller", default="tdcivf")
    ap.add_argument("--json")
    ap.add_argument("--out", default=None, help="where the MCAP goes (default: a temporary directory)")
    args = ap.parse_args(argv)
    from tdc_hil.host.netns import isolated_command, namespace_is_isolated

    if args.bus.startswith("udp_multicast") and not namespace_is_isolated():
        return subprocess.call(isolated_command([sys.executable, "-m", "benchmarks.soak",
                                                 *(argv if argv is not None else sys.argv[1:])]), cwd=ROOT)
    import tempfile

    out_dir = args.out or tempfile.mkdtemp(prefix="tdc-hil-soak-")
    seconds = args.minutes * 60.0
    # the trips widened as in the benchmark's timing runs: a host stall of a second (seen here) makes the
    # law run the arm away, and the drive's overspeed trip would end the soak whose memory is measured
    cmd = [sys.executable, "-m", "tdc_hil", "run", "-e", str(S4), "-c", args.controller, "--bus", args.bus,
           "--mode", "realtime", "--set", f"experiment.duration={seconds}", *TIMING_RUN_LIMITS,
           "--out", out_dir, "--json"]
    # on a terminal the run shows its progress bar there (ticks, time left, worst lateness, lost replies)
    on_terminal = sys.stderr.isatty()
    if on_terminal:
        cmd.append("--progress")
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=None if on_terminal else subprocess.PIPE,
                            text=True)
    samples: list[dict[str, Any]] = []
    drive = None
    t0 = time.monotonic()
    while proc.poll() is None:
        time.sleep(5.0 if samples else 2.0)
        if drive is None:
            drive = next((c for c in children(proc.pid) if "firmware_sim" in cmdline(c)), None)
        samples.append({"t_s": round(time.monotonic() - t0, 1), "controller_kib": rss_kib(proc.pid),
                        "drive_kib": rss_kib(drive) if drive else None})
    stdout, stderr = proc.communicate()
    good = [s for s in samples if s["controller_kib"] and s["drive_kib"]]
    if proc.returncode != 0:
        if stderr:
            print(stderr, file=sys.stderr)
        if good:   # what a soak that failed safe still measured: its memory until then
            print(f"soak ended after {good[-1]['t_s']} s: RSS controller {good[0]['controller_kib']} -> "
                  f"{good[-1]['controller_kib']} KiB, drive {good[0]['drive_kib']} -> {good[-1]['drive_kib']} KiB; "
                  f"the log in {out_dir} (tdc-hil info)", file=sys.stderr)
        return proc.returncode
    run = json.loads(stdout)["runs"][0]
    t = run["timing"]
    # the log as tdc-hil info reads it back: every tick run is in the file
    info = json.loads(subprocess.run([sys.executable, "-m", "tdc_hil", "info", run["mcap"], "--json"], cwd=ROOT,
                                     capture_output=True, text=True, check=True).stdout)
    result = {
        "minutes": args.minutes, "bus": args.bus, "controller": args.controller, "ticks": run["ticks"],
        "missed_deadlines": t["missed_deadlines"], "lost_replies": t["lost_replies"],
        "late_replies": t["late_replies"], "lateness_us": t["lateness_us"], "rtt_us": t["rtt_us"],
        # ticks whose reply was not there in time (late or lost): while the controller itself was stalled
        # (late at its tick, or woken late from the wait) they are the host's, the rest the drive's or the bus's
        "missing_while_controller_stalled": t.get("lost_while_stalled"),
        "missing_otherwise": t["late_replies"] + t["lost_replies"] - (t.get("lost_while_stalled") or 0),
        "mcap_ticks": info.get("ticks"), "mcap_complete": info.get("complete"),
        "rss_kib": {"controller": {"start": good[0]["controller_kib"], "end": good[-1]["controller_kib"],
                                   "max": max(s["controller_kib"] for s in good)},
                    "drive": {"start": good[0]["drive_kib"], "end": good[-1]["drive_kib"],
                              "max": max(s["drive_kib"] for s in good)}} if good else None,
        "samples": samples, "mcap": run.get("mcap"),
    }
    text = json.dumps(result, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    r = result["rss_kib"]
    print(f"soak {args.minutes:g} min over {args.bus}: {run['ticks']} ticks, {t['missed_deadlines']} missed deadlines, "
          f"{t['lost_replies']} lost and {t['late_replies']} late replies (of the ticks without their reply, "
          f"{result['missing_while_controller_stalled']} while the controller was stalled, "
          f"{result['missing_otherwise']} otherwise), lateness max {t['lateness_us']['max']} us; MCAP {info.get('ticks')} ticks, "
          f"complete {info.get('complete')}; RSS controller "
          f"{r['controller']['start']} -> {r['controller']['end']} KiB, drive {r['drive']['start']} -> "
          f"{r['drive']['end']} KiB" if r else "no RSS samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
