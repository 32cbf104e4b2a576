"""The SYNC object (CiA 301 7.2.5): COB-ID 0x080, no data, or one counter byte.

With the synchronous counter overflow value 0x1019 = 0 a SYNC carries no data; with 2-240 it carries
a counter that runs 1, 2, ..., overflow, 1, ... (CiA 301 7.5.2.22), so that a consumer can tell a
second producer's SYNC (one whose counter does not follow) from its master's. The producer is the
controller (:mod:`tdc_hil.loop.cia402`); consumers check what they receive
(:meth:`firmware_sim.cia402.slave.SlaveNode.accept_sync`).
"""

from __future__ import annotations

from tdc_hil.errors import CodecError

from .cobid import SYNC_ID

MAX_OVERFLOW = 240


def counter(number: int, overflow: int) -> int | None:
    """The counter byte of the ``number``-th SYNC (1, 2, ...) with overflow value ``overflow`` (None: no
    counter, ``overflow`` = 0)."""
    if overflow == 0:
        return None
    if not 2 <= overflow <= MAX_OVERFLOW:
        raise CodecError(f"SYNC: counter overflow value {overflow} (0 or 2-{MAX_OVERFLOW})")
    return (number - 1) % overflow + 1


def encode(count: int | None) -> tuple[int, bytes]:
    """The SYNC frame: no data, or the counter byte (1-240)."""
    if count is None:
        return SYNC_ID, b""
    if not 1 <= count <= MAX_OVERFLOW:
        raise CodecError(f"SYNC: counter {count} out of range 1-{MAX_OVERFLOW}")
    return SYNC_ID, bytes((count,))


def decode(data: bytes) -> int | None:
    """The counter a SYNC carries (None: none); CodecError for a length other than 0 or 1."""
    if len(data) == 0:
        return None
    if len(data) != 1:
        raise CodecError(f"SYNC: dlc {len(data)}, expected 0 or 1")
    return data[0]
