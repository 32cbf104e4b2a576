"""The cia402 profile with two real processes: the controller (tdc-hil run --profile cia402) and the
drive (python -m firmware_sim --profile cia402), over udp_multicast in a private network namespace.

Spawned in lockstep (equal to the embedded run) and in realtime (a short run with the trips widened,
as tests/conftest.py STALL_TOLERANT), a drive started by hand (--drive external), drives the profile
must refuse before anything is enabled (one line, exit 2), and a third node's rogue frames, which
change nothing. Timing is checked for sanity only; the figures are benchmarks/.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import IN_VM, ROOT, S4, STALL_TOLERANT, assert_one_line_error, cli, cli_json

from tdc_hil.host.netns import isolated_command
from tdc_hil.logs.reader import read_log

UDP = "udp_multicast:239.74.163.4"
CIA = ["--profile", "cia402"]
pytestmark = pytest.mark.multiprocess


def _with_drive(drive_args: str, body: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """``body`` with a cia402 drive started by hand beside it (its summary goes to stderr at the end)."""
    script = (f"{sys.executable} -m firmware_sim --bus {UDP} --profile cia402 {drive_args} & D=$!; {body}; S=$?; "
              f"kill -TERM $D; wait $D; exit $S")
    return subprocess.run(isolated_command(["sh", "-c", script]), cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_lockstep_over_udp_multicast_equals_embedded_with_a_spawned_drive() -> None:
    short = ["--set", "experiment.duration=2"]
    ref = cli_json("run", "-c", "tdcivf", "--no-log", *CIA, *short)["runs"][0]
    got = cli_json("run", "-c", "tdcivf", "--no-log", *CIA, *short, "--bus", UDP, "--mode", "lockstep",
                   isolated=True)["runs"][0]
    assert got["bus"] == UDP and got["ticks"] == ref["ticks"] == 2000 and got["drive_pid"] != ref["drive_pid"]
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad"):
        assert got[key] == ref[key], key
    # the same frames on both buses (lockstep heartbeats go by SYNCs), the same measured load
    assert got["bus_load_basis"] == "simulated" and abs(got["bus_load_pct"] - ref["bus_load_pct"]) < 0.01
    assert got["timing"]["lost_replies"] == 0 and got["frames"]["late_replies"] == 0


# STALL_TOLERANT's 0.5 s is not enough for this host these days: other sessions' loads have stalled a
# process for 0.5-0.7 s, and then either side trips (the drive's watchdog or the controller's count of
# missing TPDOs, whichever comes first). This is a function test: widen both to 3 s.
PATIENT_REALTIME = [*STALL_TOLERANT, "--set", "drive.watchdog_periods=3000", "--set", "runtime.max_missed_replies=3000",
                    "--set", "runtime.heartbeat_timeout=5"]


def test_realtime_over_udp_multicast_at_1khz(tmp_path: Path) -> None:
    out = cli_json("run", "-c", "tdcivf", *CIA, "--bus", UDP, "--mode", "realtime", "--set", "experiment.duration=1.5",
                   *PATIENT_REALTIME, "--out", str(tmp_path), isolated=True)["runs"][0]
    t = out["timing"]
    assert out["ticks"] == 1500 and out["mode"] == "realtime" and "fault" not in out
    # sanity only, the 0.1 % target is a benchmark's: 922 Hz measured here while other jobs loaded the
    # host (lateness p50 90 ms); a realtime loop never runs ahead of its deadlines
    assert IN_VM or 100.0 < t["rate_hz"] < 1010.0, t     # (a VM without KVM runs slower; 479 Hz on a loaded day)
    assert 0 < t["rtt_us"]["p50"] < t["rtt_us"]["p99"] < 1e6
    # the frame set's load is the profile's; the measured one is over the wall time the loop took, so a
    # loaded host makes it smaller (30.2 % in one CI run at 1 kHz nominal), never larger
    assert 45.0 < out["bus_load_nominal_pct"] < 75.0 and out["bus_load_basis"] == "wall"
    assert 0.0 < out["bus_load_pct"] <= 1.05 * out["bus_load_nominal_pct"], out
    info = cli_json("info", out["mcap"])
    assert info["ticks"] == 1500 and info["complete"]


def test_an_external_drive_started_by_hand(tmp_path: Path) -> None:
    body = (f"sleep 0.3; {sys.executable} -m tdc_hil run -e {S4} -c pid --profile cia402 --bus {UDP} --mode lockstep "
            f"--drive external --no-log --json --set experiment.duration=1.5 > {tmp_path}/run.json")
    proc = _with_drive(f"--plant {S4} --mode lockstep", body)
    assert proc.returncode == 0, proc.stderr
    run = json.loads((tmp_path / "run.json").read_text())["runs"][0]
    assert run["ticks"] == 1500 and run["drive_pid"] is None and "fault" not in run
    summary = re.search(r"cia402 node 1 stopped: (\d+) SYNCs, (\d+) RPDOs \((\d+) refused\), (\d+) bad SYNCs", proc.stderr)
    assert summary is not None, proc.stderr
    assert int(summary[1]) == 1503 and int(summary[2]) == 1503 and summary[3] == summary[4] == "0"   # + bring-up, disable


def test_drives_that_cannot_run_this_experiment_are_refused_before_anything_is_enabled(tmp_path: Path) -> None:
    """A drive whose torque limit is below the experiment's (an SDO abort configuring 0x6072), and a drive on
    the other clock: one line, exit 2, the log finished with a refused fault record, no RPDO, no enable."""
    plant = yaml.safe_load(S4.read_text())
    plant["drive"]["torque_limit"] = 50.0
    weak = tmp_path / "weak.yaml"
    weak.write_text(yaml.safe_dump(plant))
    cases = [(f"--plant {weak} --mode lockstep", "lockstep",
              r"^tdc-hil: error: drive node 1: writing 0x6072:00 \(max torque\) = 30000: SDO abort 0x06090031 "
              r"\(value too high\); nothing was enabled$"),
             (f"--plant {S4} --mode realtime", "lockstep",
              r"drive node 1 on udp_multicast:\S+ runs the realtime clock but this run is lockstep: start the drive "
              r"with --mode lockstep")]
    for i, (drive, mode, message) in enumerate(cases):
        out = tmp_path / str(i)
        body = (f"sleep 0.3; {sys.executable} -m tdc_hil run -e {S4} -c pid --profile cia402 --bus {UDP} --mode {mode} "
                f"--drive external --out {out} --set experiment.duration=1")
        proc = _with_drive(drive, body)
        lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("firmware_sim")]
        line = assert_one_line_error(subprocess.CompletedProcess(proc.args, proc.returncode, proc.stdout,
                                                                 "\n".join(lines)))
        assert re.search(message, line), line
        assert re.search(r"cia402 node 1 stopped: 0 SYNCs, 0 RPDOs", proc.stderr), proc.stderr
        (log,) = out.glob("*.mcap")
        data = read_log(str(log))
        assert data.metadata["fault"]["cause"] == "refused"
        tx = [(f["id"], f["data"]) for f in data.frames if f["direction"] == "tx"]
        assert not [1 for fid, d in tx if fid in (0x080, 0x201) or fid == 0x601 and d[1:3] == b"\x40\x60"
                    and d[0] >> 5 == 1]                            # no SYNC, no RPDO, no controlword written


def test_rogue_frames_are_counted_never_applied(tmp_path: Path) -> None:
    """Malformed and short PDOs both ways, SYNCs of a second producer, PDOs of other nodes: counted by
    the controller and by the drive, and the lockstep run equals the run without them (each run with a
    fresh drive started by hand, so that its counters can be read)."""
    run = (f"{sys.executable} -m tdc_hil run -e {S4} -c tdcivf --profile cia402 --bus {UDP} --mode lockstep "
           f"--drive external --no-log --json --set experiment.duration=2")
    clean = _with_drive(f"--plant {S4} --mode lockstep", f"sleep 0.3; {run} > {tmp_path}/clean.json")
    body = (f"{sys.executable} {ROOT}/tests/cia402_rogue.py {UDP} 60 3000 & R=$!; sleep 0.5; {run} > "
            f"{tmp_path}/dirty.json; T=$?; kill $R; wait $R; test $T = 0")
    dirty = _with_drive(f"--plant {S4} --mode lockstep", body)
    assert clean.returncode == 0 and dirty.returncode == 0, clean.stderr + dirty.stderr
    ref = json.loads((tmp_path / "clean.json").read_text())["runs"][0]
    got = json.loads((tmp_path / "dirty.json").read_text())["runs"][0]
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad", "ticks"):
        assert got[key] == ref[key], key
    f = got["frames"]
    # (on udp_multicast the controller's port drops every frame with an id it sent itself, the echo of
    # its own: the second producer's SYNCs are seen only until the controller's first SYNC; the drive
    # sees them all. On CAN, which does not echo, the controller counts them all.)
    assert f["bad_pdos"] > 100 and f["foreign_syncs"] > 10 and f["foreign_frames"] > 100, f
    assert f["pdo_length_emcys"] >= 1 and f["late_replies"] == f["duplicate_replies"] == 0
    assert all(ref["frames"][k] == 0 for k in ("bad_pdos", "foreign_syncs", "foreign_frames", "pdo_length_emcys"))
    # the drive's side: bad SYNCs and refused RPDOs counted, never applied (else the run would differ)
    pattern = r"(\d+) SYNCs, (\d+) RPDOs \((\d+) refused\), (\d+) bad SYNCs"
    (syncs, rpdos, refused, bad_syncs), = [tuple(int(x) for x in m) for m in re.findall(pattern, dirty.stderr)]
    assert syncs == 2003 and refused > 50 and bad_syncs > 100 and rpdos - refused == 2003, dirty.stderr
    assert re.findall(pattern, clean.stderr) == [("2003", "2003", "0", "0")]


def test_no_drive_on_the_bus_is_a_clean_fault() -> None:
    proc = cli("run", "-c", "pid", *CIA, "--bus", UDP, "--drive", "external", "--no-log",
               "--set", "runtime.handshake_timeout=0.5", isolated=True)
    assert proc.returncode == 1, proc.stderr
    assert "no answer from drive node 1 (SDO read of 0x1000) within 0.5 s" in proc.stderr
    assert "Traceback" not in proc.stderr
