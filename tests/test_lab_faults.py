"""Faults a bench meets in a lab: the bus goes away, the drive hangs, the disk fills, the log writer
dies, a directory cannot be written, a log is damaged, a plant cannot be stepped. Each ends with the
torque off, one line and its exit status; no traceback; no log lost."""

from __future__ import annotations

import json
import os
import random
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import ROOT, S4, STALL_TOLERANT, assert_one_line_error, cli, cli_json

from tdc_hil.cli import main as tdc_hil_main
from tdc_hil.host.netns import isolated_command
from tdc_hil.logs.reader import read_log

PY = sys.executable
UDP = "udp_multicast:239.74.163.13"
# a stall of this shared host of up to 250 ms is not the fault a test provokes
HOST_STALLS = ["--set", "drive.watchdog_periods=250", "--set", "runtime.max_missed_replies=250"]
# waits (up to 100 s) until the drive answers with its torque on: a loaded host can take longer than
# any fixed sleep to start a run, and a drive stopped before it has opened the bus is another fault
TICKING = f"{PY} tests/bus_listener.py {UDP} 100 --until-ticking"
DRIVE_UP = f"{PY} tests/bus_listener.py {UDP} 100 --until-heartbeat"


def _sh(script: str, timeout: float = 120, fresh: bool = False,  # type: ignore[no-untyped-def]
        **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isolated_command(["sh", "-c", script], fresh=fresh), capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout, **kw)


# ------------------------------------------------------------------------------ the bus goes away
@pytest.mark.multiprocess
def test_the_bus_going_away_mid_run_is_a_fault_on_both_sides(tmp_path: Path) -> None:
    """udp_multicast inside its namespace: loopback set down under a realtime run. The controller ends
    with exit 1 and one line naming the bus, its log finished with a fault record; the drive takes its
    torque off and exits 1 on its own (it does not wait for a bus that is gone)."""
    drive_err = tmp_path / "drive.txt"
    script = (f"{PY} -m firmware_sim --bus {UDP} --plant {S4} --mode realtime 2> {drive_err} & D=$!; {DRIVE_UP}; "
              f"{PY} -m tdc_hil run -e {S4} -c pid --bus {UDP} --drive external --set experiment.duration=8 "
              f"{shlex.join(STALL_TOLERANT)} --out {tmp_path} --json > {tmp_path}/run.json & R=$!; {TICKING}; sleep 1; "
              f"ip link set lo down; wait $R; S=$?; wait $D; echo DRIVE=$?; exit $S")
    started = time.monotonic()
    proc = _sh(script, fresh=True)   # a namespace of its own: its loopback goes down
    assert time.monotonic() - started < 60
    line = assert_one_line_error(proc, 1)
    assert line.startswith("tdc-hil: fault: bus " + UDP), line
    assert "DRIVE=1" in proc.stdout, proc.stdout
    said = drive_err.read_text()
    assert "torque off, exiting" in said and "Traceback" not in said, said
    run = json.loads((tmp_path / "run.json").read_text())["runs"][0]
    log = read_log(run["mcap"], frames=False)
    assert log.fault is not None and UDP in log.fault["message"] and log.ticks.shape[0] == run["ticks"] > 0


# ------------------------------------------------------------------------------- a hung drive
@pytest.mark.multiprocess
def test_a_drive_that_hangs_for_good_is_declared_lost_and_the_bench_exits(tmp_path: Path) -> None:
    """The drive (spawned by the run) stopped for good 1 s after it first answered: declared lost,
    terminated, killed. The run tolerates 250 missed replies, not 10, so that a stall of this shared host
    before the stop (CI saw one end a run at t=0.095 s) does not end the run before the fault provoked."""
    script = (f"{PY} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode realtime --set experiment.duration=20 "
              f"{shlex.join(HOST_STALLS)} --no-log & R=$!; {TICKING} || echo NOT_TICKING; sleep 1; "
              f"D=$(pgrep -f '^{PY} -m firmware_sim --bus {UDP}'); kill -STOP $D; "
              f"T0=$(date +%s); wait $R; S=$?; echo TOOK=$(( $(date +%s) - T0 )); "
              f"if kill -0 $D 2>/dev/null; then echo DRIVE=alive; else echo DRIVE=gone; fi; exit $S")
    proc = _sh(script)
    line = assert_one_line_error(proc, 1)
    assert "drive node 1 lost" in line
    took = int(proc.stdout.split("TOOK=")[1].split()[0])
    assert took <= 10, proc.stdout                        # lost within 250 ms, then terminated, then killed
    assert "DRIVE=gone" in proc.stdout


