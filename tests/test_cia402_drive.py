"""The simulated drive as CiA 301/402 slaves, in-process with a fake clock: NMT, SDO aborts, PDO remapping,
the SYNC-driven cycle, the power state machine against the standard's table, faults and EMCY, bad frames."""

from __future__ import annotations

import math

import pytest
from canopen.profiles.p402 import State402

from firmware_sim.cia402 import Cia402Drive
from firmware_sim.cia402.power import TRANSITIONS, Event, PowerStateMachine
from firmware_sim.drive import DriveNode
from tdc_hil.config.experiment import DriveConfig, DrivePlantFile, PlantConfig
from tdc_hil.wire.canopen import cia402, emcy, nmt, sdo
from tdc_hil.wire.canopen.cia402 import State
from tdc_hil.wire.canopen.datatypes import DataType, encode
from tdc_hil.wire.canopen.nmt import NmtCommand, NmtState
from tdc_hil.wire.canopen.sdo import AbortCode
from tdc_hil.wire.frames import Codec, Control, Encoder, FaultCode, FtForce

S = State


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Bench:
    """A Cia402Drive with a fake clock and the frames it sent; a minimal master around it."""

    def __init__(self, mode: str = "lockstep", plant: PlantConfig | None = None, **drive: object) -> None:
        self.sent: list[tuple[int, bytes]] = []
        self.clock = FakeClock()
        cfg = DrivePlantFile(plant or PlantConfig(coulomb=0.0, viscous=1.0, gravity=0.0, spring=0.0),
                             DriveConfig(**drive), seed=3, rate_hz=1000.0)  # type: ignore[arg-type]
        self.drive = Cia402Drive(cfg, lambda i, d: self.sent.append((i, bytes(d))), self.clock, mode)  # type: ignore[arg-type]
        self.drive.start()
        self.axis = self.drive.axes[0]

    def frames(self, can_id: int) -> list[bytes]:
        return [d for i, d in self.sent if i == can_id]

    def take(self) -> list[tuple[int, bytes]]:
        out, self.sent[:] = list(self.sent), []
        return out

    def nmt(self, command: NmtCommand, node: int = 0) -> None:
        self.drive.handle_frame(*nmt.encode_command(command, node))

    def request(self, node: int, req: sdo.Request) -> sdo.Response:
        self.take()
        self.drive.handle_frame(0x600 + node, sdo.encode_request(req))
        replies = self.frames(0x580 + node)
        assert len(replies) == 1, replies
        return sdo.decode_response(replies[0])

    def write(self, index: int, sub: int, data_type: DataType, value: int, node: int = 1) -> sdo.Response:
        data = encode(data_type, value)
        return self.request(node, sdo.InitiateDownload(index, sub, data, len(data)))

    def read(self, index: int, sub: int = 0, node: int = 1) -> sdo.Response:
        return self.request(node, sdo.InitiateUpload(index, sub))

    def sync(self, step: float = 0.001) -> None:
        self.clock.t += step
        self.drive.handle_frame(0x080, b"")
        self.drive.poll()

    def rpdo1(self, controlword: int, torque: float, mode: int = 10) -> None:
        raw = int(round(torque / 1e-5))
        self.drive.handle_frame(0x201, encode(DataType.UNSIGNED16, controlword) + encode(DataType.INTEGER32, raw)
                                + encode(DataType.INTEGER8, mode))

    def enable(self) -> None:
        self.nmt(NmtCommand.START)
        for word in (0x06, 0x07, 0x0F):
            self.rpdo1(word, 0.0)
            self.sync()
        assert self.axis.power.state is S.OPERATION_ENABLED


def abort_code(response: sdo.Response) -> int:
    assert isinstance(response, sdo.Abort), response
    return response.code


# ------------------------------------------------------------------------------- state machine
STANDARD = [  # CiA 402-2 figure 14: (from, controlword, to, transition)
    (S.SWITCH_ON_DISABLED, 0x06, S.READY_TO_SWITCH_ON, 2),
    (S.READY_TO_SWITCH_ON, 0x07, S.SWITCHED_ON, 3),
    (S.SWITCHED_ON, 0x0F, S.OPERATION_ENABLED, 4),
    (S.OPERATION_ENABLED, 0x07, S.SWITCHED_ON, 5),
    (S.SWITCHED_ON, 0x06, S.READY_TO_SWITCH_ON, 6),
    (S.READY_TO_SWITCH_ON, 0x00, S.SWITCH_ON_DISABLED, 7),
    (S.READY_TO_SWITCH_ON, 0x02, S.SWITCH_ON_DISABLED, 7),
    (S.OPERATION_ENABLED, 0x06, S.READY_TO_SWITCH_ON, 8),
    (S.OPERATION_ENABLED, 0x00, S.SWITCH_ON_DISABLED, 9),
    (S.SWITCHED_ON, 0x00, S.SWITCH_ON_DISABLED, 10),
    (S.SWITCHED_ON, 0x02, S.SWITCH_ON_DISABLED, 10),
    (S.FAULT, 0x80, S.SWITCH_ON_DISABLED, 15),
]


