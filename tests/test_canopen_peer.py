"""Our simulated CiA 402 drive against python canopen, an independent CANopen master (unmodified).

In-process over python-can's virtual bus (fast, every run), and as two processes over udp_multicast
(``python -m firmware_sim --profile cia402``), which needs the private network namespace ``make test``
runs in. The same checks over SocketCAN (vcan0) are in tests/test_canopen_socketcan.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from canopen_peer import DRIVE_EDS, PAPER_ARM, ROOT, LockstepSync, p402_run, relax, sdo_checks
from conftest import IN_VM, multicast_group

from firmware_sim.cia402 import Cia402Drive
from firmware_sim.main import DriveLoop
from tdc_hil.config.files import load_drive_file
from tdc_hil.wire.ports import namespace_is_isolated, open_bus, parse_bus_spec


@pytest.fixture()
def in_process() -> Iterator[tuple[canopen.Network, Cia402Drive]]:
    """Our drive in a thread on a python-can virtual channel, python canopen's network on the same one."""
    with drive_in_a_thread(PAPER_ARM) as both:
        yield both


@contextmanager
def drive_in_a_thread(plant: Path) -> Iterator[tuple[canopen.Network, Cia402Drive]]:
    channel = f"cia402-peer-{os.getpid()}-{time.monotonic_ns()}"
    port = open_bus(parse_bus_spec(f"virtual:{channel}"))
    drive = Cia402Drive(load_drive_file(plant), port.send, time.perf_counter, "lockstep")
    loop = DriveLoop(port, drive)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    drive.start()                     # boot-up messages, before the loop's thread touches the node
    thread = threading.Thread(target=loop.run, daemon=True)
    thread.start()
    time.sleep(0.05)
    try:
        yield network, drive
    finally:
        loop.running = False
        thread.join(2.0)
        network.disconnect()
        port.close()


def test_sdo_client_in_process(in_process: tuple[canopen.Network, Cia402Drive]) -> None:
    network, drive = in_process
    sdo_checks(network)
    assert drive.counters.sdo_requests > 20 and drive.axes[0].sdo.aborts_sent == 10 and drive.ft.sdo.aborts_sent == 1


def test_base_node_402_in_process(in_process: tuple[canopen.Network, Cia402Drive]) -> None:
    network, drive = in_process
    seen = p402_run(network, seconds=0.75)
    c = drive.counters
    assert c.syncs >= 1000 and c.bad_syncs == 0 and c.bad_rpdos == 0 and not c.faults
    assert seen["tpdo1"] >= 1000


def test_two_base_node_402s_drive_the_two_axes_of_one_device() -> None:
    """A two-axis device (``plant.kind: links``, nodes 1 and 2 and the F/T sensor 16) under two of
    python canopen's BaseNode402 masters on one SYNC: each brought to OPERATION ENABLED in CST through
    its own SDO, NMT and PDOs, each axis moving the way its own torque says (+50 Nm up, -50 Nm down at
    once), and each node's statusword its own."""
    with drive_in_a_thread(ROOT / "configs" / "experiments" / "links2.yaml") as (network, drive):
        assert [a.node_id for a in drive.axes] == [1, 2]
        nodes = [BaseNode402(n, DRIVE_EDS) for n in (1, 2)]
        for node in nodes:
            network.add_node(node)
            relax(node, False)
            node.nmt.wait_for_heartbeat(2.0)
            node.setup_402_state_machine()
            assert [v.index for v in node.rpdo[1]] == [0x6040, 0x2000, 0x6060]
            assert node.rpdo[1].cob_id == 0x200 + node.id and node.tpdo[1].cob_id == 0x180 + node.id
        sync = LockstepSync(network, nodes[0], 0.001, stall=0.1, others=nodes[1:])
        network.nmt.state = "OPERATIONAL"                  # one broadcast NMT start for the device
        for node in nodes:
            node.nmt.wait_for_heartbeat(2.0)
        sync.start()
        try:
            for node in nodes:
                node.check_statusword()
                node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
                node.state = "OPERATION ENABLED"
                assert node.state == "OPERATION ENABLED"
            start = [node.tpdo[1]["Position actual value"].raw for node in nodes]
            nodes[0].rpdo[1]["Target torque high resolution"].raw = 5_000_000      # axis 1: +50 Nm
            nodes[1].rpdo[1]["Target torque high resolution"].raw = -5_000_000     # axis 2: -50 Nm
            sync.wait_answers(500)
            moved = [node.tpdo[1]["Position actual value"].raw - s for node, s in zip(nodes, start)]
            states = [node.state for node in nodes]
            nodes[1].state = "SWITCH ON DISABLED"                                   # one axis off, alone
            assert nodes[1].state == "SWITCH ON DISABLED" and nodes[0].state == "OPERATION ENABLED"
            nodes[0].state = "SWITCH ON DISABLED"
        finally:
            sync.stop()
    rad = 2 * 3.141592653589793 / (1 << 20)
    assert states == ["OPERATION ENABLED"] * 2
    assert moved[0] * rad > 0.1 and moved[1] * rad < -0.1, moved    # each its own way, 0.5 s of the arm
    c = drive.counters
    assert c.syncs >= 500 and c.bad_syncs == 0 and c.bad_rpdos == 0 and not c.faults


