"""The controller's loop on an injected clock, its reply tracking, and a bus that fails mid-run.

On a :class:`FakeClock` the realtime loop is deterministic: every deadline is met exactly unless a
test stalls the clock, and the embedded drive (on the same clock) integrates exactly the time that
passed between commands. So the realtime code path can be checked tick by tick, the way the drive's
own tests check it on a fake clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import S4

from tdc_hil.config.files import load_experiment
from tdc_hil.errors import BusFailure
from tdc_hil.loop.bench import run_one
from tdc_hil.loop.clock import FakeClock, PerfClock
from tdc_hil.loop.tdc.replies import ReplyTracker
from tdc_hil.wire.frames import Codec, Function
from tdc_hil.wire.ports import parse_bus_spec

EMBEDDED = parse_bus_spec(None)
L = 1e-3


class Rows:
    """A tick sink that keeps every row, and can act at a given tick (stall the clock, break the bus)."""

    def __init__(self, at: int = -1, action=None) -> None:  # type: ignore[no-untyped-def]
        self.rows: list[tuple[float, ...]] = []
        self.at, self.action = at, action

    def tick(self, row: tuple[float, ...]) -> None:
        self.rows.append(row)
        if int(row[0]) == self.at and self.action is not None:
            self.action()


def run(mode: str, clock: FakeClock | None, sink: Rows, *overrides: str):  # type: ignore[no-untyped-def]
    exp = load_experiment(str(S4), ["experiment.duration=0.5", *overrides], ("tdcivf",))
    result, node = run_one(exp, "tdcivf", EMBEDDED, mode, sink_factory=lambda fields, pid: sink,  # type: ignore[arg-type]
                           clock=clock)
    return result, node, np.array(sink.rows)


def test_realtime_on_a_fake_clock_meets_every_deadline_and_tracks_like_lockstep() -> None:
    rt_result, node, rt_rows = run("realtime", FakeClock(start=10.0), Rows())
    ls_result, _, ls_rows = run("lockstep", None, Rows())
    col = {name: i for i, name in enumerate(node.fields)}
    assert rt_result.fault is None and rt_result.ticks == 500
    assert np.all(rt_rows[:, col["lateness"]] == 0.0)                 # sleep_until lands on the deadline
    assert np.all(rt_rows[:, col["rtt"]] == 0.0)                      # nothing costs time on this clock
    assert rt_result.timing.missed_deadlines == 0 and rt_result.timing.rate_hz == pytest.approx(1000.0)
    # the drive integrated the clock's time between commands: one period each, up to the rounding
    # of (start + k L) - (start + (k-1) L); the same arm as lockstep to far below one encoder count
    assert np.max(np.abs(rt_rows[:, col["theta"]] - ls_rows[:, col["theta"]])) < 1e-9
    assert rt_rows[:, col["theta"]].std() > 1e-3                        # and it did move


def test_a_stalled_clock_shows_as_lateness_then_the_loop_catches_up() -> None:
    clock = FakeClock(start=10.0)
    result, node, rows = run("realtime", clock, Rows(at=100, action=lambda: clock.stall(3.5 * L)))
    lateness = rows[:, node.fields.index("lateness")]
    # tick 100 ran on time and then the machine stalled for 3.5 periods: ticks 101-103 start late
    # against their absolute deadlines (2.5, 1.5, 0.5 periods), tick 104 is on time again
    assert lateness[:101].max() == 0.0
    assert lateness[101:104] == pytest.approx([2.5 * L, 1.5 * L, 0.5 * L], abs=1e-12)
    assert lateness[104:].max() == 0.0
    assert result.timing.missed_deadlines == 2
    assert result.timing.lateness_us.max == pytest.approx(2500.0, abs=0.01)


def test_a_stall_longer_than_the_watchdog_faults_the_drive_and_the_run_ends_safely() -> None:
    clock = FakeClock(start=10.0)
    result, _, rows = run("realtime", clock, Rows(at=50, action=lambda: clock.stall(0.2)))  # 200 ms > 100 ms
    assert result.fault is not None and "WATCHDOG" in result.fault
    assert rows.shape[0] == 52 and result.ticks == 52   # the tick that saw the fault is logged, then the stop


def test_a_bus_that_fails_mid_run_is_a_bench_fault_with_every_tick_kept() -> None:
    holder: dict[str, object] = {}

    class Breaking(Rows):
        def tick(self, row: tuple[float, ...]) -> None:
            super().tick(row)
            if int(row[0]) == 40:
                holder["node"].profile.link.port.close()  # type: ignore[attr-defined]

    sink = Breaking()
    exp = load_experiment(str(S4), ["experiment.duration=0.5"], ("pid",))

    def factory(fields, pid):  # type: ignore[no-untyped-def]
        return sink

    import tdc_hil.loop.bench as bench

    original = bench.ControllerNode

    class Keep(original):  # type: ignore[misc, valid-type]
        def __init__(self, *a, **k) -> None:  # type: ignore[no-untyped-def]
            super().__init__(*a, **k)
            holder["node"] = self

    bench.ControllerNode = Keep  # type: ignore[misc]
    try:
        result, node = run_one(exp, "pid", EMBEDDED, "lockstep", sink_factory=factory)
    finally:
        bench.ControllerNode = original  # type: ignore[misc]
    assert result.fault is not None and "send on a closed port" in result.fault
    assert result.ticks == 41 and len(sink.rows) == 41
    # the torque-off could not be sent either; the fault line says so once, no second note
    assert not any("disable command not confirmed" in n for n in node.notes)


def test_the_real_clock_sleeps_then_spins_to_the_deadline() -> None:
    clock = PerfClock(spin=0.0002)
    t0 = clock.now()
    woke = clock.sleep_until(t0 + 0.003)
    assert woke >= t0 + 0.003
    assert clock.sleep_until(t0) >= t0       # a deadline in the past returns at once


# ---------------------------------------------------------------------------- reply tracking
codec = Codec()


def _tracker(nodes: list[int]) -> ReplyTracker:
    return ReplyTracker(codec, nodes, 0x10)


def test_a_tick_is_complete_with_every_encoder_and_the_force() -> None:
    t = _tracker([1, 2])
    t.expect(7)
    assert not t.take(*codec.encoder(1, 7, 100, 1))
    assert not t.take(*codec.ft_force(0x10, 7, 9.0, 9.0, 9.0))  # ahead of the encoders: never the drive's
    assert t.reply.positions is None and t.reply.force is None and t.frames()["early_replies"] == 1
    assert not t.take(*codec.encoder(2, 7, -100, 1))
    assert t.take(*codec.ft_force(0x10, 7, 0.0, 2.0, 0.0))
    assert t.reply.positions == [100 * codec.rad_per_count, -100 * codec.rad_per_count]
    assert t.reply.force == pytest.approx((0.0, 2.0, 0.0))
    assert t.frames()["replies"] == 1


def test_late_duplicate_future_foreign_and_bad_frames_are_told_apart() -> None:
    t = _tracker([1])
    t.expect(5)
    t.take(*codec.encoder(1, 5, 0, 1))
    t.expect(6)
    t.take(*codec.encoder(1, 5, 0, 1))                    # seq 5 again, after 6 went out: a duplicate
    t.take(*codec.encoder(1, 4, 0, 1))                    # an older seq never answered: late
    t.take(*codec.encoder(1, 9, 0, 1))                    # not sent yet: another master?
    t.take(*codec.encoder(3, 6, 0, 1))                    # another drive's reply
    fid, data = codec.encoder(1, 6, 0, 1)
    t.take(fid, data[:7] + bytes([data[7] ^ 0xFF]))       # bad crc
    t.take(0x7FF, bytes(8))                               # not in the map
    t.take(*codec.torque_command(1, 6, 1.0, 1))           # a command on our id: someone else commanding
    f = t.frames()
    assert (f["replies"], f["duplicate_replies"], f["late_replies"], f["future_replies"]) == (1, 1, 1, 1)
    assert (f["foreign_frames"], f["bad_frames"], f["unknown_frames"], f["foreign_commands"]) == (1, 1, 1, 1)
    assert t.reply.positions is None                      # nothing of that completes tick 6


def test_heartbeats_and_faults_update_the_drive_state_only() -> None:
    t = _tracker([1])
    t.take(*codec.heartbeat(1, 1, 1, 0, 5, lockstep=True))
    assert t.heartbeat_seen and t.drive_lockstep is True and t.drive_state == 1
    t.take(*codec.fault(1, 1, 2, 0x10, 3, 0))
    assert t.drive_fault is not None and t.drive_state == 2
    assert int(Function.FAULT) + 1 == 0x081 and t.frames()["fault_frames"] == 1


def test_bus_failure_is_an_os_error() -> None:
    assert issubclass(BusFailure, OSError)
    assert math.isfinite(L)


@pytest.mark.parametrize("profile", ["tdc", "cia402"])
def test_a_run_past_the_seq_wrap_runs_on(profile: str) -> None:
    """Over 65 536 ticks the 16-bit seq wraps (and the summary streams its figures): the run goes on
    as before the wrap, every reply taken, nothing counted as a copy or a stranger's. (The tracker's
    table of sent commands once held only 32 768 seqs: such a run ended in a traceback at tick 32 768.)"""
    from conftest import cli_json

    run = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--mode", "lockstep", "--profile", profile, "--no-log",
                   "--set", "experiment.duration=70", timeout=600)["runs"][0]
    assert run["ticks"] == 70000 and run.get("fault") is None
    assert run["timing"]["percentiles"] == "log histogram, 0.05 %"
    assert run["timing"]["lost_replies"] == 0 and run["timing"]["late_replies"] == 0
    frames = run["frames"]
    assert frames["replies"] >= 70000
    assert frames.get("copied_commands", 0) == frames.get("foreign_commands", 0) == frames.get("id_conflicts", 0) == 0
    assert abs(run["max_abs_error_rad"] - 0.004193356566496928) < 1e-15   # the periodic trajectory's, as in 6 s


@pytest.mark.parametrize("experiment", ["paper_s4.yaml", "planar2_joints.yaml"])
def test_a_run_without_a_log_has_the_logged_runs_summary(experiment: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Without a sink the loop builds no tick rows (the summary takes the error straight from the law):
    its figures equal a logged run's to the bit, one joint (error) and two (error_norm)."""
    from conftest import EXPERIMENTS, cli_json

    args = ["run", "-e", str(EXPERIMENTS / experiment), "-c", "tdcivf", "--set", "experiment.duration=1.5"]
    bare = cli_json(*args, "--no-log")["runs"][0]
    logged = cli_json(*args, "--out", str(tmp_path))["runs"][0]
    for key in ("ticks", "max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad", "max_abs_error_m",
                "mean_abs_error_m", "rms_error_m"):
        assert bare.get(key) == logged.get(key), key
    assert any(isinstance(bare.get(k), float) and bare[k] > 0 for k in ("max_abs_error_rad", "max_abs_error_m"))


def test_a_realtime_run_leaves_the_calling_process_as_it_found_it() -> None:
    """A realtime run in a process that goes on (the API in a notebook, this test session) asks for
    SCHED_FIFO and a CPU for its loop, then gives both back: left at SCHED_FIFO, every process started
    afterwards inherited it (a busy child at FIFO 50 on each CPU hung the next run of the suite)."""
    import os
    import subprocess
    import sys

    from tdc_hil import api

    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0))
    runs = api.run(str(S4), "pid", mode="realtime", log=False,
                           overrides=["experiment.duration=0.2", "runtime.cpu=0", "runtime.max_missed_replies=1000",
                                      "drive.watchdog_periods=5000"])
    assert runs["pid"].ticks == 200, runs.fault
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0)) == before
    child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                           capture_output=True, text=True, check=True).stdout
    assert int(child) == before[0]