@pytest.mark.multiprocess
def test_a_drive_stopped_then_continued_has_faulted_itself_and_applies_no_old_torque(tmp_path: Path) -> None:
    """An external drive (not ours to kill) stopped under a realtime run, 1 s after it first answered: the
    bench declares it lost and ends; continued, the drive finds its watchdog expired, faults, and the torque stays off.
    (A stop that lands while the drive handles a command lets that one reply out late, ENABLED as it was
    computed: seen once in a loaded ``make test``; no ENABLED encoder follows the fault.)
    Both ends tolerate 250 ms of silence (the drive's watchdog, the run's missed replies), not 100 and 10,
    so that a stall of this shared host before the stop does not end the run first."""
    listen = tmp_path / "heard.json"
    plant = tmp_path / "plant.yaml"
    exp = yaml.safe_load(S4.read_text())
    exp["drive"]["watchdog_periods"] = 250
    plant.write_text(yaml.safe_dump(exp))
    script = (f"{PY} -m firmware_sim --bus {UDP} --plant {plant} --mode realtime 2> {tmp_path}/drive.txt & D=$!; "
              f"{DRIVE_UP}; {PY} -m tdc_hil run -e {plant} -c pid --bus {UDP} --drive external "
              f"--set experiment.duration=20 {shlex.join(HOST_STALLS)} --no-log 2> {tmp_path}/run.txt & R=$!; "
              f"{TICKING} || echo NOT_TICKING; sleep 1; kill -STOP $D; "
              f"wait $R; echo RUN=$?; sleep 1.5; {PY} tests/bus_listener.py {UDP} 1.5 > {listen} & L=$!; "
              f"sleep 0.2; kill -CONT $D; wait $L; kill $D; wait $D")
    script = script.replace(f"{PY} tests/bus_listener.py {UDP} 1.5 > {listen}", f"{PY} tests/bus_listener.py {UDP} 1.5 {listen}")
    proc = _sh(script)
    assert "RUN=1" in proc.stdout, (proc.stdout, proc.stderr)
    said = (tmp_path / "run.txt").read_text()
    # lost while stopped; or, when this shared host stalled the drive's commands before the stop (its
    # watchdog is 250 periods here), faulted first: either way the run ended failing safe, exit 1
    assert "drive node 1 lost" in said or "drive node 1 faulted: WATCHDOG" in said, said
    heard = {"frames": [(fid, data) for _, fid, data in json.loads(listen.read_text())]}
    from tdc_hil.wire.frames import Codec, DriveFault, Encoder, FaultCode, Heartbeat

    codec = Codec()
    values = []
    for fid, data_hex in heard["frames"]:
        try:
            values.append(codec.decode(fid, bytes.fromhex(data_hex)))
        except Exception:  # noqa: BLE001 - the listener hears everything
            pass
    in_order = [(type(v).__name__, getattr(v, "state", getattr(v, "code", None)), getattr(v, "seq", None))
                for v in values]
    tripped = next((i for i, v in enumerate(values) if isinstance(v, DriveFault) and v.code == FaultCode.WATCHDOG),
                   None)
    assert tripped is not None, in_order[:20]
    enabled = [i for i, v in enumerate(values) if isinstance(v, Encoder) and v.state.name == "ENABLED"]
    # none once it tripped; before, at most the one reply the stop caught the drive computing, sent
    # late as it was computed (tests/test_drive.py pins this down with the drive's clock in hand)
    assert all(i < tripped for i in enabled) and len(enabled) <= 1, in_order[:20]
    states = [v.state for v in values if isinstance(v, Heartbeat) and v.node == 1]
    assert states and all(s == 2 for s in states)          # FAULT, brake on: the old torque is not resumed
    assert "WATCHDOG" in (tmp_path / "drive.txt").read_text()