def machine_in(state: State) -> PowerStateMachine:
    m = PowerStateMachine()
    m.state = state
    return m


@pytest.mark.parametrize(("start", "word", "end", "number"), STANDARD)
def test_each_transition_of_the_standard(start: State, word: int, end: State, number: int) -> None:
    m = machine_in(start)
    m.controlword(word)
    assert m.state is end and m.transitions == [number]


def test_the_transition_table_is_the_standards() -> None:
    numbers = {(k[0], k[1]): v[1] for k, v in TRANSITIONS.items()}
    assert numbers[(S.NOT_READY_TO_SWITCH_ON, Event.INITIALISED)] == 1
    assert numbers[(S.OPERATION_ENABLED, Event.QUICK_STOP)] == 11
    assert numbers[(S.QUICK_STOP_ACTIVE, Event.DISABLE_VOLTAGE)] == 12
    assert numbers[(S.QUICK_STOP_ACTIVE, Event.ENABLE_OPERATION)] == 16
    assert numbers[(S.FAULT_REACTION_ACTIVE, Event.FAULT_REACTION_DONE)] == 14
    assert {s for (s, e), n in numbers.items() if n == 13} == set(State) - {S.FAULT, S.FAULT_REACTION_ACTIVE}
    assert sorted(set(numbers.values())) == list(range(1, 17))
    # nothing else: a command without a transition leaves the state as it is
    for state in State:
        for word in range(16):
            m = machine_in(state)
            m.controlword(word)
            command = cia402.decode_command(word)
            assert command is not None
            if not m.transitions:
                assert m.state is state


def test_python_canopens_402_table_drives_our_machine() -> None:
    """Every transition python canopen's BaseNode402 would command takes our machine where it expects."""
    for (start, end), word in State402.TRANSITIONTABLE.items():
        if start in ("START", "NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE"):
            continue  # automatic transitions (0, 1, 14)
        m = machine_in(State(start))
        m.controlword(word)
        if end == "QUICK STOP ACTIVE":   # quick stop option code 0: through QUICK STOP ACTIVE (11) and on (12)
            assert m.transitions == [11, 12] and m.state is S.SWITCH_ON_DISABLED
            continue
        assert m.state is State(end), (start, end, word)


def test_switch_on_and_enable_at_once_quick_stop_and_fault_reset_edge() -> None:
    m = machine_in(S.READY_TO_SWITCH_ON)
    m.controlword(0x0F)
    assert m.state is S.OPERATION_ENABLED and m.transitions == [3, 4]
    m.controlword(0x02)   # quick stop option code 0: complete at once, to SWITCH ON DISABLED
    assert m.state is S.SWITCH_ON_DISABLED and m.transitions[-2:] == [11, 12]
    m.fire(Event.FAULT)
    assert m.state is S.FAULT and m.transitions[-2:] == [13, 14]
    m.controlword(0x80)
    assert m.state is S.SWITCH_ON_DISABLED            # rising edge of bit 7
    m.fire(Event.FAULT)
    m.controlword(0x80)                               # bit 7 still set: no edge, no reset
    assert m.state is S.FAULT
    m.controlword(0x00)
    m.controlword(0x80)
    assert m.state is S.SWITCH_ON_DISABLED


# ----------------------------------------------------------------------------------------- NMT
def test_boot_up_heartbeat_and_nmt_commands() -> None:
    b = Bench()
    assert b.frames(0x701) == [b"\x00"] and b.frames(0x710) == [b"\x00"]   # boot-up of the axis and the F/T node
    b.take()
    b.clock.t += 0.1
    b.drive.poll()
    assert b.frames(0x701) == [b"\x7f"] and b.frames(0x710) == [b"\x7f"]
    b.nmt(NmtCommand.START)                 # broadcast
    b.nmt(NmtCommand.STOP, 1)               # addressed: the drive only
    b.take()
    b.clock.t += 0.1
    b.drive.poll()
    assert b.frames(0x701) == [b"\x04"] and b.frames(0x710) == [b"\x05"]
    b.drive.handle_frame(0x601, sdo.encode_request(sdo.InitiateUpload(0x1000, 0)))
    assert not b.frames(0x581)              # no SDO in STOPPED
    b.nmt(NmtCommand.ENTER_PRE_OPERATIONAL, 1)
    assert isinstance(b.write(0x1017, 0, DataType.UNSIGNED16, 250), sdo.DownloadResponse)
    b.take()
    b.nmt(NmtCommand.RESET_COMMUNICATION, 1)
    assert b.frames(0x701) == [b"\x00"] and not b.frames(0x710)
    assert b.axis.nmt_state is NmtState.PRE_OPERATIONAL
    upload = b.read(0x1017)
    assert isinstance(upload, sdo.UploadResponse) and upload.data == encode(DataType.UNSIGNED16, 100)


