"""NMT: module control commands and the NMT state a boot-up or heartbeat carries (CiA 301 7.2.8).

Module control (COB-ID 0x000, 2 bytes): command specifier, node id (0: every node). The heartbeat
(COB-ID 0x700 + node, 1 byte) carries the producer's NMT state; the boot-up message is the same frame
with state 0x00, sent once when a node enters PRE-OPERATIONAL from initialisation.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

from tdc_hil.errors import CodecError

from .cobid import NMT_ID, Service, cob_id


class NmtCommand(enum.IntEnum):
    """NMT module control command specifiers (CiA 301 7.2.8.3.1)."""

    START = 0x01                    # enter OPERATIONAL
    STOP = 0x02                     # enter STOPPED
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81               # reset application (and communication), boot-up, PRE-OPERATIONAL
    RESET_COMMUNICATION = 0x82      # reset communication parameters, boot-up, PRE-OPERATIONAL


class NmtState(enum.IntEnum):
    """NMT states as the heartbeat encodes them (CiA 301 7.2.8.3.2.1)."""

    BOOT_UP = 0x00           # the boot-up message (initialisation finished)
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class NmtRequest(NamedTuple):
    command: NmtCommand
    node: int   # 0: every node


def encode_command(command: NmtCommand, node: int) -> tuple[int, bytes]:
    """The NMT module control frame addressed to ``node`` (0: broadcast)."""
    if not 0 <= node <= 127:
        raise CodecError(f"NMT: node id {node} out of range 0-127")
    return NMT_ID, bytes((int(command), node))


def decode_command(data: bytes) -> NmtRequest:
    """The command a frame on 0x000 carries; CodecError for a wrong length or unknown specifier."""
    if len(data) != 2:
        raise CodecError(f"NMT: dlc {len(data)}, expected 2")
    try:
        command = NmtCommand(data[0])
    except ValueError as exc:
        raise CodecError(f"NMT: unknown command specifier 0x{data[0]:02X}") from exc
    if data[1] > 127:
        raise CodecError(f"NMT: node id {data[1]} out of range 0-127")
    return NmtRequest(command, data[1])


def encode_heartbeat(node: int, state: NmtState) -> tuple[int, bytes]:
    """Heartbeat (or, with BOOT_UP, the boot-up message) of ``node``; bit 7 (the node-guarding toggle)
    is always 0 in a heartbeat."""
    return cob_id(Service.HEARTBEAT, node), bytes((int(state),))


def decode_heartbeat(data: bytes) -> NmtState:
    """The NMT state of a heartbeat or boot-up frame."""
    if len(data) != 1:
        raise CodecError(f"heartbeat: dlc {len(data)}, expected 1")
    try:
        return NmtState(data[0] & 0x7F)
    except ValueError as exc:
        raise CodecError(f"heartbeat: unknown NMT state 0x{data[0]:02X}") from exc
