"""Bring-up and disable for the ``cia402`` profile.

Bring-up, in this order (the README's "Driving a real CiA 402 drive" is the same list):

0. with ``drive.eds``, the EDS is checked against what the profile needs (:mod:`.datasheet`);
1. find: every node (each axis, the F/T sensor) answers an SDO read of its device type 0x1000,
   retried until ``runtime.handshake_timeout`` (a drive that boots after the controller is found
   when it does); an axis must be a CiA 402 device (0x1000 bits 0-15 = 0x0192);
2. NMT enter PRE-OPERATIONAL to each node: PDOs can be mapped only there, and a drive a previous run
   left OPERATIONAL stops its PDOs (its 0x6007 reaction if it was still enabled);
3. inspect: every object the profile needs is read, the optional ones probed (:mod:`.objects`);
   0x6502 must offer mode 10, the encoder resolution 0x608F must be set, and a drive's clock must be
   the run's (a tdc-hil drive says which in 0x2004; any other drive runs on its own: realtime);
4. configure: the writes of :func:`~.objects.axis_plan` and :func:`~.objects.sensor_plan`, then
   0x6061 must show mode 10;
5. NMT start each node;
6. walk each axis's power state machine to OPERATION ENABLED by SDO (controlword 0x6040 written,
   statusword 0x6041 read back after each step, each within a timeout): a fault reset first if it is
   in FAULT, then shutdown, switch on, enable operation;
7. the first cycle: RPDO1 (enable operation, zero torque) and SYNC 1; its TPDOs are the first
   sample, and every axis must report OPERATION ENABLED with bit 12 (the drive follows the command).

Steps 1-4 write nothing that moves anything: a required object missing, no mode 10, or an SDO abort
is a :class:`~tdc_hil.errors.DriveConfigError` naming the node, the object and the abort code
(exit 2), and nothing has been enabled. A failure in 6-7 disables what was enabled (disable voltage
by SDO, NMT enter PRE-OPERATIONAL) and is a bench fault.

Disable (the end of every run, and every fault): quick stop (controlword 0x0002), then disable
voltage (0x0000), each in RPDO1 with zero torque and a SYNC, confirmed by the statuswords of the
TPDOs; then NMT enter PRE-OPERATIONAL, which stops the node's PDOs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from tdc_hil.config.experiment import Experiment
from tdc_hil.errors import BenchFault, BenchTimeout, CodecError, DriveConfigError, UserError
from tdc_hil.loop.cia402 import objects as o
from tdc_hil.loop.cia402.datasheet import check_eds
from tdc_hil.loop.cia402.objects import Obj, PdoPlan, SyncSettings, TorqueObjects
from tdc_hil.loop.cia402.replies import OPERATION_ENABLED, OPERATION_ENABLED_MASK, Cia402Tracker, Layout
from tdc_hil.loop.cia402.sdo import SdoClient, SdoTimeout
from tdc_hil.loop.link import Link
from tdc_hil.wire.canopen import nmt
from tdc_hil.wire.canopen.cia402 import CONTROLWORD, FAULT_RESET_BIT, Command, State, StatusBit, state_of
from tdc_hil.wire.canopen.datatypes import DataType
from tdc_hil.wire.canopen.emcy import describe
from tdc_hil.wire.canopen.nmt import NmtCommand
from tdc_hil.wire.canopen.od import CLOCK_LOCKSTEP
from tdc_hil.wire.canopen.sdo import AbortCode
from tdc_hil.wire.canopen.sdo_client import SdoAborted, abort_text


class Master(Protocol):
    """What bring-up and disable use of the profile (:class:`~tdc_hil.loop.cia402.profile.Cia402Profile`)."""

    exp: Experiment
    link: Link
    mode: str
    axes: list[int]
    sensor: int | None
    nodes: list[int]
    tracker: Cia402Tracker
    notes: list[str]
    sync_overflow: int

    def send_cycle(self, controlword: int, torques: list[float]) -> float: ...

    def await_reply(self, until: float) -> float | None: ...

    def use_torque(self, torque: TorqueObjects) -> None: ...


FIND_TRY = 0.1          # s per SDO read of 0x1000 while looking for a node
STATE_TIMEOUT = 0.5     # s for the statusword to follow a controlword
REALTIME_FIRST_CYCLE = 0.5
DISABLE_WAIT = {"realtime": 0.2, "lockstep": 1.0}
ABSENT = (AbortCode.OBJECT_DOES_NOT_EXIST, AbortCode.SUBINDEX_DOES_NOT_EXIST)
NEXT_COMMAND = {State.SWITCH_ON_DISABLED: Command.SHUTDOWN, State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
                State.SWITCHED_ON: Command.ENABLE_OPERATION, State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE}
FAULT_STATES = (State.FAULT, State.FAULT_REACTION_ACTIVE)
NOTHING_ENABLED = "nothing was enabled"


@dataclass
class NodeInfo:
    """What inspecting a node found."""

    node: int
    values: dict[Obj, int]
    has: frozenset[Obj]
    pdos: tuple[tuple[bool, int], ...]
    tdc_hil: bool = False
    torque: TorqueObjects = o.HIGH_RESOLUTION
    rad_per_count: float = 0.0
    lockstep: bool = False


def _show(obj: Obj, value: int) -> str:
    return f"0x{value:08X}" if obj.data_type is DataType.UNSIGNED32 else str(value)


class Session:
    """One bring-up: the profile, an SDO client per node, and what was found."""

    def __init__(self, p: Master) -> None:
        self.p = p
        rt = p.exp.runtime
        timeout = max(0.5, rt.lockstep_timeout)
        self.clients = {n: SdoClient(p.link, n, timeout, p.tracker.take) for n in p.nodes}
        self.info: dict[int, NodeInfo] = {}
        self._pdos: dict[int, list[PdoPlan]] = {}

    # -- reading ---------------------------------------------------------------------------------
    def read(self, node: int, obj: Obj, optional: bool = False) -> int | None:
        """An integer object; None for an optional one the node does not have."""
        try:
            value = self.clients[node].read(obj.index, obj.subindex, obj.data_type)
        except SdoAborted as exc:
            if optional and exc.frame is None and exc.code in ABSENT:
                return None
            raise DriveConfigError(f"drive node {node}: reading {obj}: SDO abort {abort_text(exc.code)}; "
                                   f"{NOTHING_ENABLED}") from exc
        except CodecError as exc:
            raise DriveConfigError(f"drive node {node}: reading {obj}: {exc}; {NOTHING_ENABLED}") from exc
        return o.as_value(value)

    def write(self, node: int, obj: Obj, value: int) -> None:
        try:
            self.clients[node].write(obj.index, obj.subindex, obj.data_type, value)
        except SdoAborted as exc:
            raise DriveConfigError(f"drive node {node}: writing {obj} = {_show(obj, value)}: SDO abort "
                                   f"{abort_text(exc.code)}; {NOTHING_ENABLED}") from exc
        except CodecError as exc:
            raise DriveConfigError(f"drive node {node}: writing {obj} = {value}: {exc}; {NOTHING_ENABLED}") from exc

    # -- 1. find -----------------------------------------------------------------------------------
    def find(self, timeout: float, stop_requested: Callable[[], bool]) -> None:
        p = self.p
        clock = p.link.clock
        deadline = clock.now() + timeout
        pending = list(p.nodes)
        while pending:
            for node in list(pending):
                try:
                    self.clients[node].read(o.DEVICE_TYPE.index, 0, o.DEVICE_TYPE.data_type, FIND_TRY)
                except SdoTimeout:
                    continue
                except SdoAborted as exc:
                    raise DriveConfigError(f"drive node {node}: reading {o.DEVICE_TYPE}: SDO abort "
                                           f"{abort_text(exc.code)}; {NOTHING_ENABLED}") from exc
                pending.remove(node)
            if not pending:
                break
            if stop_requested():
                raise BenchFault("interrupted", "interrupted while looking for the drive")
            if clock.now() > deadline:
                raise BenchTimeout("no_drive", f"no answer from drive node {pending[0]} (SDO read of 0x1000) within "
                                               f"{timeout:g} s on bus {p.link.port.spec}")

    def nmt(self, command: NmtCommand) -> None:
        for node in self.p.nodes:
            self.p.link.send(*nmt.encode_command(command, node))

    # -- 3. inspect --------------------------------------------------------------------------------
    def _pdo_records(self, node: int) -> tuple[tuple[bool, int], ...]:
        present = []
        for transmit in (False, True):
            for number in o.PDO_NUMBERS:
                record = Obj((0x1800 if transmit else 0x1400) + number - 1, 1,
                             f"{'TPDO' if transmit else 'RPDO'}{number} COB-ID", DataType.UNSIGNED32)
                if self.read(node, record, optional=True) is not None:
                    present.append((transmit, number))
        return tuple(present)

    def inspect_axis(self, node: int, standard: bool) -> NodeInfo:
        values = {obj: self.read(node, obj) for obj in o.AXIS_REQUIRED}
        v: dict[Obj, int] = {k: val for k, val in values.items() if val is not None}
        device = v[o.DEVICE_TYPE]
        if device & 0xFFFF != o.CIA402_PROFILE:
            raise DriveConfigError(f"drive node {node}: {o.DEVICE_TYPE} = 0x{device:08X} is not a CiA 402 device "
                                   f"(bits 0-15 must be 0x0192); {NOTHING_ENABLED}")
        modes = v[o.SUPPORTED_MODES]
        if not modes & o.CST_BIT:
            raise DriveConfigError(f"drive node {node}: {o.SUPPORTED_MODES} = 0x{modes:08X} has no cyclic synchronous "
                                   f"torque (mode 10, bit 9); {NOTHING_ENABLED}")
        increments, revolutions = v[o.ENCODER_INCREMENTS], v[o.MOTOR_REVOLUTIONS]
        if increments <= 0 or revolutions <= 0:
            raise DriveConfigError(f"drive node {node}: {o.ENCODER_INCREMENTS} = {increments} per {revolutions} "
                                   f"revolution(s) cannot scale positions; {NOTHING_ENABLED}")
        has = frozenset(obj for obj in o.AXIS_OPTIONAL if self.read(node, obj, optional=True) is not None)
        info = NodeInfo(node, v, has, self._pdo_records(node))
        info.tdc_hil = o.is_tdc_hil_drive(v[o.VENDOR], v[o.PRODUCT])
        rated = self.read(node, o.RATED_TORQUE)
        assert rated is not None
        if rated <= 0:
            raise DriveConfigError(f"drive node {node}: {o.RATED_TORQUE} = {rated} mNm; {NOTHING_ENABLED}")
        v[o.RATED_TORQUE] = rated
        info.torque = o.HIGH_RESOLUTION if info.tdc_hil and not standard else o.standard_torque(rated)
        for obj in (info.torque.target, info.torque.actual):
            self.read(node, obj)
        rad = 2.0 * math.pi / increments if revolutions == 1 else 2.0 * math.pi * revolutions / increments
        info.rad_per_count = rad
        if info.tdc_hil:
            clock = self.read(node, o.CLOCK)
            info.lockstep = clock == CLOCK_LOCKSTEP
            self.read(node, o.WATCHDOG_TIME)
        return info

    def inspect_sensor(self, node: int) -> NodeInfo:
        v = {obj: self.read(node, obj) for obj in o.SENSOR_REQUIRED}
        has = frozenset(obj for obj in o.SENSOR_OPTIONAL if self.read(node, obj, optional=True) is not None)
        return NodeInfo(node, {k: val for k, val in v.items() if val is not None}, has, self._pdo_records(node))

    def check_clock(self) -> None:
        """A lockstep drive under a realtime controller (or the reverse) is not a loop: refused before
        any torque, as the tdc profile does with its heartbeat's clock bit."""
        p = self.p
        want = p.mode == "lockstep"
        for node in p.axes:
            info = self.info[node]
            if info.lockstep == want:
                continue
            if not info.tdc_hil:
                raise UserError(f"drive node {node} on {p.link.port.spec} is not a tdc-hil drive (vendor "
                                f"0x{info.values[o.VENDOR]:08X}, product 0x{info.values[o.PRODUCT]:08X}): it runs on "
                                "its own clock and cannot run lockstep: run with --mode realtime")
            have = "lockstep" if info.lockstep else "realtime"
            raise UserError(f"drive node {node} on {p.link.port.spec} runs the {have} clock but this run is {p.mode}: "
                            f"start the drive with --mode {p.mode} (or run with --mode {have})")

    # -- 4. configure ------------------------------------------------------------------------------
    def plans(self) -> dict[int, list[o.Write]]:
        p = self.p
        exp, d = p.exp, p.exp.drive
        counter = all(o.SYNC_COUNTER in self.info[n].has for n in p.nodes)
        sync = SyncSettings(int(round(exp.period * 1e6)), o.SYNC_OVERFLOW if counter else 0)
        p.sync_overflow = sync.overflow
        heartbeat_ms = int(round(d.heartbeat_interval * 1000))
        out: dict[int, list[o.Write]] = {}
        for node in p.axes:
            info = self.info[node]
            try:
                pdos = o.axis_pdos(node, info.torque, info.pdos)
            except ValueError as exc:
                raise DriveConfigError(f"drive node {node}: no {exc} (communication parameter 0x1400/0x1800+): "
                                       f"{NOTHING_ENABLED}") from exc
            self._pdos[node] = pdos
            rated = info.values[o.RATED_TORQUE]
            permille = min(0xFFFF, max(0, int(round(d.torque_limit * 1e6 / rated))))
            out[node] = o.axis_plan(heartbeat_ms=heartbeat_ms, sync=sync, period=exp.period,
                                    max_torque_permille=permille, has=info.has, tdc_hil=info.tdc_hil,
                                    watchdog_us=int(round(d.watchdog_periods * exp.period * 1e6)), pdos=pdos)
        if p.sensor is not None:
            sensor = self.info[p.sensor]
            try:
                spdos = o.sensor_pdos(p.sensor, sensor.pdos)
            except ValueError as exc:
                raise DriveConfigError(f"F/T sensor node {p.sensor}: no {exc}; {NOTHING_ENABLED}") from exc
            out[p.sensor] = o.sensor_plan(heartbeat_ms=heartbeat_ms, sync=sync, has=sensor.has, pdos=spdos)
            self._pdos[p.sensor] = spdos
        return out

    def configure(self) -> None:
        for node, plan in self.plans().items():
            for w in plan:
                self.write(node, w.obj, w.value)
        for node in self.p.axes:
            shown = self._poll(node, o.MODES_DISPLAY, lambda v: v == o.CST)
            if shown != o.CST:
                raise DriveConfigError(f"drive node {node}: {o.MODES_DISPLAY} = {shown} after {o.MODES} = {o.CST}; "
                                       f"{NOTHING_ENABLED}")

    def layout(self) -> Layout:
        p = self.p
        mapped = {plan.can_id: plan.mapped for pdos in self._pdos.values() for plan in pdos
                  if plan.transmit and plan.mapped}
        return Layout(self.info[p.axes[0]].torque, [self.info[n].rad_per_count for n in p.axes], mapped)

    def _poll(self, node: int, obj: Obj, done: Callable[[int], bool]) -> int:
        """Read ``obj`` until ``done`` says so or STATE_TIMEOUT passes; the last value read."""
        clock = self.p.link.clock
        deadline = clock.now() + STATE_TIMEOUT
        while True:
            value = self.read(node, obj)
            assert value is not None
            if done(value) or clock.now() > deadline:
                return value

    # -- 6. the power state machine ----------------------------------------------------------------
    def enable(self, node: int) -> None:
        word = self._poll(node, o.STATUSWORD, lambda w: state_of(w) is not State.NOT_READY_TO_SWITCH_ON)
        for _ in range(8):
            state = state_of(word)
            if state is State.OPERATION_ENABLED:
                return
            if state in FAULT_STATES:
                self._fault_reset(node)
            elif state in NEXT_COMMAND:
                self.write_controlword(node, CONTROLWORD[NEXT_COMMAND[state]])
            else:
                break
            word = self._poll(node, o.STATUSWORD, _left(state))
        raise BenchFault("enable_failed", f"drive node {node} did not reach OPERATION ENABLED (statusword "
                                          f"0x{word:04X}: {state_name(word)})")

    def write_controlword(self, node: int, word: int) -> None:
        try:
            self.clients[node].write(o.CONTROLWORD.index, 0, o.CONTROLWORD.data_type, word)
        except SdoAborted as exc:
            raise BenchFault("enable_failed", f"drive node {node}: writing {o.CONTROLWORD} = 0x{word:04X}: SDO abort "
                                              f"{abort_text(exc.code)}") from exc

    def _fault_reset(self, node: int) -> None:
        state = self.p.tracker.axis[self.p.axes.index(node)]
        if state.emcy is not None and state.emcy.code:
            why = f"EMCY 0x{state.emcy.code:04X} {describe(state.emcy.code)}"
        else:
            code = self.read(node, Obj(0x603F, 0, "error code", DataType.UNSIGNED16), optional=True)
            why = f"error code 0x{code:04X} {describe(code)}" if code else "no error code"
        self.p.notes.append(f"drive node {node} was in FAULT ({why}); sent a fault reset")
        self.write_controlword(node, 0x0000)
        self.write_controlword(node, FAULT_RESET_BIT)

    def abandon(self) -> None:
        """Bring-up failed after NMT start: disable voltage where it can be heard, PDOs off."""
        for node in self.p.axes:
            try:
                self.clients[node].write(o.CONTROLWORD.index, 0, o.CONTROLWORD.data_type,
                                         CONTROLWORD[Command.DISABLE_VOLTAGE])
            except Exception:  # noqa: BLE001 - best effort on the way out; the drive's watchdog covers the rest
                pass
        try:
            self.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        except Exception:  # noqa: BLE001 - as above
            pass

    # -- 7. the first cycle ------------------------------------------------------------------------
    def first_cycle(self) -> None:
        p = self.p
        limit = p.exp.runtime.lockstep_timeout if p.mode == "lockstep" else REALTIME_FIRST_CYCLE
        sent = p.send_cycle(CONTROLWORD[Command.ENABLE_OPERATION], [0.0] * len(p.axes))
        p.await_reply(sent + limit)
        tracker = p.tracker
        if tracker.incomplete_in_row:
            raise BenchFault("enable_failed", f"drive node {p.axes[0]}: no {', '.join(tracker.missing)} after the "
                                              "first SYNC")
        for node, word in zip(p.axes, tracker.statuswords()):
            assert word is not None
            if word & OPERATION_ENABLED_MASK != OPERATION_ENABLED or not word & StatusBit.DRIVE_FOLLOWS_COMMAND:
                raise BenchFault("enable_failed", f"drive node {node} does not follow the torque after the first SYNC "
                                                  f"(statusword 0x{word:04X}: {state_name(word)})")


