"""The live object dictionary of one node: the values behind a description, and SDO access rules.

CiA 301 7.4 and 7.2.4: an SDO read or write is checked in this order, each failure an abort code:
object exists (0x06020000), sub-index exists (0x06090011), access (read of a write-only object
0x06010001, write of a read-only or const one 0x06010002), length of the data against the data type
(too long 0x06070012, too short 0x06070013), value limits (above 0x06090031, below 0x06090032),
then the node's own rule for the entry (a validator: an invalid value 0x06090030, not in this NMT or
device state 0x08000022, ...). A write that passes is stored and the entry's listeners run.

The node itself (PDOs, the drive cycle) uses :meth:`get` and :meth:`set`, which bypass the access
rules: a read-only entry like the statusword is written by the device, not by a client.
"""

from __future__ import annotations

from collections.abc import Callable

from tdc_hil.errors import CodecError
from tdc_hil.wire.canopen import datatypes
from tdc_hil.wire.canopen.datatypes import Value
from tdc_hil.wire.canopen.od import Entry, ObjectDictionary
from tdc_hil.wire.canopen.sdo import AbortCode, SdoAbort

Key = tuple[int, int]
Validator = Callable[[Value], None]      # raises SdoAbort
Listener = Callable[[Value], None]


class LiveDictionary:
    """Values of every entry of ``description`` for ``node_id``, reset to their defaults on demand."""

    def __init__(self, description: ObjectDictionary, node_id: int) -> None:
        self.description = description
        self.node_id = node_id
        self._entries: dict[Key, Entry] = {(e.index, e.subindex): e for e in description.entries()}
        self.values: dict[Key, Value] = {}
        self.validators: dict[Key, list[Validator]] = {}
        self.listeners: dict[Key, list[Listener]] = {}
        self.reset(0x0000, 0xFFFF)

    def reset(self, first: int, last: int) -> None:
        """Every entry with an index in [first, last] back to its default (CiA 301 7.2.8.2.2.2:
        reset communication is 0x1000-0x1FFF, reset application 0x2000-0x9FFF)."""
        for key, entry in self._entries.items():
            if first <= key[0] <= last:
                self.values[key] = entry.default_for(self.node_id)

    # -- the node's side ---------------------------------------------------------------------
    def entry(self, index: int, subindex: int) -> Entry:
        """The entry, or the SdoAbort a client would get for it."""
        entry = self._entries.get((index, subindex))
        if entry is None:
            if self.description.object(index) is None:
                raise SdoAbort(AbortCode.OBJECT_DOES_NOT_EXIST, f"0x{index:04X}")
            raise SdoAbort(AbortCode.SUBINDEX_DOES_NOT_EXIST, f"0x{index:04X}:{subindex:02X}")
        return entry

    def get(self, index: int, subindex: int = 0) -> Value:
        return self.values[(index, subindex)]

    def get_int(self, index: int, subindex: int = 0) -> int:
        value = self.values[(index, subindex)]
        assert isinstance(value, int)
        return value

    def set(self, index: int, subindex: int, value: Value) -> None:
        """Store without access checks or listeners (the device updating its own values)."""
        self.values[(index, subindex)] = value

    def validate(self, index: int, subindex: int, value: Value) -> None:
        """The limits and validators of an entry for ``value``; SdoAbort if it may not be written."""
        entry = self.entry(index, subindex)
        if isinstance(value, int) and entry.data_type in datatypes.INTEGERS:
            lo, hi = datatypes.value_range(entry.data_type) or (value, value)
            lo = entry.low if entry.low is not None else lo
            hi = entry.high if entry.high is not None else hi
            if value > hi:
                raise SdoAbort(AbortCode.VALUE_TOO_HIGH, f"0x{index:04X}:{subindex:02X} = {value} > {hi}")
            if value < lo:
                raise SdoAbort(AbortCode.VALUE_TOO_LOW, f"0x{index:04X}:{subindex:02X} = {value} < {lo}")
        for validator in self.validators.get((index, subindex), ()):
            validator(value)

    def apply(self, index: int, subindex: int, value: Value) -> None:
        """Store a validated value and tell the listeners (an SDO download or an RPDO)."""
        self.values[(index, subindex)] = value
        for listener in self.listeners.get((index, subindex), ()):
            listener(value)

    def on_write(self, index: int, subindex: int, listener: Listener) -> None:
        self.listeners.setdefault((index, subindex), []).append(listener)

    def add_validator(self, index: int, subindex: int, validator: Validator) -> None:
        self.validators.setdefault((index, subindex), []).append(validator)

    # -- the SDO server's side ---------------------------------------------------------------
    def read(self, index: int, subindex: int) -> bytes:
        """The bytes an SDO upload returns."""
        entry = self.entry(index, subindex)
        if not entry.access.readable:
            raise SdoAbort(AbortCode.READ_WRITE_ONLY, f"0x{index:04X}:{subindex:02X}")
        return datatypes.encode(entry.data_type, self.values[(index, subindex)])

    def check_writable(self, index: int, subindex: int) -> Entry:
        """The entry of an SDO download, once it is known to exist and be writable."""
        entry = self.entry(index, subindex)
        if not entry.access.writable:
            raise SdoAbort(AbortCode.WRITE_READ_ONLY, f"0x{index:04X}:{subindex:02X}")
        return entry

    def write(self, index: int, subindex: int, data: bytes) -> None:
        """An SDO download of ``data``: every check of the module's docstring, then :meth:`apply`."""
        entry = self.check_writable(index, subindex)
        n = datatypes.size(entry.data_type)
        if n is not None and len(data) > n:
            raise SdoAbort(AbortCode.LENGTH_TOO_HIGH, f"0x{index:04X}:{subindex:02X}: {len(data)} bytes, not {n}")
        if n is not None and len(data) < n:
            raise SdoAbort(AbortCode.LENGTH_TOO_LOW, f"0x{index:04X}:{subindex:02X}: {len(data)} bytes, not {n}")
        try:
            value = datatypes.decode(entry.data_type, data)
        except CodecError as exc:
            raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, str(exc)) from exc
        self.validate(index, subindex, value)
        self.apply(index, subindex, value)


def expect_int(value: Value) -> int:
    """An integer entry's value (entries of integer types always hold ints)."""
    assert isinstance(value, int)
    return value

