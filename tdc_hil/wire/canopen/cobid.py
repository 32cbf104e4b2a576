"""COB-IDs of CiA 301's pre-defined connection set (CiA 301 7.3.5) and the restricted ones.

An 11-bit COB-ID is a function code (bits 7-10) plus a node id (bits 0-6, 1-127). The
pre-defined set gives every node its EMCY, four TPDOs, four RPDOs, an SDO channel and a heartbeat;
NMT (0x000) and SYNC (0x080) are broadcast. :func:`classify` names the service and node of any
11-bit id of that set; :func:`is_restricted` says whether a PDO may not use an id (CiA 301 table 43).
"""

from __future__ import annotations

import enum
from typing import NamedTuple

from tdc_hil.errors import CodecError

NODE_IDS = range(1, 128)


class Service(enum.IntEnum):
    """Function codes (the COB-ID of node 0) of the pre-defined connection set."""

    NMT = 0x000
    SYNC = 0x080        # broadcast: node 0; EMCY is 0x080 + node
    EMCY = 0x081        # marker: classify() returns EMCY for 0x081-0x0FF
    TPDO1 = 0x180
    RPDO1 = 0x200
    TPDO2 = 0x280
    RPDO2 = 0x300
    TPDO3 = 0x380
    RPDO3 = 0x400
    TPDO4 = 0x480
    RPDO4 = 0x500
    SDO_TX = 0x580      # server -> client (the node's responses)
    SDO_RX = 0x600      # client -> server (requests to the node)
    HEARTBEAT = 0x700   # NMT error control: boot-up and heartbeat


TPDO_BASES = (Service.TPDO1, Service.TPDO2, Service.TPDO3, Service.TPDO4)
RPDO_BASES = (Service.RPDO1, Service.RPDO2, Service.RPDO3, Service.RPDO4)
SYNC_ID = 0x080
NMT_ID = 0x000

# PDO COB-ID entry bits (CiA 301 7.5.2.35 / 7.5.2.37)
PDO_INVALID = 1 << 31       # 1: the PDO does not exist / is not valid
PDO_NO_RTR = 1 << 30        # TPDO: 1 no RTR allowed on this PDO (RPDO: reserved)
PDO_EXTENDED = 1 << 29      # 1: 29-bit CAN-ID (not supported by this bench)
CAN_ID_MASK = 0x7FF


class Address(NamedTuple):
    """The service and node of a COB-ID (node 0 for NMT and SYNC)."""

    service: Service
    node: int


def cob_id(service: Service, node: int) -> int:
    """The COB-ID of ``service`` for ``node`` (1-127)."""
    if service in (Service.NMT, Service.SYNC):
        return int(service)
    if node not in NODE_IDS:
        raise CodecError(f"{service.name}: node id {node} out of range 1-127")
    base = Service.SYNC if service is Service.EMCY else service
    return int(base) + node


def tpdo_id(number: int, node: int) -> int:
    """Default COB-ID of TPDO ``number`` (1-4) of ``node``."""
    return cob_id(TPDO_BASES[number - 1], node)


def rpdo_id(number: int, node: int) -> int:
    """Default COB-ID of RPDO ``number`` (1-4) of ``node``."""
    return cob_id(RPDO_BASES[number - 1], node)


_BASES = sorted((int(s), s) for s in Service if s not in (Service.NMT, Service.SYNC, Service.EMCY))


def classify(arbitration_id: int) -> Address | None:
    """(service, node) of an 11-bit id of the pre-defined connection set, or None for any other id."""
    if arbitration_id == NMT_ID:
        return Address(Service.NMT, 0)
    if arbitration_id == SYNC_ID:
        return Address(Service.SYNC, 0)
    if not 0 <= arbitration_id <= CAN_ID_MASK:
        return None
    base, node = arbitration_id & ~0x7F, arbitration_id & 0x7F
    if node == 0:
        return None
    if base == 0x080:
        return Address(Service.EMCY, node)
    for value, service in _BASES:
        if value == base:
            return Address(service, node)
    return None


def is_restricted(can_id: int) -> bool:
    """CAN-IDs no PDO may use (CiA 301 table 43: NMT, SYNC/EMCY, TIME, SDO, heartbeat, LSS)."""
    return (can_id == 0x000 or 0x001 <= can_id <= 0x07F or 0x101 <= can_id <= 0x180
            or 0x581 <= can_id <= 0x5FF or 0x601 <= can_id <= 0x67F or 0x6E0 <= can_id <= 0x6FF
            or 0x701 <= can_id <= 0x77F or 0x780 <= can_id <= 0x7FF)
