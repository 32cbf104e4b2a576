"""What the logs and figures say is what happened on the bus: transmit stamps before the replies they
cause, a bus load counted from every frame over the time that passed, the run's channel in exports,
the ASC header's date, and a replay that does not impersonate a live node."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest
from conftest import ROOT, S4, STALL_TOLERANT, assert_one_line_error, cli, cli_json, seq_of
from test_busload import canframelen_exact

from tdc_hil.config.files import load_experiment
from tdc_hil.logs.canfile import export_frames, read_frames, recorded_channel
from tdc_hil.logs.reader import read_log
from tdc_hil.loop.bench import run_one
from tdc_hil.loop.clock import FakeClock
from tdc_hil.wire.busload import BusLoadMeter, frame_bits
from tdc_hil.wire.frames import Codec, Control, Function, classify
from tdc_hil.wire.ports import BusSpec, is_virtual, parse_bus_spec

UDP = "udp_multicast:239.74.163.7"


@pytest.fixture(scope="module")
def loaded_udp_log(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A lockstep run over udp_multicast with both CPUs kept busy by two other processes."""
    out = tmp_path_factory.mktemp("truth")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        run = cli_json("run", "-e", str(S4), "-c", "pid", "--bus", UDP, "--mode", "lockstep",
                       "--set", "experiment.duration=2", "--out", str(out), isolated=True)["runs"][0]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return str(run["mcap"])


def replies_stamped_after_their_commands(path: str) -> int:
    """Assert that every reply (encoder, F/T) in the log at ``path`` is stamped after the command with
    its seq; the number of replies checked. (Also used on vcan0 by tests/test_socketcan.py.)"""
    log = read_log(path)
    sent: dict[int, int] = {}
    checked = 0
    for f in log.frames:
        seq = seq_of(f["id"], f["data"])
        if seq is None:
            continue
        if f["direction"] == "tx":
            sent[seq] = f["ts_ns"]
        elif seq in sent:
            assert f["ts_ns"] > sent[seq], (hex(f["id"]), seq, f["ts_ns"] - sent[seq])
            checked += 1
    return checked


def test_every_reply_is_stamped_after_the_command_it_answers(loaded_udp_log: str) -> None:
    assert replies_stamped_after_their_commands(loaded_udp_log) >= 3 * 2000   # every reply of the 2000 ticks


