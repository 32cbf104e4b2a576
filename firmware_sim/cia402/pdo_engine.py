"""The PDOs of a node: configuration by SDO in PRE-OPERATIONAL, RPDOs in, TPDOs out (CiA 301 7.2.2).

Configuration. The communication (0x1400+/0x1800+) and mapping (0x1600+/0x1A00+) records may be
written in PRE-OPERATIONAL only (otherwise abort 0x08000022), in the order CiA 301 7.5.2.36 gives and
python canopen's ``PdoMap.save()`` sends: COB-ID with the invalid bit 31 set; transmission type and
the other parameters; mapping count 0; the entries; the count n; the COB-ID without bit 31. The
checks: a mapping may change only while the PDO is invalid and its count is 0 (0x08000022); an entry
must name an existing, PDO-mappable object of the right size and direction (0x06040041); the count
may not make the PDO longer than 64 bits (0x06040042); a valid PDO's CAN-ID cannot change, and
29-bit ids, restricted ids (CiA 301 table 43) and the SYNC's 0x080, and RTR on TPDOs are refused (0x06090030); transmission
types 241-253 are refused (0x06090030; no RTR). The engine compiles the records when the node enters
OPERATIONAL (:meth:`configure`), so a new mapping takes effect at NMT start.

Operation (only in OPERATIONAL). An RPDO of a synchronous type (0-240) is kept until the next SYNC and
applied then (the newest one wins); of an event type (254, 255) applied at once. An RPDO whose length
is not its mapping's, or with a value its entry refuses, is counted and not applied. A TPDO of type
1-240 goes out after every n-th SYNC (from the SYNC whose counter is its SYNC start value, when that
is set and the SYNC has a counter); of type 0 after a SYNC when its data changed; of types 254/255
every event-timer period (0: never; the timer is this device's only application event), no sooner than
its inhibit time after the previous one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from tdc_hil.errors import CodecError
from tdc_hil.wire.canopen import datatypes
from tdc_hil.wire.canopen.cobid import (
    CAN_ID_MASK,
    PDO_EXTENDED,
    PDO_INVALID,
    PDO_NO_RTR,
    SYNC_ID,
    is_restricted,
)
from tdc_hil.wire.canopen.datatypes import DataType, Value
from tdc_hil.wire.canopen.nmt import NmtState
from tdc_hil.wire.canopen.pdo import (
    EVENT_MANUFACTURER,
    EVENT_PROFILE,
    MAX_PDO_BITS,
    MappingEntry,
    PdoLayout,
    is_event_driven,
    is_synchronous,
)
from tdc_hil.wire.canopen.sdo import AbortCode, SdoAbort

from .dictionary import LiveDictionary, expect_int

RPDO_COMMUNICATION, RPDO_MAPPING = 0x1400, 0x1600
TPDO_COMMUNICATION, TPDO_MAPPING = 0x1800, 0x1A00


@dataclass
class Pdo:
    """One compiled PDO."""

    number: int
    transmit: bool
    can_id: int
    transmission_type: int
    layout: PdoLayout
    inhibit: float = 0.0          # s
    event_timer: float = 0.0      # s
    sync_start: int = 0
    syncs: int = 0                # SYNCs counted towards the next transmission
    started: bool = True          # a SYNC start value was reached (or none is set)
    last_sent: float | None = None
    last_data: bytes | None = None
    pending: list[Value] | None = None   # RPDO: received, waiting for the SYNC
    received: int = 0


@dataclass
class PdoCounters:
    received: int = 0
    applied: int = 0
    bad_length: int = 0
    bad_value: int = 0
    sent: int = 0
    late: int = 0              # synchronous TPDOs dropped: outside the synchronous window
    rejected: dict[int, int] = field(default_factory=dict)   # RPDO number -> refused frames


class PdoEngine:
    """The PDOs of one node, built from and configured through its :class:`LiveDictionary`."""

    def __init__(self, od: LiveDictionary, nmt_state: Callable[[], NmtState]) -> None:
        self.od = od
        self.nmt_state = nmt_state
        self.rpdos: list[Pdo] = []
        self.tpdos: list[Pdo] = []
        self.rpdo_by_id: dict[int, Pdo] = {}
        self.counters = PdoCounters()
        self.rpdo_numbers = [i - RPDO_COMMUNICATION + 1 for i in range(RPDO_COMMUNICATION, RPDO_COMMUNICATION + 512)
                             if i in od.description]
        self.tpdo_numbers = [i - TPDO_COMMUNICATION + 1 for i in range(TPDO_COMMUNICATION, TPDO_COMMUNICATION + 512)
                             if i in od.description]
        for number in self.rpdo_numbers:
            self._guard(RPDO_COMMUNICATION, RPDO_MAPPING, number, transmit=False)
        for number in self.tpdo_numbers:
            self._guard(TPDO_COMMUNICATION, TPDO_MAPPING, number, transmit=True)

    # -- configuration by SDO ------------------------------------------------------------------
    def _guard(self, com_base: int, map_base: int, number: int, transmit: bool) -> None:
        com, mapping = com_base + number - 1, map_base + number - 1
        od = self.od

        def pre_operational(_: Value) -> None:
            if self.nmt_state() is not NmtState.PRE_OPERATIONAL:
                raise SdoAbort(AbortCode.CANNOT_STORE_DEVICE_STATE, "PDO parameters change in PRE-OPERATIONAL only")

        def invalid_pdo() -> None:
            if not expect_int(od.get(com, 1)) & PDO_INVALID:
                raise SdoAbort(AbortCode.CANNOT_STORE_DEVICE_STATE, "the PDO is valid (COB-ID bit 31 clear)")

        def cob_id(value: Value) -> None:
            v = expect_int(value)
            if v & PDO_EXTENDED:
                raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, "29-bit CAN-IDs are not supported")
            if transmit and not v & PDO_NO_RTR:
                raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, "RTR is not supported on TPDOs (bit 30 must be 1)")
            if v & 0x1FFFF800:
                raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, "CAN-ID beyond 11 bits")
            old = expect_int(od.get(com, 1))
            if not v & PDO_INVALID:
                if is_restricted(v & CAN_ID_MASK) or v & CAN_ID_MASK == SYNC_ID:
                    raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, f"CAN-ID 0x{v & CAN_ID_MASK:03X} is restricted")
                if not old & PDO_INVALID and (old & CAN_ID_MASK) != (v & CAN_ID_MASK):
                    raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, "a valid PDO's CAN-ID cannot change")

        def transmission_type(value: Value) -> None:
            v = expect_int(value)
            if not (is_synchronous(v) or is_event_driven(v)):
                raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, f"transmission type {v} is not supported")

        def count(value: Value) -> None:
            invalid_pdo()
            n = expect_int(value)
            bits = 0
            for sub in range(1, n + 1):
                entry = MappingEntry.decode(expect_int(od.get(mapping, sub)))
                if entry.index == 0:
                    raise SdoAbort(AbortCode.CANNOT_MAP, f"mapping entry {sub} is empty")
                bits += entry.bits
            if bits > MAX_PDO_BITS:
                raise SdoAbort(AbortCode.PDO_LENGTH_EXCEEDED, f"{bits} bits mapped")

        def mapping_entry(value: Value) -> None:
            invalid_pdo()
            if expect_int(od.get(mapping, 0)) != 0:
                raise SdoAbort(AbortCode.CANNOT_STORE_DEVICE_STATE, "set the number of mapped objects to 0 first")
            v = expect_int(value)
            if v == 0:
                return
            self._check_mappable(MappingEntry.decode(v), transmit)

        for sub in (1, 2, 3, 5, 6):
            if od.description.entry(com, sub) is not None:
                od.add_validator(com, sub, pre_operational)
        od.add_validator(com, 1, cob_id)
        od.add_validator(com, 2, transmission_type)
        od.add_validator(mapping, 0, pre_operational)
        od.add_validator(mapping, 0, count)
        for sub in range(1, 9):
            od.add_validator(mapping, sub, pre_operational)
            od.add_validator(mapping, sub, mapping_entry)

    def _check_mappable(self, entry: MappingEntry, transmit: bool) -> DataType:
        described = self.od.description.entry(entry.index, entry.subindex)
        what = f"0x{entry.index:04X}:{entry.subindex:02X}"
        if described is None or not described.pdo_mappable:
            raise SdoAbort(AbortCode.CANNOT_MAP, f"{what} does not exist or is not PDO-mappable")
        if datatypes.bits(described.data_type) != entry.bits:
            raise SdoAbort(AbortCode.CANNOT_MAP, f"{what} is {datatypes.bits(described.data_type)} bits, not {entry.bits}")
        if transmit and not described.access.readable or not transmit and not described.access.writable:
            raise SdoAbort(AbortCode.CANNOT_MAP, f"{what} cannot be mapped in this direction")
        return described.data_type

    # -- compile at NMT start --------------------------------------------------------------------
    def configure(self) -> None:
        """Read every PDO's records (at the transition to OPERATIONAL)."""
        self.rpdos = [p for p in (self._compile(n, False) for n in self.rpdo_numbers) if p is not None]
        self.tpdos = [p for p in (self._compile(n, True) for n in self.tpdo_numbers) if p is not None]
        self.rpdo_by_id = {p.can_id: p for p in self.rpdos}

    def _compile(self, number: int, transmit: bool) -> Pdo | None:
        od = self.od
        com = (TPDO_COMMUNICATION if transmit else RPDO_COMMUNICATION) + number - 1
        mapping = (TPDO_MAPPING if transmit else RPDO_MAPPING) + number - 1
        cob = expect_int(od.get(com, 1))
        if cob & PDO_INVALID:
            return None
        entries = []
        for sub in range(1, expect_int(od.get(mapping, 0)) + 1):
            e = MappingEntry.decode(expect_int(od.get(mapping, sub)))
            entries.append((e.index, e.subindex, self._check_mappable(e, transmit)))
        pdo = Pdo(number, transmit, cob & CAN_ID_MASK, expect_int(od.get(com, 2)), PdoLayout(entries))
        if transmit:
            pdo.inhibit = expect_int(od.get(com, 3)) * 100e-6
            pdo.event_timer = expect_int(od.get(com, 5)) * 1e-3
            pdo.sync_start = expect_int(od.get(com, 6))
            pdo.started = pdo.sync_start == 0
        return pdo

    def stop(self) -> None:
        """Leaving OPERATIONAL: no PDO is sent or applied, pending RPDOs are dropped."""
        for pdo in self.rpdos:
            pdo.pending = None

    # -- RPDOs -----------------------------------------------------------------------------------
    def receive(self, pdo: Pdo, data: bytes) -> bool:
        """An RPDO frame arrived; True if it was accepted (applied, or kept for the SYNC)."""
        self.counters.received += 1
        try:
            if len(data) != pdo.layout.length:
                raise CodecError(f"PDO of {len(data)} bytes, mapping needs {pdo.layout.length}")
            values: list[Value] = list(pdo.layout.unpack_values(data))
        except CodecError:
            self.counters.bad_length += 1
            self.counters.rejected[pdo.number] = self.counters.rejected.get(pdo.number, 0) + 1
            return False
        try:
            for (index, subindex, _), value in zip(pdo.layout.entries, values):
                self.od.validate(index, subindex, value)
        except SdoAbort:
            self.counters.bad_value += 1
            self.counters.rejected[pdo.number] = self.counters.rejected.get(pdo.number, 0) + 1
            return False
        pdo.received += 1
        if is_synchronous(pdo.transmission_type):
            pdo.pending = values
        else:
            self._apply(pdo, values)
        return True

    def _apply(self, pdo: Pdo, values: list[Value]) -> None:
        for (index, subindex, _), value in zip(pdo.layout.entries, values):
            self.od.apply(index, subindex, value)
        self.counters.applied += 1

    def apply_pending(self) -> None:
        """The SYNC came: apply the synchronous RPDOs received since the last one."""
        for pdo in self.rpdos:
            if pdo.pending is not None:
                values, pdo.pending = pdo.pending, None
                self._apply(pdo, values)

    # -- TPDOs -----------------------------------------------------------------------------------
    def _data(self, pdo: Pdo) -> bytes:
        get = self.od.get
        return pdo.layout.pack_values(*[get(i, s) for i, s, _ in pdo.layout.entries])  # type: ignore[arg-type]

    def after_sync(self, counter: int | None, now: float) -> list[tuple[int, bytes]]:
        """The synchronous TPDOs due after this SYNC (the device has updated its values)."""
        out = []
        for pdo in self.tpdos:
            t = pdo.transmission_type
            if not is_synchronous(t):
                continue
            data = self._data(pdo)
            if t == 0:
                if data != pdo.last_data:
                    out.append((pdo.can_id, data))
                    pdo.last_data = data
                continue
            if not pdo.started:
                if counter is None or counter != pdo.sync_start:
                    continue
                pdo.started = True
                pdo.syncs = t - 1      # the start SYNC is the first to transmit on
            pdo.syncs += 1
            if pdo.syncs >= t:
                pdo.syncs = 0
                out.append((pdo.can_id, data))
                pdo.last_data = data
                pdo.last_sent = now
        return out

    def due_events(self, now: float) -> list[tuple[int, bytes]]:
        """Event-driven TPDOs whose event timer has elapsed."""
        out = []
        for pdo in self.tpdos:
            if pdo.transmission_type not in (EVENT_MANUFACTURER, EVENT_PROFILE) or pdo.event_timer <= 0.0:
                continue
            if pdo.last_sent is None:
                pdo.last_sent = now
                continue
            if now - pdo.last_sent >= max(pdo.event_timer, pdo.inhibit):
                data = self._data(pdo)
                out.append((pdo.can_id, data))
                pdo.last_sent = now
                pdo.last_data = data
        return out

    def next_event(self) -> float:
        t = float("inf")
        for pdo in self.tpdos:
            if pdo.transmission_type in (EVENT_MANUFACTURER, EVENT_PROFILE) and pdo.event_timer > 0.0 \
                    and pdo.last_sent is not None:
                t = min(t, pdo.last_sent + max(pdo.event_timer, pdo.inhibit))
        return t

