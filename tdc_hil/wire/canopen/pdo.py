"""PDO mapping entries, transmission types, and packing mapped values into a PDO (CiA 301 7.2.2, 7.5.2.35-38).

A mapping entry (sub-indices 1-8 of 0x1600+/0x1A00+) is ``index << 16 | sub-index << 8 | bits``;
the mapped objects are laid end to end, little-endian, from bit 0 of the PDO. Only whole-byte
entries are supported (every object of this bench is 8, 16 or 32 bits), so a mapping is a list of
(index, sub-index, data type) and a PDO is their concatenated bytes. A PDO is at most 8 bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from tdc_hil.errors import CodecError

from . import datatypes
from .datatypes import DataType, Value

MAX_PDO_BITS = 64

# transmission types (CiA 301 table 70/71)
SYNC_ACYCLIC = 0          # TPDO: on SYNC if the data changed; RPDO: applied at the next SYNC
SYNC_CYCLIC_MAX = 240     # 1-240: TPDO every n-th SYNC; RPDO: applied at the next SYNC
RTR_SYNC = 252
RTR_EVENT = 253
EVENT_MANUFACTURER = 254
EVENT_PROFILE = 255


@dataclass(frozen=True)
class MappingEntry:
    """One PDO mapping entry: the object (index, sub-index) and its length in bits."""

    index: int
    subindex: int
    bits: int

    def encode(self) -> int:
        return self.index << 16 | self.subindex << 8 | self.bits

    @classmethod
    def decode(cls, value: int) -> MappingEntry:
        return cls(value >> 16 & 0xFFFF, value >> 8 & 0xFF, value & 0xFF)


def is_synchronous(transmission_type: int) -> bool:
    """Types 0-240: the PDO belongs to the SYNC (a TPDO is sent after it, an RPDO applied at it)."""
    return 0 <= transmission_type <= SYNC_CYCLIC_MAX


def is_event_driven(transmission_type: int) -> bool:
    return transmission_type in (EVENT_MANUFACTURER, EVENT_PROFILE)


class PdoLayout:
    """A compiled mapping: pack values into a PDO and unpack a PDO into values."""

    def __init__(self, entries: list[tuple[int, int, DataType]]) -> None:
        self.entries = list(entries)
        self.sizes = []
        for index, subindex, data_type in self.entries:
            n = datatypes.size(data_type)
            if n is None:
                raise CodecError(f"0x{index:04X}:{subindex:02X}: {data_type.name} cannot be mapped")
            self.sizes.append(n)
        self.length = sum(self.sizes)
        if self.length * 8 > MAX_PDO_BITS:
            raise CodecError(f"PDO of {self.length * 8} bits (at most {MAX_PDO_BITS})")
        self.struct = struct.Struct("<" + "".join(datatypes.struct_code(dt) for _, _, dt in self.entries))
        """The whole PDO as one precompiled struct (the 1 kHz path packs and unpacks with it in one call)."""

    def pack_values(self, *values: int | float) -> bytes:
        """The PDO of ``values`` in one call of the compiled struct (the 1 kHz path; ``struct.error`` for
        a value outside its type, which the caller has clamped)."""
        return self.struct.pack(*values)

    def unpack_values(self, data: bytes) -> tuple[int | float, ...]:
        """The mapped values of a PDO of exactly ``length`` bytes, in one call (the caller checks the
        length first: a PDO of another length is not this mapping's)."""
        return tuple(self.struct.unpack(data))

    def pack(self, values: list[Value]) -> bytes:
        return b"".join(datatypes.encode(dt, v) for (_, _, dt), v in zip(self.entries, values))

    def unpack(self, data: bytes) -> list[Value]:
        """The mapped values of a received PDO; CodecError unless its length is the mapping's.

        CiA 301 7.2.2.2 does not process a PDO shorter than its mapping (EMCY 0x8210) and lets a
        device use the first bytes of a longer one (EMCY 0x8220); this bench refuses both, so a
        command of the wrong shape is never half trusted."""
        if len(data) != self.length:
            raise CodecError(f"PDO of {len(data)} bytes, mapping needs {self.length}")
        out: list[Value] = []
        offset = 0
        for (_, _, data_type), n in zip(self.entries, self.sizes):
            out.append(datatypes.decode(data_type, bytes(data[offset:offset + n])))
            offset += n
        return out