# --------------------------------------------------------------------------- the disk fills up
def _limited(limit: int):  # type: ignore[no-untyped-def]
    def preexec() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_log_that_cannot_grow_stops_the_bench_with_one_line_and_a_readable_log(tmp_path: Path) -> None:
    """RLIMIT_FSIZE of 400 kB on the run (the log writer inherits it): the run stops at once with one
    line that says the file could not grow and where, exit 1; the log opens with ``tdc-hil info``."""
    proc = subprocess.run([PY, "-m", "tdc_hil", "run", "-e", str(S4), "-c", "pid", "--out", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120, preexec_fn=_limited(400_000))
    line = assert_one_line_error(proc, 1)
    assert "file size limit is reached" in line and str(tmp_path) in line, line
    (log,) = tmp_path.glob("*.mcap")
    info = cli_json("info", str(log))
    assert 0 < info["ticks"] < 6000 and info["complete"] is False


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None, reason="mounting a tmpfs needs root")
def test_a_full_disk_stops_the_bench_and_says_where(tmp_path: Path) -> None:
    mount = tmp_path / "small"
    mount.mkdir()
    script = (f"mount -t tmpfs -o size=400k tmpfs {mount} && {PY} -m tdc_hil run -e {S4} -c pid --out {mount}; "
              f"S=$?; {PY} -m tdc_hil info {mount}/*.mcap --json > {tmp_path}/info.json; umount {mount}; exit $S")
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    line = assert_one_line_error(proc, 1)
    assert "the disk is full" in line and str(mount) in line, line
    info = json.loads((tmp_path / "info.json").read_text())
    assert 0 < info["ticks"] < 6000


def test_a_log_directory_that_cannot_be_written_is_refused_before_anything_runs(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):   # root ignores the mode bits: make it a file in the way instead
            ro.chmod(0o755)
            ro.rmdir()
            ro.write_text("not a directory")
        started = time.monotonic()
        line = assert_one_line_error(cli("run", "-e", str(S4), "-c", "pid", "--out", str(ro)), 2)
        assert str(ro) in line and time.monotonic() - started < 20
    finally:
        if ro.is_dir():
            ro.chmod(0o755)


@pytest.mark.multiprocess
def test_a_log_writer_killed_mid_run_is_a_fault_and_its_ticks_are_kept(tmp_path: Path) -> None:
    script = (f"{PY} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode realtime --set experiment.duration=20 "
              f"{shlex.join(STALL_TOLERANT)} --out {tmp_path} & R=$!; {TICKING}; sleep 1.5; "
              f"kill -KILL $(pgrep -f '^{PY} -m tdc_hil.logs.writer {tmp_path}'); T0=$(date +%s); wait $R; S=$?; "
              f"echo TOOK=$(( $(date +%s) - T0 )); exit $S")
    proc = _sh(script)
    line = assert_one_line_error(proc, 1)
    assert "MCAP writer" in line and "killed by signal 9" in line, line
    assert int(proc.stdout.split("TOOK=")[1].split()[0]) <= 10
    (log,) = tmp_path.glob("*.mcap")
    assert read_log(log, frames=False).ticks.shape[0] > 500   # the chunks written before the kill


# ------------------------------------------------------------------ damaged logs, impossible plants
@pytest.fixture(scope="module")
def a_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("intact")
    run = cli_json("run", "-e", str(S4), "-c", "pid", "--set", "experiment.duration=3", "--out", str(out))
    return Path(run["runs"][0]["mcap"])


