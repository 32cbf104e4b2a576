"""Replay that keeps time: ``python -m benchmarks.replay_timing [--seconds 10] [--json FILE]``.

In one sitting, on udp_multicast inside a private network namespace:

1. a realtime run (TDCIVF, the section 4 experiment, the timing runs' widened trips) writes its MCAP;
2. ``tdc-hil export LOG -f blf`` writes the same frames as a BLF file;
3. a third process (:mod:`benchmarks.capture`, python-can with the kernel's receive timestamps)
   records what ``tdc-hil replay LOG --direction both`` puts on a bus of its own (at SCHED_FIFO, the
   default, and with ``--realtime-priority 0``), then what python-can's ``can.player`` puts there
   from the BLF.

For each replayer: every captured frame is matched to its recorded frame (same id and payload, in
order), and its offset from the first frame compared with the recorded one: ``|error|`` p50, p99 and
max in µs, from the first frame (``from_first``) and about the median error (``about_median``: a
constant delay taken out), and how many frames were sent and heard. The issue's target is every
frame within 100 µs (p99) of its recorded offset on a quiet machine; this machine is shared, so
``load_avg_at_start`` says how quiet it was.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from bisect import bisect_left
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.__main__ import TIMING_RUN_LIMITS, log, machine

ROOT = Path(__file__).resolve().parent.parent
S4 = ROOT / "configs" / "experiments" / "paper_s4.yaml"
RUN_BUS = "udp_multicast:239.74.163.6"
REPLAY_BUS = "udp_multicast:239.74.163.7"


def recorded_frames(mcap: str) -> list[tuple[float, int, bytes]]:
    """What ``replay --direction both`` sends: the log's classic data frames, by time (offset s, id, data)."""
    from tdc_hil.logs.reader import read_log

    frames = sorted((f for f in read_log(mcap, frames=True).frames
                     if not (f["is_extended"] or f["is_rtr"] or f["is_error"])), key=lambda f: f["ts_ns"])
    t0 = frames[0]["ts_ns"]
    return [((f["ts_ns"] - t0) / 1e9, int(f["id"]), bytes(f["data"])) for f in frames]


def errors(recorded: list[tuple[float, int, bytes]], captured: list[list[Any]]) -> dict[str, Any]:
    """Each captured frame against the recorded frame it is: the first one after the last matched with
    its id and payload (the seq in every cyclic frame makes them unique; a capture that lost a burst
    of frames goes on matching after it)."""
    where: dict[tuple[int, bytes], list[int]] = {}
    for j, (_, fid, data) in enumerate(recorded):
        where.setdefault((fid, data), []).append(j)
    pairs: list[tuple[float, float]] = []
    i = 0
    for ts, fid, data_hex in captured:
        candidates = where.get((fid, bytes.fromhex(data_hex)), [])
        k = bisect_left(candidates, i)
        if k < len(candidates):
            j = candidates[k]
            pairs.append((float(ts), recorded[j][0]))
            i = j + 1
    if len(pairs) < 2:
        return {"matched": len(pairs)}
    cap = np.array([p[0] for p in pairs])
    rec = np.array([p[1] for p in pairs])
    raw = (cap - cap[0]) - rec

    def pct(e: np.ndarray) -> dict[str, float]:
        a = np.abs(e) * 1e6
        return {"p50": round(float(np.percentile(a, 50)), 1), "p99": round(float(np.percentile(a, 99)), 1),
                "max": round(float(a.max()), 1)}

    return {"matched": len(pairs), "unmatched": len(captured) - len(pairs), "from_first_us": pct(raw), "about_median_us": pct(raw - np.median(raw)),
            "within_100us_pct": round(100.0 * float(np.mean(np.abs(raw - np.median(raw)) <= 100e-6)), 2)}


