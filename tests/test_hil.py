"""Two real processes talking CAN: the drive (firmware_sim) and the controller (tdc-hil run).

Here the transport is python-can's udp_multicast inside a private network namespace whose only
link is loopback (``make test`` runs the suite in one; otherwise each command is wrapped). The same
tests run over SocketCAN where a vcan0 exists (``make test-socketcan`` provides one everywhere).
Timing figures are checked for presence and sanity with wide margins only: the machine is shared;
the targets live in ``benchmarks/``.
"""

from __future__ import annotations

import os

import pytest
from conftest import IN_VM, S4, STALL_TOLERANT, assert_one_line_error, cli, cli_json

UDP = "udp_multicast:239.74.163.2"
SHORT = ["--set", "experiment.duration=1.5"]

pytestmark = pytest.mark.multiprocess


def embedded(controller: str, *extra: str) -> dict:
    return cli_json("run", "-e", str(S4), "-c", controller, "--no-log", *extra)["runs"][0]


def test_lockstep_over_udp_multicast_equals_embedded() -> None:
    ref = embedded("tdcivf")
    got = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--bus", UDP, "--mode", "lockstep", "--no-log",
                   isolated=True)["runs"][0]
    assert got["bus"] == UDP and ref["bus"] == "embedded"
    assert got["ticks"] == ref["ticks"] == 6000
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad"):
        assert abs(got[key] - ref[key]) <= 1e-9, key
    assert got["drive_pid"] != os.getpid() and got["timing"]["lost_replies"] == 0
    # the same frames on both buses (lockstep heartbeats go by simulated time): the same measured load,
    # up to one idle heartbeat pair (0.003 %) should the host stall the run for 100 ms
    assert got["bus_load_basis"] == ref["bus_load_basis"] == "simulated"
    assert abs(got["bus_load_pct"] - ref["bus_load_pct"]) < 0.01, (got["bus_load_pct"], ref["bus_load_pct"])


def test_realtime_over_udp_multicast_is_a_separate_process_at_1khz(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--bus", UDP, "--mode", "realtime", *SHORT, *STALL_TOLERANT,
                   "--out", str(tmp_path), isolated=True)["runs"][0]
    t = out["timing"]
    assert out["ticks"] == 1500 and out["mode"] == "realtime"
    # sanity only, the 0.1 % target is a benchmark's: 922 Hz measured here while other jobs loaded the
    # host (lateness p50 90 ms); a realtime loop never runs ahead of its deadlines
    assert IN_VM or 100.0 < t["rate_hz"] < 1010.0, t     # (a VM without KVM runs slower; 479 Hz on a loaded day)
    for key in ("lateness_us", "rtt_us"):
        assert t[key]["p50"] is not None and 0 < t[key]["p99"] < 1e7   # under 10 s: sane, not a target
    assert t["rtt_us"]["p50"] > 0
    # ~4 frames of ~121 bits a tick on 1 Mbit/s: the frame set's load at 1 kHz, and what was measured on
    # the wire at the rate the loop kept (a host at half speed that evening: 19.6 % at a lower rate)
    nominal = out["bus_load_nominal_pct"]
    assert 30.0 < nominal < 70.0, out
    at_rate = nominal * t["rate_hz"] / 1000.0
    assert 0.5 * at_rate < out["bus_load_pct"] < 1.5 * at_rate, (out["bus_load_pct"], nominal, t["rate_hz"])
    # the drive was its own process, and its pid is in the run's metadata
    from mcap.reader import make_reader

    with open(out["mcap"], "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert int(meta["run"]["drive_pid"]) == out["drive_pid"] != int(meta["run"]["controller_pid"])


def test_three_controllers_in_turn_one_drive_each() -> None:
    runs = cli_json("run", "-e", str(S4), "-c", "pid,afc,tdcivf", "--bus", UDP, "--mode", "lockstep",
                    "--no-log", *SHORT, isolated=True)["runs"]
    assert [r["controller"] for r in runs] == ["pid", "afc", "tdcivf"]
    assert len({r["drive_pid"] for r in runs}) == 3
    for r in runs:
        assert r["ticks"] == 1500 and r["timing"]["lost_replies"] == 0


def test_external_drive_on_the_bus(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A drive started separately (as a real one would be) and a controller that only talks to it."""
    import subprocess
    import sys

    from conftest import ROOT

    from tdc_hil.host.netns import isolated_command

    script = (f"{sys.executable} -m firmware_sim --bus {UDP} --plant {S4} --mode lockstep & "
              f"DRIVE=$!; {sys.executable} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode lockstep "
              f"--drive external --no-log --json {' '.join(SHORT)}; S=$?; kill $DRIVE; wait $DRIVE; exit $S")
    proc = subprocess.run(isolated_command(["sh", "-c", script]), capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    import json

    run = json.loads(proc.stdout)["runs"][0]
    assert run["ticks"] == 1500 and run["drive_pid"] is None
    assert "firmware_sim: node 1 stopped" in proc.stderr


def test_an_external_drive_on_the_other_clock_is_refused_before_any_torque(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A realtime drive under a lockstep controller (and the reverse) is not a loop: the heartbeat's
    lockstep bit tells, and the controller refuses with one line, exit 2, before enabling the drive."""
    import subprocess
    import sys

    from conftest import ROOT

    from tdc_hil.host.netns import isolated_command
    from tdc_hil.logs.reader import read_log

    for drive_mode, run_mode in (("realtime", "lockstep"), ("lockstep", "realtime")):
        out = tmp_path / run_mode
        script = (f"{sys.executable} -m firmware_sim --bus {UDP} --plant {S4} --mode {drive_mode} 2>/dev/null & "
                  f"DRIVE=$!; {sys.executable} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode {run_mode} "
                  f"--drive external --out {out} {' '.join(SHORT)}; S=$?; kill $DRIVE; wait $DRIVE; exit $S")
        proc = subprocess.run(isolated_command(["sh", "-c", script]), capture_output=True, text=True, cwd=ROOT,
                              timeout=120)
        line = assert_one_line_error(proc)
        assert f"runs the {drive_mode} clock but this run is {run_mode}" in line and f"--mode {run_mode}" in line
        (log,) = out.glob("*.mcap")
        data = read_log(str(log))
        assert data.metadata["fault"]["cause"] == "refused"
        assert not [f for f in data.frames if f["direction"] == "tx" and f["id"] == 0x201]  # not one command


def test_no_drive_on_the_bus_is_a_clean_fault() -> None:
    proc = cli("run", "-e", str(S4), "-c", "pid", "--bus", UDP, "--drive", "external", "--no-log",
               "--set", "runtime.handshake_timeout=0.5", isolated=True)
    assert proc.returncode == 1, proc.stderr
    assert "no heartbeat from drive node 1" in proc.stderr and "Traceback" not in proc.stderr