def heartbeat_times(b: Bench, node: int, seconds: float, step: float = 0.001) -> list[float]:
    """Let ``seconds`` of clock pass in ``step``s (the drive polled after each, as its loop does): the
    times of ``node``'s heartbeats, from the start of the wait."""
    b.take()
    t0, times = b.clock.t, []
    for k in range(1, round(seconds / step) + 1):
        b.clock.t = t0 + k * step
        b.drive.poll()
        times += [round(k * step, 6) for i, _ in b.take() if i == 0x700 + node]
    return times


def heartbeat_syncs(b: Bench, syncs: int, step: float) -> dict[int, list[int]]:
    """``syncs`` SYNCs ``step`` seconds of clock apart: after which of them (1, 2 ...) each node's
    heartbeats went out."""
    b.take()
    out: dict[int, list[int]] = {1: [], 16: []}
    for k in range(1, syncs + 1):
        b.sync(step)
        for i, _ in b.take():
            if i in (0x701, 0x710):
                out[i - 0x700].append(k)
    return out


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_new_heartbeat_time_written_by_sdo_changes_the_heartbeat_and_0_stops_it(mode: str) -> None:
    """The producer heartbeat time 0x1017 (CiA 301 7.2.8.3.2.2): a new value written by SDO is the period
    from the write on, 0 stops the heartbeat, a value again restarts it; each node has its own. By the
    clock: realtime, and lockstep while no SYNC comes (here PRE-OPERATIONAL)."""
    b = Bench(mode)
    assert heartbeat_times(b, 1, 0.35) == [0.1, 0.2, 0.3]                    # 100 ms from the configuration
    b.clock.t += 0.02
    assert isinstance(b.write(0x1017, 0, DataType.UNSIGNED16, 250), sdo.DownloadResponse)
    assert heartbeat_times(b, 1, 1.0) == [0.25, 0.5, 0.75, 1.0]               # 250 ms from the write on
    assert heartbeat_times(b, 16, 0.3) == [0.03, 0.13, 0.23]                  # the F/T node keeps its 100 ms
    upload = b.read(0x1017)
    assert isinstance(upload, sdo.UploadResponse) and upload.data == encode(DataType.UNSIGNED16, 250)
    b.clock.t += 0.1
    b.write(0x1017, 0, DataType.UNSIGNED16, 0)
    assert heartbeat_times(b, 1, 2.0) == []                                   # 0: no heartbeat
    assert b.drive.next_event() < math.inf                                    # the F/T node's still goes
    b.write(0x1017, 0, DataType.UNSIGNED16, 0, node=16)
    assert heartbeat_times(b, 16, 1.0) == [] and b.drive.next_event() == math.inf   # nothing left to wake for
    b.write(0x1017, 0, DataType.UNSIGNED16, 30)
    assert heartbeat_times(b, 1, 0.1) == [0.03, 0.06, 0.09]                   # back, 30 ms from the write
    b.nmt(NmtCommand.START, 1)
    b.take()
    b.clock.t += 0.03
    b.drive.poll()
    assert b.frames(0x701) == [b"\x05"]                                      # the state byte: OPERATIONAL


