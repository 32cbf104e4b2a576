"""The bench against can-utils itself on a real vcan0 (``make test-socketcan`` puts Debian's can-utils on
the VM's PATH): candump of a live run decoded with our DBC by cantools, canplayer of our export without
a mapping, canbusload's exact bit count against ours and against the run's ``bus_load_pct``.

Skipped where there is no vcan0 or no can-utils (the reason says which).
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import cantools
import pytest
from conftest import CAN_CHANNEL, IN_VM, ROOT, S4, cli, cli_json, seq_of, socketcan_skip_reason

from tdc_hil.logs.reader import read_log
from tdc_hil.wire.busload import frame_bits
from tdc_hil.wire.frames import Codec, Function, TorqueCommand, classify

_reason = socketcan_skip_reason(CAN_CHANNEL)
if _reason is None and shutil.which("candump") is None:
    _reason = "can-utils not on PATH (make test-socketcan provides Debian's can-utils in the VM)"
pytestmark = [pytest.mark.socketcan, pytest.mark.skipif(_reason is not None, reason=_reason or "")]

DBC = ROOT / "configs" / "tdc_hil.dbc"
BITRATE = 1_000_000
# Python runs 15-20x slower in the VM: a lockstep reply may take long (tests/test_socketcan.py)
VM_LIMITS = ["--set", "runtime.lockstep_timeout=30", "--set", "drive.watchdog_periods=30000"]
SETTLE = 3.0 if IN_VM else 1.5        # for candump/canbusload to start, and canbusload's last 1 s interval


@contextmanager
def can_utils_capture(tmp: Path, busload: bool = False) -> Iterator[dict[str, Path]]:
    """candump -L (and canbusload -e, and canbusload in its default worst-case mode) on the channel while
    the block runs; stopped by SIGINT after."""
    files = {"candump": tmp / "candump.log", "canbusload": tmp / "canbusload.txt",
             "canbusload_worst": tmp / "canbusload_worst.txt"}
    procs = [subprocess.Popen(["candump", "-L", CAN_CHANNEL], stdout=files["candump"].open("w"),
                              stderr=subprocess.PIPE, text=True)]
    if busload:
        procs.append(subprocess.Popen(["canbusload", "-e", f"{CAN_CHANNEL}@{BITRATE}"],
                                      stdout=files["canbusload"].open("w"), stderr=subprocess.PIPE, text=True))
        procs.append(subprocess.Popen(["canbusload", f"{CAN_CHANNEL}@{BITRATE}"],
                                      stdout=files["canbusload_worst"].open("w"), stderr=subprocess.PIPE, text=True))
    time.sleep(SETTLE)
    try:
        yield files
    finally:
        time.sleep(SETTLE)
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            _, err = p.communicate(timeout=30)
            assert p.returncode in (0, 1, -signal.SIGINT, 130), err


def candump_frames(path: Path) -> list[tuple[int, bytes, float]]:
    """The frames of a candump -L file, read by python-can's own reader."""
    return [(m.arbitration_id, bytes(m.data), m.timestamp) for m in can.CanutilsLogReader(str(path))]


def lockstep_run(tmp: Path, seconds: float = 0.3) -> dict:  # type: ignore[type-arg]
    return cli_json("run", "-e", str(S4), "-c", "pid", "--bus", CAN_CHANNEL, "--mode", "lockstep", "--out", str(tmp),
                    "--set", f"experiment.duration={seconds}", *VM_LIMITS, timeout=600)["runs"][0]


@pytest.fixture(scope="module")
def captured(tmp_path_factory: pytest.TempPathFactory) -> dict:  # type: ignore[type-arg]
    """One lockstep run on the channel, with candump and canbusload watching it."""
    tmp = tmp_path_factory.mktemp("canutils")
    with can_utils_capture(tmp, busload=True) as files:
        run = lockstep_run(tmp)
    return {"run": run, "frames": candump_frames(files["candump"]), "canbusload": files["canbusload"].read_text(),
            "canbusload_worst": files["canbusload_worst"].read_text()}


def test_candump_of_a_live_run_decodes_with_our_dbc_and_holds_every_logged_frame(captured: dict) -> None:  # type: ignore[type-arg]
    dumped = captured["frames"]
    log = read_log(captured["run"]["mcap"])
    logged = Counter((int(f["id"]), bytes(f["data"])) for f in log.frames)
    on_wire = Counter((fid, data) for fid, data, _ in dumped)
    assert not logged - on_wire                       # every frame the controller logged was on the wire
    commands = [(fid, data) for fid, data, _ in dumped if classify(fid) == (Function.TORQUE_CMD, 1)]
    assert len(commands) == sum(n for (fid, _), n in logged.items() if fid == 0x201) >= 300
    db = cantools.database.load_file(str(DBC))
    codec = Codec()
    for fid, data, _ in dumped:
        message = db.get_message_by_frame_id(fid)     # every frame on the bus is one of ours
        decoded = message.decode(data)
        if (fid, data) in set(commands):
            ours = codec.decode(fid, data)
            assert isinstance(ours, TorqueCommand)
            assert decoded["seq"] == ours.seq and abs(decoded["torque"] - ours.torque) < 1e-9, (decoded, ours)


