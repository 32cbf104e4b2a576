"""What the ``cia402`` profile needs of a drive and what it writes there, in order: the configuration
as data, so that a reader (and the README) can check it object by object.

Every axis is read before anything is written (:data:`AXIS_REQUIRED`, and the optional objects of
:data:`AXIS_OPTIONAL`, whose absence is noted, not refused), then configured by :func:`axis_plan`:

1. producer heartbeat 0x1017 (the controller consumes it, ``runtime.heartbeat_timeout``);
2. the SYNC: communication cycle period 0x1006 = 0, counter overflow 0x1019 = 240 (CiA 301 allows
   0x1019 to change only while 0x1006 is 0), then 0x1006 = the period: the drive's own SYNC
   monitoring, where it has one;
3. interpolation time period 0x60C2 = the period (what a lockstep drive advances per SYNC);
4. max torque 0x6072 = ``drive.torque_limit`` in per mille of the rated torque 0x6076;
5. abort connection option 0x6007 = 3: quick stop when the connection is lost (NMT takes the drive
   out of OPERATIONAL, or its own connection monitoring trips; the master's life sign is its SYNC);
6. on a tdc-hil drive, its SYNC/RPDO watchdog 0x2003 = ``drive.watchdog_periods`` periods;
7. modes of operation 0x6060 = 10 (cyclic synchronous torque), confirmed by 0x6061;
8. the PDOs, each in the order python canopen's ``PdoMap.save()`` writes (COB-ID with bit 31 set,
   transmission type, mapping count 0, the entries, the count, the COB-ID without bit 31):
   RPDO1 = controlword 0x6040 + target torque, TPDO1 = statusword 0x6041 + position actual 0x6064,
   TPDO2 = velocity actual 0x606C + torque actual, all of transmission type 1 (every SYNC); every
   other PDO of the node is switched off (bit 31), so nothing else of it is on the bus.

Torque: on a tdc-hil drive (identity 0x1018: vendor 0, product 0x402) the high-resolution objects
0x2000/0x2001 (INTEGER32, 1e-5 Nm: the tdc frame's scaling, so no resolution is lost); on any other
drive, or with ``drive.cia402_torque: standard``, CiA 402's 0x6071/0x6077 (INTEGER16 per mille of
0x6076). The F/T sensor node (no device profile): heartbeat, the SYNC objects, TPDO1 = Fx Fy Fz
0x2100, TPDO2 = Mx My Mz 0x2101 (0.02 N, 0.001 Nm).
"""

from __future__ import annotations

from dataclasses import dataclass

from tdc_hil.wire.canopen import datatypes
from tdc_hil.wire.canopen.cobid import PDO_INVALID, PDO_NO_RTR, rpdo_id, tpdo_id
from tdc_hil.wire.canopen.datatypes import DataType, Value
from tdc_hil.wire.canopen.od import PRODUCT_DRIVE, TORQUE_HIRES_LSB, VENDOR_ID, interpolation_period

U8, I8, U16, I16, U32, I32 = (DataType.UNSIGNED8, DataType.INTEGER8, DataType.UNSIGNED16, DataType.INTEGER16,
                              DataType.UNSIGNED32, DataType.INTEGER32)

CIA402_PROFILE = 0x0192          # 0x1000 bits 0-15 of a CiA 402 device
CST = 10                         # modes of operation: cyclic synchronous torque
CST_BIT = 1 << 9                 # 0x6502 bit of mode 10
SYNC_OVERFLOW = 240              # 0x1019 written when every node has it
QUICK_STOP_ON_LOSS = 3           # 0x6007: quick stop
TRANSMISSION_EVERY_SYNC = 1


@dataclass(frozen=True)
class Obj:
    """One entry of a drive's dictionary as the master uses it."""

    index: int
    subindex: int
    name: str
    data_type: DataType

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.subindex:02X} ({self.name})"