def test_in_lockstep_a_new_heartbeat_time_counts_in_syncs_from_the_write() -> None:
    """Lockstep, OPERATIONAL: the heartbeat goes every 0x1017 ms of simulated time, that many SYNCs of the
    1 ms period, however fast or slowly the SYNCs come; a new value counts from the write, as the clock's
    timer does; 0 stops it."""
    b = Bench("lockstep")
    b.nmt(NmtCommand.START)
    assert heartbeat_syncs(b, 250, step=0.0001) == {1: [100, 200], 16: [100, 200]}   # a fast master
    assert heartbeat_syncs(b, 70, step=0.01) == {1: [50], 16: [50]}       # a slow one: still 100 SYNCs
    b.write(0x1017, 0, DataType.UNSIGNED16, 30)                           # 20 SYNCs after node 1's last
    assert heartbeat_syncs(b, 100, step=0.0001) == {1: [30, 60, 90], 16: [80]}   # 30 SYNCs from the write on
    b.write(0x1017, 0, DataType.UNSIGNED16, 0)
    assert heartbeat_syncs(b, 300, step=0.01) == {1: [], 16: [80, 180, 280]}     # 0: none, by SYNC or by clock
    b.write(0x1017, 0, DataType.UNSIGNED16, 7)
    assert heartbeat_syncs(b, 22, step=0.0001) == {1: [7, 14, 21], 16: []}
    b.write(0x1017, 0, DataType.UNSIGNED16, 0, node=16)
    b.write(0x1017, 0, DataType.UNSIGNED16, 100, node=16)
    assert heartbeat_syncs(b, 100, step=0.0001)[16] == [100]


def test_reset_node_restores_the_dictionary_and_the_power_state() -> None:
    b = Bench()
    b.enable()
    b.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
    b.write(0x6072, 0, DataType.UNSIGNED16, 1000)
    b.take()
    b.nmt(NmtCommand.RESET_NODE)
    assert b.frames(0x701) == [b"\x00"] and b.frames(0x710) == [b"\x00"]
    assert b.axis.power.state is S.SWITCH_ON_DISABLED
    assert b.axis.od.get(0x6072) == 30000 and b.axis.od.get_int(0x6041) & 0x4F == 0x40


def test_leaving_operational_while_enabled_disables_voltage() -> None:
    b = Bench()
    b.enable()
    b.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)          # 0x6007 = 2: disable voltage
    assert b.axis.power.state is S.SWITCH_ON_DISABLED
    b.nmt(NmtCommand.START)
    b.write(0x6007, 0, DataType.INTEGER16, 1)        # now: fault
    b.enable()
    b.take()
    b.nmt(NmtCommand.STOP)
    assert b.axis.power.state is S.FAULT
    assert emcy.decode(1, b.frames(0x081)[0]).code == 0x8100


# ----------------------------------------------------------------------------------------- SDO
def test_sdo_abort_codes_for_each_wrong_access() -> None:
    b = Bench()
    H = bytes.fromhex
    assert abort_code(b.read(0x1234)) == AbortCode.OBJECT_DOES_NOT_EXIST
    assert abort_code(b.read(0x1018, 9)) == AbortCode.SUBINDEX_DOES_NOT_EXIST
    assert abort_code(b.write(0x6041, 0, DataType.UNSIGNED16, 0)) == AbortCode.WRITE_READ_ONLY
    assert abort_code(b.write(0x1008, 0, DataType.UNSIGNED8, 0)) == AbortCode.WRITE_READ_ONLY   # const
    assert abort_code(b.read(0x2120, 0, node=16)) == AbortCode.READ_WRITE_ONLY
    assert abort_code(b.request(1, sdo.InitiateDownload(0x6040, 0, H("0f000000"), 4))) == AbortCode.LENGTH_TOO_HIGH
    assert abort_code(b.request(1, sdo.InitiateDownload(0x6040, 0, H("0f"), 1))) == AbortCode.LENGTH_TOO_LOW
    assert abort_code(b.write(0x6060, 0, DataType.INTEGER8, 3)) == AbortCode.VALUE_RANGE_EXCEEDED  # not CST
    assert abort_code(b.write(0x6072, 0, DataType.UNSIGNED16, 40000)) == AbortCode.VALUE_TOO_HIGH
    assert abort_code(b.write(0x60C2, 2, DataType.INTEGER8, -7)) == AbortCode.VALUE_TOO_LOW
    assert abort_code(b.write(0x2120, 0, DataType.UNSIGNED32, 1, node=16)) == AbortCode.CANNOT_STORE
    b.nmt(NmtCommand.START)
    assert abort_code(b.write(0x1A00, 0, DataType.UNSIGNED8, 0)) == AbortCode.CANNOT_STORE_DEVICE_STATE
    assert abort_code(b.write(0x1800, 2, DataType.UNSIGNED8, 2)) == AbortCode.CANNOT_STORE_DEVICE_STATE
    raw = H("e000100000000000")                       # ccs 7
    b.take()
    b.drive.handle_frame(0x601, raw)
    assert sdo.decode_response(b.frames(0x581)[0]) == sdo.Abort(0x1000, 0, int(AbortCode.COMMAND_SPECIFIER_INVALID))
    assert abort_code(b.request(1, sdo.UploadSegmentRequest(0))) == AbortCode.COMMAND_SPECIFIER_INVALID