def test_every_reply_of_a_realtime_run_under_load_is_stamped_after_its_command(tmp_path: Path) -> None:
    """Realtime, where the drive answers on its own clock: with both CPUs kept busy."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        run = cli_json("run", "-e", str(S4), "-c", "pid", "--bus", UDP, "--mode", "realtime", *STALL_TOLERANT,
                       "--set", "experiment.duration=2", "--out", str(tmp_path), isolated=True)["runs"][0]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    checked = replies_stamped_after_their_commands(run["mcap"])
    # the replies that came (a loaded host may lose some: counted, and not what this checks)
    assert checked >= 3 * (run["ticks"] - run["timing"]["lost_replies"]) - 3 > 0, (checked, run["timing"])


def _tick_frames(path: str) -> tuple[list[dict], int]:
    """The frames the run's bus load counts: from the first tick's command to the torque-off command."""
    log = read_log(path)
    seqs = log.column("seq")
    first, last = int(seqs[0]), int(seqs[-1])
    tx = [i for i, f in enumerate(log.frames) if f["direction"] == "tx" and classify(f["id"])
          and classify(f["id"])[0] is Function.TORQUE_CMD]
    start = next(i for i in tx if seq_of(log.frames[i]["id"], log.frames[i]["data"]) == first)
    stop = next(i for i in tx if seq_of(log.frames[i]["id"], log.frames[i]["data"]) == (last + 1) & 0xFFFF)
    return log.frames[start:stop], len(seqs)


def test_bus_load_counts_every_frame_of_the_run_exactly(tmp_path: Path) -> None:
    run = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--out", str(tmp_path))["runs"][0]
    frames, ticks = _tick_frames(run["mcap"])
    bits = sum(canframelen_exact(f["id"], bytes(f["data"])) for f in frames)   # the oracle, frame by frame
    assert run["bus_load_pct"] == round(100.0 * bits / (ticks * 1e-3) / 1e6, 3)
    assert run["bus_load_basis"] == "simulated" and run["bus_load_pct"] == run["bus_load_nominal_pct"]
    again = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--no-log")["runs"][0]
    assert again["bus_load_pct"] == run["bus_load_pct"]     # lockstep: the same frames, the same load
    summary = cli_json("info", run["mcap"])["summary"]     # the log's info says the same three
    assert (summary["bus_load_pct"], summary["bus_load_nominal_pct"], summary["bus_load_basis"]) == (
        run["bus_load_pct"], run["bus_load_nominal_pct"], "simulated")


def test_a_slow_realtime_run_measures_the_load_it_really_made() -> None:
    """At a quarter of the rate a quarter of the bits per second reach the bus: measured, not assumed."""
    clock = FakeClock(start=5.0)

    class Slow:
        def tick(self, row: tuple[float, ...]) -> None:
            clock.stall(4e-3)   # every tick ends 4 ms after it started: the next starts then, 3 ms late

    exp = load_experiment(str(S4), ["experiment.duration=1"], ("pid",))
    result, _ = run_one(exp, "pid", parse_bus_spec(None), "realtime", sink_factory=lambda f, p: Slow(),
                        clock=clock)
    load = result.bus_load
    assert load.basis == "wall" and result.ticks == 1000
    assert load.measured_pct == pytest.approx(load.nominal_pct / 4, rel=0.01)
    assert 40.0 < load.nominal_pct < 55.0
    # the run's table says both, each its own figure
    from tdc_hil.study.tables import run_table

    header, _, row = run_table([result]).splitlines()[:3]
    assert header.rstrip().endswith("bus %  nominal %")
    assert row.split()[-2:] == [f"{load.measured_pct:.2f}", f"{load.nominal_pct:.2f}"]


def test_the_meter_agrees_with_canframelen_on_every_kind_of_frame() -> None:
    import random

    rng = random.Random(11)
    meter = BusLoadMeter()
    expected = 0
    for _ in range(3000):
        fid = rng.randrange(0x800)
        data = bytes(rng.choice((0, 255, rng.randrange(256))) for _ in range(rng.randrange(9)))
        meter(0.0, fid, data, rng.random() < 0.5)
        expected += canframelen_exact(fid, data)
    meter(0.0, 0x20000001, bytes(8), False)     # an error frame is no frame on the wire
    assert meter.load_percent(1.0) == pytest.approx(100.0 * expected / 1e6) and meter.frames == 3000


def test_worst_case_is_canbusload_2020s() -> None:
    assert frame_bits(0x123, bytes(8), mode="worstcase") == 135          # can-utils 2020.11 canframelen
    assert frame_bits(0x123, bytes(8), extended=True, mode="worstcase") == 160
    assert frame_bits(0x123, b"", mode="worstcase") == 55


# ------------------------------------------------------------------------------------- export
@pytest.fixture(scope="module")
def embedded_log(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("export")
    return str(cli_json("run", "-e", str(S4), "-c", "pid", "--set", "experiment.duration=0.3",
                        "--out", str(out))["runs"][0]["mcap"])


def test_export_writes_the_runs_channel_or_the_one_asked_for(embedded_log: str, tmp_path: Path) -> None:
    assert recorded_channel("vcan0") == "vcan0" and recorded_channel("socketcan:vcan1") == "vcan1"
    assert recorded_channel("udp_multicast:239.1.2.3") == "can0" and recorded_channel("embedded") == "can0"
    default = tmp_path / "default.log"
    export_frames(embedded_log, "log", str(default))
    assert {line.split()[1] for line in default.read_text().splitlines()} == {"can0"}
    proc = cli("export", embedded_log, "-f", "log", "-o", str(tmp_path / "named.log"), "--channel", "vcan3")
    assert proc.returncode == 0, proc.stderr
    lines = (tmp_path / "named.log").read_text().splitlines()
    assert lines and {line.split()[1] for line in lines} == {"vcan3"}
    assert {m.channel for m in read_frames(str(tmp_path / "named.log"))} == {"vcan3"}   # python-can's reader
    assert_one_line_error(cli("export", embedded_log, "-f", "log", "-o", str(tmp_path / "x.log"), "--channel", "a b"))
    # ASC and BLF number channels from 1: python-can's writers make vcan3 their channel 4, its readers read 3
    for fmt in ("asc", "blf"):
        out = tmp_path / f"named.{fmt}"
        assert cli("export", embedded_log, "-f", fmt, "-o", str(out), "--channel", "vcan3").returncode == 0
        assert {m.channel for m in read_frames(str(out))} == {3}, fmt
    proc = cli("export", embedded_log, "-f", "csv", "-o", str(tmp_path / "named.csv"), "--channel", "vcan3")
    assert proc.returncode == 0 and "no channel column" in proc.stderr, proc.stderr


def test_the_asc_header_dates_the_recording_not_the_export(embedded_log: str, tmp_path: Path) -> None:
    out = tmp_path / "run.asc"
    time.sleep(1.1)   # the export happens at least a second after the recording
    export_frames(embedded_log, "asc", str(out))
    start = datetime.fromisoformat(read_log(embedded_log).run["start_time"]).astimezone().replace(tzinfo=None)
    header = out.read_text().splitlines()[0]
    assert header.startswith("date ")
    written = datetime.strptime(header[len("date "):], "%a %b %d %H:%M:%S.%f %Y")
    assert abs((written - start).total_seconds()) < 0.001, (header, start)
    trigger = next(ln for ln in out.read_text().splitlines() if ln.startswith("Begin Triggerblock"))
    first = datetime.strptime(trigger[len("Begin Triggerblock "):], "%a %b %d %H:%M:%S.%f %Y")
    assert 0.0 <= (first - written).total_seconds() < 5.0    # the first frame came after the start


# ------------------------------------------------------------------------------------- replay
def test_virtual_is_what_the_kernel_says_not_the_name(tmp_path: Path) -> None:
    sysfs = tmp_path / "class" / "net"
    sysfs.mkdir(parents=True)
    (tmp_path / "devices" / "virtual" / "net" / "vcan0").mkdir(parents=True)
    (tmp_path / "devices" / "pci0000:00" / "net" / "vcan9").mkdir(parents=True)
    os.symlink(tmp_path / "devices" / "virtual" / "net" / "vcan0", sysfs / "vcan0")
    os.symlink(tmp_path / "devices" / "pci0000:00" / "net" / "vcan9", sysfs / "vcan9")   # a USB adapter so named
    assert is_virtual(BusSpec("socketcan", "vcan0", "vcan0"), str(sysfs))
    assert not is_virtual(BusSpec("socketcan", "vcan9", "vcan9"), str(sysfs))
    assert not is_virtual(BusSpec("socketcan", "vcan7", "vcan7"), str(sysfs))           # not there at all
    assert is_virtual(parse_bus_spec(UDP)) and is_virtual(parse_bus_spec("virtual:x"))
    assert not is_virtual(parse_bus_spec("pcan:PCAN_USBBUS1"))


@pytest.mark.multiprocess
def test_replay_sends_the_controllers_side_and_never_impersonates_a_live_drive(embedded_log: str) -> None:
    from tdc_hil.host.netns import isolated_command

    py = sys.executable
    replay = f"{py} -m tdc_hil replay {embedded_log} --bus {UDP} --json"
    script = (f"{py} -m firmware_sim --bus {UDP} --plant {S4} --mode lockstep & DRIVE=$!; "
              f"{py} tests/bus_listener.py {UDP} 100 --until-heartbeat; "
              f"{replay} --direction rx; echo RX=$?; {replay}; echo TX=$?; kill $DRIVE; wait $DRIVE")
    proc = subprocess.run(isolated_command(["sh", "-c", script]), capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    out = proc.stdout
    assert "RX=2" in out and "TX=0" in out, (out, proc.stderr)
    refused = [ln for ln in proc.stderr.splitlines() if "refusing to impersonate" in ln]
    assert len(refused) == 1 and "node 1 is alive" in refused[0] and "Traceback" not in proc.stderr
    said = [ln for ln in proc.stderr.splitlines() if ln.startswith("tdc-hil: replaying")]
    assert len(said) == 1 and "tx frames" in said[0] and "TORQUE_CMD node 1" in said[0]
    import json

    doc = json.loads(out[out.index("{"):out.rindex("}") + 1])
    assert doc["direction"] == "tx" and doc["ids"] == ["TORQUE_CMD node 1 (0x201)"]
    assert doc["frames_sent"] == len([f for f in read_log(embedded_log).frames if f["direction"] == "tx"])


class _HeardPort:
    """A port that has heard ``frames`` (then nothing): what a replay's listen finds on the bus."""

    def __init__(self, frames: list[tuple[int, bytes]]) -> None:
        self.frames = list(frames)

    def recv(self, timeout: float) -> tuple[int, bytes, float] | None:
        return (*self.frames.pop(0), 0.0) if self.frames else None