def state_name(word: int) -> str:
    """The CiA 402 state a statusword shows, in the standard's words."""
    state = state_of(word)
    return state.value if state is not None else "no state"


def _left(state: State | None) -> Callable[[int], bool]:
    """A statusword test: the drive is no longer in ``state``."""
    return lambda word: state_of(word) is not state


def bring_up(p: Master, stop_requested: Callable[[], bool]) -> None:
    """Steps 0-7 of the module; the first sample is in ``p.reply`` afterwards."""
    if p.exp.drive.eds:
        check_eds(p.exp.drive.eds, p.axes, p.exp.drive.cia402_torque == "standard")
    s = Session(p)
    s.find(p.exp.runtime.handshake_timeout, stop_requested)
    s.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
    standard = p.exp.drive.cia402_torque == "standard"
    for node in p.axes:
        s.info[node] = s.inspect_axis(node, standard)
    if p.sensor is not None:
        s.info[p.sensor] = s.inspect_sensor(p.sensor)
    s.check_clock()
    s.configure()
    p.use_torque(s.info[p.axes[0]].torque)
    p.tracker.configure(s.layout())
    if stop_requested():
        raise BenchFault("interrupted", "interrupted while configuring the drive")
    s.nmt(NmtCommand.START)
    try:
        for node in p.axes:
            s.enable(node)
        s.first_cycle()
    except BaseException:
        s.abandon()
        raise
    p.tracker.start()