def test_segmented_upload_and_download_with_the_toggle_bit() -> None:
    b = Bench()
    first = b.read(0x1008)
    assert isinstance(first, sdo.UploadResponse) and not first.expedited
    name, toggle = b"", 0
    while True:
        seg = b.request(1, sdo.UploadSegmentRequest(toggle))
        assert isinstance(seg, sdo.UploadSegment) and seg.toggle == toggle
        name += seg.data
        toggle ^= 1
        if seg.last:
            break
    assert len(name) == first.size and name.decode() == "tdc-hil CiA 402 servo drive (simulated)"
    # a toggle that does not alternate ends the transfer
    b.read(0x1008)
    b.request(1, sdo.UploadSegmentRequest(0))
    assert abort_code(b.request(1, sdo.UploadSegmentRequest(0))) == AbortCode.TOGGLE_BIT_NOT_ALTERNATED
    # segmented download of a 2-byte value; then a length mismatch
    assert isinstance(b.request(1, sdo.InitiateDownload(0x1017, 0, b"", 2, expedited=False)), sdo.DownloadResponse)
    assert b.request(1, sdo.DownloadSegment(0, encode(DataType.UNSIGNED16, 500), True)) == sdo.DownloadSegmentResponse(0)
    assert b.axis.od.get(0x1017) == 500
    b.request(1, sdo.InitiateDownload(0x1017, 0, b"", 2, expedited=False))
    assert abort_code(b.request(1, sdo.DownloadSegment(0, b"\x01\x02\x03", True))) == AbortCode.LENGTH_MISMATCH
    b.request(1, sdo.InitiateDownload(0x1017, 0, b"", 2, expedited=False))
    assert abort_code(b.request(1, sdo.DownloadSegment(1, b"\x01\x02", True))) == AbortCode.TOGGLE_BIT_NOT_ALTERNATED
    assert b.axis.od.get(0x1017) == 500


def test_two_views_of_one_torque_demand() -> None:
    b = Bench()
    b.write(0x2000, 0, DataType.INTEGER32, 1_234_567)      # 12.34567 Nm
    assert b.axis.od.get(0x6071) == 1235                   # per mille of 10 Nm: 0.01 Nm counts
    b.write(0x6071, 0, DataType.INTEGER16, -250)           # -2.5 Nm
    assert b.axis.od.get(0x2000) == -250_000


# ----------------------------------------------------------------------------------------- PDOs
def save_tpdo1(b: Bench, entries: list[int], transmission_type: int) -> None:
    """The writes python canopen's PdoMap.save() sends, in its order."""
    U8, U32 = DataType.UNSIGNED8, DataType.UNSIGNED32
    for index, sub, dt, value in [(0x1800, 1, U32, 0xC0000181), (0x1800, 2, U8, transmission_type),
                                  (0x1A00, 0, U8, 0)] + [(0x1A00, i + 1, U32, e) for i, e in enumerate(entries)] + \
                                 [(0x1A00, 0, U8, len(entries)), (0x1800, 1, U32, 0x40000181)]:
        assert isinstance(b.write(index, sub, dt, value), sdo.DownloadResponse), hex(index)


def test_remapping_in_pre_operational_takes_effect_at_nmt_start() -> None:
    b = Bench()
    save_tpdo1(b, [0x60410010, 0x60770010], 2)            # statusword + torque actual, every 2nd SYNC
    b.nmt(NmtCommand.START)
    b.take()
    for _ in range(4):
        b.sync()
    tpdo1 = b.frames(0x181)
    assert len(tpdo1) == 2 and all(len(d) == 4 for d in tpdo1)
    assert len(b.frames(0x281)) == 4                       # TPDO2 unchanged: every SYNC


