"""What the peer tests ask of our drive through python canopen, the independent CANopen master.

Shared by tests/test_canopen_peer.py (in-process over python-can's virtual bus, two processes over
udp_multicast) and tests/test_socketcan.py's copy over vcan0; each function takes a connected
``canopen.Network`` with our drive (node 1) and F/T sensor (node 16) on it, just booted.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError

ROOT = Path(__file__).resolve().parent.parent
DRIVE_EDS = str(ROOT / "configs" / "tdc_hil_drive.eds")
FT_EDS = str(ROOT / "configs" / "tdc_hil_ft_sensor.eds")
PAPER_ARM = ROOT / "configs" / "plants" / "paper_arm.yaml"


def relax(node: canopen.RemoteNode, slow: bool) -> None:
    """Python runs 15-40x slower in the SocketCAN VM (TCG; 40x on a day this shared host ran at half
    its speed, when BaseNode402's 20x state-switch timeout ran out once): python canopen's timeouts
    60x longer there."""
    if not slow:
        return
    node.sdo.RESPONSE_TIMEOUT = 6.0
    for name in ("TIMEOUT_RESET_FAULT", "TIMEOUT_SWITCH_OP_MODE", "TIMEOUT_SWITCH_STATE_FINAL",
                 "TIMEOUT_SWITCH_STATE_SINGLE", "TIMEOUT_CHECK_TPDO"):
        if hasattr(node, name):
            setattr(node, name, 60 * getattr(node, name))


def abort_of(call: object, *args: object) -> int:
    with pytest.raises(SdoAbortedError) as info:
        call(*args)  # type: ignore[operator]
    return int(info.value.code)


def sdo_checks(network: canopen.Network, slow: bool = False) -> None:
    """python canopen's SDO client reads and writes our objects, segmented both ways, and gets CiA 301's
    abort code for each wrong access."""
    drive = network.add_node(1, DRIVE_EDS)
    ft = network.add_node(16, FT_EDS)
    relax(drive, slow)
    relax(ft, slow)
    assert drive.sdo[0x1000].raw == 0x00020192
    assert drive.sdo[0x1008].raw == "tdc-hil CiA 402 servo drive (simulated)"     # segmented upload
    assert [drive.sdo[0x1018][s].raw for s in (1, 2, 3, 4)] == [0, 0x402, 0x00010000, 1]
    assert drive.sdo[0x6502].raw == 1 << 9 and drive.sdo[0x6076].raw == 10_000
    assert drive.sdo[0x608F][1].raw == 1 << 20
    drive.sdo[0x1017].raw = 250
    assert drive.sdo[0x1017].raw == 250
    drive.sdo.download(0x1017, 0, (300).to_bytes(2, "little"), force_segment=True)   # segmented download
    assert drive.sdo[0x1017].raw == 300
    drive.sdo[0x6071].raw = -250                      # per mille of 10 Nm
    assert drive.sdo[0x2000].raw == -250_000          # the same demand in 1e-5 Nm
    drive.sdo[0x6071].raw = 0
    assert ft.sdo[0x1008].raw == "tdc-hil 6-axis F/T sensor (simulated)"
    assert abs(ft.sdo[0x2110].raw - 0.02) < 1e-9
    up, down = drive.sdo.upload, drive.sdo.download
    assert abort_of(up, 0x1234, 0) == 0x06020000                       # object does not exist
    assert abort_of(up, 0x1018, 9) == 0x06090011                       # sub-index does not exist
    assert abort_of(down, 0x6041, 0, b"\x01\x00") == 0x06010002        # read-only
    assert abort_of(down, 0x1008, 0, b"new name") == 0x06010002        # const, segmented
    assert abort_of(ft.sdo.upload, 0x2120, 0) == 0x06010001            # write-only
    assert abort_of(down, 0x6040, 0, b"\x0f\x00\x00\x00") == 0x06070012   # too long
    assert abort_of(down, 0x6040, 0, b"\x0f") == 0x06070013            # too short
    assert abort_of(down, 0x6060, 0, b"\x03") == 0x06090030            # mode not supported
    assert abort_of(down, 0x6072, 0, (40000).to_bytes(2, "little")) == 0x06090031
    assert abort_of(down, 0x60C2, 2, (-7).to_bytes(1, "little", signed=True)) == 0x06090032
    drive.nmt.state = "OPERATIONAL"
    assert abort_of(down, 0x1A00, 0, b"\x00") == 0x08000022            # remapping outside PRE-OPERATIONAL
    drive.nmt.state = "PRE-OPERATIONAL"
    drive.sdo[0x1017].raw = 100


def p402_run(network: canopen.Network, seconds: float = 1.5, slow: bool = False) -> dict[str, float]:
    """python canopen's BaseNode402 brings our drive to OPERATION ENABLED in mode 10 through SDO, NMT and
    PDOs, commands torque through RPDO1 and reads position from TPDO1 on a 1 ms SYNC; the link moves the
    way the torque says. Returns what it saw."""
    node = BaseNode402(1, DRIVE_EDS)
    network.add_node(node)
    relax(node, slow)
    node.nmt.wait_for_heartbeat(2.0)                    # the NMT state from the heartbeat: PRE-OPERATIONAL
    node.setup_402_state_machine()                      # reads every PDO's configuration by SDO
    assert [v.index for v in node.rpdo[1]] == [0x6040, 0x2000, 0x6060]
    assert [v.index for v in node.tpdo[1]] == [0x6041, 0x6064, 0x6061]
    node.tpdo[3].enabled = True                         # TPDO3 (torque actual per mille, error register)
    node.tpdo[3].trans_type = 1
    node.tpdo.save()                                    # PdoMap.save(): the remapping sequence
    assert node.sdo[0x1802][1].raw == 0x40000381
    received = {"tpdo1": 0}
    lock = threading.Lock()

    def on_tpdo1(_: object) -> None:
        with lock:
            received["tpdo1"] += 1

    node.tpdo[1].add_callback(on_tpdo1)
    node.nmt.state = "OPERATIONAL"
    node.nmt.wait_for_heartbeat(2.0)
    # 1 ms SYNC and RPDO1; 10 ms in the VM, where Python runs 15-40x slower: a drive that needs more
    # than a period per SYNC falls behind a queue of SYNCs and RPDOs, answers seconds late, and
    # BaseNode402, reacting to old statuswords, never settles (its state switch timed out there, at
    # any timeout, on a day this host ran at half its speed)
    period = 0.01 if slow else 0.001
    network.sync.start(period)
    node.rpdo[1].start(period)
    try:
        node.check_statusword()                         # the first TPDO1 after the SYNC started
        assert node.state == "SWITCH ON DISABLED"
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"
        start = node.tpdo[1]["Position actual value"].raw
        node.rpdo[1]["Target torque high resolution"].raw = 5_000_000       # +50 Nm
        time.sleep(seconds)
        node.check_statusword()
        assert node.statusword & 0x1000                                      # drive follows the command
        up = node.tpdo[1]["Position actual value"].raw
        torque_actual = node.tpdo[3]["Torque actual value"].raw              # per mille of 10 Nm
        node.rpdo[1]["Target torque high resolution"].raw = -5_000_000      # -50 Nm
        # on its way down (inc/s) within 0.15 s; in the VM the SYNC runs slower than 1 kHz: up to `seconds`
        turn = time.monotonic() + (seconds if slow else 0.15)
        while True:
            time.sleep(0.05)
            velocity = node.tpdo[2]["Velocity actual value"].raw
            if velocity < 0 or time.monotonic() > turn:
                break
        time.sleep(seconds)
        down = node.tpdo[1]["Position actual value"].raw
        node.state = "SWITCH ON DISABLED"
        assert node.state == "SWITCH ON DISABLED"
    finally:
        node.rpdo[1].stop()
        network.sync.stop()
    rad = 2 * 3.141592653589793 / (1 << 20)
    assert torque_actual == 5000
    assert up * rad > start * rad + 0.2, (start, up)      # +50 Nm against 20 Nm of Coulomb friction: up
    if not slow:
        # then -50 Nm: back down. Not asserted in the SocketCAN VM: its SYNC runs far below 1 kHz and
        # unevenly, so how far the arm has turned back after a wall-clock wait varies from run to run
        # (two of three CI runs there failed on it); make test asserts it in one process and over
        # udp_multicast between two processes (tests/test_canopen_peer.py)
        assert down < up - 1000, (up, down)
        assert velocity < 0, velocity
    with lock:
        return {"tpdo1": received["tpdo1"], "up_rad": up * rad, "down_rad": down * rad}