def capture_while(sender: list[str], seconds: float, out: Path) -> dict[str, Any]:
    """Run ``sender`` while :mod:`benchmarks.capture` records REPLAY_BUS; the capture and the sender's output."""
    cap = subprocess.Popen([sys.executable, "-m", "benchmarks.capture", REPLAY_BUS, str(seconds + 30), str(out),
                            "--idle", "1.5"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert cap.stdout is not None
    cap.stdout.readline()          # its bus is open
    started = time.monotonic()
    proc = subprocess.run(sender, cwd=ROOT, capture_output=True, text=True, timeout=seconds * 3 + 120)
    wall = time.monotonic() - started
    cap.wait(timeout=seconds + 60)
    result: dict[str, Any] = {"exit": proc.returncode, "wall_s": round(wall, 2), "captured": json.loads(out.read_text())}
    if proc.returncode != 0:
        result["error"] = (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
    result["stdout"] = proc.stdout
    return result


def measure(seconds: float, tmp: str) -> dict[str, Any]:
    result: dict[str, Any] = {"machine": machine(), "seconds": seconds}
    log(f"replay timing: a {seconds:g} s realtime run")
    run = subprocess.run([sys.executable, "-m", "tdc_hil", "run", "-e", str(S4), "-c", "tdcivf", "--bus", RUN_BUS,
                          "--mode", "realtime", "--set", f"experiment.duration={seconds}", *TIMING_RUN_LIMITS,
                          "--out", tmp, "--json"], cwd=ROOT, capture_output=True, text=True, timeout=seconds * 3 + 120)
    if run.returncode != 0:
        return {**result, "error": run.stderr.strip().splitlines()[-1]}
    mcap = json.loads(run.stdout)["runs"][0]["mcap"]
    blf = str(Path(tmp) / "run.blf")
    subprocess.run([sys.executable, "-m", "tdc_hil", "export", mcap, "-f", "blf", "-o", blf], cwd=ROOT, check=True,
                   capture_output=True)
    recorded = recorded_frames(mcap)
    result["recorded_frames"] = len(recorded)
    interface, channel = REPLAY_BUS.split(":", 1)
    senders = {
        "tdc_hil_replay": [sys.executable, "-m", "tdc_hil", "replay", mcap, "--bus", REPLAY_BUS, "--direction", "both",
                           "--json"],
        "tdc_hil_replay_no_fifo": [sys.executable, "-m", "tdc_hil", "replay", mcap, "--bus", REPLAY_BUS, "--direction",
                                   "both", "--realtime-priority", "0", "--json"],
        "can_player": [sys.executable, "-m", "can.player", "-i", interface, "-c", channel, blf],
    }
    for name, cmd in senders.items():
        log(f"replay timing: {name}")
        got = capture_while(cmd, seconds, Path(tmp) / f"{name}.json")
        entry: dict[str, Any] = {"captured": len(got["captured"]), "wall_s": got["wall_s"]}
        if "error" in got:
            entry["error"] = got["error"]
        else:
            entry.update(errors(recorded, got["captured"]))
            if name.startswith("tdc_hil_replay"):
                entry["own_lateness_us"] = json.loads(got["stdout"])["lateness_us"]
        result[name] = entry
    return result


def render(r: dict[str, Any]) -> str:
    if "error" in r:
        return f"replay timing: {r['error']}"
    rows = [f"{r['recorded_frames']} recorded frames of a {r['seconds']:g} s realtime run; |offset error| in us",
            "replayer                heard  from first p50/p99/max    about median p50/p99/max  within 100 us"]
    for name in ("tdc_hil_replay", "tdc_hil_replay_no_fifo", "can_player"):
        e = r[name]
        if "error" in e or "from_first_us" not in e:
            rows.append(f"{name:<22}  {e.get('error', 'nothing matched')}")
            continue
        a, b = e["from_first_us"], e["about_median_us"]
        rows.append(f"{name:<22}  {e['matched']:>5}  {a['p50']:>8}/{a['p99']:>8}/{a['max']:<8}  "
                    f"{b['p50']:>8}/{b['p99']:>8}/{b['max']:<8}  {e['within_100us_pct']:>6} %")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.replay_timing", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the recorded run")
    ap.add_argument("--json", help="write the full result here")
    args = ap.parse_args(argv)
    from tdc_hil.host.netns import isolated_command, namespace_is_isolated

    if not namespace_is_isolated():   # multicast never leaves a private namespace
        return subprocess.call(isolated_command([sys.executable, "-m", "benchmarks.replay_timing",
                                                 *(argv if argv is not None else sys.argv[1:])]), cwd=ROOT)
    with tempfile.TemporaryDirectory(prefix="tdc-hil-replay-") as tmp:
        result = measure(args.seconds, tmp)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        log(f"wrote {args.json}")
    print(render(result))
    return 0 if "error" not in result else 1


if __name__ == "__main__":
    sys.exit(main())
