"""SDO frames both ways: expedited and segmented upload and download, abort (CiA 301 7.2.4.3).

Every SDO frame is 8 bytes. Byte 0 is the command specifier: the client's (ccs) on COB-ID
0x600 + node, the server's (scs) on 0x580 + node, which number the same services differently, so
there is one decoder per direction. The initiate frames carry the multiplexer (index u16, sub-index
u8) in bytes 1-3 and either up to 4 data bytes (expedited, ``e`` = 1) or the size of the data
(segmented, ``s`` = 1) in bytes 4-7. Segments carry up to 7 bytes, the toggle bit ``t`` (0 in the
first segment, alternating after) and ``c`` = 1 on the last one. An abort (cs 4) carries an
:class:`AbortCode`. Block transfer (ccs 5 and 6) is not supported: a server answers it with
``COMMAND_SPECIFIER_INVALID``.

This module only knows bytes; the server's transfer state lives with the node
(:mod:`firmware_sim.cia402.sdo_server`), a client's with the master.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from tdc_hil.errors import CodecError

DLC = 8
SEGMENT_DATA = 7
EXPEDITED_DATA = 4

_HEAD = struct.Struct("<BHB")            # command, index, sub-index
_INITIATE = struct.Struct("<BHB4s")      # ..., 4 data bytes or size
_SIZE = struct.Struct("<I")
_ABORT = struct.Struct("<BHBI")


class AbortCode(enum.IntEnum):
    """SDO abort codes (CiA 301 table 22)."""

    TOGGLE_BIT_NOT_ALTERNATED = 0x05030000
    TIMEOUT = 0x05040000
    COMMAND_SPECIFIER_INVALID = 0x05040001
    OUT_OF_MEMORY = 0x05040005
    UNSUPPORTED_ACCESS = 0x06010000
    READ_WRITE_ONLY = 0x06010001        # attempt to read a write-only object
    WRITE_READ_ONLY = 0x06010002        # attempt to write a read-only object
    OBJECT_DOES_NOT_EXIST = 0x06020000
    CANNOT_MAP = 0x06040041             # object cannot be mapped to the PDO
    PDO_LENGTH_EXCEEDED = 0x06040042    # number and length of mapped objects exceed the PDO
    PARAMETER_INCOMPATIBLE = 0x06040043
    HARDWARE_ERROR = 0x06060000
    LENGTH_MISMATCH = 0x06070010        # data type does not match, length of service parameter does not match
    LENGTH_TOO_HIGH = 0x06070012
    LENGTH_TOO_LOW = 0x06070013
    SUBINDEX_DOES_NOT_EXIST = 0x06090011
    VALUE_RANGE_EXCEEDED = 0x06090030   # invalid value (download only)
    VALUE_TOO_HIGH = 0x06090031
    VALUE_TOO_LOW = 0x06090032
    GENERAL_ERROR = 0x08000000
    CANNOT_STORE = 0x08000020
    CANNOT_STORE_LOCAL_CONTROL = 0x08000021
    CANNOT_STORE_DEVICE_STATE = 0x08000022   # not allowed in the present device (or NMT) state
    NO_DATA = 0x08000024


class SdoAbort(Exception):
    """Raised by an object dictionary access that the server must answer with an abort."""

    def __init__(self, code: AbortCode, detail: str = "") -> None:
        super().__init__(f"0x{int(code):08X} {code.name}" + (f": {detail}" if detail else ""))
        self.code = code


# ---------------------------------------------------------------------------- client -> server
@dataclass(frozen=True)
class InitiateDownload:
    """ccs 1: write ``data`` (expedited) or announce ``size`` bytes to follow in segments."""

    index: int
    subindex: int
    data: bytes = b""          # expedited: the value's bytes (1-4); segmented: empty
    size: int | None = None    # bytes of the whole value, if indicated
    expedited: bool = True


@dataclass(frozen=True)
class DownloadSegment:
    """ccs 0: up to 7 bytes of a segmented download."""

    toggle: int
    data: bytes
    last: bool


@dataclass(frozen=True)
class InitiateUpload:
    """ccs 2: read an entry."""

    index: int
    subindex: int


@dataclass(frozen=True)
class UploadSegmentRequest:
    """ccs 3: ask for the next segment of an upload."""

    toggle: int


@dataclass(frozen=True)
class Abort:
    """cs 4, either direction: the transfer of (index, subindex) ends with ``code``."""

    index: int
    subindex: int
    code: int


Request = InitiateDownload | DownloadSegment | InitiateUpload | UploadSegmentRequest | Abort


# ---------------------------------------------------------------------------- server -> client
@dataclass(frozen=True)
class DownloadResponse:
    """scs 3: the initiate download was accepted (an expedited one: the value was written)."""

    index: int
    subindex: int


@dataclass(frozen=True)
class DownloadSegmentResponse:
    """scs 1: the segment with ``toggle`` was accepted."""

    toggle: int


@dataclass(frozen=True)
class UploadResponse:
    """scs 2: the value (expedited, 1-4 bytes) or the size of a segmented upload that follows."""

    index: int
    subindex: int
    data: bytes = b""
    size: int | None = None
    expedited: bool = True


@dataclass(frozen=True)
class UploadSegment:
    """scs 0: up to 7 bytes of a segmented upload."""

    toggle: int
    data: bytes
    last: bool


Response = DownloadResponse | DownloadSegmentResponse | UploadResponse | UploadSegment | Abort


# ------------------------------------------------------------------------------------ encoding
def _initiate(cs: int, index: int, subindex: int, data: bytes, size: int | None, expedited: bool) -> bytes:
    if expedited:
        if not 1 <= len(data) <= EXPEDITED_DATA:
            raise CodecError(f"SDO: expedited transfer of {len(data)} bytes (1-4)")
        n = EXPEDITED_DATA - len(data)
        command = cs << 5 | n << 2 | 0x02 | 0x01
        return _INITIATE.pack(command, index, subindex, data.ljust(EXPEDITED_DATA, b"\0"))
    if data:
        raise CodecError("SDO: a segmented initiate carries no data")
    command = cs << 5 | (0x01 if size is not None else 0)
    return _INITIATE.pack(command, index, subindex, _SIZE.pack(size if size is not None else 0))


def _segment(cs: int, toggle: int, data: bytes, last: bool) -> bytes:
    if len(data) > SEGMENT_DATA:
        raise CodecError(f"SDO: segment of {len(data)} bytes (at most 7)")
    n = SEGMENT_DATA - len(data)
    return bytes((cs << 5 | (toggle & 1) << 4 | n << 1 | (1 if last else 0),)) + data.ljust(SEGMENT_DATA, b"\0")


def _abort(abort: Abort) -> bytes:
    return _ABORT.pack(0x80, abort.index, abort.subindex, abort.code)


def encode_request(request: Request) -> bytes:
    """The 8 bytes a client sends on 0x600 + node."""
    if isinstance(request, InitiateDownload):
        return _initiate(1, request.index, request.subindex, request.data, request.size, request.expedited)
    if isinstance(request, DownloadSegment):
        return _segment(0, request.toggle, request.data, request.last)
    if isinstance(request, InitiateUpload):
        return _HEAD.pack(2 << 5, request.index, request.subindex) + bytes(4)
    if isinstance(request, UploadSegmentRequest):
        return bytes(((3 << 5) | (request.toggle & 1) << 4,)) + bytes(7)
    return _abort(request)


def encode_response(response: Response) -> bytes:
    """The 8 bytes a server sends on 0x580 + node."""
    if isinstance(response, DownloadResponse):
        return _HEAD.pack(3 << 5, response.index, response.subindex) + bytes(4)
    if isinstance(response, DownloadSegmentResponse):
        return bytes(((1 << 5) | (response.toggle & 1) << 4,)) + bytes(7)
    if isinstance(response, UploadResponse):
        return _initiate(2, response.index, response.subindex, response.data, response.size, response.expedited)
    if isinstance(response, UploadSegment):
        return _segment(0, response.toggle, response.data, response.last)
    return _abort(response)


# ------------------------------------------------------------------------------------ decoding
def _check(data: bytes) -> bytes:
    if len(data) != DLC:
        raise CodecError(f"SDO: dlc {len(data)}, expected {DLC}")
    return bytes(data)


def _decode_initiate(data: bytes) -> tuple[int, int, bytes, int | None, bool]:
    command, index, subindex, payload = _INITIATE.unpack(data)
    expedited = bool(command & 0x02)
    sized = bool(command & 0x01)
    if expedited:
        n = (command >> 2) & 0x03 if sized else 0
        value = payload[:EXPEDITED_DATA - n]
        return index, subindex, value, len(value) if sized else None, True
    return index, subindex, b"", _SIZE.unpack(payload)[0] if sized else None, False


def _decode_segment(data: bytes) -> tuple[int, bytes, bool]:
    command = data[0]
    n = (command >> 1) & 0x07
    return (command >> 4) & 1, data[1:1 + SEGMENT_DATA - n], bool(command & 0x01)


def decode_request(data: bytes) -> Request:
    """What a client asked; CodecError for a wrong length or a command specifier that is not
    ccs 0-4 (block transfers, ccs 5 and 6, included: :func:`multiplexer` still names the entry)."""
    data = _check(data)
    ccs = data[0] >> 5
    if ccs == 1:
        index, subindex, value, size, expedited = _decode_initiate(data)
        return InitiateDownload(index, subindex, value, size, expedited)
    if ccs == 0:
        return DownloadSegment(*_decode_segment(data))
    if ccs == 2:
        _, index, subindex = _HEAD.unpack_from(data)
        return InitiateUpload(index, subindex)
    if ccs == 3:
        return UploadSegmentRequest((data[0] >> 4) & 1)
    if ccs == 4:
        _, index, subindex, code = _ABORT.unpack(data)
        return Abort(index, subindex, code)
    raise CodecError(f"SDO: client command specifier {ccs} not supported")


def decode_response(data: bytes) -> Response:
    """What a server answered; CodecError for a wrong length or an unknown command specifier."""
    data = _check(data)
    scs = data[0] >> 5
    if scs == 3:
        _, index, subindex = _HEAD.unpack_from(data)
        return DownloadResponse(index, subindex)
    if scs == 1:
        return DownloadSegmentResponse((data[0] >> 4) & 1)
    if scs == 2:
        index, subindex, value, size, expedited = _decode_initiate(data)
        return UploadResponse(index, subindex, value, size, expedited)
    if scs == 0:
        return UploadSegment(*_decode_segment(data))
    if scs == 4:
        _, index, subindex, code = _ABORT.unpack(data)
        return Abort(index, subindex, code)
    raise CodecError(f"SDO: server command specifier {scs} not supported")


def multiplexer(data: bytes) -> tuple[int, int]:
    """(index, sub-index) of bytes 1-3 of any initiate-style frame (0, 0 if it is too short)."""
    if len(data) < _HEAD.size:
        return 0, 0
    _, index, subindex = _HEAD.unpack_from(bytes(data))
    return index, subindex