def _corrupt(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    kind = rng.choice(("truncate", "flip", "block", "hole"))
    n = len(data)
    if kind == "truncate":
        return kind, data[:rng.randrange(8, n)]
    if kind == "flip":
        b = bytearray(data)
        for _ in range(rng.randrange(1, 12)):
            b[rng.randrange(8, n)] ^= 1 << rng.randrange(8)
        return kind, bytes(b)
    if kind == "block":
        at = rng.randrange(8, n - 4096)
        return kind, data[:at] + bytes(rng.randrange(256) for _ in range(4096)) + data[at + 4096:]
    at = rng.randrange(8, n - 1)
    return kind, data[:at] + data[min(n, at + rng.randrange(1, 60000)):]


def _call(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = tdc_hil_main(argv)   # in-process: an exception that escapes would fail the test right here
    out, err = capsys.readouterr()
    return code, out, err


def test_sixty_damaged_logs_never_crash_a_log_command_nor_pass_for_whole(a_log: Path, tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    data = a_log.read_bytes()
    whole = read_log(a_log, frames=False).ticks.shape[0]
    rng = random.Random(2026)
    seen = set()
    for case in range(60):
        kind, bad = _corrupt(data, rng)
        seen.add(kind)
        p = tmp_path / f"bad{case}.mcap"
        p.write_bytes(bad)
        for argv in (["info", str(p), "--json"], ["replay", str(p), "--offline", "--json"],
                     ["export", str(p), "-f", "log", "-o", str(tmp_path / f"bad{case}.log")],
                     ["compare", str(p), "--json"]):
            code, out, err = _call(argv, capsys)
            assert code in (0, 2), (case, kind, argv[0], code, err)
            if code == 2:
                lines = [ln for ln in err.splitlines() if ln.strip()]
                assert len(lines) == 1 and lines[0].startswith("tdc-hil: error:"), (case, kind, argv[0], err)
            if code == 0 and argv[0] == "info":
                info = json.loads(out)
                if info["complete"]:
                    assert info["ticks"] == whole, (case, kind, info)   # never a silently short log
                if info["ticks"] < whole:
                    assert not info["complete"] and (info["truncated"] or info["damaged"]), (case, kind, info)
    assert seen == {"truncate", "flip", "block", "hole"}


def test_an_overwritten_block_is_reported_as_damage_with_what_was_lost(a_log: Path, tmp_path: Path) -> None:
    data = a_log.read_bytes()
    at = len(data) // 3
    p = tmp_path / "block.mcap"
    p.write_bytes(data[:at] + os.urandom(4096) + data[at + 4096:])
    info = cli_json("info", str(p))
    assert info["damaged"] is True and info["complete"] is False and info["truncated"] is False
    assert info["ticks_missing"] > 0 and info["ticks"] + info["ticks_missing"] == 3000
    problem = info["problem"].lower()
    assert info["chunks_skipped"] >= 1 and ("crc" in problem or "corrupt" in problem), problem
    line = assert_one_line_error(cli("replay", str(p), "--offline"), 2)   # never a replay of a gapped log
    assert "ticks are missing" in line
    proc = cli("export", str(p), "-f", "log", "-o", str(tmp_path / "x.log"))
    assert proc.returncode == 0 and "damaged" in proc.stderr


def test_a_plant_the_drive_cannot_step_is_refused_at_load_time() -> None:
    line = assert_one_line_error(cli("run", "-e", str(S4), "-c", "pid", "--set", "plant.inertia=1e-12", "--no-log"))
    assert "plant: inertia 1e-12" in line and "steps stably only above" in line


# ------------------------------------------------------------------------------- exit statuses
def test_interrupts_end_with_128_plus_the_signal_and_a_finished_log(tmp_path: Path) -> None:
    for sig, status in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        proc = subprocess.Popen([PY, "-m", "tdc_hil", "run", "-e", str(S4), "-c", "pid", "--mode", "realtime",
                                 "--set", "experiment.duration=30", *STALL_TOLERANT, "--out", str(tmp_path / sig.name)],
                                cwd=ROOT, stderr=subprocess.PIPE, text=True)
        time.sleep(3)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == status, (sig, proc.returncode, err)
        assert "Traceback" not in err and f"interrupted by {sig.name}" in err
        (log,) = (tmp_path / sig.name).glob("*.mcap")
        got = read_log(log, frames=False)
        assert got.fault is not None and got.fault["cause"] == "interrupted" and not got.truncated
