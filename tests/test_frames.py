"""The frame map: golden (values, bytes) tables both ways, checks, and the DBC generated from it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tdc_hil.errors import CodecError
from tdc_hil.wire.dbc import write_dbc
from tdc_hil.wire.frames import (
    Codec,
    DriveFault,
    Encoder,
    FtForce,
    FtTorque,
    Function,
    Heartbeat,
    TorqueCommand,
    classify,
    crc8,
)

ROOT = Path(__file__).resolve().parent.parent
codec = Codec(1 << 20)


def crc8_bitwise(data: bytes) -> int:
    """An independent (bit-at-a-time) CRC-8/SAE-J1850 to check the codec's table-driven one."""
    c = 0xFF
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c ^ 0xFF


# (encode call, id, payload hex, decoded value)
GOLDEN = [
    (lambda: codec.torque_command(1, 0x0102, 1.5, 1), 0x201, "f049020002010194",
     TorqueCommand(1, 0x0102, 1.5, 1)),
    (lambda: codec.torque_command(2, 65535, -0.00001, 3), 0x202, "ffffffffffff03d5",
     TorqueCommand(2, 65535, -0.00001, 3)),
    (lambda: codec.encoder(1, 7, 123456, 0x05), 0x181, "40e20100070005b5", Encoder(1, 7, 123456, 0x05)),
    (lambda: codec.encoder(1, 7, -5, 0x12), 0x181, "fbffffff07001217", Encoder(1, 7, -5, 0x12)),
    (lambda: codec.ft_force(16, 9, 1.0, -2.5, 655.34), 0x290, "320083ffff7f0900", FtForce(16, 9, 1.0, -2.5, 655.34)),
    (lambda: codec.ft_torque(16, 9, 0.001, -0.002, 0.0), 0x310, "0100feff00000900", FtTorque(16, 9, 0.001, -0.002, 0.0)),
    (lambda: codec.fault(1, 2, 2, 8, 300, -1234), 0x081, "0202082c012efb95", DriveFault(1, 2, 2, 8, 300, -1234)),
    (lambda: codec.heartbeat(1, 1, 1, 255, 123456), 0x701, "010103ffd204000c", Heartbeat(1, 1, 1, 3, 255, 123400)),
    (lambda: codec.heartbeat(1, 2, 1, 3, 65, lockstep=True), 0x701, "82010303000000c0",
     Heartbeat(1, 2, 1, 3, 3, 0, True)),
]


@pytest.mark.parametrize("encode, fid, payload, value", GOLDEN)
def test_golden_encode(encode, fid: int, payload: str, value) -> None:  # type: ignore[no-untyped-def]
    got_id, got = encode()
    assert (got_id, got.hex()) == (fid, payload)


@pytest.mark.parametrize("encode, fid, payload, value", GOLDEN)
def test_golden_decode(encode, fid: int, payload: str, value) -> None:  # type: ignore[no-untyped-def]
    decoded = codec.decode(fid, bytes.fromhex(payload))
    assert type(decoded) is type(value)
    for a, b in zip(decoded, value):
        assert a == pytest.approx(b, abs=1e-12)


def test_crc() -> None:
    assert crc8(b"123456789") == 0x4B  # the catalogue check value of CRC-8/SAE-J1850
    for fid, hexdata in ((0x201, "f049020002010194"), (0x181, "40e20100070005b5"), (0x081, "0202082c012efb95"),
                         (0x701, "010103ffd204000c")):
        data = bytes.fromhex(hexdata)
        assert data[7] == crc8_bitwise(fid.to_bytes(2, "little") + data[:7])


def test_position_scaling_and_range() -> None:
    assert codec.rad_per_count == pytest.approx(2 * math.pi / 2**20)
    assert codec.counts(math.pi) == 2**19
    assert codec.position(codec.counts(0.123456)) == pytest.approx(0.123456, abs=codec.rad_per_count / 2)
    assert Codec(4096).counts(2 * math.pi) == 4096


def _signed(fid: int, head_hex: str) -> tuple[bytes]:
    """Seven payload bytes and their valid CRC: a frame that only its contents make wrong."""
    head = bytes.fromhex(head_hex)
    return (head + bytes([crc8_bitwise(fid.to_bytes(2, "little") + head)]),)