def test_mapping_rules() -> None:
    b = Bench()
    U8, U32 = DataType.UNSIGNED8, DataType.UNSIGNED32
    assert abort_code(b.write(0x1A00, 0, U8, 0)) == AbortCode.CANNOT_STORE_DEVICE_STATE      # PDO still valid
    b.write(0x1800, 1, U32, 0xC0000181)
    assert abort_code(b.write(0x1A00, 1, U32, 0x60410010)) == AbortCode.CANNOT_STORE_DEVICE_STATE  # count not 0
    b.write(0x1A00, 0, U8, 0)
    assert abort_code(b.write(0x1A00, 1, U32, 0x10080008)) == AbortCode.CANNOT_MAP      # not mappable
    assert abort_code(b.write(0x1A00, 1, U32, 0x60410020)) == AbortCode.CANNOT_MAP      # wrong length
    assert abort_code(b.write(0x1600, 1, U32, 0x60410010)) == AbortCode.CANNOT_STORE_DEVICE_STATE  # RPDO1 valid
    for sub in (1, 2, 3):
        b.write(0x1A00, sub, U32, 0x20010020)
    assert abort_code(b.write(0x1A00, 0, U8, 3)) == AbortCode.PDO_LENGTH_EXCEEDED       # 96 bits
    assert abort_code(b.write(0x1A00, 0, U8, 9)) == AbortCode.VALUE_TOO_HIGH
    assert abort_code(b.write(0x1800, 1, U32, 0x00000181)) == AbortCode.VALUE_RANGE_EXCEEDED  # RTR on a TPDO
    assert abort_code(b.write(0x1800, 1, U32, 0x40000601)) == AbortCode.VALUE_RANGE_EXCEEDED  # restricted id
    assert abort_code(b.write(0x1800, 2, U8, 252)) == AbortCode.VALUE_RANGE_EXCEEDED
    b.write(0x1A00, 0, U8, 2)
    b.write(0x1800, 1, U32, 0x40000181)
    assert abort_code(b.write(0x1800, 1, U32, 0x40000191)) == AbortCode.VALUE_RANGE_EXCEEDED  # valid: id fixed
    # the RPDO side: only writable objects can be received
    b.write(0x1400, 1, U32, 0x80000201)
    b.write(0x1600, 0, U8, 0)
    assert abort_code(b.write(0x1600, 1, U32, 0x60410010)) == AbortCode.CANNOT_MAP


def test_an_rpdo_is_applied_at_the_next_sync_and_tpdos_follow_it() -> None:
    b = Bench()
    b.nmt(NmtCommand.START)
    b.rpdo1(0x06, 0.0)
    assert b.axis.power.state is S.SWITCH_ON_DISABLED and b.axis.od.get(0x6040) == 0   # not before the SYNC
    b.take()
    b.sync()
    assert b.axis.power.state is S.READY_TO_SWITCH_ON
    (tpdo1,) = b.frames(0x181)
    assert int.from_bytes(tpdo1[:2], "little") & 0x6F == 0x21 and tpdo1[6] == 10   # statusword, modes display


def test_event_driven_rpdo_is_applied_at_once() -> None:
    b = Bench()
    b.write(0x1400, 1, DataType.UNSIGNED32, 0x80000201)
    b.write(0x1400, 2, DataType.UNSIGNED8, 255)
    b.write(0x1400, 1, DataType.UNSIGNED32, 0x00000201)
    b.nmt(NmtCommand.START)
    b.rpdo1(0x06, 0.0)
    assert b.axis.power.state is S.READY_TO_SWITCH_ON


def test_lockstep_cycle_equals_the_tdc_drive_tick_for_tick() -> None:
    """The same torques through the tdc drive (one command per tick) and the cia402 drive (RPDO then SYNC
    per tick) give the same encoder counts and F/T readings: the physics is shared, only the protocol differs."""
    plant = PlantConfig()        # the paper arm: gravity, spring, Coulomb friction
    b = Bench(plant=plant)
    tdc_sent: list[tuple[int, bytes]] = []
    cfg = DrivePlantFile(plant, DriveConfig(), seed=3, rate_hz=1000.0)
    tdc = DriveNode(cfg, lambda i, d: tdc_sent.append((i, d)), FakeClock(), "lockstep")
    codec = Codec()
    b.enable()
    torques = [60.0 * math.sin(k / 50.0) + 25.0 for k in range(600)]
    # the tdc drive starts from rest too: its three enable ticks with zero torque (seq 0 introduces the master)
    for seq in range(0, 4):
        tdc.handle_frame(*codec.torque_command(1, seq, 0.0, Control.ENABLE))
    tdc_sent.clear()
    counts_cia, counts_tdc, fy_cia, fy_tdc = [], [], [], []
    for k, torque in enumerate(torques):
        b.take()
        b.rpdo1(0x0F, torque)
        b.sync()
        tpdo1 = b.frames(0x181)[0]
        counts_cia.append(int.from_bytes(tpdo1[2:6], "little", signed=True))
        fy_cia.append(int.from_bytes(b.frames(0x190)[0][2:4], "little", signed=True))
        tdc_sent.clear()
        tdc.handle_frame(*codec.torque_command(1, k + 4, torque, Control.ENABLE))
        replies = [codec.decode(i, d) for i, d in tdc_sent]
        enc = next(r for r in replies if isinstance(r, Encoder))
        force = next(r for r in replies if isinstance(r, FtForce))
        counts_tdc.append(enc.counts)
        fy_tdc.append(round(force.fy / 0.02))
    assert counts_cia == counts_tdc and max(counts_cia) > 10_000
    assert fy_cia == fy_tdc


