"""Faults on the bench: each provoked, each failing safe, none losing a logged tick.

Timing margins: nothing here depends on winning a race against the clock. Runs that must be killed
mid-way are long (60 s planned) and are killed after a fixed delay, so how far they got varies but
the outcome does not; detection of a dead peer is checked against its configured limit with a
generous upper margin (a loaded shared machine can delay any process by tens of milliseconds).
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, S4, STALL_TOLERANT, cli, cli_json

from tdc_hil.host.netns import isolated_command
from tdc_hil.host.procfs import children, cmdline

UDP = "udp_multicast:239.74.163.2"
pytestmark = pytest.mark.multiprocess


def mcap_ticks(path: str) -> tuple[int, dict]:  # type: ignore[type-arg]
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        ticks = sum(summary.statistics.channel_message_counts[cid] for cid, ch in summary.channels.items()
                    if ch.topic == "/tdc_hil/tick")
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return ticks, meta


def test_drive_killed_mid_run(tmp_path: Path) -> None:
    cmd = isolated_command([sys.executable, "-m", "tdc_hil", "run", "-e", str(S4), "-c", "tdcivf", "--bus", UDP,
                            "--mode", "lockstep", "--set", "experiment.duration=60", "--out", str(tmp_path), "--json"])
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    drive = None
    for _ in range(100):
        time.sleep(0.1)
        drive = next((c for c in children(proc.pid) if "firmware_sim" in cmdline(c)), None)
        if drive is not None:
            break
    assert drive is not None, "no drive child found"
    time.sleep(2.0)
    subprocess.run(["kill", "-KILL", str(drive)], check=True)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1, stderr
    lines = [ln for ln in stderr.splitlines() if ln.startswith("tdc-hil: fault")]
    assert len(lines) == 1 and "drive node 1 lost: 10 replies missed in a row" in lines[0], stderr
    assert "Traceback" not in stderr
    (log,) = list(tmp_path.glob("*.mcap"))
    ticks, meta = mcap_ticks(str(log))
    assert meta["fault"]["cause"] == "bench" and "lost" in meta["fault"]["message"]
    summary = json.loads(meta["summary"]["result"])
    assert ticks == summary["ticks"] > 500          # every tick the controller completed is in the file
    # after the fault: one torque-off command, nothing that could move the arm
    from tdc_hil.logs.reader import read_log

    frames = [f for f in read_log(str(log)).frames if f["direction"] == "tx" and f["id"] == 0x201]
    assert frames[-1]["data"][:4] == b"\0\0\0\0" and frames[-1]["data"][6] == 0  # torque 0, not enabled


def _external_drive(tmp_path: Path, extra: str, body: str) -> subprocess.CompletedProcess[str]:
    # the drive runs in the controller's mode (lockstep): a realtime drive under a lockstep controller
    # integrates wall time between commands the controller thinks are 1 ms apart -- not a loop at all
    script = (f"{sys.executable} -m firmware_sim --bus {UDP} --plant {S4} --mode lockstep {extra} "
              f"2> {tmp_path}/drive.err & D=$!; sleep 0.3; {body}; kill -TERM $D; wait $D; exit 0")
    return subprocess.run(isolated_command(["sh", "-c", script]), cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_controller_killed_mid_run_watchdog_then_reset_and_new_run(tmp_path: Path) -> None:
    # the kill comes 1 s after the run is under way (a loaded host may take seconds to start it), and
    # the listener hears until the second run has ended (then SIGTERM: it writes what it heard)
    listen = (f"{sys.executable} {ROOT}/tests/bus_listener.py {UDP} 60 {tmp_path}/frames.json & L=$!; sleep 0.5; ")
    ticking = f"{sys.executable} {ROOT}/tests/bus_listener.py {UDP} 60 --until-ticking"
    run = (f"{sys.executable} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode lockstep --drive external "
           f"--set experiment.duration=60 --no-log > /dev/null 2>&1 & C=$!; {ticking}; sleep 1; kill -KILL $C; "
           "sleep 2.5; ")
    again = (f"{sys.executable} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode lockstep --drive external "
             f"--set experiment.duration=1 --no-log --json > {tmp_path}/second.json 2> {tmp_path}/second.err; "
             "kill -TERM $L; wait $L")
    proc = _external_drive(tmp_path, "", listen + run + again)
    assert proc.returncode == 0, proc.stderr
    drive_err = (tmp_path / "drive.err").read_text()
    assert "'WATCHDOG': 1" in drive_err, drive_err                 # torque off once, and the node stayed up
    second = json.loads((tmp_path / "second.json").read_text())["runs"][0]
    assert second["ticks"] == 1000                                   # a new run without restarting the drive
    assert "was in FAULT (WATCHDOG); sent a fault reset" in (tmp_path / "second.err").read_text()
    frames = json.loads((tmp_path / "frames.json").read_text())
    fault_at = next(t for t, fid, data in frames if fid == 0x081)
    last_cmd = max(t for t, fid, data in frames if fid == 0x201 and t < fault_at)
    # lockstep watchdog: max(100 periods, 2 s) = 2 s; it must not fire early, and fires within a
    # wide margin (a loaded machine delays any process by tens of milliseconds)
    assert 1.99 <= fault_at - last_cmd <= 3.5, fault_at - last_cmd


def test_lost_replies_are_held_and_counted(tmp_path: Path) -> None:
    clean = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--no-log")["runs"][0]
    lossy = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--out", str(tmp_path),
                     "--set", "drive.faults.drop_pct=5", "--set", "drive.faults.seed=3")["runs"][0]
    lost = lossy["timing"]["lost_replies"]
    assert 150 < lost < 450, lost                                   # ~5 % of 6000
    assert lossy["ticks"] == 6000 and lossy.get("fault") is None
    assert lossy["max_abs_error_rad"] < 3 * clean["max_abs_error_rad"]
    from tdc_hil.logs.reader import read_log

    log = read_log(lossy["mcap"], frames=False)
    acc, stale = log.column("acceleration"), log.column("stale")
    assert int(stale.sum()) == lost
    clean_log = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--out", str(tmp_path))["runs"][0]["mcap"]
    clean_acc = read_log(clean_log, frames=False).column("acceleration")
    assert abs(acc).max() < 2.0 * abs(clean_acc).max()              # no spike from a repeated sample


def test_too_many_lost_replies_abort_cleanly(tmp_path: Path) -> None:
    proc = cli("run", "-e", str(S4), "-c", "tdcivf", "--out", str(tmp_path), "--set", "drive.faults.drop_pct=70",
               "--set", "runtime.max_missed_replies=5")
    assert proc.returncode == 1 and "5 replies missed in a row" in proc.stderr and "Traceback" not in proc.stderr
    (log,) = list(tmp_path.glob("*.mcap"))
    ticks, meta = mcap_ticks(str(log))
    assert ticks == json.loads(meta["summary"]["result"])["ticks"] and "fault" in meta
    ok = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--no-log", "--set", "drive.faults.drop_pct=70",
                  "--set", "runtime.max_missed_replies=1000")["runs"][0]
    assert ok["ticks"] == 6000                                       # below the limit: the run goes on


def test_late_replies_are_counted_over_a_real_bus() -> None:
    out = cli_json("run", "-e", str(S4), "-c", "pid", "--bus", UDP, "--mode", "realtime", "--no-log",
                   "--set", "experiment.duration=2", "--set", "drive.faults.delay_pct=5", "--set",
                   "drive.faults.delay=0.003", *STALL_TOLERANT, isolated=True)["runs"][0]
    t = out["timing"]
    assert t["late_replies"] > 20 and out["ticks"] == 2000          # ~100 delayed by 3 ms, seen as late


def test_junk_on_the_bus_changes_nothing(tmp_path: Path) -> None:
    clean = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--bus", UDP, "--mode", "lockstep", "--no-log",
                     "--set", "experiment.duration=3", isolated=True)["runs"][0]
    ready = tmp_path / "junk.ready"
    # the run starts once the junk sender listens (it keeps copies of the run's first frames to resend)
    script = (f"{sys.executable} {ROOT}/tests/junk_sender.py {UDP} 30 8000 --ready {ready} & J=$!; "
              f"for i in $(seq 300); do [ -e {ready} ] && break; sleep 0.1; done; "
              f"{sys.executable} -m tdc_hil run -e {S4} -c tdcivf --bus {UDP} --mode lockstep --no-log --json "
              f"--set experiment.duration=3 --set runtime.lockstep_timeout=0.4; S=$?; kill $J; wait $J; exit $S")
    proc = subprocess.run(isolated_command(["sh", "-c", script]), cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    dirty = json.loads(proc.stdout)["runs"][0]
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad", "ticks"):
        assert dirty[key] == clean[key], key
    f = dirty["frames"]
    assert f["unknown_frames"] > 100 and f["bad_frames"] > 100 and f["foreign_frames"] > 100
    assert f["duplicate_replies"] + f["late_replies"] > 10, (f, proc.stderr[-1000:])
    assert dirty["timing"]["lost_replies"] == 0


def test_torque_beyond_the_drive_limit_is_saturated_and_flagged() -> None:
    out = cli_json("run", "-e", str(S4), "-c", "pid", "--no-log", "--set", "drive.torque_limit=15")["runs"][0]
    assert out["frames"]["saturated_replies"] > 100 and out["ticks"] == 6000


def test_leaving_the_position_limits_faults_the_drive(tmp_path: Path) -> None:
    proc = cli("run", "-e", str(S4), "-c", "pid", "--out", str(tmp_path), "--set", "drive.position_limits=[-0.05, 0.05]")
    assert proc.returncode == 1
    assert re.search(r"drive node 1 faulted: POSITION_LIMIT \(position 0\.05\d* rad\)", proc.stderr), proc.stderr
    (log,) = list(tmp_path.glob("*.mcap"))
    ticks, meta = mcap_ticks(str(log))
    assert 0 < ticks < 6000 and ticks == json.loads(meta["summary"]["result"])["ticks"]


def test_overspeed_faults_the_drive(tmp_path: Path) -> None:
    proc = cli("run", "-e", str(S4), "-c", "pid", "--out", str(tmp_path), "--set", "drive.velocity_limit=0.3")
    assert proc.returncode == 1                                 # PID peaks at 0.62 rad/s on this trajectory
    assert re.search(r"drive node 1 faulted: OVERSPEED \(velocity -?0\.3\d rad/s\)", proc.stderr), proc.stderr
    (log,) = list(tmp_path.glob("*.mcap"))
    ticks, meta = mcap_ticks(str(log))
    assert 0 < ticks < 6000 and ticks == json.loads(meta["summary"]["result"])["ticks"]


def test_a_non_finite_torque_is_never_sent(tmp_path: Path) -> None:
    proc = cli("run", "-e", str(S4), "-c", "tdcivf", "--out", str(tmp_path),
               "--set", "controller.mbar=1e308", "--set", "controller.gamma=1e308")
    assert proc.returncode == 1 and "non-finite torque" in proc.stderr and "Traceback" not in proc.stderr
    from tdc_hil.logs.reader import read_log

    (log,) = list(tmp_path.glob("*.mcap"))
    for f in read_log(str(log)).frames:
        if f["id"] == 0x201:  # every command that went out decodes to a finite torque
            from tdc_hil.wire.frames import Codec

            assert abs(Codec().decode(0x201, f["data"]).torque) < 1e4


def test_controller_clamps_its_own_command() -> None:
    out = cli_json("run", "-e", str(S4), "-c", "pid", "--out", "/tmp", "--set", "experiment.command_limit=12")["runs"][0]
    from tdc_hil.logs.reader import read_log

    torque = read_log(out["mcap"], frames=False).column("torque")
    assert abs(torque).max() == 12.0 and out["frames"]["saturated_replies"] == 0
    Path(out["mcap"]).unlink()


def test_interrupt_signal_names() -> None:
    assert signal.SIGINT + 128 == 130


def _fake_python(tmp_path: Path, body: str) -> str:
    script = tmp_path / "fake-python"
    script.write_text(f"#!/bin/sh\n{body}\n")
    script.chmod(0o755)
    return str(script)


@pytest.mark.parametrize("body, limit, message", [
    ("echo 'ModuleNotFoundError: firmware_sim' >&2; exit 3", 30.0,
     "the drive process exited with status 3 before it opened bus virtual:start-test; "
     "drive said: ModuleNotFoundError: firmware_sim"),
    ("exec sleep 30", 0.3, "the drive process did not open bus virtual:start-test within 0.3 s"),
])
def test_a_spawned_drive_that_never_opens_the_bus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                  body: str, limit: float, message: str) -> None:
    """The wait for a spawned drive is its start-up (however slow the machine), not the handshake's
    10 s; a drive that dies or hangs before opening the bus is a clean fault naming what happened."""
    from tdc_hil.config.experiment import replace
    from tdc_hil.config.files import load_experiment
    from tdc_hil.errors import BenchFault
    from tdc_hil.loop.bench import run_one
    from tdc_hil.wire.ports import parse_bus_spec

    exp = load_experiment(str(S4))
    exp = replace(exp, runtime=replace(exp.runtime, drive_start_timeout=limit))
    monkeypatch.setattr(sys, "executable", _fake_python(tmp_path, body))
    started = time.monotonic()
    with pytest.raises(BenchFault, match=re.escape(message)) as info:
        run_one(exp, "pid", parse_bus_spec("virtual:start-test"), "lockstep", "spawn")
    assert info.value.cause == "no_drive"
    assert time.monotonic() - started < 20.0     # the hung one was stopped, not waited for


def test_an_interrupt_while_the_drive_starts_is_not_a_long_wait(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tdc_hil.config.files import load_experiment
    from tdc_hil.errors import BenchFault
    from tdc_hil.loop.bench import run_one
    from tdc_hil.wire.ports import parse_bus_spec

    monkeypatch.setattr(sys, "executable", _fake_python(tmp_path, "exec sleep 30"))
    started = time.monotonic()
    with pytest.raises(BenchFault, match="interrupted while the drive was starting") as info:
        run_one(load_experiment(str(S4)), "pid", parse_bus_spec("virtual:start-test"), "lockstep", "spawn",
                stop_requested=lambda: True)
    assert info.value.cause == "interrupted" and time.monotonic() - started < 20.0
