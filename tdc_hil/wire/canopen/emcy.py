"""EMCY frames (CiA 301 7.2.7) and the error codes and error register bits this bench uses.

An EMCY (COB-ID 0x080 + node, 8 bytes) carries the emergency error code (u16), the error register
0x1001 (u8) and 5 manufacturer-specific bytes. A node sends one when an error occurs and one with
code 0x0000 ("error reset or no error") when its errors are gone (CiA 301 7.2.7.1).

Error codes chosen for the drive's faults (CiA 301 table 21 and CiA 402 / IEC 61800-7-201 annex):

==================== ======= ================================================================
fault                 code    why this code
==================== ======= ================================================================
SYNC missing          0x8100  communication, generic: CiA 301 has no SYNC-loss code (CANopenNode
                              uses 0x8100 for its SYNC timeout too)
RPDO missing          0x8250  RPDO timeout (CiA 301 v4.2)
RPDO wrong length     0x8210  PDO not processed due to length error (the tdc drive's bad command)
position limit        0x8612  CiA 402 positioning controller: reference limit (the software
                              position limits 0x607D were left)
overspeed             0x8400  CiA 402 velocity speed controller (the overspeed trip)
NMT left OPERATIONAL  0x8100  communication, generic (abort connection option 0x6007 = 1)
injected (tests)      0x4310  drive temperature (``drive.faults.emcy_at``: an EMCY, no fault)
injected (tests)      0x6100  internal software (``drive.faults.fault_at``: the drive faults)
==================== ======= ================================================================

:func:`describe` names a code for a one-line message: the codes above by name, any other by its
group of CiA 301 table 21 (0x2xxx current, 0x4xxx temperature, 0x8xxx monitoring, ...).

The manufacturer-specific bytes say which tdc fault it is (:class:`tdc_hil.wire.frames.FaultCode`,
u8) and the same detail the tdc DRIVE_FAULT frame carries (i16: position in mrad, velocity in
0.01 rad/s), so a master can report a CiA 402 fault in the words of the tdc profile.
"""

from __future__ import annotations

import enum
import struct
from typing import NamedTuple

from tdc_hil.errors import CodecError

from .cobid import Service, cob_id

_EMCY = struct.Struct("<HB5s")
_MANUFACTURER = struct.Struct("<Bh2x")


class EmcyCode(enum.IntEnum):
    """The emergency error codes this bench sends (see the module's table)."""

    NO_ERROR = 0x0000
    GENERIC = 0x1000
    COMMUNICATION = 0x8100
    HEARTBEAT = 0x8130
    PDO_LENGTH = 0x8210
    PDO_LENGTH_EXCEEDED = 0x8220
    SYNC_LENGTH = 0x8240
    RPDO_TIMEOUT = 0x8250
    VELOCITY_CONTROLLER = 0x8400
    REFERENCE_LIMIT = 0x8612
    DRIVE_TEMPERATURE = 0x4310
    INTERNAL_SOFTWARE = 0x6100


_GROUPS = {0x0: "error reset or no error", 0x1: "generic error", 0x2: "current", 0x3: "voltage", 0x4: "temperature",
           0x5: "device hardware", 0x6: "device software", 0x7: "additional modules", 0x8: "monitoring",
           0x9: "external error", 0xF: "additional functions"}
_NAMES = {
    EmcyCode.NO_ERROR: "error reset or no error",
    EmcyCode.COMMUNICATION: "communication (SYNC or RPDO missing, or NMT left OPERATIONAL)",
    EmcyCode.HEARTBEAT: "life guard or heartbeat error",
    EmcyCode.PDO_LENGTH: "PDO not processed due to length error",
    EmcyCode.PDO_LENGTH_EXCEEDED: "PDO length exceeded",
    EmcyCode.SYNC_LENGTH: "unexpected SYNC data length",
    EmcyCode.RPDO_TIMEOUT: "RPDO timeout",
    EmcyCode.VELOCITY_CONTROLLER: "velocity speed controller (overspeed)",
    EmcyCode.REFERENCE_LIMIT: "reference limit (software position limit)",
    EmcyCode.DRIVE_TEMPERATURE: "drive temperature",
    EmcyCode.INTERNAL_SOFTWARE: "internal software",
}


def describe(code: int) -> str:
    """What an emergency error code means, in a few words (its group for a code not in the table)."""
    name = _NAMES.get(code)  # type: ignore[call-overload]
    if name is not None:
        return str(name)
    if code & 0xFF00 == 0xFF00:
        return "device specific"
    return _GROUPS.get(code >> 12, "reserved")


class ErrorRegister(enum.IntFlag):
    """Bits of the error register 0x1001 (CiA 301 7.5.2.2)."""

    NONE = 0
    GENERIC = 0x01
    CURRENT = 0x02
    VOLTAGE = 0x04
    TEMPERATURE = 0x08
    COMMUNICATION = 0x10
    DEVICE_PROFILE = 0x20
    MANUFACTURER = 0x80


def register_bits(code: int) -> ErrorRegister:
    """The error register bits an error code sets (generic always; the group's own bit)."""
    if code == EmcyCode.NO_ERROR:
        return ErrorRegister.NONE
    group = code & 0xF000
    bits = ErrorRegister.GENERIC
    if group == 0x2000:
        bits |= ErrorRegister.CURRENT
    elif group == 0x3000:
        bits |= ErrorRegister.VOLTAGE
    elif group == 0x4000:
        bits |= ErrorRegister.TEMPERATURE
    elif code & 0xFF00 in (0x8100, 0x8200):
        bits |= ErrorRegister.COMMUNICATION
    elif group in (0x8000, 0x7000):
        bits |= ErrorRegister.DEVICE_PROFILE
    return bits


class Emcy(NamedTuple):
    node: int
    code: int
    register: int
    manufacturer: bytes   # 5 bytes


def encode(node: int, code: int, register: int, manufacturer: bytes = bytes(5)) -> tuple[int, bytes]:
    """The EMCY frame of ``node``."""
    if len(manufacturer) != 5:
        raise CodecError(f"EMCY: manufacturer field of {len(manufacturer)} bytes, expected 5")
    if not 0 <= code <= 0xFFFF or not 0 <= register <= 0xFF:
        raise CodecError(f"EMCY: code 0x{code:X} or register 0x{register:X} out of range")
    return cob_id(Service.EMCY, node), _EMCY.pack(code, register, manufacturer)


def decode(node: int, data: bytes) -> Emcy:
    if len(data) != 8:
        raise CodecError(f"EMCY: dlc {len(data)}, expected 8")
    code, register, manufacturer = _EMCY.unpack(bytes(data))
    return Emcy(node, code, register, manufacturer)


def manufacturer_field(fault_code: int, detail: int) -> bytes:
    """The 5 manufacturer bytes: the tdc FaultCode (u8) and its detail (i16, saturated), 2 zero bytes."""
    return _MANUFACTURER.pack(fault_code & 0xFF, max(-32768, min(32767, int(detail))))


def parse_manufacturer_field(field: bytes) -> tuple[int, int]:
    """(tdc fault code, detail) of :func:`manufacturer_field`."""
    fault, detail = _MANUFACTURER.unpack(bytes(field))
    return int(fault), int(detail)