def test_realtime_advances_by_the_wall_time_between_syncs() -> None:
    b = Bench("realtime")
    b.enable()
    t0 = b.drive.plant.time
    b.sync(0.0025)
    assert b.drive.plant.time - t0 == pytest.approx(0.0025)
    t0 = b.drive.plant.time
    b.rpdo1(0x0F, 0.0)
    b.sync(0.0007)
    assert b.drive.plant.time - t0 == pytest.approx(0.0007)


def test_a_positive_torque_turns_the_link_positive_and_torque_needs_cst() -> None:
    b = Bench()
    b.nmt(NmtCommand.START)
    for word in (0x06, 0x07, 0x0F):
        b.rpdo1(word, 5.0, mode=0)        # enabled, but no mode of operation: no torque, brake on
        b.sync()
    assert b.axis.power.state is S.OPERATION_ENABLED and b.drive.plant.position == 0.0
    assert not b.axis.od.get_int(0x6041) & 0x1000
    for _ in range(100):
        b.rpdo1(0x0F, 5.0)
        b.sync()
    assert b.drive.plant.position > 0.0 and b.axis.od.get_int(0x6041) & 0x1000     # bit 12: follows the command
    assert b.axis.od.get(0x2001) == 500_000 and b.axis.od.get(0x6077) == 500


def test_max_torque_saturates_and_sets_internal_limit_active() -> None:
    b = Bench()
    b.write(0x6072, 0, DataType.UNSIGNED16, 200)      # 2 Nm
    b.enable()
    b.rpdo1(0x0F, 50.0)
    b.sync()
    assert b.axis.od.get(0x2001) == 200_000 and b.axis.od.get_int(0x6041) & 0x0800


# ------------------------------------------------------------------------------ faults, EMCY
def emcys(b: Bench, node: int = 1) -> list[emcy.Emcy]:
    return [emcy.decode(node, d) for d in b.frames(0x080 + node)]


def test_watchdog_rpdo_missing_faults_with_emcy_and_fault_reset_clears_it() -> None:
    b = Bench(watchdog_periods=100)
    b.enable()
    b.take()
    for _ in range(600):                 # SYNCs keep coming, RPDOs stop: 0.5 s lockstep watchdog
        b.sync()
    (fault,) = emcys(b)
    assert fault.code == 0x8250 and fault.register == 0x11
    assert emcy.parse_manufacturer_field(fault.manufacturer) == (int(FaultCode.WATCHDOG), 0)
    assert b.axis.power.state is S.FAULT and b.axis.od.get(0x603F) == 0x8250 and b.axis.od.get(0x1001) == 0x11
    assert b.axis.od.get(0x1003, 0) == 1 and b.axis.od.get(0x1003, 1) == 0x8250
    assert cia402.state_of(b.axis.od.get_int(0x6041)) is S.FAULT
    b.take()
    b.rpdo1(0x80, 0.0)                   # rising edge of bit 7
    b.sync()
    assert b.axis.power.state is S.SWITCH_ON_DISABLED
    assert [(e.code, e.register) for e in emcys(b)] == [(0, 0)]
    assert b.axis.od.get(0x1001) == 0


def test_watchdog_sync_missing_realtime() -> None:
    b = Bench("realtime", watchdog_periods=50)
    b.enable()
    b.take()
    b.clock.t += 0.051
    assert b.drive.next_event() <= b.clock.t
    b.drive.poll()
    assert [e.code for e in emcys(b)] == [0x8100] and b.axis.power.state is S.FAULT


def test_position_limit_and_overspeed_send_their_emcy() -> None:
    b = Bench(position_limits=(-0.01, 0.01))
    b.enable()
    b.take()
    for _ in range(300):
        b.rpdo1(0x0F, 100.0)
        b.sync()
        if b.axis.power.state is S.FAULT:
            break
    (fault,) = emcys(b)
    assert fault.code == 0x8612 and fault.register == 0x21
    code, detail = emcy.parse_manufacturer_field(fault.manufacturer)
    assert code == int(FaultCode.POSITION_LIMIT) and detail >= 10
    b = Bench(velocity_limit=0.5)
    b.enable()
    b.take()
    for _ in range(300):
        b.rpdo1(0x0F, 100.0)
        b.sync()
        if b.axis.power.state is S.FAULT:
            break
    assert [e.code for e in emcys(b)] == [0x8400] and b.drive.counters.faults["OVERSPEED"] == 1