def start_drive(bus: str, tmp_path: Path, network: canopen.Network) -> subprocess.Popen[str]:
    """``python -m firmware_sim --profile cia402`` on ``bus``; returns once both nodes have booted."""
    ready = tmp_path / "drive.ready"
    plant = PAPER_ARM
    if IN_VM:   # python canopen's SYNC thread may pause for seconds under TCG: not the watchdog's fault to find
        plant = tmp_path / "paper_arm.yaml"
        plant.write_text(PAPER_ARM.read_text().replace("watchdog_periods: 100", "watchdog_periods: 30000"))
    drive = subprocess.Popen([sys.executable, "-m", "firmware_sim", "--profile", "cia402", "--bus", bus,
                              "--plant", str(plant), "--mode", "lockstep", "--ready-file", str(ready)],
                             cwd=ROOT, stderr=subprocess.PIPE, text=True)
    booted: set[int] = set()
    done = threading.Event()

    def on_message(can_id: int, data: bytearray, timestamp: float) -> None:
        if bytes(data) == b"\x00":
            booted.add(can_id - 0x700)
            if {1, 16} <= booted:
                done.set()

    network.subscribe(0x701, on_message)
    network.subscribe(0x710, on_message)
    if not done.wait(120):
        drive.kill()
        pytest.fail(f"no boot-up from the drive: {drive.communicate()[1]}")
    network.unsubscribe(0x701)
    network.unsubscribe(0x710)
    return drive


def stop_drive(drive: subprocess.Popen[str]) -> str:
    drive.terminate()
    _, err = drive.communicate(timeout=30)
    assert drive.returncode == 0, err
    return err


@pytest.mark.multiprocess
@pytest.mark.skipif(not namespace_is_isolated(), reason="udp_multicast only inside a private network namespace "
                    "(make test, or tdc-hil netns -- pytest)")
def test_base_node_402_drives_a_separate_drive_process_over_udp_multicast(tmp_path: Path) -> None:
    group = multicast_group("cia402-peer")
    network = canopen.Network()
    network.connect(interface="udp_multicast", channel=group)
    try:
        drive = start_drive(f"udp_multicast:{group}", tmp_path, network)
        try:
            sdo_checks(network)
            network.nodes.clear()
            seen = p402_run(network, seconds=1.5)
        finally:
            err = stop_drive(drive)
    finally:
        network.disconnect()
    assert seen["tpdo1"] >= 2000, seen
    line = next(ln for ln in err.splitlines() if "stopped" in ln)
    syncs = int(line.split("stopped: ")[1].split(" SYNCs")[0])
    assert syncs >= 2000 and "faults none" in line and "(0 refused)" in line, line
