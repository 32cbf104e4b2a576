"""Bits on the wire of classic CAN frames, counted the way can-utils' ``canframelen`` does, and the
bus load a run measured from them.

vcan and udp_multicast have no bitrate, so the load a run's frames would put on a real bus is
computed from them: ``exact`` mode builds each frame's bit stream (SOF to the end of the CRC),
computes the CRC-15 (poly 0x4599) and counts the stuff bits (one after every five equal bits, the
stuff bit starting the next run), then adds CRC delimiter, ACK slot, ACK delimiter, EOF (7) and
intermission (3). ``worstcase`` is canframelen's bound of can-utils 2020.11 and later,
``55 + 10 n`` bits for a standard frame (``80 + 10 n`` extended: one stuff bit per four bits, the
stuff bits themselves stuffed); ``no_stuffing`` its plain count.

:class:`BusLoadMeter` counts every frame exactly: a frame listener that only buffers (a few tenths of
a microsecond in the loop) and counts the buffered frames in vectorised batches (about 0.1 µs a
frame), so the 1 kHz loop pays almost nothing for an exact figure.
"""

from __future__ import annotations

from array import array
from collections.abc import Iterable
from typing import Literal

import numpy as np

Mode = Literal["exact", "worstcase", "no_stuffing"]

TRAILER_BITS = 3 + 7 + 3  # CRC delimiter, ACK slot and delimiter; EOF; intermission
CRC_POLY = 0x4599
EFF_FLAG, RTR_FLAG, ERR_FLAG = 0x80000000, 0x40000000, 0x20000000


def _bits(value: int, width: int) -> list[int]:
    return [(value >> s) & 1 for s in range(width - 1, -1, -1)]


def crc15(bits: list[int]) -> int:
    crc = 0
    for bit in bits:
        feedback = ((crc >> 14) & 1) ^ bit
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CRC_POLY
    return crc


def stuff_bits(bits: list[int]) -> int:
    """Number of stuff bits the transmitter inserts into ``bits``."""
    stuffed, _ = _stuff(bits, _START)
    return stuffed


# run state of the bit stuffer: (bit << 2) | (run length - 1) for runs of 1..4 equal bits; _START
# before the first bit (SOF)
_START = 8


def _stuff(bits: list[int], state: int) -> tuple[int, int]:
    """(stuff bits inserted into ``bits``, the run state after them) from run ``state``."""
    if state == _START:
        bit, run = -1, 0
    else:
        bit, run = state >> 2, (state & 3) + 1
    stuffed = 0
    for b in bits:
        if b == bit:
            run += 1
        else:
            bit, run = b, 1
        if run == 5:
            stuffed += 1
            bit, run = 1 - b, 1  # the stuff bit has the opposite level and starts a new run
    return stuffed, (bit << 2) | (run - 1)


def _head(arbitration_id: int, dlc: int, extended: bool) -> list[int]:
    """SOF, arbitration and control fields of a data frame."""
    if extended:
        return ([0] + _bits(arbitration_id >> 18, 11) + [1, 1] + _bits(arbitration_id & 0x3FFFF, 18)
                + [0, 0, 0] + _bits(dlc, 4))
    return [0] + _bits(arbitration_id, 11) + [0, 0, 0] + _bits(dlc, 4)


def frame_bits(arbitration_id: int, data: bytes, extended: bool = False, mode: Mode = "exact") -> int:
    """Length in bits of one classic data frame on the wire, including intermission."""
    n = len(data)
    if n > 8:
        raise ValueError("classic CAN frames carry at most 8 bytes")
    if mode == "no_stuffing":
        return (67 if extended else 47) + 8 * n
    if mode == "worstcase":
        return (80 if extended else 55) + 10 * n
    head = _head(arbitration_id, n, extended)
    for byte in data:
        head += _bits(byte, 8)
    stream = head + _bits(crc15(head), 15)
    return len(stream) + stuff_bits(stream) + TRAILER_BITS


def load_percent(frames: Iterable[tuple[int, bytes]], duration: float, bitrate: float = 1e6) -> float:
    """Bus load (%) of ``frames`` sent within ``duration`` seconds at ``bitrate``."""
    if duration <= 0:
        return 0.0
    total = sum(frame_bits(i, d) for i, d in frames)
    return 100.0 * total / (bitrate * duration)


