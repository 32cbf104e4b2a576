"""Bit lengths of classic frames, checked against can-utils' canframelen algorithm."""

from __future__ import annotations

import random

import pytest

from tdc_hil.wire.busload import frame_bits, load_percent


def canframelen_exact(can_id: int, data: bytes) -> int:
    """A line-by-line transliteration of can-utils' cfl_exact() (standard frames), as the oracle."""
    bitmap = bytearray(16)
    dlc = len(data)
    bitmap[0] = (can_id & 0x7FF) >> 9
    bitmap[1] = (can_id >> 1) & 0xFF
    bitmap[2] = ((can_id << 7) & 0xFF) | (dlc & 0xF)
    bitmap[3:3 + dlc] = data
    start, end = 5, 24 + 8 * dlc
    crc = 0
    for i in range(start, end):  # bitwise CRC-15 over the bitmap bits
        bit = (bitmap[i // 8] >> (7 - i % 8)) & 1
        fb = ((crc >> 14) & 1) ^ bit
        crc = (crc << 1) & 0x7FFF
        if fb:
            crc ^= 0x4599
    crc_be = (crc << 1).to_bytes(2, "big")
    bitmap[end // 8:end // 8 + 2] = crc_be
    end += 15
    clz = [5, 4, 3, 3, 2, 2, 2, 2] + [1] * 8 + [0] * 16
    mask, lookfor, i, stuffed = 0x1F, 0, start, 0
    while i < end:
        bits = ((bitmap[i // 8] << 8 | bitmap[i // 8 + 1]) >> (16 - 5 - i % 8))
        lookfor = 0 if lookfor else mask
        change = (bits & mask) ^ lookfor
        if change:
            i += clz[change]
            mask = 0x1F
        else:
            i += 5 if mask == 0x1F else 4
            if i <= end:
                stuffed += 1
                mask = 0x1E
    return end - start + stuffed + 13


@pytest.mark.parametrize("seed", range(5))
def test_exact_length_matches_canframelen(seed: int) -> None:
    rng = random.Random(seed)
    for _ in range(200):
        fid = rng.randrange(0x800)
        data = bytes(rng.randrange(256) if rng.random() < 0.7 else rng.choice((0, 255)) for _ in range(rng.randrange(9)))
        assert frame_bits(fid, data) == canframelen_exact(fid, data), (hex(fid), data.hex())


def test_known_lengths_and_modes() -> None:
    assert frame_bits(0x000, bytes(8)) == canframelen_exact(0x000, bytes(8))
    assert frame_bits(0x7FF, b"\xff" * 8, mode="no_stuffing") == 111
    assert frame_bits(0x123, bytes(8), mode="worstcase") == 135   # can-utils 2020.11: 55 + 10 n
    assert 111 <= frame_bits(0x201, bytes(8)) <= 135
    assert load_percent([(0x201, bytes(8))] * 1000, 1.0) == pytest.approx(frame_bits(0x201, bytes(8)) / 10)
