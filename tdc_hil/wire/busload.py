"""Bits on the wire of classic CAN frames, counted the way can-utils' ``canframelen`` does.

vcan and udp_multicast have no bitrate, so the load a frame set would put on a real 1 Mbit/s bus is
computed, not measured: ``exact`` mode builds the frame's bit stream (SOF to the end of the CRC),
computes the CRC-15 (poly 0x4599) and counts the stuff bits (one after every five equal bits,
the stuff bit starting the next run), then adds CRC delimiter, ACK slot, ACK delimiter, EOF (7)
and intermission (3). ``worstcase`` and ``no_stuffing`` are canframelen's other two modes.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

Mode = Literal["exact", "worstcase", "no_stuffing"]

TRAILER_BITS = 3 + 7 + 3  # CRC delimiter, ACK slot and delimiter; EOF; intermission


def _bits(value: int, width: int) -> list[int]:
    return [(value >> s) & 1 for s in range(width - 1, -1, -1)]


def crc15(bits: list[int]) -> int:
    crc = 0
    for bit in bits:
        feedback = ((crc >> 14) & 1) ^ bit
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return crc


def stuff_bits(bits: list[int]) -> int:
    """Number of stuff bits the transmitter inserts into ``bits``."""
    stuffed, run_bit, run = 0, -1, 0
    for b in bits:
        if b == run_bit:
            run += 1
        else:
            run_bit, run = b, 1
        if run == 5:
            stuffed += 1
            run_bit, run = 1 - b, 1  # the stuff bit has the opposite level and starts a new run
    return stuffed


def frame_bits(arbitration_id: int, data: bytes, extended: bool = False, mode: Mode = "exact") -> int:
    """Length in bits of one classic data frame on the wire, including intermission."""
    n = len(data)
    if n > 8:
        raise ValueError("classic CAN frames carry at most 8 bytes")
    if mode == "no_stuffing":
        return (67 if extended else 47) + 8 * n
    if mode == "worstcase":
        return ((389 if extended else 269) + 48 * n) // 5
    if extended:
        head = ([0] + _bits(arbitration_id >> 18, 11) + [1, 1] + _bits(arbitration_id & 0x3FFFF, 18)
                + [0, 0, 0] + _bits(n, 4))
    else:
        head = [0] + _bits(arbitration_id, 11) + [0, 0, 0] + _bits(n, 4)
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


class BusLoadMeter:
    """A frame listener: counts frames per id and the exact bit length of the first few of each id.

    Stuffing depends on the payload, so the first ``SAMPLES_PER_ID`` frames of each id are measured
    exactly and their mean stands for the rest (the cyclic frames' payloads vary little).
    """

    SAMPLES_PER_ID = 64

    def __init__(self) -> None:
        self.count: dict[int, int] = {}
        self.samples: dict[int, list[int]] = {}

    def __call__(self, ts: float, fid: int, data: bytes, is_tx: bool) -> None:
        n = self.count[fid] = self.count.get(fid, 0) + 1
        if n <= self.SAMPLES_PER_ID and fid < 0x800:
            self.samples.setdefault(fid, []).append(frame_bits(fid, data))

    def load_percent(self, duration: float, bitrate: float = 1e6) -> float:
        if duration <= 0:
            return 0.0
        bits = 0.0
        for fid, n in self.count.items():
            s = self.samples.get(fid)
            per = (sum(s) / len(s)) if s else 130.0  # extended / remote / junk ids: roughly a full frame
            bits += n * per
        return 100.0 * bits / (bitrate * duration)
