"""The replay's send loop: each frame at its deadline, and a real-time replayer that cannot keep its
log's pace still leaves its CPU to the rest of the machine (the kernel's softirq thread among them,
which delivers the replayer's own frames on that host)."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest
from conftest import S4, cli_json

from tdc_hil.logs import replay


class _Clock:
    """Time that moves by 10 ns a reading, by a sleep's length, and by ``send_s`` a frame sent."""

    def __init__(self, send_s: float) -> None:
        self.t = 100.0
        self.send_s = send_s
        self.sleeps: list[tuple[float, float]] = []     # (when, how long)
        self.sends: list[float] = []

    def perf_counter(self) -> float:
        self.t += 1e-8
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append((self.t, seconds))
        self.t += seconds

    def send(self, fid: int, data: bytes) -> float:
        self.sends.append(self.t)
        self.t += self.send_s
        return self.t


def _paced(monkeypatch: pytest.MonkeyPatch, offsets: list[float], rests: bool, send_s: float = 30e-6):
    clock = _Clock(send_s)
    monkeypatch.setattr(time, "perf_counter", clock.perf_counter)
    monkeypatch.setattr(time, "sleep", clock.sleep)
    lateness: list[float] = []
    items = [(0x201, bytes(8))] * len(offsets)
    sent, loops, rests_taken = replay._send_paced(clock.send, items, offsets, False, lambda: False, None, lateness,
                                                  rests=rests)
    assert (sent, loops) == (len(offsets), 1)
    return clock, lateness, rests_taken


def _longest_awake(clock: _Clock) -> float:
    """The longest stretch between the end of one sleep and the start of the next (or the last send)."""
    edges = [(when, when + length) for when, length in clock.sleeps] + [(clock.sends[-1], clock.sends[-1])]
    return max(start - end for (_, end), (start, _) in zip(edges, edges[1:], strict=False))


def test_a_realtime_replayer_behind_its_log_rests_every_hold(monkeypatch: pytest.MonkeyPatch) -> None:
    # 2000 frames due at once, 30 us each to send: 60 ms behind from the first frame on
    clock, lateness, rests_taken = _paced(monkeypatch, [0.0] * 2000, rests=True)
    longest = _longest_awake(clock)
    assert replay.HOLD < longest <= replay.HOLD + 35e-6, longest      # at most one frame past HOLD
    rests = [length for _, length in clock.sleeps[1:]]                  # the first sleep waits for the start
    assert rests and set(rests) == {replay.REST} and rests_taken == len(rests)
    busy = 2000 * 30e-6
    assert len(rests) == pytest.approx(busy / replay.HOLD, rel=0.1)
    assert max(lateness) == pytest.approx(busy + len(rests) * replay.REST, rel=0.05)


def test_without_a_real_time_policy_the_replayer_never_rests(monkeypatch: pytest.MonkeyPatch) -> None:
    clock, _, rests_taken = _paced(monkeypatch, [0.0] * 2000, rests=False)
    assert rests_taken == 0 and len(clock.sleeps) == 1                   # the wait for the start only
    assert _longest_awake(clock) == pytest.approx(2000 * 30e-6, rel=0.01)


def test_a_log_at_1khz_takes_no_rest_and_keeps_its_deadlines(monkeypatch: pytest.MonkeyPatch) -> None:
    # a run's tick: the command and three replies within 0.1 ms, then 0.9 ms of nothing
    offsets = [k * 1e-3 + j * 25e-6 for k in range(500) for j in range(4)]
    clock, lateness, rests_taken = _paced(monkeypatch, offsets, rests=True, send_s=5e-6)
    assert rests_taken == 0
    assert all(length > replay.REST for _, length in clock.sleeps)     # only the waits for the next tick
    assert max(lateness) < 10e-6


