"""The floors the product is compared with, measured in the same run.

* ``deadline_loop``: a bare absolute-deadline loop at 1 kHz in one process (the same sleep-then-spin
  wait, scheduler settings and held garbage collector as the controller), doing no work;
* ``c_deadline_loop``: the same wait written in C (clock_nanosleep, SCHED_FIFO): the machine's floor;
* ``echo``: a bare python-can echo between two processes on the same transport and with the same
  frame count per tick as the bench (one frame out, three back), nothing else. python-can is used
  directly here on purpose: the floor is python-can itself. Like the bench, the client takes only
  the replies that echo the tick's sequence number: a reply that comes after its tick's timeout is
  late, not the next tick's answer (an earlier version counted any three frames, and one late reply
  then shifted every later tick onto its predecessor's replies, which made the floor look faster
  than the wire).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from typing import Any

from tdc_hil.host import rt
from tdc_hil.logs.metrics import percentiles_us
from tdc_hil.loop.clock import PerfClock

REPLIES = 3


def deadline_loop(seconds: float, period: float = 1e-3, spin: float = 2e-4, priority: int = 50) -> dict[str, Any]:
    notes = rt.setup_realtime(priority, None)
    n = int(seconds / period)
    lateness = [0.0] * n
    clock = PerfClock(spin)
    with rt.gc_held():
        start = time.perf_counter() + 0.002
        for k in range(n):
            d = start + k * period
            lateness[k] = clock.sleep_until(d) - d
    out = {"ticks": n, "lateness_us": percentiles_us(lateness), "missed_deadlines": sum(1 for x in lateness if x >= period)}
    if notes:
        out["notes"] = notes
    return out


def c_deadline_loop(seconds: float, priority: int = 50) -> dict[str, object]:
    """The same 1 kHz absolute-deadline wait in C (clock_nanosleep): what the machine itself allows."""
    import shutil
    import tempfile

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return {"available": False, "reason": "no C compiler"}
    src = os.path.join(os.path.dirname(__file__), "cyclic.c")
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "cyclic")
        build = subprocess.run([cc, "-O2", "-o", exe, src], capture_output=True, text=True)
        if build.returncode != 0:
            return {"available": False, "reason": build.stderr.strip()[:200]}
        out = subprocess.run([exe, str(priority), str(int(seconds * 1000))], capture_output=True, text=True)
    p50, p99, mx = (float(x) for x in out.stdout.split())
    return {"available": True, "ticks": int(seconds * 1000), "lateness_us": {"p50": p50, "p99": p99, "max": mx}}


def _open(interface: str, channel: str):  # type: ignore[no-untyped-def]
    import can

    return can.Bus(interface=interface, channel=channel)


def echo_server(interface: str, channel: str, seconds: float, priority: int = 40) -> None:
    """Answer each frame with id 0x201 by three frames (like the drive) that echo its bytes 4-5 (the
    seq of a TORQUE_CMD), for ``seconds``."""
    import can

    rt.setup_realtime(priority, None)
    bus = _open(interface, channel)
    replies = [can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in (0x181, 0x290, 0x310)]
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            msg = bus.recv(0.1)
            if msg is not None and msg.arbitration_id == 0x201:
                seq = bytes(msg.data[4:6])
                for r in replies:
                    r.data[4:6] = seq
                    bus.send(r)
    finally:
        bus.shutdown()


def echo_client(interface: str, channel: str, seconds: float, period: float = 1e-3, spin: float = 2e-4,
                timeout: float = 8e-4, priority: int = 50) -> dict[str, Any]:
    """1 kHz: at each deadline send one frame and wait for its three replies (matched by seq);
    lateness, rtt, lost and late replies."""
    import can

    rt.setup_realtime(priority, None)
    bus = _open(interface, channel)
    cmd = can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False)
    n = int(seconds / period)
    lateness, rtt = [0.0] * n, [float("nan")] * n
    lost = late = 0
    clock = PerfClock(spin)
    try:
        with rt.gc_held():
            t_end = time.perf_counter() + 5.0
            while time.perf_counter() < t_end:  # wait until the server answers
                bus.send(cmd)
                got = 0
                w_end = time.perf_counter() + 0.05
                while got < REPLIES and time.perf_counter() < w_end:
                    m = bus.recv(0.01)
                    if m is not None and m.arbitration_id != 0x201:
                        got += 1
                if got == REPLIES:
                    break
            while bus.recv(0.02) is not None:
                pass
            start = time.perf_counter() + 0.002
            for k in range(n):
                d = start + k * period
                lateness[k] = clock.sleep_until(d) - d
                seq = (k + 1) & 0xFFFF
                cmd.data[4:6] = seq.to_bytes(2, "little")
                want = bytes(cmd.data[4:6])
                sent = time.perf_counter()
                bus.send(cmd)
                got = 0
                until = sent + timeout
                while got < REPLIES:
                    left = until - time.perf_counter()
                    if left <= 0:
                        break
                    m = bus.recv(left)
                    if m is not None and m.arbitration_id != 0x201:
                        if bytes(m.data[4:6]) == want:
                            got += 1
                        else:
                            late += 1
                if got == REPLIES:
                    rtt[k] = time.perf_counter() - sent
                else:
                    lost += 1
    finally:
        bus.shutdown()
    return {"ticks": n, "lateness_us": percentiles_us(lateness), "rtt_us": percentiles_us(rtt), "lost_replies": lost,
            "late_reply_frames": late}


def echo(interface: str, channel: str, seconds: float) -> dict[str, Any]:
    """The echo floor: a server process (or thread, for the in-process virtual bus) and a client."""
    if interface == "virtual":
        server = threading.Thread(target=echo_server, args=(interface, channel, seconds + 3.0, 0), daemon=True)
        server.start()
        time.sleep(0.1)
        out = echo_client(interface, channel, seconds, priority=0)
        server.join(seconds + 5.0)
        out["server"] = "thread (the virtual bus is in-process)"
        return out
    code = ("import sys; from benchmarks.floors import echo_server; "
            f"echo_server({interface!r}, {channel!r}, {seconds + 5.0!r})")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=os.path.dirname(os.path.dirname(__file__)))
    try:
        time.sleep(0.5)
        out = echo_client(interface, channel, seconds)
    finally:
        proc.terminate()
        proc.wait(10)
    out["server"] = "process"
    return out


if __name__ == "__main__":
    print(json.dumps(deadline_loop(2.0)))