DEVICE_TYPE = Obj(0x1000, 0, "device type", U32)
HEARTBEAT_TIME = Obj(0x1017, 0, "producer heartbeat time", U16)
VENDOR = Obj(0x1018, 1, "vendor-ID", U32)
PRODUCT = Obj(0x1018, 2, "product code", U32)
CYCLE_PERIOD = Obj(0x1006, 0, "communication cycle period", U32)
SYNC_COUNTER = Obj(0x1019, 0, "synchronous counter overflow value", U8)
WATCHDOG_TIME = Obj(0x2003, 0, "watchdog time", U32)
CLOCK = Obj(0x2004, 0, "clock", U8)
ABORT_CONNECTION = Obj(0x6007, 0, "abort connection option code", I16)
CONTROLWORD = Obj(0x6040, 0, "controlword", U16)
STATUSWORD = Obj(0x6041, 0, "statusword", U16)
MODES = Obj(0x6060, 0, "modes of operation", I8)
MODES_DISPLAY = Obj(0x6061, 0, "modes of operation display", I8)
POSITION_ACTUAL = Obj(0x6064, 0, "position actual value", I32)
VELOCITY_ACTUAL = Obj(0x606C, 0, "velocity actual value", I32)
TARGET_TORQUE = Obj(0x6071, 0, "target torque", I16)
MAX_TORQUE = Obj(0x6072, 0, "max torque", U16)
RATED_TORQUE = Obj(0x6076, 0, "motor rated torque", U32)
TORQUE_ACTUAL = Obj(0x6077, 0, "torque actual value", I16)
ENCODER_INCREMENTS = Obj(0x608F, 1, "position encoder resolution: encoder increments", U32)
MOTOR_REVOLUTIONS = Obj(0x608F, 2, "position encoder resolution: motor revolutions", U32)
INTERPOLATION_VALUE = Obj(0x60C2, 1, "interpolation time period value", U8)
INTERPOLATION_INDEX = Obj(0x60C2, 2, "interpolation time index", I8)
SUPPORTED_MODES = Obj(0x6502, 0, "supported drive modes", U32)
TARGET_TORQUE_HR = Obj(0x2000, 0, "target torque high resolution", I32)
TORQUE_ACTUAL_HR = Obj(0x2001, 0, "torque actual value high resolution", I32)
FORCES = tuple(Obj(0x2100, i + 1, f"F{a}", I16) for i, a in enumerate("xyz"))
MOMENTS = tuple(Obj(0x2101, i + 1, f"M{a}", I16) for i, a in enumerate("xyz"))

AXIS_REQUIRED = (DEVICE_TYPE, HEARTBEAT_TIME, VENDOR, PRODUCT, SUPPORTED_MODES, CONTROLWORD, STATUSWORD, MODES,
                 MODES_DISPLAY, POSITION_ACTUAL, VELOCITY_ACTUAL, MAX_TORQUE, ENCODER_INCREMENTS, MOTOR_REVOLUTIONS,
                 INTERPOLATION_VALUE, INTERPOLATION_INDEX)
"""Read from every axis before anything is written; a drive without one of them is refused."""
AXIS_OPTIONAL = (CYCLE_PERIOD, SYNC_COUNTER, ABORT_CONNECTION)
SENSOR_REQUIRED = (DEVICE_TYPE, HEARTBEAT_TIME, *FORCES, *MOMENTS)
SENSOR_OPTIONAL = (CYCLE_PERIOD, SYNC_COUNTER)


@dataclass(frozen=True)
class TorqueObjects:
    """The torque demand and actual objects the master maps, and Nm per count of both."""

    target: Obj
    actual: Obj
    lsb: float


HIGH_RESOLUTION = TorqueObjects(TARGET_TORQUE_HR, TORQUE_ACTUAL_HR, TORQUE_HIRES_LSB)


def standard_torque(rated_mnm: int) -> TorqueObjects:
    """CiA 402's 0x6071/0x6077, per mille of the rated torque 0x6076 (mNm)."""
    return TorqueObjects(TARGET_TORQUE, TORQUE_ACTUAL, rated_mnm / 1e6)


def is_tdc_hil_drive(vendor: int, product: int) -> bool:
    """The identity of the simulated drive (its own objects 0x2000-0x2004 may be used)."""
    return vendor == VENDOR_ID and product == PRODUCT_DRIVE


@dataclass(frozen=True)
class Write:
    """One SDO download of the configuration."""

    obj: Obj
    value: int


def _entry(index: int, subindex: int, name: str, data_type: DataType) -> Obj:
    return Obj(index, subindex, name, data_type)


@dataclass(frozen=True)
class PdoPlan:
    """One PDO of a node as the master sets it: its COB-ID and mapped objects (none: switched off)."""

    number: int
    transmit: bool
    can_id: int
    mapped: tuple[Obj, ...] = ()

    @property
    def communication(self) -> int:
        return (0x1800 if self.transmit else 0x1400) + self.number - 1

    @property
    def mapping(self) -> int:
        return (0x1A00 if self.transmit else 0x1600) + self.number - 1

    @property
    def kind(self) -> str:
        return f"{'TPDO' if self.transmit else 'RPDO'}{self.number}"

    def writes(self) -> list[Write]:
        """python canopen's ``PdoMap.save()`` order (a switched-off PDO: its COB-ID with bit 31 only)."""
        com, mapping = self.communication, self.mapping
        rtr = PDO_NO_RTR if self.transmit else 0
        cob = _entry(com, 1, f"{self.kind} COB-ID", U32)
        out = [Write(cob, self.can_id | PDO_INVALID | rtr)]
        if not self.mapped:
            return out
        out.append(Write(_entry(com, 2, f"{self.kind} transmission type", U8), TRANSMISSION_EVERY_SYNC))
        count = _entry(mapping, 0, f"{self.kind} number of mapped objects", U8)
        out.append(Write(count, 0))
        for sub, obj in enumerate(self.mapped, 1):
            bits = datatypes.bits(obj.data_type) or 0
            out.append(Write(_entry(mapping, sub, f"{self.kind} mapped object {sub}", U32),
                             obj.index << 16 | obj.subindex << 8 | bits))
        out.append(Write(count, len(self.mapped)))
        out.append(Write(cob, self.can_id | rtr))
        return out


