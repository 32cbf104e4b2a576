"""The bench over real SocketCAN (AF_CAN raw sockets on vcan0).

Skipped with the reason where the kernel has no CAN or there is no vcan0; ``make test-socketcan``
runs them on a real vcan0 everywhere (natively, or in a qemu VM on kernels without CAN, where
``TDC_HIL_IN_VM=1`` says Python runs 15-20x slower: these tests check function, never timing).
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from conftest import CAN_CHANNEL, ROOT, S4, cli_json, socketcan_skip_reason

from tdc_hil.wire.frames import Codec, Control, DriveFault, DriveState, Encoder, FaultCode, Function
from tdc_hil.wire.ports import open_bus, parse_bus_spec

_reason = socketcan_skip_reason(CAN_CHANNEL)
pytestmark = [pytest.mark.socketcan, pytest.mark.skipif(_reason is not None, reason=_reason or "")]
codec = Codec()
SHORT = ["--set", "experiment.duration=1.0"]
PAPER_ARM = ROOT / "configs" / "plants" / "paper_arm.yaml"
# Python runs 15-20x slower inside the VM, and the host deschedules the VM's vCPUs for up to a few
# hundred ms: a lockstep reply may take more than the 0.25 s default (a reply counted lost would be
# held, and the run would no longer equal the embedded one). Lockstep timing is not what these tests
# check, so its limits are wide here. (A spawned drive's slow start needs nothing: the controller waits
# for its process to open the bus, runtime.drive_start_timeout, before the handshake's clock starts.)
VM_LIMITS = ["--set", "runtime.lockstep_timeout=30",
              "--set", "drive.watchdog_periods=30000"]


def test_every_frame_type_through_af_can_and_back() -> None:
    spec = parse_bus_spec(CAN_CHANNEL)
    assert spec.interface == "socketcan"
    frames = [
        codec.torque_command(1, 77, -12.5, Control.ENABLE),
        codec.encoder(1, 77, 123456, int(DriveState.ENABLED)),
        codec.ft_force(16, 77, 1.0, -2.5, 30.0),
        codec.ft_torque(16, 77, 0.01, 0.0, -0.02),
        codec.fault(1, int(FaultCode.WATCHDOG), int(DriveState.FAULT), 0x10, 76, 0),
        codec.heartbeat(1, int(DriveState.ENABLED), 1, 5, 1000),
    ]
    raw = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)  # a plain kernel socket as a witness
    raw.bind((CAN_CHANNEL,))
    raw.settimeout(5.0)
    with open_bus(spec) as tx, open_bus(spec) as rx:
        for fid, data in frames:
            tx.send(fid, data)
        got = [rx.recv(5.0) for _ in frames]
        wire = [struct.unpack("=IB3x8s", raw.recv(16)) for _ in frames]
    raw.close()
    for (fid, data), frame, (can_id, dlc, payload) in zip(frames, got, wire):
        assert frame is not None and frame[0] == fid and frame[1] == data
        assert (can_id, dlc, payload) == (fid, 8, data)            # exactly these bytes on the wire
        assert codec.decode(frame[0], frame[1]) == codec.decode(fid, data)


def test_lockstep_over_vcan0_equals_the_embedded_run() -> None:
    ref = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--no-log", *SHORT)["runs"][0]
    got = cli_json("run", "-e", str(S4), "-c", "tdcivf", "--bus", CAN_CHANNEL, "--mode", "lockstep", "--no-log",
                   *SHORT, *VM_LIMITS, timeout=600)["runs"][0]
    assert got["bus"] == CAN_CHANNEL and got["ticks"] == ref["ticks"] == 1000
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad"):
        assert abs(got[key] - ref[key]) <= 1e-9, key


def test_every_reply_on_vcan0_is_stamped_after_its_command_under_load(tmp_path: Path) -> None:
    """Transmit stamps taken where the frame leaves, receive stamps the kernel's: on vcan0 a reply is
    never stamped before the command it answers, with both vCPUs kept busy (before the fix 632 of
    6002 commands were stamped after their replies). The two busy loops run at nice 10: they take every
    idle moment of both vCPUs, and the run is preempted by them, but in the VM's emulation two loops at
    the run's own priority starved it (its drive did not open the bus within 120 s)."""
    from test_bus_truth import replies_stamped_after_their_commands

    hogs = [subprocess.Popen([sys.executable, "-c", "import os; os.nice(10)\nwhile True: pass"]) for _ in range(2)]
    try:
        run = cli_json("run", "-e", str(S4), "-c", "pid", "--bus", CAN_CHANNEL, "--mode", "lockstep",
                       "--out", str(tmp_path), "--set", "experiment.duration=0.5", *VM_LIMITS, timeout=900)["runs"][0]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert run["ticks"] == 500
    assert replies_stamped_after_their_commands(run["mcap"]) >= 3 * 500


# The watchdog for this test: 2 s, not the plant's 100 ms. In the VM (TCG, 15-20x slower) the test's own
# Python between one reply and the next command once took longer than 100 ms, and the drive rightly
# tripped while the test was still "sending". What is checked is the behaviour, not the timeout's size.
WATCHDOG_PERIODS = 2000


