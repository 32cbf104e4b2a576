"""What the peer tests ask of our drive through python canopen, the independent CANopen master.

Shared by tests/test_canopen_peer.py (in-process over python-can's virtual bus, two processes over
udp_multicast) and tests/test_canopen_socketcan.py's copy over vcan0; each function takes a connected
``canopen.Network`` with our drive (node 1) and F/T sensor (node 16) on it, just booted.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import canopen
import pytest
from can.interfaces.udp_multicast import UdpMulticastBus
from can.typechecking import CanFilter
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError

ROOT = Path(__file__).resolve().parent.parent
DRIVE_EDS = str(ROOT / "configs" / "tdc_hil_drive.eds")
FT_EDS = str(ROOT / "configs" / "tdc_hil_ft_sensor.eds")
PAPER_ARM = ROOT / "configs" / "plants" / "paper_arm.yaml"
# What the master hears of the bus: our nodes' EMCYs, TPDOs 1-4, SDO responses and heartbeats, not its
# own frames. udp_multicast (python-can: "receive_own_messages ... CURRENTLY UNSUPPORTED") still hands a
# sender its own datagrams back, which a CAN controller never does; python canopen's PdoMap takes a
# frame on an RPDO's id, its own RPDO1 coming back, for new data and overwrites what BaseNode402 has just
# written there (unless its own periodic thread sends it).
DRIVE_FRAMES: list[CanFilter] = [
    *(CanFilter(can_id=emcy, can_mask=0x7FF) for emcy in (0x081, 0x090)),
    *(CanFilter(can_id=base, can_mask=0x780) for base in (0x180, 0x280, 0x380, 0x480, 0x580, 0x700))]


def relax(node: canopen.RemoteNode, slow: bool) -> None:
    """python canopen's timeouts (its documented class attributes, set on the instance) 5x longer on this
    host, which stalls a vCPU for up to ~250 ms (tests/conftest.py), longer than BaseNode402's 0.2 s wait
    for a TPDO; 60x in the SocketCAN VM, where Python runs 15-40x slower (TCG; 40x on a day this shared
    host ran at half its speed, when BaseNode402's 20x state-switch timeout ran out once)."""
    node.sdo.RESPONSE_TIMEOUT = 6.0 if slow else 1.5
    factor = 60 if slow else 5
    for name in ("TIMEOUT_RESET_FAULT", "TIMEOUT_SWITCH_OP_MODE", "TIMEOUT_SWITCH_STATE_FINAL",
                 "TIMEOUT_SWITCH_STATE_SINGLE", "TIMEOUT_CHECK_TPDO"):
        if hasattr(node, name):
            setattr(node, name, factor * getattr(type(node), name))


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


class LockstepSync:
    """The master's clock: python canopen's RPDO1 (``PdoMap.transmit()``) and then its SYNC
    (``SyncProducer.transmit()``), one pair every ``period``, never more than ``AHEAD`` SYNCs ahead of
    the drive's TPDO1 answers.

    Not ``network.sync.start(period)``: its thread sends by the wall clock whatever the drive does. Our
    drive needs ~0.37 ms of CPU a SYNC over udp_multicast (the SYNC, the RPDO and its own three TPDOs back
    from the multicast group through python-can's msgpack, three sends the kernel delivers to both
    processes); on this 2-core host under load (two busy loops besides the host's own) it got 20-30% of a
    core, answered 550-600 of the 1000 SYNCs a second, and fell ever further behind in its 4 MiB receive
    buffer, more than a second after 2.75 s: the statusword BaseNode402 waited for was that old, and its
    0.8 s state switch timed out (5 runs of 5 for an auditor). The SocketCAN VM fell behind the same way.
    Held to ``AHEAD`` SYNCs, the drive is never more than a few periods behind, however slowly it runs;
    in lockstep it advances one 0x60C2 period (1 ms) per SYNC whatever the wall clock does, so the run is
    counted in SYNCs, not seconds, and its motion does not depend on the host's load.

    A TPDO1 that does not come within ``stall`` (a lost datagram, or a stalled host) lets one more SYNC
    go, so a lost answer never stops the clock (the drive's watchdog would trip)."""

    AHEAD = 8

    def __init__(self, network: canopen.Network, node: BaseNode402, period: float, stall: float,
                 others: Sequence[BaseNode402] = ()) -> None:
        """``node``'s TPDO1 answers pace the SYNC; the RPDO1 of ``node`` and of ``others`` (more axes on
        the same SYNC) go out before each SYNC."""
        self.network = network
        self.node = node
        self.nodes = [node, *others]
        self.period = period
        self.stall = stall
        self.sent = 0
        self.answered = 0            # TPDO1s received
        self.excused = 0             # SYNCs let go without an answer
        self.cond = threading.Condition()
        self.stopping = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        node.tpdo[1].add_callback(self._answer)
        # python canopen (PdoMap.is_periodic): "if some external mechanism is used to transmit the PDO
        # regularly, its cycle time should be written to the period member"; BaseNode402 then updates
        # the controlword in RPDO1 and leaves sending it to us
        for each in self.nodes:
            each.rpdo[1].period = period

    def _answer(self, _: object) -> None:
        with self.cond:
            self.answered += 1
            self.excused = min(self.excused, max(0, self.sent - self.answered))
            self.cond.notify_all()

    def _ahead(self) -> int:
        return self.sent - self.answered - self.excused

    def _run(self) -> None:
        due = time.monotonic()
        while True:
            with self.cond:
                if not self.cond.wait_for(lambda: self.stopping or self._ahead() < self.AHEAD, self.stall):
                    self.excused += 1
                if self.stopping:
                    return
                self.sent += 1
            for each in self.nodes:              # the RPDOs first: the drive applies them at this SYNC
                each.rpdo[1].transmit()
            self.network.sync.transmit()
            due += self.period
            now = time.monotonic()
            if due > now:
                time.sleep(due - now)
            elif now - due > self.period:
                due = now                        # behind: go on from now, no burst to catch up

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        with self.cond:
            self.stopping = True
            self.cond.notify_all()
        self.thread.join(5.0)

    def wait_answers(self, count: int, until: Callable[[], bool] = lambda: False) -> int:
        """Wait for ``count`` more TPDO1s (or for ``until()``, checked after each); the TPDO1s waited."""
        with self.cond:
            mark = self.answered
            limit = time.monotonic() + 60.0 + 50 * count * self.period
            while self.answered < mark + count:
                remaining = limit - time.monotonic()
                assert remaining > 0, f"{self.answered - mark} of {count} TPDO1s, {self.sent} SYNCs sent"
                self.cond.wait(remaining)
                if until():
                    break
            return self.answered - mark


def p402_run(network: canopen.Network, seconds: float = 1.5, slow: bool = False) -> dict[str, float]:
    """python canopen's BaseNode402 brings our drive to OPERATION ENABLED in mode 10 through SDO, NMT and
    PDOs, commands torque through RPDO1 and reads position from TPDO1 on a 1 ms SYNC; the link moves the
    way the torque says. Each torque is held for ``seconds`` of SYNCs at the period (``seconds / period``
    SYNCs, counted: see :class:`LockstepSync`). Returns what it saw."""
    if isinstance(network.bus, UdpMulticastBus):
        network.bus.set_filters(DRIVE_FRAMES)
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
    # 1 ms SYNC and RPDO1; 10 ms in the VM, where Python runs 15-40x slower (the drive's lockstep period,
    # 0x60C2, stays 1 ms: a SYNC is 1 ms of the arm's time either way)
    period = 0.01 if slow else 0.001
    phase = max(1, round(seconds / period))             # SYNCs per torque
    turn_limit = 150                                    # SYNCs (0.15 s of the arm's time) to turn back
    sync = LockstepSync(network, node, period, stall=1.0 if slow else 0.1)
    node.nmt.state = "OPERATIONAL"
    node.nmt.wait_for_heartbeat(2.0)
    sync.start()
    try:
        node.check_statusword()                         # the first TPDO1 after the SYNC started
        assert node.state == "SWITCH ON DISABLED"
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"
        start = node.tpdo[1]["Position actual value"].raw
        node.rpdo[1]["Target torque high resolution"].raw = 5_000_000       # +50 Nm
        sync.wait_answers(phase)
        node.check_statusword()
        assert node.statusword & 0x1000                                      # drive follows the command
        up = node.tpdo[1]["Position actual value"].raw
        torque_actual = node.tpdo[3]["Torque actual value"].raw              # per mille of 10 Nm
        node.rpdo[1]["Target torque high resolution"].raw = -5_000_000      # -50 Nm
        # on its way down (inc/s, TPDO2) within 150 SYNCs
        turned = sync.wait_answers(turn_limit, lambda: node.tpdo[2]["Velocity actual value"].raw < 0)
        velocity = node.tpdo[2]["Velocity actual value"].raw
        sync.wait_answers(phase)
        down = node.tpdo[1]["Position actual value"].raw
        node.state = "SWITCH ON DISABLED"
        assert node.state == "SWITCH ON DISABLED"
    finally:
        sync.stop()
    rad = 2 * 3.141592653589793 / (1 << 20)
    assert torque_actual == 5000
    assert up * rad > start * rad + 0.2, (start, up)      # +50 Nm against 20 Nm of Coulomb friction: up
    # then -50 Nm: back down, in the SocketCAN VM too (when the phases were wall-clock waits, how far the
    # arm turned back there varied with its uneven SYNC, and this was not asserted in the VM; counted in
    # SYNCs, the arm's motion is the same at any speed: 300 SYNCs a torque there, 0.49 rad up, -0.30 down)
    assert down < up - 1000, (up, down)
    assert velocity < 0, (velocity, turned)
    return {"tpdo1": sync.answered, "syncs": sync.sent, "excused": sync.excused, "turned": turned,
            "up_rad": up * rad, "down_rad": down * rad}
