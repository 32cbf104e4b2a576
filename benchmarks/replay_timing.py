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
constant delay taken out), how much later the first frame left than the rest (``first_frame_late_us``:
what ``from_first`` adds to every other frame), and how many frames were sent and heard.
``--sittings N`` replays the one recording N times with each replayer, their order rotated, so one
command shows how the host's moods move the figures. The issue's target is every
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

    median = float(np.median(raw))
    return {"matched": len(pairs), "unmatched": len(captured) - len(pairs), "from_first_us": pct(raw),
            "about_median_us": pct(raw - median),
            "within_100us_pct": round(100.0 * float(np.mean(np.abs(raw - median) <= 100e-6)), 2),
            # how much later than the frames after it the first one left, relative to the schedule: what
            # from_first_us adds to every frame (a first send is slow: python-can's first pack, the
            # kernel's first datagram to the group)
            "first_frame_late_us": round(-median * 1e6, 1)}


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


def measure(seconds: float, tmp: str, sittings: int = 1) -> dict[str, Any]:
    result: dict[str, Any] = {"machine": machine(), "seconds": seconds, "sittings": sittings}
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
    names = list(senders)
    result["by_sitting"] = []
    for sitting in range(sittings):
        # the same recording each sitting, the replayers' order rotated (each meets the host's moods alike)
        order = names[sitting % len(names):] + names[:sitting % len(names)]
        entries: dict[str, Any] = {}
        for name in order:
            log(f"replay timing: {name}" + (f" (sitting {sitting + 1} of {sittings})" if sittings > 1 else ""))
            got = capture_while(senders[name], seconds, Path(tmp) / f"{name}.json")
            entry: dict[str, Any] = {"captured": len(got["captured"]), "wall_s": got["wall_s"]}
            if "error" in got:
                entry["error"] = got["error"]
            else:
                entry.update(errors(recorded, got["captured"]))
                if name.startswith("tdc_hil_replay"):
                    report = json.loads(got["stdout"])
                    entry["own_lateness_us"] = report["lateness_us"]
                    entry["rests"] = report["rests"]     # the CPU rests it took (SCHED_FIFO, 2 ms awake)
            entries[name] = entry
        result["by_sitting"].append({name: entries[name] for name in names})
    result.update(result["by_sitting"][0])   # the first sitting's figures at the top, as before
    return result


def render(r: dict[str, Any]) -> str:
    if "error" in r:
        return f"replay timing: {r['error']}"
    rows = [f"{r['recorded_frames']} recorded frames of a {r['seconds']:g} s realtime run; |offset error| in us",
            "replayer                heard  from first p50/p99/max    about median p50/p99/max  within 100 us  "
            "first frame late  rests"]
    for k, sitting in enumerate(r.get("by_sitting") or [r]):
        if len(r.get("by_sitting") or ()) > 1:
            rows.append(f"sitting {k + 1}:")
        for name in ("tdc_hil_replay", "tdc_hil_replay_no_fifo", "can_player"):
            e = sitting[name]
            if "error" in e or "from_first_us" not in e:
                rows.append(f"{name:<22}  {e.get('error', 'nothing matched')}")
                continue
            a, b = e["from_first_us"], e["about_median_us"]
            rows.append(f"{name:<22}  {e['matched']:>5}  {a['p50']:>8}/{a['p99']:>8}/{a['max']:<8}  "
                        f"{b['p50']:>8}/{b['p99']:>8}/{b['max']:<8}  {e['within_100us_pct']:>6} %  "
                        f"{e['first_frame_late_us']:>9}  {e.get('rests', '-'):>5}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.replay_timing", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the recorded run")
    ap.add_argument("--sittings", type=int, default=1,
                    help="replay the recording this many times with each replayer (their order rotated)")
    ap.add_argument("--json", help="write the full result here")
    args = ap.parse_args(argv)
    if args.sittings < 1:
        ap.error("--sittings must be at least 1")
    from tdc_hil.host.netns import isolated_command, namespace_is_isolated

    if not namespace_is_isolated():   # multicast never leaves a private namespace
        return subprocess.call(isolated_command([sys.executable, "-m", "benchmarks.replay_timing",
                                                 *(argv if argv is not None else sys.argv[1:])]), cwd=ROOT)
    with tempfile.TemporaryDirectory(prefix="tdc-hil-replay-") as tmp:
        result = measure(args.seconds, tmp, args.sittings)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        log(f"wrote {args.json}")
    print(render(result))
    return 0 if "error" not in result else 1


if __name__ == "__main__":
    sys.exit(main())