def test_quick_stop_takes_torque_off_and_ends_in_switch_on_disabled() -> None:
    b = Bench()
    b.enable()
    b.rpdo1(0x0F, 5.0)
    b.sync()
    b.rpdo1(0x02, 5.0)
    b.sync()
    assert b.axis.power.state is S.SWITCH_ON_DISABLED and b.axis.od.get(0x2001) == 0
    assert b.axis.power.transitions[-2:] == [11, 12]


# ------------------------------------------------------------------------------ bad frames
def test_malformed_frames_are_counted_never_applied() -> None:
    b = Bench()
    b.enable()
    pos = b.drive.plant.position
    b.take()
    b.drive.handle_frame(0x201, bytes.fromhex("0f00a086"))        # short RPDO
    b.drive.handle_frame(0x201, bytes.fromhex("0f00a08601000a00"))  # long RPDO
    b.drive.handle_frame(0x201, bytes.fromhex("0f00a0860100") + b"\x03")   # mode 3: refused value
    assert b.drive.counters.bad_rpdos == 3 and b.axis.od.get(0x2000) == 0
    assert [e.code for e in emcys(b)] == [0x8210]                 # once for the burst
    b.drive.handle_frame(0x205, bytes(7))                         # another node's RPDO
    b.drive.handle_frame(0x185, bytes(7))                         # another node's TPDO
    b.drive.handle_frame(0x80000201, bytes(7))                    # extended id
    b.drive.handle_frame(0x100, bytes(6))                         # TIME: not ours
    b.drive.handle_frame(0x000, bytes.fromhex("010000"))          # NMT of 3 bytes
    assert b.drive.counters.foreign_frames == 2 and b.drive.counters.unknown_frames == 2
    assert b.drive.counters.bad_nmt == 1
    syncs = b.drive.counters.syncs
    b.clock.t += 0.001
    b.drive.handle_frame(0x080, b"\x01")                          # a SYNC with a counter: not ours
    assert b.drive.counters.bad_syncs == 1 and b.drive.counters.syncs == syncs
    assert b.drive.plant.position == pos
    b.rpdo1(0x0F, 0.0)
    b.sync()
    assert [e.code for e in emcys(b)][-1] == 0x0000               # good RPDO again: error reset


def test_sync_counter_discontinuity_is_a_second_producer() -> None:
    b = Bench()
    for node in (1, 16):
        b.write(0x1019, 0, DataType.UNSIGNED8, 4, node=node)
    b.nmt(NmtCommand.START)
    accepted = b.drive.counters.syncs
    for counter in (1, 2, 3, 3, 4, 1, 2, 9):
        b.clock.t += 0.001
        b.drive.handle_frame(0x080, bytes((counter,)))
    assert b.drive.counters.syncs - accepted == 6                # the second 3 and the 9 were refused
    assert b.drive.counters.bad_syncs == 2
    b.clock.t += 10.0                                            # a stream lost for longer than the watchdog
    b.drive.handle_frame(0x080, b"\x02")                         # restarts anywhere
    assert b.drive.counters.syncs - accepted == 7


def test_ft_node_sends_forces_and_moments_and_tares() -> None:
    b = Bench(plant=PlantConfig(gravity=0.0, spring=0.0, coulomb=0.0, push=None))
    b.enable()
    b.take()
    b.sync()
    (forces,) = b.frames(0x190)
    (moments,) = b.frames(0x290)
    assert len(forces) == 6 and len(moments) == 6
    assert isinstance(b.write(0x2120, 0, DataType.UNSIGNED32, 0x65726174, node=16), sdo.DownloadResponse)
    reading = b.drive.ft.reading
    b.drive.ft.update(reading[:3], reading[3:])  # type: ignore[arg-type]
    assert all(b.drive.ft.od.get(0x2100, s) == 0 for s in (1, 2, 3))


def test_drive_profile_in_the_config() -> None:
    from tdc_hil.config.schema import Loader
    from tdc_hil.errors import ConfigError

    assert DriveConfig().profile == "tdc"              # nothing existing changes
    cfg = Loader("t.yaml").load(DrivePlantFile, {"drive": {"profile": "cia402"}})
    assert cfg.drive.profile == "cia402"
    with pytest.raises(ConfigError, match="drive.profile"):
        Loader("t.yaml").load(DrivePlantFile, {"drive": {"profile": "ethercat"}})
