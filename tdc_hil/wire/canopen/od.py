"""The object dictionaries of the bench's CANopen nodes, as data: what each entry is, not its value now.

:class:`ObjectDictionary` is the description a slave serves and a master reads (and what the EDS
is generated from, :mod:`tdc_hil.wire.canopen.eds`): objects (VAR, ARRAY, RECORD) with their
entries' index, sub-index, name, data type, access, default, PDO-mappability and limits. The live
values are the node's (:mod:`firmware_sim.cia402.dictionary`).

Two dictionaries: :func:`drive_dictionary` (one per axis: CiA 301 communication objects and the
CiA 402 objects of cyclic synchronous torque mode) and :func:`ft_sensor_dictionary` (the F/T sensor:
no standard profile, its forces and moments in the manufacturer area).

Torque scaling. CiA 402 gives target torque 0x6071 and torque actual 0x6077 as INTEGER16 in per
mille of the rated torque 0x6076. With 0x6076 = 10 000 mNm one count is 0.01 Nm and the range is
+-327.67 Nm, enough for the drive's 300 Nm limit and the chapter's commands (up to ~250 Nm), but
1000 times coarser than the tdc frame's 1e-5 Nm: a law whose torque moves by less than 10 mNm a tick
would be quantised away, and the paper's numbers would not reproduce to the digits the tdc profile
gives. A smaller rated torque would buy resolution only by losing range (1 Nm rated: 1 mNm counts,
+-32.8 Nm). So the drive offers, beside the standard objects, a manufacturer-specific target torque
0x2000 and torque actual 0x2001, INTEGER32 in 1e-5 Nm (0.01 mNm: the tdc frame's scaling,
+-21 474 Nm), and maps those in the default RPDO1 and TPDO2. 0x6071 and 0x2000 are two views of one
torque demand: writing either sets it (the last write wins), reading either returns it in its own
unit (0x6071 rounded and saturated). A generic master that knows only CiA 402 enables RPDO2
(controlword + 0x6071) instead and gets the same drive at 0.01 Nm.

Default PDO mapping (cyclic synchronous torque, transmission type 1: every SYNC)::

    RPDO1 0x200+n  valid    controlword 0x6040, target torque 0x2000 (1e-5 Nm), modes of operation 0x6060
    RPDO2 0x300+n  invalid  controlword 0x6040, target torque 0x6071 (per mille of 0x6076)
    RPDO3/4        invalid  empty
    TPDO1 0x180+n  valid    statusword 0x6041, position actual 0x6064 (increments), modes display 0x6061
    TPDO2 0x280+n  valid    velocity actual 0x606C (increments/s), torque actual 0x2001 (1e-5 Nm)
    TPDO3 0x380+n  invalid  torque actual 0x6077 (per mille), error register 0x1001, error code 0x603F
    TPDO4          invalid  empty

The F/T sensor's TPDO1 (0x180+n) carries Fx, Fy, Fz and TPDO2 (0x280+n) Mx, My, Mz, INTEGER16 each,
in the tdc FT frames' units (0.02 N, 0.001 Nm), on the same SYNC.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from .cia402 import SUPPORTED_MODE_BIT, OperationMode
from .cobid import PDO_INVALID, PDO_NO_RTR, RPDO_BASES, TPDO_BASES
from .datatypes import DataType, Value
from .pdo import MappingEntry

DEVICE_TYPE_SERVO = 0x00020192   # CiA 402 (0x0192), servo drive (additional information 0x0002)
DEVICE_TYPE_NO_PROFILE = 0x00000000
VENDOR_ID = 0x00000000           # no CiA vendor id is assigned to this simulation
PRODUCT_DRIVE = 0x00000402
PRODUCT_FT_SENSOR = 0x00000116
REVISION = 0x00010000            # major 1, minor 0
RATED_TORQUE_MNM = 10_000        # 0x6076: 10 Nm, so 0x6071/0x6077 count 0.01 Nm over +-327.67 Nm
TORQUE_HIRES_LSB = 1e-5          # Nm per count of 0x2000/0x2001 (the tdc frame's TORQUE_SCALE)
FORCE_LSB = 0.02                 # N per count of the F/T forces (the tdc FT_FORCE frame's)
MOMENT_LSB = 0.001               # Nm per count of the F/T moments (the tdc FT_TORQUE frame's)
CLOCK_REALTIME = 0               # 0x2004: a SYNC advances the plant by the wall time since the last one
CLOCK_LOCKSTEP = 1               # 0x2004: a SYNC advances the plant by exactly one period (0x60C2)
TARE_SIGNATURE = 0x65726174      # "tare" in ASCII, little-endian (as 0x1010's "save")
DRIVE_NAME = "tdc-hil CiA 402 servo drive (simulated)"
FT_NAME = "tdc-hil 6-axis F/T sensor (simulated)"
SOFTWARE_VERSION = "tdc-hil 0.1.0"
HARDWARE_VERSION = "simulation"


DRIVE_NOTES = """\
tdc-hil simulated servo drive, one CANopen node per axis, CiA 402 cyclic synchronous torque (mode 10).
Torque: 0x6071 target torque and 0x6077 torque actual are INTEGER16 per mille of the rated torque 0x6076,
10000 mNm, so one count is 0.01 Nm over +-327.67 Nm. That is 1000 times coarser than the bench's own
frames (1e-5 Nm), too coarse to reproduce the paper's numbers, so 0x2000 target torque high resolution
and 0x2001 torque actual high resolution are INTEGER32 in 0.01 mNm (1e-5 Nm). 0x2000 and 0x6071 set one
torque demand (the last write wins). Default RPDO1 maps 0x2000, RPDO2 (disabled) maps 0x6071.
Position 0x6064 in encoder increments (0x608F: increments per revolution), velocity 0x606C in increments/s.
Default PDOs (transmission type 1, every SYNC): RPDO1 0x200+n = 0x6040 controlword, 0x2000, 0x6060 modes
of operation. TPDO1 0x180+n = 0x6041 statusword, 0x6064, 0x6061 modes display. TPDO2 0x280+n = 0x606C,
0x2001. RPDO2 (0x6040, 0x6071) and TPDO3 (0x6077, 0x1001, 0x603F) disabled, RPDO3-4 and TPDO4 empty.
An RPDO received is applied at the next SYNC, at which the drive advances one period (0x60C2) and sends
its synchronous TPDOs. Remap in PRE-OPERATIONAL only, the new mapping takes effect at NMT start.
Quick stop option code 0: torque off, brake on, SWITCH ON DISABLED. The fault reaction is the same
and ends in FAULT at once. The holding brake holds the joints unless every axis is OPERATION ENABLED.
0x2003 watchdog time (us, writable), 0x2004 clock (0 realtime, 1 lockstep: one period per SYNC).
EMCY: 0x8100 SYNC missing for 0x2003 (or NMT left OPERATIONAL with 0x6007 = 1), 0x8250 RPDO missing
for 0x2003, 0x8210 RPDO of the wrong length (not applied, no fault), 0x8612 software position limit
0x607D left, 0x8400 overspeed (0x2002). Manufacturer bytes: tdc fault code u8, detail i16.
Fault reset (rising edge of controlword bit 7) sends EMCY 0x0000.
"""

FT_NOTES = """\
tdc-hil simulated 6-axis force/torque sensor at the tip, its own CANopen node, no standard device profile.
TPDO1 0x180+n = 0x2100 Fx, Fy, Fz (INTEGER16, 0.02 N), TPDO2 0x280+n = 0x2101 Mx, My, Mz (INTEGER16,
0.001 Nm), transmission type 1: sent after every SYNC, sampled when the drive has advanced its plant.
Sensor frame: x along the link, y along +theta. Writing 0x65726174 ("tare") to 0x2120 zeroes every axis.
"""


class Access(enum.Enum):
    """EDS AccessType (CiA 306 4.6.3.3)."""

    RO = "ro"
    WO = "wo"
    RW = "rw"
    CONST = "const"

    @property
    def readable(self) -> bool:
        return self is not Access.WO

    @property
    def writable(self) -> bool:
        return self in (Access.WO, Access.RW)


class ObjectType(enum.IntEnum):
    """EDS ObjectType (CiA 306 table 1)."""

    VAR = 0x7
    ARRAY = 0x8
    RECORD = 0x9


@dataclass(frozen=True)
class Entry:
    """One (index, sub-index) of the dictionary. ``node_relative``: the default is ``default + node id``
    (the EDS writes ``$NODEID+...``). ``low``/``high``: the value limits an SDO download is checked
    against (None: the data type's range)."""

    index: int
    subindex: int
    name: str
    data_type: DataType
    access: Access
    default: Value
    pdo_mappable: bool = False
    low: int | None = None
    high: int | None = None
    node_relative: bool = False
    unit: str = ""
    doc: str = ""

    def default_for(self, node: int) -> Value:
        if self.node_relative:
            assert isinstance(self.default, int)
            return self.default + node
        return self.default


@dataclass(frozen=True)
class Object:
    """A VAR (one entry, sub-index 0) or an ARRAY/RECORD (sub-index 0: the highest sub-index)."""

    index: int
    name: str
    kind: ObjectType
    entries: tuple[Entry, ...]
    doc: str = ""

    def entry(self, subindex: int) -> Entry | None:
        for e in self.entries:
            if e.subindex == subindex:
                return e
        return None


@dataclass(frozen=True)
class DeviceInfo:
    """The EDS [DeviceInfo] section (CiA 306 4.5.2)."""

    vendor_name: str
    vendor_number: int
    product_name: str
    product_number: int
    revision_number: int
    order_code: str
    nr_of_rx_pdo: int
    nr_of_tx_pdo: int


@dataclass(frozen=True)
class ObjectDictionary:
    info: DeviceInfo
    objects: tuple[Object, ...]
    description: str = ""
    _by_index: dict[int, Object] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_index", {o.index: o for o in self.objects})

    def __contains__(self, index: object) -> bool:
        return index in self._by_index

    def object(self, index: int) -> Object | None:
        return self._by_index.get(index)

    def entry(self, index: int, subindex: int) -> Entry | None:
        obj = self._by_index.get(index)
        return obj.entry(subindex) if obj is not None else None

    def entries(self) -> list[Entry]:
        return [e for o in self.objects for e in o.entries]


# --------------------------------------------------------------------------------- builders
def var(index: int, name: str, data_type: DataType, access: Access, default: Value, **kw: object) -> Object:
    return Object(index, name, ObjectType.VAR, (Entry(index, 0, name, data_type, access, default, **kw),))  # type: ignore[arg-type]


def record(index: int, name: str, entries: list[tuple[int, str, DataType, Access, Value, dict[str, object]]],
           kind: ObjectType = ObjectType.RECORD, count_access: Access = Access.CONST) -> Object:
    """A RECORD/ARRAY with sub-index 0 (UNSIGNED8, the highest sub-index) and the given entries."""
    highest = max(e[0] for e in entries)
    subs = [Entry(index, 0, "Highest sub-index supported", DataType.UNSIGNED8, count_access, highest)]
    subs += [Entry(index, sub, nm, dt, acc, dflt, **kw) for sub, nm, dt, acc, dflt, kw in entries]  # type: ignore[arg-type]
    return Object(index, name, kind, tuple(subs))


def _pdo_communication(index: int, number: int, tpdo: bool, valid: bool, transmission_type: int) -> Object:
    base = int((TPDO_BASES if tpdo else RPDO_BASES)[number - 1])
    cob = base | (PDO_NO_RTR if tpdo else 0) | (0 if valid else PDO_INVALID)
    name = f"{'Transmit' if tpdo else 'Receive'} PDO {number} communication parameter"
    entries: list[tuple[int, str, DataType, Access, Value, dict[str, object]]] = [
        (1, "COB-ID used by PDO", DataType.UNSIGNED32, Access.RW, cob, {"node_relative": True}),
        (2, "Transmission type", DataType.UNSIGNED8, Access.RW, transmission_type, {}),
    ]
    if tpdo:
        entries += [
            (3, "Inhibit time", DataType.UNSIGNED16, Access.RW, 0, {"unit": "100 us"}),
            (5, "Event timer", DataType.UNSIGNED16, Access.RW, 0, {"unit": "ms"}),
            (6, "SYNC start value", DataType.UNSIGNED8, Access.RW, 0, {"high": 240}),
        ]
    return record(index, name, entries)


def _pdo_mapping(index: int, number: int, tpdo: bool, mapped: list[MappingEntry]) -> Object:
    name = f"{'Transmit' if tpdo else 'Receive'} PDO {number} mapping parameter"
    entries: list[tuple[int, str, DataType, Access, Value, dict[str, object]]] = [
        (sub, f"Mapped object {sub}", DataType.UNSIGNED32, Access.RW,
         mapped[sub - 1].encode() if sub <= len(mapped) else 0, {})
        for sub in range(1, 9)]
    obj = record(index, name, entries, count_access=Access.RW)
    count = Entry(index, 0, "Number of mapped objects", DataType.UNSIGNED8, Access.RW, len(mapped), high=8)
    return Object(obj.index, obj.name, obj.kind, (count,) + obj.entries[1:])


def _pdos(tpdo: bool, maps: list[tuple[bool, list[MappingEntry]]]) -> list[Object]:
    com, mapping = (0x1800, 0x1A00) if tpdo else (0x1400, 0x1600)
    out = []
    for i, (valid, _) in enumerate(maps):
        out.append(_pdo_communication(com + i, i + 1, tpdo, valid, 1))
    for i, (_, mapped) in enumerate(maps):
        out.append(_pdo_mapping(mapping + i, i + 1, tpdo, mapped))
    return out


def interpolation_period(seconds: float) -> tuple[int, int]:
    """0x60C2 (mantissa u8, exponent i8) of a period: mantissa * 10**exponent s, the coarsest exact one
    (1 ms -> (1, -3)); a period no exponent -6..0 gives exactly is rounded at 1 us."""
    for exponent in range(0, -7, -1):
        mantissa = seconds / 10.0 ** exponent
        if abs(mantissa - round(mantissa)) < 1e-9 * max(1.0, mantissa) and 1 <= round(mantissa) <= 255:
            return int(round(mantissa)), exponent
    for exponent in range(-6, 1):
        mantissa = round(seconds / 10.0 ** exponent)
        if 1 <= mantissa <= 255:
            return int(mantissa), exponent
    raise ValueError(f"period {seconds} s cannot be written as 0x60C2 (1-255 x 10^-6..10^0 s)")


def _error_history() -> Object:
    """0x1003: the last 8 EMCY codes, newest in sub-index 1; sub-index 0 the number of them (writing 0
    clears the history, CiA 301 7.5.2.4)."""
    history = record(0x1003, "Pre-defined error field", [
        (sub, f"Standard error field {sub}", DataType.UNSIGNED32, Access.RO, 0, {}) for sub in range(1, 9)],
        kind=ObjectType.ARRAY)
    count = Entry(0x1003, 0, "Number of errors", DataType.UNSIGNED8, Access.RW, 0, high=0)
    return Object(history.index, history.name, history.kind, (count,) + history.entries[1:])


def _communication(device_type: int, name: str, product: int, heartbeat_ms: int, period_us: int) -> list[Object]:
    """The CiA 301 communication objects every node of the bench has."""
    return [
        var(0x1000, "Device type", DataType.UNSIGNED32, Access.RO, device_type),
        var(0x1001, "Error register", DataType.UNSIGNED8, Access.RO, 0, pdo_mappable=True),
        _error_history(),
        var(0x1005, "COB-ID SYNC", DataType.UNSIGNED32, Access.RO, 0x80,
            doc="this node consumes SYNC at 0x080 and does not produce it"),
        var(0x1006, "Communication cycle period", DataType.UNSIGNED32, Access.RW, period_us, unit="us"),
        var(0x1007, "Synchronous window length", DataType.UNSIGNED32, Access.RW, 0, unit="us",
            doc="0: no window; otherwise synchronous TPDOs not sent within it after the SYNC are dropped"),
        var(0x1008, "Manufacturer device name", DataType.VISIBLE_STRING, Access.CONST, name),
        var(0x1009, "Manufacturer hardware version", DataType.VISIBLE_STRING, Access.CONST, HARDWARE_VERSION),
        var(0x100A, "Manufacturer software version", DataType.VISIBLE_STRING, Access.CONST, SOFTWARE_VERSION),
        var(0x1014, "COB-ID EMCY", DataType.UNSIGNED32, Access.RO, 0x80, node_relative=True),
        var(0x1017, "Producer heartbeat time", DataType.UNSIGNED16, Access.RW, heartbeat_ms, unit="ms"),
        record(0x1018, "Identity object", [
            (1, "Vendor-ID", DataType.UNSIGNED32, Access.RO, VENDOR_ID, {}),
            (2, "Product code", DataType.UNSIGNED32, Access.RO, product, {}),
            (3, "Revision number", DataType.UNSIGNED32, Access.RO, REVISION, {}),
            (4, "Serial number", DataType.UNSIGNED32, Access.RO, 0, {"node_relative": True}),
        ]),
        var(0x1019, "Synchronous counter overflow value", DataType.UNSIGNED8, Access.RW, 0, high=240,
            doc="0: SYNC without counter (DLC 0); 2-240: SYNC carries a counter 1..value (DLC 1)"),
    ]


@dataclass(frozen=True)
class DriveParameters:
    """What the drive's dictionary takes from the drive's configuration (defaults: DriveConfig's)."""

    counts_per_rev: int = 1 << 20
    torque_limit: float = 300.0               # Nm
    position_limits: tuple[float, float] = (-3.0, 3.0)   # rad
    velocity_limit: float = 10.0              # rad/s
    heartbeat_ms: int = 100
    period: float = 0.001                     # s
    watchdog: float = 0.1                     # s
    lockstep: bool = False                    # 0x2004: the drive's clock

    @property
    def max_torque_permille(self) -> int:
        return min(0xFFFF, int(round(self.torque_limit * 1e6 / RATED_TORQUE_MNM)))

    def counts(self, radians: float) -> int:
        return int(round(radians * self.counts_per_rev / (2.0 * math.pi)))


def drive_dictionary(p: DriveParameters = DriveParameters()) -> ObjectDictionary:
    """One axis of the simulated drive: CiA 301 communication objects and CiA 402 CST objects."""
    mantissa, exponent = interpolation_period(p.period)
    lo, hi = p.position_limits
    cst = int(OperationMode.CYCLIC_SYNCHRONOUS_TORQUE)
    objects = _communication(DEVICE_TYPE_SERVO, DRIVE_NAME, PRODUCT_DRIVE, p.heartbeat_ms,
                             int(round(p.period * 1e6)))
    objects += _pdos(False, [
        (True, [MappingEntry(0x6040, 0, 16), MappingEntry(0x2000, 0, 32), MappingEntry(0x6060, 0, 8)]),
        (False, [MappingEntry(0x6040, 0, 16), MappingEntry(0x6071, 0, 16)]),
        (False, []), (False, []),
    ])
    objects += _pdos(True, [
        (True, [MappingEntry(0x6041, 0, 16), MappingEntry(0x6064, 0, 32), MappingEntry(0x6061, 0, 8)]),
        (True, [MappingEntry(0x606C, 0, 32), MappingEntry(0x2001, 0, 32)]),
        (False, [MappingEntry(0x6077, 0, 16), MappingEntry(0x1001, 0, 8), MappingEntry(0x603F, 0, 16)]),
        (False, []),
    ])
    objects += [
        var(0x2000, "Target torque high resolution", DataType.INTEGER32, Access.RW, 0, pdo_mappable=True,
            unit="0.01 mNm", doc="the torque demand in 1e-5 Nm; the same demand as 0x6071"),
        var(0x2001, "Torque actual value high resolution", DataType.INTEGER32, Access.RO, 0, pdo_mappable=True,
            unit="0.01 mNm", doc="the applied torque in 1e-5 Nm (after the max torque limit)"),
        var(0x2002, "Velocity limit", DataType.UNSIGNED32, Access.RO, p.counts(p.velocity_limit), unit="inc/s",
            doc="overspeed trip: faster than this faults the drive (EMCY 0x8400)"),
        var(0x2003, "Watchdog time", DataType.UNSIGNED32, Access.RW, int(round(p.watchdog * 1e6)), unit="us",
            low=1000, high=60_000_000,
            doc="no SYNC (EMCY 0x8100) or no RPDO (EMCY 0x8250) for this long in OPERATION ENABLED faults the drive "
                "(a lockstep drive waits at least 0.5 s)"),
        var(0x2004, "Clock", DataType.UNSIGNED8, Access.RO, CLOCK_LOCKSTEP if p.lockstep else CLOCK_REALTIME,
            doc="what a SYNC advances the plant by: 0 the wall time since the previous SYNC (realtime, as a real "
                "drive), 1 exactly one interpolation period 0x60C2 (lockstep, a simulation)"),
        var(0x603F, "Error code", DataType.UNSIGNED16, Access.RO, 0, pdo_mappable=True),
        var(0x6007, "Abort connection option code", DataType.INTEGER16, Access.RW, 2, low=0, high=3,
            doc="NMT leaves OPERATIONAL while the power stage is on: 0 nothing, 1 fault, 2 disable voltage, "
                "3 quick stop"),
        var(0x6040, "Controlword", DataType.UNSIGNED16, Access.RW, 0, pdo_mappable=True),
        var(0x6041, "Statusword", DataType.UNSIGNED16, Access.RO, 0, pdo_mappable=True),
        var(0x605A, "Quick stop option code", DataType.INTEGER16, Access.RW, 0, low=0, high=0,
            doc="0 only: disable drive function (torque off, brake on) and go to SWITCH ON DISABLED"),
        var(0x6060, "Modes of operation", DataType.INTEGER8, Access.RW, int(OperationMode.NO_MODE),
            pdo_mappable=True, low=0, high=cst, doc="0 (no mode) or 10 (cyclic synchronous torque)"),
        var(0x6061, "Modes of operation display", DataType.INTEGER8, Access.RO, int(OperationMode.NO_MODE),
            pdo_mappable=True),
        var(0x6064, "Position actual value", DataType.INTEGER32, Access.RO, 0, pdo_mappable=True, unit="inc"),
        var(0x606C, "Velocity actual value", DataType.INTEGER32, Access.RO, 0, pdo_mappable=True, unit="inc/s"),
        var(0x6071, "Target torque", DataType.INTEGER16, Access.RW, 0, pdo_mappable=True, unit="per mille",
            doc="per mille of the rated torque 0x6076 (0.01 Nm); the same demand as 0x2000"),
        var(0x6072, "Max torque", DataType.UNSIGNED16, Access.RW, p.max_torque_permille, pdo_mappable=True,
            high=p.max_torque_permille, unit="per mille"),
        var(0x6074, "Torque demand", DataType.INTEGER16, Access.RO, 0, pdo_mappable=True, unit="per mille"),
        var(0x6076, "Motor rated torque", DataType.UNSIGNED32, Access.RO, RATED_TORQUE_MNM, unit="mNm"),
        var(0x6077, "Torque actual value", DataType.INTEGER16, Access.RO, 0, pdo_mappable=True, unit="per mille"),
        record(0x607D, "Software position limit", [
            (1, "Min position limit", DataType.INTEGER32, Access.RO, p.counts(lo), {"unit": "inc"}),
            (2, "Max position limit", DataType.INTEGER32, Access.RO, p.counts(hi), {"unit": "inc"}),
        ], kind=ObjectType.ARRAY),
        record(0x608F, "Position encoder resolution", [
            (1, "Encoder increments", DataType.UNSIGNED32, Access.RO, p.counts_per_rev, {}),
            (2, "Motor revolutions", DataType.UNSIGNED32, Access.RO, 1, {}),
        ], kind=ObjectType.ARRAY),
        record(0x60C2, "Interpolation time period", [
            (1, "Interpolation time period value", DataType.UNSIGNED8, Access.RW, mantissa, {"low": 1}),
            (2, "Interpolation time index", DataType.INTEGER8, Access.RW, exponent, {"low": -6, "high": 0}),
        ]),
        var(0x6502, "Supported drive modes", DataType.UNSIGNED32, Access.RO,
            SUPPORTED_MODE_BIT[OperationMode.CYCLIC_SYNCHRONOUS_TORQUE]),
    ]
    objects.sort(key=lambda o: o.index)
    info = DeviceInfo("tdc-hil", VENDOR_ID, "tdc-hil simulated CiA 402 servo drive", PRODUCT_DRIVE, REVISION,
                      "tdc-hil-drive", 4, 4)
    return ObjectDictionary(info, tuple(objects), DRIVE_NOTES)


def ft_sensor_dictionary(heartbeat_ms: int = 100, period: float = 0.001) -> ObjectDictionary:
    """The F/T sensor node: CiA 301 objects, forces and moments (manufacturer area) in two TPDOs."""
    axes_f = [(i + 1, f"F{a}", DataType.INTEGER16, Access.RO, 0, {"pdo_mappable": True, "unit": "0.02 N"})
              for i, a in enumerate("xyz")]
    axes_m = [(i + 1, f"M{a}", DataType.INTEGER16, Access.RO, 0, {"pdo_mappable": True, "unit": "0.001 Nm"})
              for i, a in enumerate("xyz")]
    objects = _communication(DEVICE_TYPE_NO_PROFILE, FT_NAME, PRODUCT_FT_SENSOR, heartbeat_ms,
                             int(round(period * 1e6)))
    objects += _pdos(True, [
        (True, [MappingEntry(0x2100, i, 16) for i in (1, 2, 3)]),
        (True, [MappingEntry(0x2101, i, 16) for i in (1, 2, 3)]),
    ])
    objects += [
        record(0x2100, "Force", axes_f, kind=ObjectType.ARRAY),       # type: ignore[arg-type]
        record(0x2101, "Moment", axes_m, kind=ObjectType.ARRAY),      # type: ignore[arg-type]
        var(0x2110, "Force resolution", DataType.REAL32, Access.CONST, FORCE_LSB, unit="N"),
        var(0x2111, "Moment resolution", DataType.REAL32, Access.CONST, MOMENT_LSB, unit="Nm"),
        var(0x2120, "Tare", DataType.UNSIGNED32, Access.WO, 0,
            doc='write 0x65726174 ("tare"): the present reading becomes the zero of every axis'),
    ]
    objects.sort(key=lambda o: o.index)
    info = DeviceInfo("tdc-hil", VENDOR_ID, "tdc-hil simulated 6-axis F/T sensor", PRODUCT_FT_SENSOR, REVISION,
                      "tdc-hil-ft", 0, 2)
    return ObjectDictionary(info, tuple(objects), FT_NOTES)
