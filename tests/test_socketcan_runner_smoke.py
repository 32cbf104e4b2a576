"""Smoke tests proving a run happens on a real SocketCAN interface (vcan0).

They skip where AF_CAN or the interface is missing; ``scripts/socketcan_runner.py`` is what guarantees
they run (natively or inside a qemu VM) and fails loudly when it cannot.
"""

from __future__ import annotations

import os
import socket
import time

import pytest

pytestmark = pytest.mark.socketcan

CHANNEL = os.environ.get("TDC_HIL_CAN_CHANNEL", "vcan0")
ARPHRD_CAN = 280
RECV_TIMEOUT = 10.0  # generous: inside the emulated VM Python runs 15-20x slower


def _require_socketcan() -> None:
    if not hasattr(socket, "AF_CAN"):
        pytest.skip("this Python has no socket.AF_CAN; run via scripts/socketcan_runner.py")
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as e:
        pytest.skip(
            f"kernel has no SocketCAN (socket(AF_CAN) failed: {e}); run via scripts/socketcan_runner.py"
        )
    sock.close()
    if not os.path.exists(f"/sys/class/net/{CHANNEL}"):
        pytest.skip(f"no {CHANNEL} interface; run via scripts/socketcan_runner.py")


def test_raw_can_socket_binds_to_vcan() -> None:
    _require_socketcan()
    with open(f"/sys/class/net/{CHANNEL}/type") as fh:
        assert int(fh.read()) == ARPHRD_CAN, f"{CHANNEL} is not a CAN interface"
    with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
        sock.bind((CHANNEL,))
        assert sock.getsockname()[0] == CHANNEL


def test_python_can_frame_round_trip_on_vcan() -> None:
    _require_socketcan()
    can = pytest.importorskip("can")
    # Unusual ids and a marker payload, filtered, so other traffic on a shared vcan0 cannot confuse us.
    frames = [
        can.Message(
            arbitration_id=0x5A3, data=bytes([0xDE, 0xAD, 0xBE, 0xEF, 1, 2, 3, 4]), is_extended_id=False
        ),
        can.Message(arbitration_id=0x1ABCDE5, data=b"tdc-hil", is_extended_id=True),
    ]
    filters = [
        {
            "can_id": m.arbitration_id,
            "can_mask": 0x1FFFFFFF if m.is_extended_id else 0x7FF,
            "extended": m.is_extended_id,
        }
        for m in frames
    ]
    with (
        can.Bus(interface="socketcan", channel=CHANNEL) as tx,
        can.Bus(interface="socketcan", channel=CHANNEL, can_filters=filters) as rx,
    ):
        for sent in frames:
            tx.send(sent)
            deadline = time.monotonic() + RECV_TIMEOUT
            got = None
            while time.monotonic() < deadline:
                msg = rx.recv(timeout=deadline - time.monotonic())
                if msg is not None and bytes(msg.data) == bytes(sent.data):
                    got = msg
                    break
            assert got is not None, f"frame {sent} not received on {CHANNEL} within {RECV_TIMEOUT} s"
            assert got.arbitration_id == sent.arbitration_id
            assert got.is_extended_id == sent.is_extended_id
            assert bytes(got.data) == bytes(sent.data)
            assert got.dlc == len(sent.data)
            assert got.channel == CHANNEL
