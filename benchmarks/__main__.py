"""``python -m benchmarks [--quick] [--json FILE]``: the bench's timing, side by side with its floors.

On each transport available (embedded; udp_multicast in a private network namespace; SocketCAN
where a vcan0 exists) it measures the floors (a bare 1 kHz deadline loop; a bare python-can echo
with the bench's frame count), the product (1 kHz realtime runs of each law with logging on and
off), lockstep throughput, CPU per tick of each process, the two drive profiles (tdc, cia402) side
by side (realtime rtt and lateness, lockstep throughput), and in-process costs (step() per law,
codec per frame, the logger's share of a tick, MCAP bytes per minute), the live view's lateness with a
connected client against none (interleaved pairs over udp_multicast) and its share of a tick, then
the ratios of product over floor and the issue's targets, met or not. Raw percentiles are all kept in the JSON so the next
run can be compared with this one. Figures, not tests: nothing here fails on a slow machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from tdc_hil.host import native

ROOT = Path(__file__).resolve().parent.parent
S4 = str(ROOT / "configs" / "experiments" / "paper_s4.yaml")
UDP = "udp_multicast:239.74.163.2"
LAWS = ("pid", "afc", "ifbic", "tdcivf")


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def machine() -> dict[str, Any]:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"host": socket.gethostname(), "cores": os.cpu_count(), "cpu": model, "kernel": platform.release(),
            "python": platform.python_version(), "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "load_avg_at_start": os.getloadavg(), "hot_path": native.status().describe()}


def run_cli(args: list[str], timeout: float = 900) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "tdc_hil", *args, "--json"], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}"}
    run: dict[str, Any] = json.loads(proc.stdout)["runs"][0]
    notes = [ln for ln in proc.stderr.splitlines() if "note:" in ln]
    if notes:
        run["notes"] = notes
    return run


# The realtime runs measure timing, and this host stalls a vCPU for up to ~250 ms. A stall hands a law a
# position that moved for many periods as if it moved for one (the drive holds the last torque in
# the meantime), and AFC's unbounded adaptation can then run the arm away: with the drive's trips at
# their defaults, two full runs each lost an AFC run to POSITION_LIMIT. The trips are the bench's
# safety, tested in tests/test_faults.py and tests/test_drive.py; here they would end the run whose
# timing is being measured, so the timing runs widen them (and the watchdog and the lost-reply limit).
TIMING_RUN_LIMITS = ["--set", "drive.watchdog_periods=1000", "--set", "runtime.max_missed_replies=100000",
                     "--set", "drive.velocity_limit=1000", "--set", "drive.position_limits=[-1000, 1000]"]


def product(bus: str | None, law: str, seconds: float, logging: bool, out: str,
            profile: str = "tdc") -> dict[str, Any]:
    args = ["run", "-e", S4 if law != "ifbic" else S4.replace("paper_s4", "paper_s3"), "-c", law, "--mode", "realtime",
            "--set", f"experiment.duration={seconds}", *TIMING_RUN_LIMITS, "--out", out, "--profile", profile]
    if profile == "cia402":
        args += ["--set", "runtime.heartbeat_timeout=60"]   # a stall must not end a timing run (as the trips)
    if bus:
        args += ["--bus", bus]
    if not logging:
        args.append("--no-log")
    run = run_cli(args)
    if "error" in run:
        return run
    keep: dict[str, Any] = {k: run[k] for k in ("ticks", "timing", "bus_load_pct", "max_abs_error_rad", "frames")
                            if k in run}
    if logging and run.get("mcap"):
        size = os.path.getsize(run["mcap"])
        keep["mcap_bytes_per_minute"] = round(size / (run["ticks"] / 1000.0) * 60.0)
        os.unlink(run["mcap"])
    return keep


def logging_ab(bus: str | None, pairs: int, seconds: float, out: str) -> dict[str, Any]:
    """Logging on against off, interleaved: ``pairs`` x (on, off) realtime TDCIVF runs of ``seconds``.

    One pair of runs minutes apart compares the host's noise at two moments more than it compares
    logging (the PID pair of one full run: p99 15 ms with logging on, 43 ms off); interleaving short
    runs and taking the median of each side's p99 puts both sides under the same noise."""
    p99: dict[str, list[float]] = {"on": [], "off": []}
    for _ in range(pairs):
        for side in ("on", "off"):
            run = product(bus, "tdcivf", seconds, side == "on", out)
            if "error" in run:
                return run
            p99[side].append(run["timing"]["lateness_us"]["p99"])
    med = {side: sorted(v)[len(v) // 2] for side, v in p99.items()}
    return {"pairs": pairs, "seconds": seconds, "lateness_p99_us": p99, "median_p99_us": med,
            "ratio_on_over_off": float(f"{med['on'] / med['off']:.4g}") if med["off"] else None}


def product_live(bus: str | None, law: str, seconds: float, out: str) -> dict[str, Any]:
    """A realtime run with logging on and ``--live`` on loopback, watched by a client in its own
    process (``python -m tdc_hil.logs.live.client``, subscribed to every topic) from the first tick
    (``--live-wait``): the run's timing, the live view's account and what the client received."""
    args = ["run", "-e", S4, "-c", law, "--mode", "realtime", "--set", f"experiment.duration={seconds}",
            *TIMING_RUN_LIMITS, "--out", out, "--live", "127.0.0.1:0", "--live-wait", "60", "--json"]
    if bus:
        args += ["--bus", bus]
    proc = subprocess.Popen([sys.executable, "-m", "tdc_hil", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    url = None
    for line in proc.stderr:
        if "live view on ws://" in line:
            url = line.split("live view on ", 1)[1].split()[0]
            break
    if url is None:
        proc.wait()
        return {"error": f"no live view (exit {proc.returncode})"}
    client = subprocess.Popen([sys.executable, "-m", "tdc_hil.logs.live.client", url, "--json"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = proc.communicate(timeout=900)
    seen, _ = client.communicate(timeout=120)
    if proc.returncode != 0:
        return {"error": stderr.strip().splitlines()[-1] if stderr.strip() else f"exit {proc.returncode}"}
    doc = json.loads(stdout)
    run, live = doc["runs"][0], doc.get("live", {})
    if run.get("mcap"):
        os.unlink(run["mcap"])
    clients = live.get("clients", [])
    return {"ticks": run["ticks"], "timing": run["timing"],
            "live": {k: live.get(k) for k in ("ticks_published", "frames_published", "ticks_dropped",
                                               "frames_dropped", "sdk_outbox_full")}
            | {"client": clients[0] if clients else None},
            "client_received": json.loads(seen)["messages"] if seen.strip() else None}


def live_ab(bus: str | None, pairs: int, seconds: float, out: str) -> dict[str, Any]:
    """``--live`` with a connected client against no live view, interleaved as :func:`logging_ab`:
    ``pairs`` x (live, off) realtime TDCIVF runs of ``seconds``, logging on in both."""
    p99: dict[str, list[float]] = {"live": [], "off": []}
    accounts = []
    for _ in range(pairs):
        run = product_live(bus, "tdcivf", seconds, out)
        if "error" in run:
            return run
        p99["live"].append(run["timing"]["lateness_us"]["p99"])
        accounts.append({"ticks": run["ticks"], **run["live"], "client_received": run["client_received"]})
        run = product(bus, "tdcivf", seconds, True, out)
        if "error" in run:
            return run
        p99["off"].append(run["timing"]["lateness_us"]["p99"])
    med = {side: sorted(v)[len(v) // 2] for side, v in p99.items()}
    return {"pairs": pairs, "seconds": seconds, "lateness_p99_us": p99, "median_p99_us": med,
            "ratio_live_over_off": float(f"{med['live'] / med['off']:.4g}") if med["off"] else None,
            "live_runs": accounts}


def lockstep_run(bus: str | None, seconds: float, profile: str = "tdc") -> dict[str, Any]:
    """One lockstep TDCIVF run: ticks per second, CPU per tick, rtt, load, its error."""
    # the trips widened as in the timing runs: a host stall of 0.7 s (seen here) would trip the lockstep
    # watchdog (0.5 s) and end the run whose throughput is measured; nothing else changes in lockstep
    args = ["run", "-e", S4, "-c", "tdcivf", "--mode", "lockstep", "--no-log", "--set", f"experiment.duration={seconds}",
            "--profile", profile, *TIMING_RUN_LIMITS, "--set", "runtime.heartbeat_timeout=60",
            "--set", "runtime.lockstep_timeout=5"]     # and a stalled reply is late, not lost: the run is the same
    if bus:
        args += ["--bus", bus]
    run = run_cli(args)
    if "error" in run:
        return run
    t = run["timing"]
    return {"ticks": run["ticks"], "ticks_per_s": t["rate_hz"], "realtime_factor": t["realtime_factor"],
            "rtt_us": t["rtt_us"], "cpu_us_per_tick": t.get("cpu_us_per_tick"),
            "bus_load_pct": run.get("bus_load_pct"), "max_abs_error_rad": run.get("max_abs_error_rad")}


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The median run by ticks per second, with every run kept in ``runs`` (or the first error)."""
    for run in runs:
        if "error" in run:
            return run
    median = sorted(runs, key=lambda r: r["ticks_per_s"])[len(runs) // 2]
    return {**median, "of": f"median of {len(runs)} runs", "runs": runs}


def lockstep(bus: str | None, seconds: float, repeats: int = 3, profile: str = "tdc") -> dict[str, Any]:
    """Lockstep throughput: the median of ``repeats`` runs (a shared host's noise moves single 10 s
    runs by +-15 %: 17.0k-23.8k ticks/s in five runs in a row); every run is kept in ``runs``."""
    runs = []
    for _ in range(repeats):
        run = lockstep_run(bus, seconds, profile)
        runs.append(run)
        if "error" in run:
            break
    return median_of(runs)


def transport(name: str, bus: str | None, iface: tuple[str, str], quick: bool, tmp: str) -> dict[str, Any]:
    from benchmarks import floors

    long_s = 5.0 if quick else 60.0
    law_s = 2.0 if quick else 10.0
    out: dict[str, Any] = {"bus": bus or "embedded"}
    log(f"{name}: echo floor ({law_s:g} s)")
    out["floor_echo"] = floors.echo(iface[0], iface[1], law_s if quick else 20.0)
    out["product"] = {}
    laws = ("tdcivf",) if quick else LAWS
    for law in laws:
        seconds = long_s if law == "tdcivf" else law_s
        entry = {}
        for logging in (True, False):
            log(f"{name}: {law} realtime {seconds:g} s, logging {'on' if logging else 'off'}")
            entry["log_on" if logging else "log_off"] = product(bus, law, seconds, logging, tmp)
        out["product"][law] = entry
    if bus == UDP:
        pairs, secs = (1, 2.0) if quick else (5, 5.0)
        log(f"{name}: logging on/off, {pairs} interleaved pairs of {secs:g} s")
        out["logging_ab"] = logging_ab(bus, pairs, secs, tmp)
        import importlib.util

        if importlib.util.find_spec("foxglove") is not None:
            log(f"{name}: live view with a client on/off, {pairs} interleaved pairs of {secs:g} s")
            out["live_ab"] = live_ab(bus, pairs, secs, tmp)
        else:
            out["live_ab"] = {"available": False, "reason": "foxglove-sdk is not installed (the live extra)"}
    log(f"{name}: lockstep throughput")
    out["lockstep"] = lockstep(bus, 2.0 if quick else 10.0)
    return out


PROFILES = ("tdc", "cia402")


def compare_profiles(name: str, bus: str | None, quick: bool, tmp: str) -> dict[str, Any]:
    """The two drive profiles side by side on one transport: a realtime TDCIVF run each (logging off:
    rtt, lateness, CPU per tick, bus load) and lockstep throughput, the median of three runs (one of
    1 s in --quick), the profiles' runs interleaved so that both stand under the same noise of a shared host.
    The lockstep errors must be equal (the cia402 profile loses no resolution)."""
    seconds = 1.0 if quick else 10.0
    repeats = 1 if quick else 3
    out: dict[str, Any] = {"seconds": seconds, "interleaved": True}
    realtime = {}
    for profile in PROFILES:
        log(f"{name}: profile {profile}: realtime {seconds:g} s")
        realtime[profile] = product(bus, "tdcivf", seconds, False, tmp, profile)
    runs: dict[str, list[dict[str, Any]]] = {p: [] for p in PROFILES}
    for i in range(repeats):
        for profile in PROFILES:
            log(f"{name}: profile {profile}: lockstep {seconds:g} s ({i + 1} of {repeats})")
            runs[profile].append(lockstep_run(bus, seconds, profile))
    for profile in PROFILES:
        out[profile] = {"realtime": realtime[profile], "lockstep": median_of(runs[profile])}
    errors = [out[p]["lockstep"].get("max_abs_error_rad") for p in PROFILES]
    out["lockstep_errors_equal"] = None if None in errors else errors[0] == errors[1]
    return out


def ratios(t: dict[str, Any], floor_loop: dict[str, Any]) -> dict[str, Any]:
    prod = t["product"].get("tdcivf", {}).get("log_on", {})
    timing = prod.get("timing")
    echo = t["floor_echo"]
    if not timing:
        return {}

    def ratio(a: float | None, b: float | None) -> float | None:
        return None if a is None or not b else round(a / b, 3)

    return {
        "lateness_p99_over_loop_floor": ratio(timing["lateness_us"]["p99"], floor_loop["lateness_us"]["p99"]),
        "lateness_p99_over_echo_floor": ratio(timing["lateness_us"]["p99"], echo["lateness_us"]["p99"]),
        "rtt_p50_over_echo_floor": ratio(timing["rtt_us"]["p50"], echo["rtt_us"]["p50"]),
        "rtt_p99_over_echo_floor": ratio(timing["rtt_us"]["p99"], echo["rtt_us"]["p99"]),
    }


def targets(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The performance issue's targets (udp_multicast, 60 s, logging on), each with its measured value."""
    rows: list[dict[str, Any]] = []

    def add(name: str, value: float | None, limit: float, smaller_is_better: bool = True) -> None:
        met = None if value is None else (value <= limit if smaller_is_better else value >= limit)
        rows.append({"target": name, "limit": limit, "value": value, "met": met})

    udp = result["transports"].get("udp_multicast", {})
    prod = udp.get("product", {}).get("tdcivf", {})
    on, off = prod.get("log_on", {}).get("timing"), prod.get("log_off", {}).get("timing")
    if on:
        add("udp lateness p99 <= 50 us", on["lateness_us"]["p99"], 50.0)
        add("udp lateness max <= 1000 us", on["lateness_us"]["max"], 1000.0)
        add("udp lost replies == 0", on["lost_replies"], 0)
        r = udp.get("ratios", {})
        add("udp rtt p50 <= 1.5x echo floor", r.get("rtt_p50_over_echo_floor"), 1.5)
        add("udp rtt p99 <= 1.5x echo floor", r.get("rtt_p99_over_echo_floor"), 1.5)
    ab = udp.get("logging_ab", {})
    if ab.get("ratio_on_over_off") is not None:
        add(f"logging on/off lateness p99 <= 1.1 (median of {ab['pairs']} interleaved pairs)",
            ab["ratio_on_over_off"], 1.1)
    elif on and off and off["lateness_us"]["p99"]:
        add("logging on/off lateness p99 <= 1.1", round(on["lateness_us"]["p99"] / off["lateness_us"]["p99"], 3), 1.1)
    emb = result["transports"].get("embedded", {}).get("lockstep", {})
    add("lockstep embedded >= 20x real time", emb.get("realtime_factor"), 20.0, smaller_is_better=False)
    # issue 17, item 5: the one-axis tick at 50x (the compiled hot path; machine.hot_path says which ran)
    add("lockstep embedded, one axis, >= 50x real time", emb.get("realtime_factor"), 50.0, smaller_is_better=False)
    add("lockstep udp >= 5x real time", udp.get("lockstep", {}).get("realtime_factor"), 5.0, smaller_is_better=False)
    steps = result["micro"]["step_us"]
    add("every law's step() <= 20 us", max(v["best"] for v in steps.values()), 20.0)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (1.5-2 minutes on a 2-core host: most of it start-up)")
    ap.add_argument("--json", help="write the full result here")
    ap.add_argument("--skip", action="append", default=[], choices=("embedded", "udp_multicast", "socketcan"))
    ap.add_argument("--only", choices=("profiles",),
                    help="profiles: only the two drive profiles side by side on each transport (4 min; --quick 1)")
    args = ap.parse_args(argv)

    from tdc_hil.host.netns import isolated_command, namespace_is_isolated

    if "udp_multicast" not in args.skip and not namespace_is_isolated():
        # multicast never leaves a private namespace: re-run this very command inside one
        cmd = isolated_command([sys.executable, "-m", "benchmarks", *(argv if argv is not None else sys.argv[1:])])
        return subprocess.call(cmd, cwd=ROOT)

    if args.only == "profiles":
        return _profiles_only(args)

    from benchmarks import floors, micro

    started = time.time()
    result: dict[str, Any] = {"machine": machine(), "quick": args.quick, "transports": {}}
    log("floor: bare deadline loop")
    result["floor_deadline_loop"] = floors.deadline_loop(5.0 if args.quick else 30.0)
    log("floor: the same loop in C")
    result["floor_c_deadline_loop"] = floors.c_deadline_loop(5.0 if args.quick else 30.0)
    n = 2000 if args.quick else 20000
    log("micro: step(), plant, codec, logging")
    result["micro"] = {"step_us": micro.law_steps(S4, n), "plant_advance_us": micro.plant_advance(S4, n // 4),
                       "codec_us": micro.codec_costs(n), "embedded_link_us": micro.embedded_link(n),
                       "logging": micro.logging_cost(n), "live": micro.live_cost(n)}
    with tempfile.TemporaryDirectory(prefix="tdc-hil-bench-") as tmp:
        plan: list[tuple[str, str | None, tuple[str, str]]] = [("embedded", None, ("virtual", "tdc-hil-bench-echo"))]
        if "udp_multicast" not in args.skip:
            plan.append(("udp_multicast", UDP, ("udp_multicast", "239.74.163.3")))
        sc = _socketcan_available()
        if sc is None and "socketcan" not in args.skip:
            plan.append(("socketcan", "vcan0", ("socketcan", "vcan0")))
        else:
            result["transports"]["socketcan"] = {"available": False, "reason": sc or "skipped"}
        for name, bus, iface in plan:
            if name in args.skip:
                continue
            t = transport(name, bus, iface, args.quick, tmp)
            t["ratios"] = ratios(t, result["floor_deadline_loop"])
            t["profiles"] = compare_profiles(name, bus, args.quick, tmp)
            result["transports"][name] = t
    result["targets"] = targets(result)
    result["elapsed_s"] = round(time.time() - started, 1)
    text = json.dumps(result, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
        log(f"wrote {args.json}")
    print(render(result))
    return 0


def _transports(skip: list[str]) -> list[tuple[str, str | None]]:
    plan: list[tuple[str, str | None]] = [("embedded", None)]
    if "udp_multicast" not in skip:
        plan.append(("udp_multicast", UDP))
    if _socketcan_available() is None and "socketcan" not in skip:
        plan.append(("socketcan", "vcan0"))
    return [(n, b) for n, b in plan if n not in skip]


def _profiles_only(args: argparse.Namespace) -> int:
    started = time.time()
    result: dict[str, Any] = {"machine": machine(), "quick": args.quick, "only": "profiles", "transports": {}}
    with tempfile.TemporaryDirectory(prefix="tdc-hil-bench-") as tmp:
        for name, bus in _transports(args.skip):
            result["transports"][name] = {"bus": bus or "embedded",
                                          "profiles": compare_profiles(name, bus, args.quick, tmp)}
    result["elapsed_s"] = round(time.time() - started, 1)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        log(f"wrote {args.json}")
    m = result["machine"]
    print("\n".join([f"machine: {m['cpu'] or '?'}, {m['cores']} cores, Linux {m['kernel']}, Python {m['python']} "
                     f"({'quick' if args.quick else 'full'} profiles run, {result['elapsed_s']} s)", "",
                     *render_profiles(result)]))
    return 0


def render_profiles(r: dict[str, Any]) -> list[str]:
    """The drive profiles' table: realtime timing and lockstep throughput of each, per transport."""
    lines = ["| transport | profile | realtime lateness p50 / p99 / max us | rtt p50 / p99 us | lost | CPU us/tick "
             "ctl / drive | bus % | lockstep ticks/s (x real time; each run) | lockstep CPU us/tick ctl / drive |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, t in r["transports"].items():
        for profile in PROFILES:
            entry = t.get("profiles", {}).get(profile)
            if not entry:
                continue
            rt_run, ls = entry["realtime"], entry["lockstep"]
            tm = rt_run.get("timing")
            if not tm:
                lines.append(f"| {name} | {profile} | {rt_run.get('error')} | | | | | | |")
                continue
            la, rtt = tm["lateness_us"], tm["rtt_us"]
            cpu = tm.get("cpu_us_per_tick") or {}
            each = ", ".join(_fmt(x.get("ticks_per_s")) for x in ls.get("runs", []))
            lcpu = ls.get("cpu_us_per_tick") or {}
            lines.append(f"| {name} | {profile} | {_fmt(la['p50'])} / {_fmt(la['p99'])} / {_fmt(la['max'])} | "
                         f"{_fmt(rtt['p50'])} / {_fmt(rtt['p99'])} | {tm['lost_replies']} | "
                         f"{_fmt(cpu.get('controller'))} / {_fmt(cpu.get('drive'))} | {_fmt(rt_run.get('bus_load_pct'))} | "
                         f"{_fmt(ls.get('ticks_per_s'))} ({_fmt(ls.get('realtime_factor'))}; {each}) | "
                         f"{_fmt(lcpu.get('controller'))} / {_fmt(lcpu.get('drive'))} |")
    return lines


def _socketcan_available() -> str | None:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError) as exc:
        return f"no SocketCAN in this kernel ({exc})"
    try:
        s.bind(("vcan0",))
    except OSError as exc:
        return f"no vcan0 ({exc})"
    finally:
        s.close()
    return None


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.1f}" if abs(v) >= 10 else f"{v:.2f}"
    return str(v)


def render(r: dict[str, Any]) -> str:
    m = r["machine"]
    lines = [f"machine: {m['cpu'] or '?'}, {m['cores']} cores, Linux {m['kernel']}, Python {m['python']} "
             f"({'quick' if r['quick'] else 'full'} run, {r['elapsed_s']} s)", ""]
    fl = r["floor_deadline_loop"]["lateness_us"]
    lines.append(f"floor: bare 1 kHz deadline loop (Python) lateness p50/p99/max {_fmt(fl['p50'])}/{_fmt(fl['p99'])}/"
                 f"{_fmt(fl['max'])} us")
    cf = r.get("floor_c_deadline_loop", {})
    if cf.get("available"):
        c = cf["lateness_us"]
        lines.append(f"floor: the same loop in C (clock_nanosleep, SCHED_FIFO) p50/p99/max {_fmt(c['p50'])}/"
                     f"{_fmt(c['p99'])}/{_fmt(c['max'])} us")
    lines.append("")
    lines.append("| transport | run | lateness p50 / p99 / max us | rtt p50 / p99 / max us | missed | lost | "
                 "CPU us/tick ctl / drive / log |")
    lines.append("|---|---|---|---|---|---|---|")
    for name, t in r["transports"].items():
        if not t.get("floor_echo"):
            continue
        e = t["floor_echo"]
        lines.append(f"| {name} | floor: python-can echo | {_fmt(e['lateness_us']['p50'])} / {_fmt(e['lateness_us']['p99'])}"
                     f" / {_fmt(e['lateness_us']['max'])} | {_fmt(e['rtt_us']['p50'])} / {_fmt(e['rtt_us']['p99'])} / "
                     f"{_fmt(e['rtt_us']['max'])} | - | {e['lost_replies']} | - |")
        for law, entry in t["product"].items():
            for key, run in entry.items():
                tm = run.get("timing")
                if not tm:
                    lines.append(f"| {name} | {law}, {key} | {run.get('error')} | | | | |")
                    continue
                cpu = tm.get("cpu_us_per_tick") or {}
                la, rt_ = tm["lateness_us"], tm["rtt_us"]
                lines.append(f"| {name} | {law}, {key.replace('_', ' ')} | {_fmt(la['p50'])} / {_fmt(la['p99'])} / "
                             f"{_fmt(la['max'])} | {_fmt(rt_['p50'])} / {_fmt(rt_['p99'])} / {_fmt(rt_['max'])} | "
                             f"{tm['missed_deadlines']} | {tm['lost_replies']} | {_fmt(cpu.get('controller'))} / "
                             f"{_fmt(cpu.get('drive'))} / {_fmt(cpu.get('logger'))} |")
    lines.append("")
    lines.append("| transport | lockstep ticks/s (median; every run) | x real time | ratios (product/floor): lateness p99, rtt p50, rtt p99 |")
    lines.append("|---|---|---|---|")
    for name, t in r["transports"].items():
        if "lockstep" not in t:
            continue
        ls, ra = t["lockstep"], t.get("ratios", {})
        each = ", ".join(_fmt(x.get("ticks_per_s")) for x in ls.get("runs", []))
        lines.append(f"| {name} | {_fmt(ls.get('ticks_per_s'))} ({each}) | {_fmt(ls.get('realtime_factor'))} | "
                     f"{_fmt(ra.get('lateness_p99_over_echo_floor'))}, {_fmt(ra.get('rtt_p50_over_echo_floor'))}, "
                     f"{_fmt(ra.get('rtt_p99_over_echo_floor'))} |")
    lines.append("")
    lines += render_profiles(r)
    mi = r["micro"]
    lines.append("")
    lines.append("step() us (best of 5): " + ", ".join(f"{k} {_fmt(v['best'])}" for k, v in mi["step_us"].items())
                 + f"; plant advance (10 substeps) {_fmt(mi['plant_advance_us']['best'])} us")
    lines.append("codec us/frame: " + ", ".join(f"{k} {_fmt(v['best'])}" for k, v in mi["codec_us"].items())
                 + f"; embedded link send + recv {_fmt(mi['embedded_link_us']['best'])} us/frame")
    for name, t in r["transports"].items():
        ab = t.get("logging_ab")
        if ab and "median_p99_us" in ab:
            lines.append(f"logging on/off, {name}, {ab['pairs']} interleaved pairs of {ab['seconds']:g} s: lateness p99 "
                         f"on {', '.join(_fmt(x) for x in ab['lateness_p99_us']['on'])} / off "
                         f"{', '.join(_fmt(x) for x in ab['lateness_p99_us']['off'])} us; medians' ratio "
                         f"{_fmt(ab['ratio_on_over_off'])}")
    for name, t in r["transports"].items():
        ab = t.get("live_ab")
        if ab and "median_p99_us" in ab:
            got = [a.get("client_received") or {} for a in ab["live_runs"]]
            dropped = [(a.get("client") or {}).get("ticks_dropped") for a in ab["live_runs"]]
            lines.append(f"live view with a client on/off, {name}, {ab['pairs']} interleaved pairs of {ab['seconds']:g} s: "
                         f"lateness p99 live {', '.join(_fmt(x) for x in ab['lateness_p99_us']['live'])} / off "
                         f"{', '.join(_fmt(x) for x in ab['lateness_p99_us']['off'])} us; medians' ratio "
                         f"{_fmt(ab['ratio_live_over_off'])}; the client got "
                         f"{', '.join(str(g.get('/tdc_hil/tick')) for g in got)} ticks, dropped for it "
                         f"{', '.join(str(d) for d in dropped)}")
    lv = mi.get("live", {})
    if lv.get("available"):
        lines.append(f"live view: {lv['loop_us_per_tick']} us/tick in the loop, {lv['live_process_us_per_tick']} us/tick "
                     "in the live process (no client)")
    lg = mi["logging"]
    lines.append(f"logging: {lg['loop_us_per_tick']} us/tick in the loop, {lg['writer_us_per_tick']} us/tick in the "
                 f"writer process, {lg['bytes_per_tick']} bytes/tick = {lg['bytes_per_tick'] * 60000 / 1e6:.1f} MB per "
                 "minute at 1 kHz")
    lines.append("")
    lines.append("| target | limit | measured | met |")
    lines.append("|---|---|---|---|")
    for t in r["targets"]:
        lines.append(f"| {t['target']} | {t['limit']} | {_fmt(t['value'])} | "
                     f"{'-' if t['met'] is None else ('yes' if t['met'] else 'NO')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