def test_the_watchdog_takes_torque_off_when_commands_stop(tmp_path: Path) -> None:
    plant = yaml.safe_load(PAPER_ARM.read_text())
    plant["drive"]["watchdog_periods"] = WATCHDOG_PERIODS
    plant_file = tmp_path / "arm_slow_watchdog.yaml"
    plant_file.write_text(yaml.safe_dump(plant))
    timeout = WATCHDOG_PERIODS / plant["rate_hz"]
    drive = subprocess.Popen([sys.executable, "-m", "firmware_sim", "--bus", CAN_CHANNEL, "--plant", str(plant_file),
                              "--mode", "realtime"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        with open_bus(parse_bus_spec(CAN_CHANNEL)) as port:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:  # the drive's first heartbeat (Python starts slowly in a VM)
                frame = port.recv(1.0)
                if frame and frame[0] == int(Function.HEARTBEAT) + 1:
                    break
            else:
                pytest.fail("no heartbeat from the drive")
            replies = []
            for seq in range(1, 6):
                port.send(*codec.torque_command(1, seq, 2.0, Control.ENABLE))
                end = time.monotonic() + 10
                while time.monotonic() < end:
                    frame = port.recv(1.0)
                    if frame and frame[0] == 0x181:
                        replies.append(codec.decode(*frame[:2]))
                        break
            assert replies and all(isinstance(r, Encoder) and r.state is DriveState.ENABLED for r in replies)
            stopped = time.monotonic()
            fault = None
            while time.monotonic() < stopped + 30 and fault is None:  # commands stop: the watchdog must act
                frame = port.recv(1.0)
                if frame and frame[0] == 0x081:
                    fault = codec.decode(*frame[:2])
            assert isinstance(fault, DriveFault) and fault.code == FaultCode.WATCHDOG
            assert fault.state == DriveState.FAULT
            waited = time.monotonic() - stopped
            assert waited >= 0.5 * timeout  # not before its timeout (less the reply's way back, widely)
            port.send(*codec.torque_command(1, 6, 50.0, Control.ENABLE))  # no reset: stays off
            while True:
                frame = port.recv(10.0)
                assert frame is not None
                if frame[0] == 0x181:
                    assert codec.decode(*frame[:2]).state is DriveState.FAULT  # type: ignore[union-attr]
                    break
    finally:
        drive.terminate()
        _, err = drive.communicate(timeout=60)
    assert "'WATCHDOG': 1" in err


def _rx_dropped(channel: str) -> int:
    """The frames the kernel dropped on their way in on ``channel`` (the softirq backlog's overflow)."""
    return int(Path(f"/sys/class/net/{channel}/statistics/rx_dropped").read_text())


def test_replay_of_a_log_onto_vcan0_is_received_frame_for_frame(tmp_path: Path) -> None:
    """Every frame of the log reaches a listener, in order, while a hundred other sockets on vcan0 (each
    frame's delivery a hundred copies: the kernel's receive slow, as on a slow host) hear them too.

    The replay runs at SCHED_FIFO and, in the VM, behind its log. Before it rested its CPU, the kernel
    (Linux 6.1) left the receive of its frames to ksoftirqd on the replayer's CPU once that was woken,
    ksoftirqd never ran, the backlog filled at 1000 frames and the rest were dropped: CI lost the last
    211 of 1217 this way, and with these sockets 4 of 9 runs here dropped 131-211 (rx_dropped), none of
    13 once the replayer rests."""
    run = cli_json("run", "-e", str(S4), "-c", "pid", "--out", str(tmp_path), "--set", "experiment.duration=0.3")
    log = run["runs"][0]["mcap"]
    from tdc_hil.logs.reader import read_log

    expected = [(f["id"], bytes(f["data"])) for f in sorted(read_log(log).frames, key=lambda f: f["ts_ns"])]
    received: list[tuple[int, bytes]] = []
    ready, replayed = threading.Event(), threading.Event()

    def listen() -> None:
        # until the replay has returned and the socket is drained: the replay's own start-up (a Python
        # process, its imports, the log read, its listen) can take tens of seconds in the VM, so no
        # idle timeout may end the listening before the first frame
        with open_bus(parse_bus_spec(CAN_CHANNEL)) as port:
            ready.set()
            while len(received) < len(expected):
                frame = port.recv(1.0)
                if frame is not None:
                    received.append((frame[0], frame[1]))
                elif replayed.is_set():
                    return

    others = []
    for _ in range(100):
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.bind((CAN_CHANNEL,))
        others.append(sock)
    t = threading.Thread(target=listen)
    t.start()
    ready.wait(30)
    dropped = _rx_dropped(CAN_CHANNEL)
    # both directions: nothing answers for node 1 or 16 on this vcan0, so the replay may play them too
    try:
        out = cli_json("replay", log, "--bus", CAN_CHANNEL, "--direction", "both", timeout=600)
    finally:
        replayed.set()
        t.join(120)
        for sock in others:
            sock.close()
    assert out["frames_sent"] == len(expected)
    assert (len(received), _rx_dropped(CAN_CHANNEL) - dropped) == (len(expected), 0), out
    assert received == expected
    json.dumps(out)