def edge_heartbeats(frames: list[tuple[int, bytes, float]]) -> list[tuple[int, bytes, float]]:
    """The heartbeats at the head of ``frames``, up to the first frame of another kind."""
    out = []
    for frame in frames:
        entry = classify(frame[0])
        if entry is None or entry[0] is not Function.HEARTBEAT:
            break
        out.append(frame)
    return out


def canbusload_totals(text: str) -> tuple[int, int]:
    """(frames, bits) summed over canbusload's one-second lines for the channel."""
    lines = [ln.split() for ln in text.splitlines() if ln.strip().startswith(f"{CAN_CHANNEL}@")]
    assert lines, text
    return sum(int(x[1]) for x in lines), sum(int(x[2]) for x in lines)


def test_worst_case_bits_are_canbusloads_default_count_frame_for_frame(captured: dict) -> None:  # type: ignore[type-arg]
    frames_cbl, bits_cbl = canbusload_totals(captured["canbusload_worst"])
    dumped = captured["frames"]
    assert frames_cbl == len(dumped) > 0
    assert bits_cbl == sum(frame_bits(fid, data, mode="worstcase") for fid, data, _ in dumped)


def test_canbusload_counts_the_bits_we_count_and_bus_load_pct_is_them_over_the_run(captured: dict) -> None:  # type: ignore[type-arg]
    frames_cbl, bits_cbl = canbusload_totals(captured["canbusload"])
    dumped = captured["frames"]
    assert frames_cbl == len(dumped)
    assert bits_cbl == sum(frame_bits(fid, data, mode="exact") for fid, data, _ in dumped)   # bit for bit
    # bus_load_pct: every frame's exact bits from the first tick's command to the last tick's replies,
    # over the run's simulated time (lockstep)
    run = captured["run"]
    seqs = read_log(run["mcap"]).column("seq")
    first, last = int(seqs[0]), int(seqs[-1])
    start = next(i for i, (fid, data, _) in enumerate(dumped) if fid == 0x201 and seq_of(fid, data) == first)
    end = max(i for i, (fid, data, _) in enumerate(dumped) if fid != 0x201 and seq_of(fid, data) == last)
    bits = sum(frame_bits(fid, data, mode="exact") for fid, data, _ in dumped[start:end + 1])
    # the meter counts from the loop's first tick to its last, which is a little wider than the frames
    # of the first and the last tick: a heartbeat heard just before the first command or just after
    # the last reply is counted too (the slower the host, the likelier; two in the VM of stop 20)
    edge = sum(frame_bits(fid, data, mode="exact") for fid, data, _ in
               edge_heartbeats(dumped[:start][::-1]) + edge_heartbeats(dumped[end + 1:]))
    # and at the other end, the loop ends once its last tick is complete (the encoder and the F/T frame
    # it awaits): a frame of that tick that comes after, the moment frame, is on the wire in the window
    # but after the loop's time (once 122 bits short in the VM)
    last_encoder = max(i for i, (fid, data, _) in enumerate(dumped[:end + 1])
                       if classify(fid) == (Function.ENCODER, 1) and seq_of(fid, data) == last)
    tail = sum(frame_bits(fid, data, mode="exact") for fid, data, _ in dumped[last_encoder + 1:end + 1])
    counted = run["bus_load_pct"] / 100 * BITRATE * run["ticks"] / 1000.0
    assert bits - tail - 120 <= counted <= bits + edge + 120, (run["bus_load_pct"], bits, edge, tail)


def test_canplayer_plays_our_export_without_a_mapping(tmp_path: Path) -> None:
    run = lockstep_run(tmp_path, 0.2)
    exported = tmp_path / "run.log"
    proc = cli("export", run["mcap"], "--format", "log", "-o", str(exported))
    assert proc.returncode == 0, proc.stderr
    assert f" {CAN_CHANNEL} " in exported.read_text().splitlines()[0]     # the bus the run used
    expected = [(fid, data) for fid, data, _ in candump_frames(exported)]
    (tmp_path / "play").mkdir()
    with can_utils_capture(tmp_path / "play") as files:
        play = subprocess.run(["canplayer", "-I", str(exported)], capture_output=True, text=True, timeout=300)
    assert play.returncode == 0, play.stderr
    assert [(fid, data) for fid, data, _ in candump_frames(files["candump"])] == expected