def test_a_replay_refuses_to_command_a_drive_another_master_is_commanding() -> None:
    """Replaying the controller's side while another controller commands node 1: its TORQUE_CMD is
    heard; a drive's own frames are not ours to replay in tx, so its heartbeat alone refuses nothing."""
    from tdc_hil.logs.replay import nodes_answering

    codec = Codec()
    command = codec.torque_command(1, 5, 0.5, Control.ENABLE)
    drive_heartbeat = codec.heartbeat(1, 1, 1, 0, 100)
    ours = {command[0]}
    found = nodes_answering(_HeardPort([drive_heartbeat, command]), ours, 1.0)   # type: ignore[arg-type]
    assert list(found.values()) == ["TORQUE_CMD node 1 (0x201) is already being sent by another node"]
    assert nodes_answering(_HeardPort([drive_heartbeat]), ours, 1.0) == {}   # type: ignore[arg-type]
    # the drive's side (rx) refused by the drive's heartbeat: that node is alive
    encoder = codec.encoder(1, 5, 100, 1)
    found = nodes_answering(_HeardPort([drive_heartbeat]), {encoder[0]}, 1.0)   # type: ignore[arg-type]
    assert list(found.values()) == ["node 1 is alive on the bus (its HEARTBEAT 0x701)"]