@pytest.mark.parametrize("fid, data, message", [
    (0x201, bytes.fromhex("f049020002010195"), "bad crc"),
    (0x202, bytes.fromhex("f049020002010194"), "bad crc"),       # copied to another node's id
    (0x201, bytes.fromhex("f0490200020101"), "dlc 7"),
    (0x201, bytes.fromhex("f04902000201f1" + "00"), "bad crc"),
    (0x7FF, bytes(8), "not in the frame map"),
    (0x181, bytes.fromhex("40e20100070003") + bytes([crc8(b"\x81\x01" + bytes.fromhex("40e20100070003"))]), "bad state"),
    (0x701, bytes.fromhex("010103ffd204000d"), "bad crc"),
    (0x081, bytes.fromhex("0202082c012efb94"), "bad crc"),
    (0x081, *_signed(0x081, "0902082c012efb"), "unknown fault code 9"),
    (0x081, *_signed(0x081, "0000082c012efb"), "unknown fault code 0"),
    (0x081, *_signed(0x081, "0201082c012efb"), "state 1 is not FAULT"),
    (0x701, *_signed(0x701, "010109ffd20400"), "protocol version"),
    (0x701, *_signed(0x701, "050103ffd20400"), "bad state byte"),      # an unknown heartbeat bit
    (0x701, *_signed(0x701, "830103ffd20400"), "bad state byte"),      # state 3 does not exist
    (0x701, *_signed(0x701, "010903ffd20400"), "bad node kind"),
])
def test_decoder_rejects(fid: int, data: bytes, message: str) -> None:
    with pytest.raises(CodecError, match=message):
        codec.decode(fid, data)


def test_encoder_rejects_what_cannot_be_sent() -> None:
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(CodecError, match="non-finite"):
            codec.torque_command(1, 1, bad, 1)
        with pytest.raises(CodecError, match="non-finite"):
            codec.ft_force(16, 1, bad, 0.0, 0.0)
    with pytest.raises(CodecError, match="outside"):
        codec.torque_command(1, 1, 1e6, 1)
    assert codec.decode(*codec.ft_force(16, 1, 1e9, -1e9, 0.0))[2:4] == (655.34, -655.36)  # ADC saturation


def test_id_map_has_room_for_several_nodes_and_no_overlap() -> None:
    assert classify(0x201) == (Function.TORQUE_CMD, 1) and classify(0x20F) == (Function.TORQUE_CMD, 15)
    assert classify(0x29F) == (Function.FT_FORCE, 31)
    assert classify(0x280) is None and classify(0x123) is None
    ids = [int(f) + n for f in Function for n in range(1, 32)]
    assert all(i < 0x800 for i in ids)


def test_dbc_decodes_what_the_codec_encoded() -> None:
    cantools = pytest.importorskip("cantools")
    db = cantools.database.load_string(write_dbc([1, 2], [16]), database_format="dbc")
    fid, data = codec.torque_command(2, 77, -12.34567, 1)
    assert db.decode_message(fid, data)["torque"] == pytest.approx(-12.34567, abs=1e-9)
    fid, data = codec.encoder(1, 5, 2**18, 1)
    msg = db.decode_message(fid, data, decode_choices=False)
    assert msg["position"] == pytest.approx(math.pi / 2) and msg["seq"] == 5 and msg["status"] == 1
    fid, data = codec.ft_force(16, 3, 10.0, -20.0, 0.5)
    msg = db.decode_message(fid, data)
    assert (msg["fx"], msg["fy"], msg["fz"]) == (pytest.approx(10.0), pytest.approx(-20.0), pytest.approx(0.5))
    fid, data = codec.fault(1, 1, 2, 16, 9, 0)
    assert str(db.decode_message(fid, data)["code"]) == "WATCHDOG"
    for frame in db.messages:
        assert frame.length == 8 and not frame.is_extended_frame
    # and cantools encodes what the codec decodes
    payload = db.encode_message("TORQUE_CMD_1", {"torque": 2.5, "seq": 3, "control": 1, "crc": 0})
    assert codec.decode(0x201, payload[:7] + bytes([crc8(b"\x01\x02" + payload[:7])])).torque == pytest.approx(2.5)


