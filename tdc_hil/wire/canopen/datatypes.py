"""CANopen basic data types (CiA 301 7.1 and 7.4.7): index, size, range, and their little-endian bytes.

Only the types this bench's object dictionaries use are here. Numeric types are packed with
precompiled :class:`struct.Struct`\\s; VISIBLE_STRING is ASCII without a terminator (CiA 301 7.1.6.3).
Encoding a value outside the type's range, or decoding bytes of the wrong length, is a
:class:`~tdc_hil.errors.CodecError`.
"""

from __future__ import annotations

import enum
import struct

from tdc_hil.errors import CodecError

Value = int | float | str
"""What an object dictionary entry holds: an integer, a REAL32, or a VISIBLE_STRING."""


class DataType(enum.IntEnum):
    """The data type indices of CiA 301 table 44 (also the EDS ``DataType`` keys)."""

    BOOLEAN = 0x0001
    INTEGER8 = 0x0002
    INTEGER16 = 0x0003
    INTEGER32 = 0x0004
    UNSIGNED8 = 0x0005
    UNSIGNED16 = 0x0006
    UNSIGNED32 = 0x0007
    REAL32 = 0x0008
    VISIBLE_STRING = 0x0009
    INTEGER64 = 0x0015
    UNSIGNED64 = 0x001B


_STRUCTS: dict[DataType, struct.Struct] = {
    DataType.BOOLEAN: struct.Struct("<?"),
    DataType.INTEGER8: struct.Struct("<b"),
    DataType.INTEGER16: struct.Struct("<h"),
    DataType.INTEGER32: struct.Struct("<i"),
    DataType.UNSIGNED8: struct.Struct("<B"),
    DataType.UNSIGNED16: struct.Struct("<H"),
    DataType.UNSIGNED32: struct.Struct("<I"),
    DataType.REAL32: struct.Struct("<f"),
    DataType.INTEGER64: struct.Struct("<q"),
    DataType.UNSIGNED64: struct.Struct("<Q"),
}

_RANGES: dict[DataType, tuple[int, int]] = {
    DataType.BOOLEAN: (0, 1),
    DataType.INTEGER8: (-(1 << 7), (1 << 7) - 1),
    DataType.INTEGER16: (-(1 << 15), (1 << 15) - 1),
    DataType.INTEGER32: (-(1 << 31), (1 << 31) - 1),
    DataType.INTEGER64: (-(1 << 63), (1 << 63) - 1),
    DataType.UNSIGNED8: (0, (1 << 8) - 1),
    DataType.UNSIGNED16: (0, (1 << 16) - 1),
    DataType.UNSIGNED32: (0, (1 << 32) - 1),
    DataType.UNSIGNED64: (0, (1 << 64) - 1),
}

SIGNED = frozenset({DataType.INTEGER8, DataType.INTEGER16, DataType.INTEGER32, DataType.INTEGER64})
INTEGERS = frozenset(_RANGES)


def size(data_type: DataType) -> int | None:
    """Bytes of a value of ``data_type``; None for VISIBLE_STRING (its length is the value's)."""
    st = _STRUCTS.get(data_type)
    return st.size if st is not None else None


def struct_code(data_type: DataType) -> str:
    """The :mod:`struct` format character of a numeric type (for a PDO compiled into one struct)."""
    st = _STRUCTS.get(data_type)
    if st is None:
        raise CodecError(f"{data_type.name} has no fixed size")
    return st.format[-1]


def bits(data_type: DataType) -> int | None:
    """Bits of a value of ``data_type`` as a PDO mapping entry states them (CiA 301 7.4.8.2)."""
    n = size(data_type)
    return None if n is None else 8 * n


def value_range(data_type: DataType) -> tuple[int, int] | None:
    """(min, max) of an integer type; None for REAL32 and strings."""
    return _RANGES.get(data_type)


def encode(data_type: DataType, value: Value) -> bytes:
    """The little-endian bytes of ``value`` (CiA 301 7.1.4: every numeric type is little-endian)."""
    if data_type is DataType.VISIBLE_STRING:
        if not isinstance(value, str):
            raise CodecError(f"VISIBLE_STRING: expected a string, got {value!r}")
        try:
            return value.encode("ascii")
        except UnicodeEncodeError as exc:
            raise CodecError(f"VISIBLE_STRING: {value!r} is not ASCII") from exc
    st = _STRUCTS[data_type]
    if data_type is DataType.REAL32:
        if isinstance(value, str):
            raise CodecError(f"REAL32: expected a number, got {value!r}")
        return st.pack(float(value))
    if not isinstance(value, int) or isinstance(value, bool) and data_type is not DataType.BOOLEAN:
        raise CodecError(f"{data_type.name}: expected an integer, got {value!r}")
    lo, hi = _RANGES[data_type]
    if not lo <= value <= hi:
        raise CodecError(f"{data_type.name}: {value} outside [{lo}, {hi}]")
    return st.pack(bool(value) if data_type is DataType.BOOLEAN else value)


def decode(data_type: DataType, data: bytes) -> Value:
    """The value ``data`` carries; its length must be the type's size (strings: any length)."""
    if data_type is DataType.VISIBLE_STRING:
        try:
            return bytes(data).decode("ascii")
        except UnicodeDecodeError as exc:
            raise CodecError("VISIBLE_STRING: bytes are not ASCII") from exc
    st = _STRUCTS[data_type]
    if len(data) != st.size:
        raise CodecError(f"{data_type.name}: {len(data)} bytes, expected {st.size}")
    value = st.unpack(data)[0]
    if data_type is DataType.BOOLEAN:
        return int(value)
    return value  # type: ignore[no-any-return]
