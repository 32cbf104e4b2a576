"""The CANopen codec (tdc_hil.wire.canopen): golden frames both ways, CiA 402 tables, abort codes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from canopen.profiles.p402 import State402
from canopen.sdo.exceptions import SdoAbortedError

from tdc_hil.errors import CodecError
from tdc_hil.wire.canopen import cia402, datatypes, emcy, nmt, sdo
from tdc_hil.wire.canopen.cia402 import COMMANDS, CONTROLWORD, STATE_BITS, STATUSWORD, Command, State
from tdc_hil.wire.canopen.cobid import Address, Service, classify, cob_id, is_restricted, rpdo_id, tpdo_id
from tdc_hil.wire.canopen.datatypes import DataType
from tdc_hil.wire.canopen.od import drive_dictionary, interpolation_period
from tdc_hil.wire.canopen.pdo import MappingEntry, PdoLayout

ROOT = Path(__file__).resolve().parent.parent
H = bytes.fromhex


# ----------------------------------------------------------------------------------- COB-IDs
@pytest.mark.parametrize(("can_id", "address"), [
    (0x000, Address(Service.NMT, 0)), (0x080, Address(Service.SYNC, 0)), (0x081, Address(Service.EMCY, 1)),
    (0x181, Address(Service.TPDO1, 1)), (0x201, Address(Service.RPDO1, 1)), (0x282, Address(Service.TPDO2, 2)),
    (0x302, Address(Service.RPDO2, 2)), (0x390, Address(Service.TPDO3, 16)), (0x410, Address(Service.RPDO3, 16)),
    (0x4FF, Address(Service.TPDO4, 127)), (0x57F, Address(Service.RPDO4, 127)), (0x581, Address(Service.SDO_TX, 1)),
    (0x601, Address(Service.SDO_RX, 1)), (0x701, Address(Service.HEARTBEAT, 1)),
])
def test_cob_ids_both_ways(can_id: int, address: Address) -> None:
    assert classify(can_id) == address
    assert cob_id(address.service, address.node) == can_id


def test_ids_outside_the_predefined_set() -> None:
    for can_id in (0x100, 0x180, 0x200, 0x600, 0x700, 0x7E5, 0x800, -1):
        assert classify(can_id) is None, hex(can_id)
    assert [tpdo_id(n, 5) for n in (1, 2, 3, 4)] == [0x185, 0x285, 0x385, 0x485]
    assert [rpdo_id(n, 5) for n in (1, 2, 3, 4)] == [0x205, 0x305, 0x405, 0x505]
    assert is_restricted(0x000) and is_restricted(0x050) and is_restricted(0x601) and is_restricted(0x701)
    assert not is_restricted(0x080)   # SYNC: not in table 43 (its COB-ID is configurable); the drive refuses it
    assert not is_restricted(0x181) and not is_restricted(0x201) and not is_restricted(0x580)
    with pytest.raises(CodecError):
        cob_id(Service.TPDO1, 0)


# ----------------------------------------------------------------------------------------- NMT
@pytest.mark.parametrize(("command", "node", "data"), [
    (nmt.NmtCommand.START, 0, H("0100")), (nmt.NmtCommand.STOP, 1, H("0201")),
    (nmt.NmtCommand.ENTER_PRE_OPERATIONAL, 2, H("8002")), (nmt.NmtCommand.RESET_NODE, 0, H("8100")),
    (nmt.NmtCommand.RESET_COMMUNICATION, 127, H("827f")),
])
def test_nmt_commands_both_ways(command: nmt.NmtCommand, node: int, data: bytes) -> None:
    assert nmt.encode_command(command, node) == (0x000, data)
    assert nmt.decode_command(data) == (command, node)


@pytest.mark.parametrize(("state", "byte"), [
    (nmt.NmtState.BOOT_UP, 0x00), (nmt.NmtState.STOPPED, 0x04), (nmt.NmtState.OPERATIONAL, 0x05),
    (nmt.NmtState.PRE_OPERATIONAL, 0x7F),
])
def test_heartbeat_state_bytes_of_cia301(state: nmt.NmtState, byte: int) -> None:
    assert nmt.encode_heartbeat(3, state) == (0x703, bytes((byte,)))
    assert nmt.decode_heartbeat(bytes((byte,))) is state


def test_malformed_nmt_frames_are_codec_errors() -> None:
    for data in (b"", H("01"), H("010000"), H("0300"), H("0180")):
        with pytest.raises(CodecError):
            nmt.decode_command(data)
    with pytest.raises(CodecError):
        nmt.decode_heartbeat(H("0505"))


# ----------------------------------------------------------------------------------------- SDO
REQUESTS = [
    (sdo.InitiateUpload(0x1008, 0), "4008100000000000"),
    (sdo.InitiateDownload(0x6040, 0, H("0f00"), 2), "2b4060000f000000"),
    (sdo.InitiateDownload(0x2000, 0, H("78563412"), 4), "2300200078563412"),
    (sdo.InitiateDownload(0x6060, 0, H("0a"), 1), "2f6060000a000000"),
    (sdo.InitiateDownload(0x1017, 0, b"", 10, expedited=False), "211710000a000000"),
    (sdo.DownloadSegment(0, b"abcdefg", False), "0061626364656667"),
    (sdo.DownloadSegment(1, b"xyz", True), "1978797a00000000"),
    (sdo.UploadSegmentRequest(0), "6000000000000000"),
    (sdo.UploadSegmentRequest(1), "7000000000000000"),
    (sdo.Abort(0x1000, 0, 0x06020000), "8000100000000206"),
]
RESPONSES = [
    (sdo.UploadResponse(0x1000, 0, H("92010200"), 4), "4300100092010200"),
    (sdo.UploadResponse(0x6041, 0, H("3716"), 2), "4b41600037160000"),
    (sdo.UploadResponse(0x1001, 0, H("11"), 1), "4f01100011000000"),
    (sdo.UploadResponse(0x1008, 0, b"", 39, expedited=False), "4108100027000000"),
    (sdo.UploadSegment(0, b"tdc-hil", False), "007464632d68696c"),
    (sdo.UploadSegment(1, b"ed)", True), "1965642900000000"),
    (sdo.DownloadResponse(0x6040, 0), "6040600000000000"),
    (sdo.DownloadSegmentResponse(0), "2000000000000000"),
    (sdo.DownloadSegmentResponse(1), "3000000000000000"),
    (sdo.Abort(0x1018, 9, 0x06090011), "8018100911000906"),
]


@pytest.mark.parametrize(("request_", "hexdata"), REQUESTS)
def test_sdo_requests_both_ways(request_: sdo.Request, hexdata: str) -> None:
    assert sdo.encode_request(request_).hex() == hexdata
    assert sdo.decode_request(H(hexdata)) == request_


@pytest.mark.parametrize(("response", "hexdata"), RESPONSES)
def test_sdo_responses_both_ways(response: sdo.Response, hexdata: str) -> None:
    assert sdo.encode_response(response).hex() == hexdata
    assert sdo.decode_response(H(hexdata)) == response


def test_sdo_frames_that_do_not_decode() -> None:
    for data in (H("40081000"), H("c000000000000000"), H("e000000000000000"), H("a000000000000000")):
        with pytest.raises(CodecError):
            sdo.decode_request(data)
    assert sdo.multiplexer(H("c018100300000000")) == (0x1018, 3)   # a block upload still names its entry
    with pytest.raises(CodecError):
        sdo.encode_request(sdo.InitiateDownload(0x2000, 0, H("0102030405"), 5))


def test_abort_codes_are_cia301s_and_python_canopens() -> None:
    expected = {
        "OBJECT_DOES_NOT_EXIST": 0x06020000, "SUBINDEX_DOES_NOT_EXIST": 0x06090011, "WRITE_READ_ONLY": 0x06010002,
        "READ_WRITE_ONLY": 0x06010001, "LENGTH_MISMATCH": 0x06070010, "LENGTH_TOO_HIGH": 0x06070012,
        "LENGTH_TOO_LOW": 0x06070013, "VALUE_RANGE_EXCEEDED": 0x06090030, "VALUE_TOO_HIGH": 0x06090031,
        "VALUE_TOO_LOW": 0x06090032, "CANNOT_STORE_DEVICE_STATE": 0x08000022,
        "COMMAND_SPECIFIER_INVALID": 0x05040001, "TOGGLE_BIT_NOT_ALTERNATED": 0x05030000,
        "CANNOT_MAP": 0x06040041, "PDO_LENGTH_EXCEEDED": 0x06040042,
    }
    for name, code in expected.items():
        assert int(sdo.AbortCode[name]) == code
    for code in sdo.AbortCode:   # every code we send is one python canopen knows by name
        assert int(code) in SdoAbortedError.CODES, code.name


# ---------------------------------------------------------------------------------------- EMCY
@pytest.mark.parametrize(("node", "code", "register", "manufacturer", "hexdata"), [
    (1, 0x8250, 0x11, emcy.manufacturer_field(1, 0), "5082110100000000"),
    (2, 0x8612, 0x21, emcy.manufacturer_field(2, 3005), "12862102bd0b0000"),
    (1, 0x8400, 0x21, emcy.manufacturer_field(5, -1050), "00842105e6fb0000"),
    (1, 0x0000, 0x00, bytes(5), "0000000000000000"),
])
def test_emcy_frames_both_ways(node: int, code: int, register: int, manufacturer: bytes, hexdata: str) -> None:
    assert emcy.encode(node, code, register, manufacturer) == (0x080 + node, H(hexdata))
    assert emcy.decode(node, H(hexdata)) == (node, code, register, manufacturer)


def test_error_register_bits_of_each_code() -> None:
    R = emcy.ErrorRegister
    assert emcy.register_bits(0x0000) == R.NONE
    assert emcy.register_bits(0x8100) == R.GENERIC | R.COMMUNICATION
    assert emcy.register_bits(0x8250) == R.GENERIC | R.COMMUNICATION
    assert emcy.register_bits(0x8210) == R.GENERIC | R.COMMUNICATION
    assert emcy.register_bits(0x8612) == R.GENERIC | R.DEVICE_PROFILE
    assert emcy.register_bits(0x8400) == R.GENERIC | R.DEVICE_PROFILE
    assert emcy.register_bits(0x4210) == R.GENERIC | R.TEMPERATURE
    assert emcy.parse_manufacturer_field(emcy.manufacturer_field(2, 99999)) == (2, 32767)  # saturated


# ----------------------------------------------------------------------------------------- PDO
def test_pdo_mapping_entries_and_layout() -> None:
    entry = MappingEntry(0x6040, 0, 16)
    assert entry.encode() == 0x60400010 and MappingEntry.decode(0x60400010) == entry
    assert MappingEntry.decode(0x21000310) == MappingEntry(0x2100, 3, 16)
    layout = PdoLayout([(0x6040, 0, DataType.UNSIGNED16), (0x2000, 0, DataType.INTEGER32),
                        (0x6060, 0, DataType.INTEGER8)])
    assert layout.pack([0x000F, 2_500_000, 10]) == H("0f00a02526000a")
    assert layout.unpack(H("0f00a02526000a")) == [0x000F, 2_500_000, 10]
    assert layout.unpack(H("06006060dbff00")) == [6, -2_400_160, 0]
    for bad in (H("0f00a025"), H("0f00a02526000a00")):   # short and long: not processed
        with pytest.raises(CodecError):
            layout.unpack(bad)
    with pytest.raises(CodecError):
        PdoLayout([(0x2000, 0, DataType.INTEGER32)] * 3)   # 96 bits


def test_datatypes_bytes_and_ranges() -> None:
    assert datatypes.encode(DataType.INTEGER16, -2) == H("feff")
    assert datatypes.encode(DataType.UNSIGNED32, 0x00020192) == H("92010200")
    assert datatypes.encode(DataType.VISIBLE_STRING, "tdc") == b"tdc"
    assert datatypes.decode(DataType.INTEGER8, H("f6")) == -10
    assert datatypes.decode(DataType.REAL32, datatypes.encode(DataType.REAL32, 0.02)) == pytest.approx(0.02)
    for data_type, value in ((DataType.UNSIGNED8, 256), (DataType.INTEGER16, -32769), (DataType.UNSIGNED16, -1)):
        with pytest.raises(CodecError):
            datatypes.encode(data_type, value)
    with pytest.raises(CodecError):
        datatypes.decode(DataType.UNSIGNED16, H("01"))


def test_interpolation_period() -> None:
    assert interpolation_period(0.001) == (1, -3)
    assert interpolation_period(0.002) == (2, -3)
    assert interpolation_period(0.0025) == (25, -4)
    assert interpolation_period(0.0001) == (1, -4)


# -------------------------------------------------------------------------------------- CiA 402
def test_controlword_commands_are_the_standards_and_python_canopens() -> None:
    assert CONTROLWORD[Command.SHUTDOWN] == State402.CW_SHUTDOWN == 0x06
    assert CONTROLWORD[Command.SWITCH_ON] == State402.CW_SWITCH_ON == 0x07
    assert CONTROLWORD[Command.ENABLE_OPERATION] == State402.CW_OPERATION_ENABLED == 0x0F
    assert CONTROLWORD[Command.DISABLE_VOLTAGE] == State402.CW_DISABLE_VOLTAGE == 0x00
    assert CONTROLWORD[Command.QUICK_STOP] == State402.CW_QUICK_STOP == 0x02
    for command, word in CONTROLWORD.items():
        assert cia402.decode_command(word) is command
    # the x bits do not matter; bit 7 set is no command (only its rising edge is: fault reset)
    assert cia402.decode_command(0x000E) is Command.SHUTDOWN
    assert cia402.decode_command(0x0005) is Command.DISABLE_VOLTAGE
    assert cia402.decode_command(0x000B) is Command.QUICK_STOP
    assert cia402.decode_command(0x010F) is Command.ENABLE_OPERATION   # halt bit 8 is not a command bit
    assert cia402.decode_command(0x0080) is None and cia402.decode_command(0x008F) is None
    # every combination of bits 0-3 with bit 7 clear is exactly one command
    for word in range(16):
        assert sum(word & m == v for m, v in COMMANDS.values()) == 1, word


def test_statusword_patterns_are_the_standards_and_python_canopens() -> None:
    by_name = {s.value: STATUSWORD[s] for s in State}
    assert by_name == {name: (mask, value) for name, (mask, value) in State402.SW_MASK.items()}
    written = {  # the patterns of CiA 402-2 table 30, x = any
        State.NOT_READY_TO_SWITCH_ON: "xxxxxxxxx0xx0000", State.SWITCH_ON_DISABLED: "xxxxxxxxx1xx0000",
        State.READY_TO_SWITCH_ON: "xxxxxxxxx01x0001", State.SWITCHED_ON: "xxxxxxxxx01x0011",
        State.OPERATION_ENABLED: "xxxxxxxxx01x0111", State.QUICK_STOP_ACTIVE: "xxxxxxxxx00x0111",
        State.FAULT_REACTION_ACTIVE: "xxxxxxxxx0xx1111", State.FAULT: "xxxxxxxxx0xx1000",
    }
    for state, bits in written.items():
        mask = int("".join("0" if b == "x" else "1" for b in bits), 2)
        value = int(bits.replace("x", "0"), 2)
        assert STATUSWORD[state] == (mask, value), state
    for state, word in STATE_BITS.items():   # what the drive shows matches its state's pattern and no other
        assert [s for s in State if cia402.state_of(word) is s] == [state]


def test_the_drive_dictionary_has_what_cia402_cst_needs() -> None:
    od = drive_dictionary()
    for index in (0x1000, 0x1001, 0x1005, 0x1006, 0x1007, 0x1008, 0x1017, 0x1018, 0x6040, 0x6041, 0x6060, 0x6061,
                  0x6064, 0x606C, 0x6071, 0x6072, 0x6076, 0x6077, 0x60C2, 0x6502, 0x1400, 0x1600, 0x1800, 0x1A00):
        assert index in od, hex(index)
    device_type, modes = od.entry(0x1000, 0), od.entry(0x6502, 0)
    assert device_type is not None and device_type.default == 0x00020192
    assert modes is not None and modes.default == 1 << 9   # CST only


def test_the_codec_imports_nothing_above_wire() -> None:
    """Import rule: tdc_hil/wire/canopen imports none of loop, logs, study, cli; firmware_sim/cia402 only
    tdc_hil.config, wire, laws, host, errors (and firmware_sim itself)."""
    allowed_fw = ("tdc_hil.config", "tdc_hil.wire", "tdc_hil.laws", "tdc_hil.host", "tdc_hil.errors")
    for folder, check in ((ROOT / "tdc_hil" / "wire" / "canopen",
                           lambda m: not m.startswith(("tdc_hil.loop", "tdc_hil.logs", "tdc_hil.study", "tdc_hil.cli"))),
                          (ROOT / "firmware_sim" / "cia402",
                           lambda m: not m.startswith("tdc_hil") or m.startswith(allowed_fw))):
        for path in folder.glob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                    [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
                for name in names:
                    assert check(name), f"{path.name} imports {name}"
                    assert name.split(".")[0] != "can", f"{path.name} imports python-can"