# ------------------------------------------------------------------ vectorised exact counting
def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stuffing by (state, byte), stuffing by (state, 7 bits), CRC-15 by byte): each stuffing entry
    is ``(state after << 8) | stuff bits``; the CRC table advances the CRC by one byte."""
    stuff8 = np.zeros(9 * 256, dtype=np.uint16)
    stuff7 = np.zeros(9 * 128, dtype=np.uint16)
    for state in range(9):
        for value in range(256):
            n, after = _stuff(_bits(value, 8), state)
            stuff8[state * 256 + value] = (after << 8) | n
        for value in range(128):
            n, after = _stuff(_bits(value, 7), state)
            stuff7[state * 128 + value] = (after << 8) | n
    crc = np.zeros(256, dtype=np.uint16)
    for value in range(256):
        c = value << 7
        for _ in range(8):
            c = ((c << 1) ^ CRC_POLY) if c & 0x4000 else (c << 1)
            c &= 0x7FFF
        crc[value] = c
    return stuff8, stuff7, crc


_STUFF8, _STUFF7, _CRC8 = _tables()
# the same tables as index-sized integers: gathers and arithmetic on them need no cast per batch
_STUFF8_INDEX, _STUFF7_INDEX, _CRC8_INDEX = (t.astype(np.intp) for t in (_STUFF8, _STUFF7, _CRC8))
_heads: dict[int, tuple[int, int, int, int]] = {}


def _head_state(key: int) -> tuple[int, int, int, int]:
    """(bits, stuff bits, run state, CRC) after the head of frames with ``key`` = id | flags, dlc << 32."""
    found = _heads.get(key)
    if found is None:
        fid, dlc = key & 0xFFFFFFFF, key >> 32
        head = _head(fid & 0x1FFFFFFF, dlc, bool(fid & EFF_FLAG))
        n, state = _stuff(head, _START)
        found = _heads[key] = (len(head), n, state, crc15(head))
    return found


def frame_bits_many(ids: np.ndarray, data: np.ndarray, dlc: np.ndarray) -> np.ndarray:
    """:func:`frame_bits` (exact) of many frames at once: ``ids`` with the EFF flag for 29-bit ids,
    ``data`` (n, 8) bytes (beyond ``dlc`` ignored), ``dlc`` (n,)."""
    if ids.size == 0:
        return np.zeros(0, dtype=np.int64)
    if int(ids.max()) < 0x800 and int(ids.min()) >= 0:
        # standard ids without flags (every frame of the map): the distinct heads by a table of the
        # 2^15 (id, dlc) pairs, not by sorting the batch
        small = ids.astype(np.intp) | (dlc.astype(np.intp) << 11)
        unique = np.flatnonzero(np.bincount(small, minlength=1 << 15))
        index = np.empty(1 << 15, dtype=np.intp)
        index[unique] = np.arange(unique.size)
        inverse = index[small]
        unique = (unique & 0x7FF) | ((unique >> 11) << 32)
    else:
        keys = ids.astype(np.int64) | (dlc.astype(np.int64) << 32)
        unique, inverse = np.unique(keys, return_inverse=True)
    # (bits, stuff bits, run state, CRC) after the head, one contiguous column each
    head_bits, stuffed, state, crc = (column[inverse] for column in
                                      np.array([_head_state(int(k)) for k in unique], dtype=np.intp).T)
    bits = head_bits + 8 * dlc.astype(np.intp) + 15 + TRAILER_BITS
    row = state << 8                          # the run state's row of the stuffing table
    words = np.ascontiguousarray(data).view("<i8").ravel()   # each frame's 8 bytes, little-endian on any host
    stuff8, crc8 = _STUFF8_INDEX, _CRC8_INDEX
    full = bool(dlc.min() == 8)               # every frame 8 bytes (the cyclic ones): no byte to skip
    for k in range(8):
        byte = (words >> (8 * k)) & 0xFF      # byte k of every frame
        step = stuff8[row + byte]             # (run state after the byte << 8) | its stuff bits
        step_crc = ((crc << 8) & 0x7FFF) ^ crc8[((crc >> 7) ^ byte) & 0xFF]
        if full:
            row = step & 0xFF00
            stuffed += step & 0xFF
            crc = step_crc
        else:
            active = dlc > k
            row = np.where(active, step & 0xFF00, row)
            stuffed += np.where(active, step & 0xFF, 0)
            crc = np.where(active, step_crc, crc)
    # the 15 CRC bits: their top 8, then the low 7
    step = stuff8[row + (crc >> 7)]
    stuffed += step & 0xFF
    step = _STUFF7_INDEX[((step >> 8) << 7) + (crc & 0x7F)]
    stuffed += step & 0xFF
    total: np.ndarray = (bits + stuffed).astype(np.int64, copy=False)
    return total


class BusLoadMeter:
    """A frame listener: the exact bits of every data frame on the bus (both ways), and the load they
    make over the time that passed.

    Error frames (SocketCAN's ERR flag) are the driver's reports, not frames on the wire, and are left
    out; a remote frame counts as a data frame of its DLC with no data field.
    """

    BATCH = 512          # frames counted at once by :meth:`maybe_settle` (about 0.2 ms of work)
    # lockstep: nothing waits on a tick, and numpy's cost per call amortised over 16 times the frames
    # counts a frame in 0.5 us instead of 1.1 (the 512-frame batches were 8 % of an embedded lockstep
    # tick by py-spy)
    LOCKSTEP_BATCH = 8192
    LIMIT = 1 << 16      # frames buffered at most (the listener settles itself beyond that)

    def __init__(self, batch: int = BATCH) -> None:
        self.batch = batch
        self.counting = True
        self._reset()

    def _reset(self) -> None:
        self.frames = 0
        self.bits = 0
        self.first_ts: float | None = None
        self.last_ts: float | None = None
        self._ids = array("Q")
        self._data: list[bytes] = []
        self._batch_first = 0.0

    def __call__(self, ts: float, fid: int, data: bytes, is_tx: bool) -> None:
        # only buffering here: this runs for every frame inside the loop
        if self.counting:
            buffered = self._data
            if not buffered:
                self._batch_first = ts
            self._ids.append(fid)
            buffered.append(data)
            self.last_ts = ts
            if len(buffered) >= self.LIMIT:
                self.settle()

    def start(self) -> None:
        """Count from now on only (what came before is forgotten)."""
        self._reset()
        self.counting = True

    def stop(self) -> None:
        """Count what is buffered, and nothing after."""
        self.settle()
        self.counting = False

    def maybe_settle(self) -> None:
        """Count the buffer once a batch is full: the loop calls this where it has time to spare."""
        if len(self._data) >= self.batch:
            self.settle()

    def settle(self) -> None:
        """Count the buffered frames."""
        datas = self._data
        if not datas:
            return
        if self.first_ts is None:
            self.first_ts = self._batch_first
        ids = np.frombuffer(self._ids, dtype=np.uint64).astype(np.int64)
        keep = (ids & ERR_FLAG) == 0
        dlc = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        if dlc.min() == 8 and dlc.max() == 8:   # the cyclic frames: no padding needed
            raw = b"".join(datas)
        else:
            raw = b"".join(d if len(d) == 8 else d[:8].ljust(8, b"\0") for d in datas)
            np.minimum(dlc, 8, out=dlc)
        data = np.frombuffer(raw, dtype=np.uint8).reshape(-1, 8)
        if keep.all():   # no error frame (the embedded bench's and the cyclic case): no copies
            bits = frame_bits_many(ids & ~RTR_FLAG, data, dlc)
        else:
            bits = frame_bits_many((ids & ~RTR_FLAG)[keep], data[keep], dlc[keep])
        self.bits += int(bits.sum())
        self.frames += int(keep.sum())
        self._ids = array("Q")
        self._data = []

    def load_percent(self, duration: float, bitrate: float = 1e6) -> float:
        """The load (%) of every frame counted, over ``duration`` seconds at ``bitrate``."""
        self.settle()
        if duration <= 0:
            return 0.0
        return 100.0 * self.bits / (bitrate * duration)

    def span(self) -> float:
        """Seconds from the first frame heard to the last."""
        if self.first_ts is None or self.last_ts is None:
            return 0.0
        return self.last_ts - self.first_ts