def test_a_dense_log_on_time_rests_too_and_catches_up(monkeypatch: pytest.MonkeyPatch) -> None:
    # a frame every 0.1 ms: the replayer keeps pace by spinning, and under a real-time policy it must
    # still give its CPU up: one rest every HOLD, after which it is late for a few frames only
    offsets = [k * 1e-4 for k in range(1000)]
    clock, lateness, rests_taken = _paced(monkeypatch, offsets, rests=True, send_s=5e-6)
    assert rests_taken == pytest.approx(0.1 / (replay.HOLD + replay.REST), abs=3)
    assert _longest_awake(clock) <= replay.HOLD + 0.2e-3
    late = sum(1 for x in lateness if x > 20e-6)
    assert 0 < late <= rests_taken * (replay.REST / 1e-4 + 1)


def _canary(cpu: int, stop: threading.Event, gaps: list[float]) -> None:
    """A thread of the normal class on ``cpu``: the longest time it went without running."""
    os.sched_setaffinity(0, {cpu})
    clock = time.perf_counter
    last = clock()
    longest = 0.0
    while not stop.is_set():
        now = clock()
        longest = max(longest, now - last)
        last = now
    gaps.append(longest)


def test_a_sched_fifo_replay_behind_its_log_leaves_its_cpu_to_the_rest(tmp_path: Path) -> None:
    """On the CPU the replayer runs on, a thread of the normal class still runs every few ms while a
    SCHED_FIFO replay of 80 000 frames at 1000x (never able to keep its pace) sends for a second or
    so. Before rests were taken that thread did not run at all until the replay ended; on Linux 6.1
    the kernel's ksoftirqd is such a thread, and a listener on vcan0 lost the last 211 frames of a
    replay in CI (tests/test_socketcan.py)."""
    import resource

    if os.geteuid() != 0 and resource.getrlimit(resource.RLIMIT_RTPRIO)[0] < 50:
        pytest.skip("SCHED_FIFO 50 is not permitted to this user (root, or RLIMIT_RTPRIO 50, runs this test)")
    run = cli_json("run", "-e", str(S4), "-c", "pid", "--out", str(tmp_path), "--set", "experiment.duration=20")
    log = run["runs"][0]["mcap"]
    cpu = max(os.sched_getaffinity(0))
    stop, gaps = threading.Event(), []
    canary = threading.Thread(target=_canary, args=(cpu, stop, gaps))
    mask = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {cpu})      # this thread's, inherited by the replay's process
    canary.start()
    try:
        out = cli_json("replay", log, "--bus", "udp_multicast:239.74.163.5", "--direction", "both",
                       "--speed", "1000", isolated=True)
    finally:
        os.sched_setaffinity(0, mask)
        stop.set()
        canary.join(10)
    busy = out["lateness_us"]["max"] / 1e6          # all 80 411 frames are due within 20 ms
    assert busy > 0.3, f"the replay sent for {busy:.3f} s only: too short to show anything"
    assert out["rests"] >= busy / (replay.HOLD + replay.REST) / 2, out
    assert gaps and gaps[0] < 0.1, f"the thread on CPU {cpu} went {gaps[0] * 1e3:.1f} ms without running " \
                                   f"while the replay sent for {busy:.3f} s ({out['rests']} rests)"


def test_memory_is_locked_before_the_process_goes_sched_fifo(monkeypatch: pytest.MonkeyPatch) -> None:
    """mlockall faults the whole process in (40 ms here) and holds the CPU in the kernel while it does:
    done at SCHED_FIFO, nothing of the normal class ran on that CPU meanwhile (the canary above saw
    29-38 ms gaps at the replay's start before the order was swapped, 8 ms after)."""
    import ctypes

    from tdc_hil.host import rt

    calls: list[str] = []

    class _Libc:
        def mlockall(self, flags: int) -> int:
            calls.append(f"mlockall {flags}")
            return 0

    monkeypatch.setattr(ctypes, "CDLL", lambda *a, **kw: _Libc())
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, policy, param: calls.append(f"policy {policy}"))
    assert rt.setup_realtime(50, None) == []
    assert calls == [f"mlockall {rt.MCL_CURRENT | rt.MCL_FUTURE}", f"policy {os.SCHED_FIFO}"]
    calls.clear()
    assert rt.setup_realtime(0, None) == [] and calls == []
