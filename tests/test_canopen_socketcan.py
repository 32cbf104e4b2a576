"""The python canopen peer test over real SocketCAN (vcan0): our drive as its own process.

Skipped with the reason where the kernel has no CAN or there is no vcan0; ``make test-socketcan`` runs
it on a real vcan0 (natively or in the qemu VM, where TDC_HIL_IN_VM=1: python canopen's timeouts
are stretched there, function is checked, never timing).
"""

from __future__ import annotations

from pathlib import Path

import canopen
import pytest
from canopen_peer import p402_run, sdo_checks
from conftest import CAN_CHANNEL, IN_VM, socketcan_skip_reason
from test_canopen_peer import start_drive, stop_drive

_reason = socketcan_skip_reason(CAN_CHANNEL)
pytestmark = [pytest.mark.socketcan, pytest.mark.skipif(_reason is not None, reason=_reason or "")]


def test_base_node_402_drives_a_separate_drive_process_over_vcan0(tmp_path: Path) -> None:
    network = canopen.Network()
    network.connect(interface="socketcan", channel=CAN_CHANNEL)
    try:
        drive = start_drive(CAN_CHANNEL, tmp_path, network)
        try:
            sdo_checks(network, slow=IN_VM)
            network.nodes.clear()
            seen = p402_run(network, seconds=3.0 if IN_VM else 1.5, slow=IN_VM)
        finally:
            err = stop_drive(drive)
    finally:
        network.disconnect()
    assert seen["tpdo1"] >= (200 if IN_VM else 2000), seen
    assert "faults none" in err, err