PDO_NUMBERS = (1, 2, 3, 4)


def axis_pdos(node: int, torque: TorqueObjects, present: tuple[tuple[bool, int], ...]) -> list[PdoPlan]:
    """RPDO1, TPDO1, TPDO2 of an axis as the profile maps them and every other PDO the node has
    (``present``: (transmit, number) of its PDO communication records) switched off."""
    used = {
        (False, 1): PdoPlan(1, False, rpdo_id(1, node), (CONTROLWORD, torque.target)),
        (True, 1): PdoPlan(1, True, tpdo_id(1, node), (STATUSWORD, POSITION_ACTUAL)),
        (True, 2): PdoPlan(2, True, tpdo_id(2, node), (VELOCITY_ACTUAL, torque.actual)),
    }
    return _pdos(node, used, present)


def sensor_pdos(node: int, present: tuple[tuple[bool, int], ...]) -> list[PdoPlan]:
    used = {
        (True, 1): PdoPlan(1, True, tpdo_id(1, node), FORCES),
        (True, 2): PdoPlan(2, True, tpdo_id(2, node), MOMENTS),
    }
    return _pdos(node, used, present)


def _pdos(node: int, used: dict[tuple[bool, int], PdoPlan],
          present: tuple[tuple[bool, int], ...]) -> list[PdoPlan]:
    out = []
    for key in present:
        transmit, number = key
        plan = used.get(key)
        if plan is None:
            plan = PdoPlan(number, transmit, (tpdo_id if transmit else rpdo_id)(number, node))
        out.append(plan)
    missing = [p.kind for k, p in used.items() if k not in present]
    if missing:
        raise ValueError(", ".join(missing))
    return out


@dataclass(frozen=True)
class SyncSettings:
    """The SYNC as every node is told it: the period (us) and the counter's overflow (0: none)."""

    period_us: int
    overflow: int


def sync_writes(sync: SyncSettings, has_cycle_period: bool, has_counter: bool) -> list[Write]:
    out = []
    if has_cycle_period:
        out.append(Write(CYCLE_PERIOD, 0))
    if has_counter:
        out.append(Write(SYNC_COUNTER, sync.overflow))
    if has_cycle_period:
        out.append(Write(CYCLE_PERIOD, sync.period_us))
    return out


def axis_plan(*, heartbeat_ms: int, sync: SyncSettings, period: float, max_torque_permille: int,
              has: frozenset[Obj], tdc_hil: bool, watchdog_us: int, pdos: list[PdoPlan]) -> list[Write]:
    """Every write to one axis, in order (see the module): ``has`` the optional objects it has."""
    mantissa, exponent = interpolation_period(period)
    out = [Write(HEARTBEAT_TIME, heartbeat_ms)]
    out += sync_writes(sync, CYCLE_PERIOD in has, SYNC_COUNTER in has)
    out += [Write(INTERPOLATION_VALUE, mantissa), Write(INTERPOLATION_INDEX, exponent),
            Write(MAX_TORQUE, max_torque_permille)]
    if ABORT_CONNECTION in has:
        out.append(Write(ABORT_CONNECTION, QUICK_STOP_ON_LOSS))
    if tdc_hil:
        out.append(Write(WATCHDOG_TIME, watchdog_us))
    out.append(Write(MODES, CST))
    for pdo in pdos:
        out += pdo.writes()
    return out


def sensor_plan(*, heartbeat_ms: int, sync: SyncSettings, has: frozenset[Obj], pdos: list[PdoPlan]) -> list[Write]:
    out = [Write(HEARTBEAT_TIME, heartbeat_ms)]
    out += sync_writes(sync, CYCLE_PERIOD in has, SYNC_COUNTER in has)
    for pdo in pdos:
        out += pdo.writes()
    return out


def as_value(value: Value) -> int:
    """An integer entry's value as read by SDO."""
    if not isinstance(value, int):
        raise TypeError(f"expected an integer, got {value!r}")
    return value