def disable(p: Master) -> None:
    """Quick stop, then disable voltage (each in RPDO1 with zero torque and a SYNC), then NMT enter
    PRE-OPERATIONAL. Best effort: the drive's SYNC/RPDO watchdog covers the case where none is heard."""
    tracker = p.tracker
    tracker.running = False
    zeros = [0.0] * len(p.axes)
    wait = DISABLE_WAIT[p.mode]
    try:
        for command in (Command.QUICK_STOP, Command.DISABLE_VOLTAGE):
            sent = p.send_cycle(CONTROLWORD[command], zeros)
            p.await_reply(sent + wait)
        if tracker.incomplete_in_row:
            p.notes.append(f"disable not confirmed: no {', '.join(tracker.missing)} after the disable SYNC")
        else:
            for node, word in zip(p.axes, tracker.statuswords()):
                state = state_of(word) if word is not None else None
                if state not in (State.SWITCH_ON_DISABLED, State.FAULT, State.NOT_READY_TO_SWITCH_ON):
                    p.notes.append(f"disable not confirmed: drive node {node} shows "
                                   f"{state.value if state else 'no state'} after disable voltage")
    except Exception as exc:  # noqa: BLE001 - the run is ending; say it and go on
        p.notes.append(f"disable command not confirmed: {exc}")
    try:
        for node in p.nodes:
            p.link.send(*nmt.encode_command(NmtCommand.ENTER_PRE_OPERATIONAL, node))
    except Exception as exc:  # noqa: BLE001 - as above
        p.notes.append(f"NMT enter pre-operational not sent: {exc}")