def test_shipped_dbc_matches_the_codec() -> None:
    shipped = (ROOT / "configs" / "tdc_hil.dbc").read_text()
    assert shipped == write_dbc(), "configs/tdc_hil.dbc is stale: run `make dbc`"


def test_only_frames_packs_bytes() -> None:
    """One place knows the bytes: no other module builds structs or imports python-can."""
    offenders = []
    for pkg in ("tdc_hil", "firmware_sim"):
        for path in (ROOT / pkg).rglob("*.py"):
            text = path.read_text()
            rel = path.relative_to(ROOT).as_posix()
            if "import can\n" in text or "from can " in text or "from can." in text:
                if rel not in ("tdc_hil/wire/ports.py", "tdc_hil/logs/canfile.py",
                               "tdc_hil/api.py"):  # api: for its type hints only (Log.messages)
                    offenders.append(f"{rel} imports can")
            if "struct.Struct(" in text or "struct.pack(" in text:
                if rel not in ("tdc_hil/wire/frames.py", "tdc_hil/logs/writer.py", "tdc_hil/logs/reader.py") \
                        and not rel.startswith("tdc_hil/wire/canopen/"):  # the one place for CANopen bytes
                    offenders.append(f"{rel} packs bytes")
    assert not offenders, offenders


# ------------------------------------------------------------- the hot paths against the plain ones
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FIELD = st.one_of(st.floats(-2000.0, 2000.0), st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9]))


@settings(max_examples=400, deadline=None)
@given(node=st.integers(1, 15), seq=st.integers(0, 0xFFFF), torque=st.floats(-21000.0, 21000.0),
       counts=st.integers(-(1 << 31), (1 << 31) - 1), control=st.sampled_from([0, 1, 3]),
       status=st.builds(lambda state, flags: state | flags, st.integers(0, 2), st.sampled_from([0, 0x04, 0x08, 0x1C])))
def test_the_hot_encoders_crc_is_the_bitwise_crc(node: int, seq: int, torque: float, counts: int, control: int,
                                                  status: int) -> None:
    """TORQUE_CMD and ENCODER compute their CRC from the fields they pack (16-bit table lookups): the
    same byte as a bit-at-a-time CRC over the id and the payload, and each decodes back."""
    for fid, data in (codec.torque_command(node, seq, torque, control), codec.encoder(node, seq, counts, status)):
        assert data[7] == crc8_bitwise(fid.to_bytes(2, "little") + data[:7]), (hex(fid), data.hex())
        assert codec.decode(fid, data) is not None


@settings(max_examples=400, deadline=None)
@given(node=st.integers(1, 15), seq=st.integers(0, 0x1FFFF), force=st.tuples(_FIELD, _FIELD, _FIELD),
       moment=st.tuples(_FIELD, _FIELD, _FIELD))
def test_both_ft_frames_in_one_call_are_the_two_encoders(node: int, seq: int, force: tuple[float, float, float],
                                                         moment: tuple[float, float, float]) -> None:
    """``ft_frames`` (the drive's reply, every tick) gives what ``ft_force`` and ``ft_torque`` give,
    saturation included, or the same error for a field that cannot be encoded; ``ft_seq`` reads the
    seq both echo."""
    try:
        expected = (codec.ft_force(node, seq, *force), codec.ft_torque(node, seq, *moment))
    except CodecError as exc:
        with pytest.raises(CodecError) as info:
            codec.ft_frames(node, seq, force, moment)
        assert str(info.value) == str(exc)
        return
    assert codec.ft_frames(node, seq, force, moment) == expected
    assert {codec.ft_seq(fid, data) for fid, data in expected} == {seq & 0xFFFF}


def test_ft_seq_checks_the_length_as_the_decoders_do() -> None:
    fid, data = codec.ft_force(16, 7, 1.0, 2.0, 3.0)
    with pytest.raises(CodecError) as ours:
        codec.ft_seq(fid, data[:7])
    with pytest.raises(CodecError) as decoders:
        codec.decode(fid, data[:7])
    assert str(ours.value) == str(decoders.value)
