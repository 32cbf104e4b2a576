"""The controller as CiA 402 master (tdc_hil/loop/cia402) against our drive, in one process.

The SDO client against our SDO server, the TPDO-to-SYNC matching, the configuration in its order,
the section 4 comparison equal to the tdc profile's to the bit (one and two axes), the standard
torque objects' quantisation, bad drives refused before anything is enabled, the fault reactions
(quick stop, then disable voltage; one line; the log finished), and the bus load of the frame set.
Lockstep runs in-process use a FakeClock: time stands still, so a loaded machine cannot trip the
drive's wall-clock watchdog, and every run is deterministic.
"""

from __future__ import annotations

import dataclasses
import json
import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import EXPERIMENTS, S4, assert_one_line_error, cli, cli_json

import tdc_hil.loop.bench as bench
from firmware_sim.cia402.dictionary import LiveDictionary
from firmware_sim.cia402.sdo_server import SdoServer
from tdc_hil.config.files import load_experiment
from tdc_hil.errors import DriveConfigError
from tdc_hil.logs.reader import read_log
from tdc_hil.loop.bench import run_one
from tdc_hil.loop.cia402 import objects
from tdc_hil.loop.cia402.replies import Cia402Tracker, Layout
from tdc_hil.loop.clock import FakeClock
from tdc_hil.loop.session import run_experiment
from tdc_hil.wire import busload
from tdc_hil.wire.canopen import sdo
from tdc_hil.wire.canopen.datatypes import DataType
from tdc_hil.wire.canopen.od import Access, Object, ObjectDictionary, drive_dictionary, var
from tdc_hil.wire.canopen.sdo_client import ClientTransfer, SdoAborted
from tdc_hil.wire.ports import parse_bus_spec

EMBEDDED = parse_bus_spec(None)
# The embedded drive's watchdog runs on the wall clock even in lockstep (at least 0.5 s); this shared
# host has stalled a process for 0.7 s, which trips it. Runs through the CLI (on the real clock) widen
# it to 5 s: nothing else of a lockstep run depends on it, and its trips have their own tests.
PATIENT = ["--set", "drive.watchdog_periods=5000"]
COOPERATION = EXPERIMENTS / "paper_fig10_cooperation.yaml"
Frames = list[tuple[int, bytes, bool]]


# ------------------------------------------------------------------------------------ SDO client
def _serve(server: SdoServer, transfer: ClientTransfer) -> list[bytes]:
    """Run a transfer against a server with no bus in between; the requests it sent."""
    sent = [transfer.first()]
    while True:
        answer = server.handle(sent[-1])
        assert answer is not None
        nxt = transfer.response(answer)
        if nxt is None:
            return sent
        sent.append(nxt)


def _server(extra: Object | None = None) -> SdoServer:
    od = drive_dictionary()
    if extra is not None:
        od = ObjectDictionary(od.info, (*od.objects, extra), od.description)
    return SdoServer(LiveDictionary(od, 1))


def test_sdo_client_expedited_and_segmented_both_ways_against_our_server() -> None:
    server = _server(var(0x2FFF, "A long writable string", DataType.VISIBLE_STRING, Access.RW, ""))
    up = ClientTransfer(0x6502, 0)
    assert len(_serve(server, up)) == 1 and struct.unpack("<I", up.value)[0] == 1 << 9   # expedited
    name = ClientTransfer(0x1008, 0)
    assert len(_serve(server, name)) > 3 and name.value == b"tdc-hil CiA 402 servo drive (simulated)"  # segmented
    down = ClientTransfer(0x1017, 0, struct.pack("<H", 250))
    assert len(_serve(server, down)) == 1 and server.od.get(0x1017) == 250
    text = b"fifteen bytes!!" * 2
    long = ClientTransfer(0x2FFF, 0, text)
    requests = _serve(server, long)
    assert len(requests) == 1 + 5 and server.od.get(0x2FFF) == text.decode()        # 30 bytes: 5 segments
    assert [r[0] >> 4 & 1 for r in requests[1:]] == [0, 1, 0, 1, 0] and requests[-1][0] & 1  # toggle, last


def test_sdo_client_aborts_the_servers_and_its_own() -> None:
    server = _server()
    with pytest.raises(SdoAborted) as caught:
        _serve(server, ClientTransfer(0x1234, 0))
    assert caught.value.code == 0x06020000 and caught.value.frame is None
    assert "0x1234:00: SDO abort 0x06020000 (object does not exist) by the server" in str(caught.value)
    with pytest.raises(SdoAborted) as caught:
        _serve(server, ClientTransfer(0x6041, 0, b"\x01\x00"))                       # read-only
    assert caught.value.code == 0x06010002
    # a segment with the wrong toggle: the client aborts and says so to the server
    t = ClientTransfer(0x1008, 0)
    t.response(server.handle(t.first()) or b"")
    wrong = sdo.encode_response(sdo.UploadSegment(1, b"x", False))
    with pytest.raises(SdoAborted) as caught:
        t.response(wrong)
    assert caught.value.code == 0x05030000 and caught.value.frame is not None
    assert sdo.decode_request(caught.value.frame) == sdo.Abort(0x1008, 0, 0x05030000)
    # an answer for another entry is not this transfer's
    t = ClientTransfer(0x6041, 0)
    t.first()
    with pytest.raises(SdoAborted, match="response for 0x6064:00"):
        t.response(sdo.encode_response(sdo.UploadResponse(0x6064, 0, b"\0\0\0\0", 4)))


def test_our_sdo_client_against_python_canopens_sdo_server() -> None:
    """The master's SDO client (over a Link on python-can's virtual bus) against an implementation we
    did not write: python canopen's LocalNode serving our EDS (with one long writable string added)."""
    import canopen
    from canopen.objectdictionary import ODVariable, datatypes

    from tdc_hil.loop.cia402.sdo import SdoClient
    from tdc_hil.loop.clock import PerfClock
    from tdc_hil.loop.link import Link
    from tdc_hil.wire.ports import open_bus

    channel = f"cia402-sdo-client-{id(object())}"
    od = canopen.import_od(str(EXPERIMENTS.parent / "tdc_hil_drive.eds"), 5)
    text = ODVariable("A long writable string", 0x2FFF)
    text.data_type, text.access_type, text.default = datatypes.VISIBLE_STRING, "rw", ""
    od.add_object(text)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    local = canopen.LocalNode(5, od)
    network.add_node(local)
    port = open_bus(parse_bus_spec(f"virtual:{channel}"))
    client = SdoClient(Link(port, PerfClock()), 5, 2.0, lambda fid, data: False)
    try:
        assert client.read(0x1000, 0, DataType.UNSIGNED32) == 0x00020192
        assert client.read(0x6502, 0, DataType.UNSIGNED32) == 1 << 9
        assert client.upload(0x1008, 0) == b"tdc-hil CiA 402 servo drive (simulated)"     # segmented upload
        client.write(0x1017, 0, DataType.UNSIGNED16, 250)                                  # expedited download
        assert local.sdo[0x1017].raw == 250
        client.download(0x2FFF, 0, b"segmented, 32 bytes of it: done.")                   # segmented download
        assert local.sdo[0x2FFF].raw == "segmented, 32 bytes of it: done."
        with pytest.raises(SdoAborted) as caught:
            client.read(0x1234, 0, DataType.UNSIGNED32)
        assert caught.value.code == 0x06020000 and caught.value.frame is None
    finally:
        port.close()
        network.disconnect()


def test_sync_frames_and_emcy_words() -> None:
    from tdc_hil.errors import CodecError
    from tdc_hil.wire.canopen import emcy, sync

    assert [sync.counter(n, 240) for n in (1, 2, 240, 241, 482)] == [1, 2, 240, 1, 2]
    assert sync.counter(7, 0) is None and sync.encode(None) == (0x080, b"") and sync.encode(5) == (0x080, b"\x05")
    assert sync.decode(b"") is None and sync.decode(b"\xf0") == 240
    for bad in (lambda: sync.counter(1, 1), lambda: sync.encode(0), lambda: sync.encode(241), lambda: sync.decode(b"ab")):
        with pytest.raises(CodecError):
            bad()
    assert emcy.describe(0x8612) == "reference limit (software position limit)" and emcy.describe(0x2310) == "current"
    assert emcy.describe(0xFF42) == "device specific" and emcy.describe(0x0000) == "error reset or no error"


# ------------------------------------------------------------------------------- TPDO matching
def _tracker() -> Cia402Tracker:
    t = Cia402Tracker([1], 16, FakeClock(), True, 0.001, 0.3, 10)
    mapped = {0x181: (objects.STATUSWORD, objects.POSITION_ACTUAL), 0x281: (objects.VELOCITY_ACTUAL,
              objects.TORQUE_ACTUAL_HR), 0x190: objects.FORCES, 0x290: objects.MOMENTS}
    t.configure(Layout(objects.HIGH_RESOLUTION, [1e-3], mapped))
    return t


def _set(t: Cia402Tracker, counts: int) -> list[bool]:
    frames = [(0x181, struct.pack("<Hi", 0x1637, counts)), (0x281, struct.pack("<ii", 0, 0)),
              (0x190, struct.pack("<hhh", 0, 50, 0)), (0x290, struct.pack("<hhh", 0, 0, 0))]
    return [t.take(fid, data) for fid, data in frames]


def test_tpdos_are_matched_to_their_sync_late_ones_are_never_applied() -> None:
    t = _tracker()
    t.expect(1)
    assert _set(t, 1000) == [False, False, False, True] and t.reply.positions == [1.0] and t.reply.force == (0.0, 1.0, 0.0)
    t.close()
    t.expect(2)                                         # the drive is late: nothing for SYNC 2 in time
    t.close()
    t.expect(3)
    _set(t, 2000)                                       # SYNC 2's set arrives now: late, not applied
    assert t.reply.positions is None and t.frames()["late_replies"] == 1 and t.incomplete_in_row == 1
    assert _set(t, 3000)[-1] and t.reply.positions == [3.0]     # SYNC 3's own set
    t.close()
    t.expect(4)
    frames = [(0x181, struct.pack("<Hi", 0x1637, 4000)), (0x190, bytes(6)), (0x290, bytes(6))]
    assert [t.take(*f) for f in frames] == [False] * 3  # node 1's TPDO2 is not in time
    t.close()
    t.expect(5)
    t.take(0x281, struct.pack("<ii", 0, 0))             # there it is: it continues SYNC 4's set: late
    assert t.frames()["late_replies"] == 2
    assert _set(t, 5000)[-1] and t.reply.positions == [5.0]
    assert not _set(t, 5000)[-1] and t.frames()["duplicate_replies"] == 4          # extra copies
    # a node whose whole set never came stays one behind: it fails safe as a node that stopped answering
    t.close()
    t.expect(6)
    t.take(0x181, struct.pack("<Hi", 0x1637, 6000))
    t.take(0x281, struct.pack("<ii", 0, 0))             # the sensor's set of SYNC 6 is lost on the way
    t.close()
    for sync in range(7, 7 + 10):
        t.expect(sync)
        _set(t, sync * 1000)
        t.close()
        assert t.reply.force is None                    # each sensor set is taken for the SYNC before
    assert "node 16 TPDO1 (0x190), node 16 TPDO2 (0x290) missing (late or not sent) 11 SYNCs" in (t.fault() or "")
    # malformed, other nodes, a second SYNC producer: counted only
    for fid, data in ((0x181, b"\0" * 5), (0x290, b"\0" * 8), (0x185, bytes(6)), (0x080, b""), (0x080, b"\x07")):
        assert not t.take(fid, data)
    f = t.frames()
    assert (f["bad_pdos"], f["foreign_frames"], f["foreign_syncs"]) == (2, 1, 2)


# ---------------------------------------------------------------------- the comparison, to the bit
class Rows:
    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def tick(self, row: tuple[float, ...]) -> None:
        self.rows.append(row)


@pytest.fixture()
def wire(monkeypatch: pytest.MonkeyPatch) -> Frames:
    """Every frame of the next in-process runs, both ways, as the controller's port saw them."""
    frames: Frames = []
    original = bench.make_profile

    def make(exp: Any, link: Any, mode: Any) -> Any:
        link.port.listeners.append(lambda ts, fid, data, tx: frames.append((fid, bytes(data), tx)))
        return original(exp, link, mode)

    monkeypatch.setattr(bench, "make_profile", make)
    return frames


def run_rows(path: Path, law: str, profile: str, *overrides: str) -> tuple[Any, np.ndarray, tuple[str, ...]]:
    exp = load_experiment(str(path), [f"drive.profile={profile}", *overrides], (law,))
    sink = Rows()
    result, node = run_one(exp, law, EMBEDDED, "lockstep", sink_factory=lambda fields, pid: sink,  # type: ignore[arg-type]
                           clock=FakeClock())
    return result, np.array(sink.rows), node.fields


def test_section4_comparison_in_lockstep_equals_the_tdc_profile_to_the_bit() -> None:
    """The chapter's section 4 comparison, as `make run` runs it but with --profile cia402, against the
    tdc profile's runs of the same laws (in-process: the code below the command line): the same errors."""
    runs = cli_json("run", "-c", "pid,afc,tdcivf", "--no-log", "--profile", "cia402", *PATIENT)["runs"]
    want = {"pid": 0.032787, "afc": 0.018041, "tdcivf": 0.004193}          # README, `make run`
    for cia in runs:
        law = cia["controller"]
        tdc = run_rows(S4, law, "tdc")[0]
        assert cia["ticks"] == tdc.ticks == 6000, law
        assert (cia["max_abs_error_rad"], cia["mean_abs_error_rad"], cia["rms_error_rad"]) == \
            (tdc.tracking.max, tdc.tracking.mean, tdc.tracking.rms), law
        assert round(tdc.tracking.max, 6) == want[law]
        assert "fault" not in cia and cia["timing"]["lost_replies"] == 0
        assert set(cia["frames"]) >= {"late_replies", "replies", "bad_pdos", "foreign_syncs"}


def test_every_tick_equals_the_tdc_profiles_one_and_two_axes() -> None:
    """Positions (same encoder counts), interaction (same F/T readings), torques; the logged seq one apart."""
    for path, law, duration in ((S4, "tdcivf", 1.0), (COOPERATION, "cartesian_tdcivf", 5.5)):   # into the push
        ref, tdc, fields = run_rows(path, law, "tdc", f"experiment.duration={duration}")
        got, cia, _ = run_rows(path, law, "cia402", f"experiment.duration={duration}")
        assert ref.fault is None and got.fault is None and ref.ticks == got.ticks == int(duration * 1000)
        seq = fields.index("seq")
        skip = {fields.index("rtt"), fields.index("lateness"), seq}
        same = [i for i in range(len(fields)) if i not in skip]
        assert np.array_equal(tdc[:, same], cia[:, same]), law      # every logged value, bit for bit
        assert cia[0, seq] == 2.0                                   # SYNC 1 was the bring-up's
        # the tdc master introduces itself with one command before enabling (protocol v3): one on
        assert np.array_equal(tdc[:, seq], cia[:, seq] + 1.0), law


def test_standard_torque_objects_quantise_the_command_to_10_mNm(wire: Frames) -> None:
    """CiA 402's own 0x6071 counts per mille of the rated torque (10 Nm): 0.01 Nm, where 0x2000 counts
    1e-5 Nm. Through it the law's torque reaches the drive rounded to 10 mNm: the errors are no longer
    the tdc profile's to the bit, and the difference is that rounding."""
    ref, tdc_rows, fields = run_rows(S4, "pid", "cia402", "experiment.duration=2")
    wire.clear()
    got, rows, _ = run_rows(S4, "pid", "cia402", "experiment.duration=2", "drive.cia402_torque=standard")
    assert got.fault is None and got.ticks == 2000
    torque = rows[:, fields.index("torque")]
    rpdo = [struct.unpack("<Hh", d) for fid, d, tx in wire if tx and fid == 0x201]
    sent = [raw * 0.01 for cw, raw in rpdo[1:len(torque) + 1]]                 # after the bring-up's zero
    assert np.allclose(sent, np.round(torque / 0.01) * 0.01, atol=1e-12)
    assert max(abs(np.array(sent) - torque)) <= 0.005 + 1e-12
    assert got.tracking.mean != ref.tracking.mean and got.tracking.rms != ref.tracking.rms   # not to the bit,
    for a, b in ((got.tracking.mean, ref.tracking.mean), (got.tracking.rms, ref.tracking.rms),
                 (got.tracking.max, ref.tracking.max)):
        assert abs(a - b) < 1e-4 * b                                            # but a rounding away


def test_without_the_ft_sensor_node_the_motion_task_is_the_same(wire: Frames) -> None:
    """drive.ft_sensor.enabled: false (a bus with no such sensor): its node is neither configured nor
    awaited; the motion task does not use the force, so the run is the same, on fewer frames."""
    ref, rows, fields = run_rows(S4, "tdcivf", "cia402", "experiment.duration=1")
    wire.clear()
    got, rows2, _ = run_rows(S4, "tdcivf", "cia402", "experiment.duration=1", "drive.ft_sensor.enabled=false")
    assert got.fault is None and got.tracking == ref.tracking
    theta = fields.index("theta")
    assert np.array_equal(rows[:, theta], rows2[:, theta])
    assert not [1 for fid, d, tx in wire if fid in (0x610, 0x590, 0x190, 0x290)]   # no SDO, no TPDOs of node 16
    assert got.bus_load.measured_pct < ref.bus_load.measured_pct - 15


# ----------------------------------------------------------------------------------- the bring-up
def _sdo_downloads(frames: Frames, node: int = 1) -> list[tuple[int, int, bytes]]:
    """(index, sub-index, first data bytes) of every SDO download the controller started to ``node``."""
    out = []
    for fid, data, tx in frames:
        if tx and fid == 0x600 + node and data[0] >> 5 == 1:
            request = sdo.decode_request(data)
            assert isinstance(request, sdo.InitiateDownload)
            out.append((request.index, request.subindex, request.data))
    return out


def test_configuration_order_and_pdo_mapping_in_pdomap_save_order(wire: Frames) -> None:
    result, _, _ = run_rows(S4, "pid", "cia402", "experiment.duration=0.05")
    assert result.fault is None
    writes = [(i, s) for i, s, _ in _sdo_downloads(wire)]
    first = [w for w in writes if w[0] < 0x1400 or w[0] >= 0x2000]
    assert first[:9] == [(0x1017, 0), (0x1006, 0), (0x1019, 0), (0x1006, 0), (0x60C2, 1), (0x60C2, 2), (0x6072, 0),
                         (0x6007, 0), (0x2003, 0)]
    assert first[9] == (0x6060, 0)
    rpdo1 = [w for w in writes if w[0] in (0x1400, 0x1600)]
    assert rpdo1 == [(0x1400, 1), (0x1400, 2), (0x1600, 0), (0x1600, 1), (0x1600, 2), (0x1600, 0), (0x1400, 1)]
    data = {(i, s): d for i, s, d in _sdo_downloads(wire)}
    assert struct.unpack("<I", data[(0x1A00, 1)])[0] == 0x60410010 and struct.unpack("<I", data[(0x1A00, 2)])[0] == \
        0x60640020
    assert struct.unpack("<I", data[(0x1401, 1)])[0] == 0x80000301 and (0x1601, 0) not in data   # RPDO2 off
    # then the power state machine by SDO: shutdown, switch on, enable operation; then RPDO1 and SYNC
    controlwords = [struct.unpack("<H", d)[0] for i, s, d in _sdo_downloads(wire) if i == 0x6040]
    assert controlwords == [0x0006, 0x0007, 0x000F]
    ids = [fid for fid, d, tx in wire if tx]
    assert ids.index(0x201) > max(i for i, fid in enumerate(ids) if fid == 0x601)     # no RPDO before it is enabled
    nmt = [d for fid, d, tx in wire if tx and fid == 0x000]
    assert nmt[:3] == [b"\x80\x01", b"\x80\x10", b"\x01\x01"] and nmt[-2:] == [b"\x80\x01", b"\x80\x10"]


# --------------------------------------------------------------------------------- bad drives
def _with_axis_dictionary(monkeypatch: pytest.MonkeyPatch, change: Callable[[ObjectDictionary], ObjectDictionary]) -> None:
    import firmware_sim.cia402.axis as axis

    original = axis.drive_dictionary
    monkeypatch.setattr(axis, "drive_dictionary", lambda params: change(original(params)))


def _replace_object(od: ObjectDictionary, index: int, make: Callable[[Object], Object | None]) -> ObjectDictionary:
    objs = []
    for obj in od.objects:
        new = make(obj) if obj.index == index else obj
        if new is not None:
            objs.append(new)
    return ObjectDictionary(od.info, tuple(objs), od.description)


def _entry(obj: Object, sub: int, **changes: Any) -> Object:
    entries = tuple(dataclasses.replace(e, **changes) if e.subindex == sub else e for e in obj.entries)
    return dataclasses.replace(obj, entries=entries)


BAD_DRIVES: dict[str, tuple[Callable[[ObjectDictionary], ObjectDictionary], str]] = {
    "no mode 10": (lambda od: _replace_object(od, 0x6502, lambda o: _entry(o, 0, default=0x1)),
                   r"drive node 1: 0x6502:00 \(supported drive modes\) = 0x00000001 has no cyclic synchronous torque"),
    "no encoder resolution": (lambda od: _replace_object(od, 0x608F, lambda o: None),
                              r"drive node 1: reading 0x608F:01 \(.*\): SDO abort 0x06020000 \(object does not exist\)"),
    "max torque limited": (lambda od: _replace_object(od, 0x6072, lambda o: _entry(o, 0, high=5000)),
                           r"drive node 1: writing 0x6072:00 \(max torque\) = 30000: SDO abort 0x06090031 "
                           r"\(value too high\)"),
}


@pytest.mark.parametrize("case", list(BAD_DRIVES))
def test_a_drive_that_cannot_run_the_profile_is_refused_before_anything_is_enabled(
        case: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    change, message = BAD_DRIVES[case]
    _with_axis_dictionary(monkeypatch, change)
    exp = load_experiment(str(S4), ["drive.profile=cia402", "experiment.duration=0.1"], ("pid",))
    with pytest.raises(DriveConfigError) as caught:
        run_experiment(exp, ("pid",), EMBEDDED, "lockstep", out_dir=str(tmp_path))
    text = str(caught.value)
    assert re.search(message, text) and text.endswith("nothing was enabled") and "\n" not in text, text
    (log,) = tmp_path.glob("*.mcap")
    data = read_log(str(log))
    assert data.metadata["fault"]["cause"] == "refused"
    tx = [(f["id"], f["data"]) for f in data.frames if f["direction"] == "tx"]
    assert not [d for fid, d in tx if fid == 0x201] and not [d for fid, d in tx if fid == 0x080]   # no RPDO, no SYNC
    assert not [d for fid, d in tx if fid == 0x601 and d[0] >> 5 == 1 and d[1:3] == b"\x40\x60"]  # no controlword
    assert b"\x01\x01" not in [d for fid, d in tx if fid == 0x000]                                  # no NMT start


def _eds(tmp_path: Path, name: str, edit: Callable[[str], str]) -> str:
    text = (EXPERIMENTS.parent / "tdc_hil_drive.eds").read_text()
    out = tmp_path / name
    out.write_text(edit(text))
    return str(out)


def _section(text: str, section: str, key: str, value: str) -> str:
    head = f"[{section}]\n"
    start = text.index(head)
    end = text.index("\n\n", start)
    lines = [f"{key}={value}" if ln.startswith(f"{key}=") else ln for ln in text[start:end].split("\n")]
    return text[:start] + "\n".join(lines) + text[end:]


def test_an_eds_that_does_not_offer_what_the_profile_needs_is_refused_before_the_bus(tmp_path: Path) -> None:
    ok = run_rows(S4, "pid", "cia402", "experiment.duration=0.05", "drive.eds=configs/tdc_hil_drive.eds")[0]
    assert ok.fault is None and ok.ticks == 50                               # the shipped EDS passes
    cases = {
        "no_mode10.eds": (lambda t: _section(t, "6502", "DefaultValue", "0x1"),
                          r"drive node 1: 0x6502:00 \(supported drive modes\): DefaultValue 0x00000001 has no cyclic "
                          r"synchronous torque"),
        "no_max_torque.eds": (lambda t: t.replace("[6072]", "[6F72]"),
                              r"drive node 1: 0x6072:00 \(max torque\): not in the EDS"),
        "read_only.eds": (lambda t: _section(t, "60C2sub1", "AccessType", "ro"),
                          r"0x60C2:01 \(interpolation time period value\): access 'ro' in the EDS cannot be written"),
        "not_mappable.eds": (lambda t: _section(t, "6064", "PDOMapping", "0"),
                             r"0x6064:00 \(position actual value\): not PDO-mappable in the EDS"),
    }
    for name, (edit, message) in cases.items():
        path = _eds(tmp_path, name, edit)
        out = tmp_path / name.replace(".eds", "")
        exp = load_experiment(str(S4), ["drive.profile=cia402", f"drive.eds={path}"], ("pid",))
        logged = name == "no_mode10.eds"
        with pytest.raises(DriveConfigError) as caught:
            run_experiment(exp, ("pid",), EMBEDDED, "lockstep", out_dir=str(out), log=logged)
        text = str(caught.value)
        assert re.search(message, text) and text.startswith(f"{path}: ") and text.endswith("nothing was enabled"), text
        if logged:
            (log,) = out.glob("*.mcap")
            assert not [f for f in read_log(str(log)).frames if f["direction"] == "tx"]   # not one frame sent
    proc = cli("run", "-c", "pid", "--profile", "cia402", "--no-log", "--set", f"drive.eds={tmp_path / 'read_only.eds'}")
    assert "0x60C2:01" in assert_one_line_error(proc)                               # one line, exit 2


# --------------------------------------------------------------------------------- faults
FAULTS = {
    "emcy": (["drive.faults.emcy_at=300"],
             r"drive node 1 EMCY 0x4310 \(drive temperature\), error register 0x09"),
    "statusword": (["drive.faults.fault_at=300", "drive.faults.mute=[emcy]"],
                   r"drive node 1 faulted: statusword 0x0228 \(FAULT\)"),
    "heartbeat": (["drive.faults.mute=[heartbeat]", "drive.faults.mute_after=150"],
                  r"drive node 1 lost: no heartbeat for 0\.30\d s of simulated time \(consumer timeout 0\.3 s"),
    "tpdos": (["drive.faults.mute=[tpdo2]", "drive.faults.mute_after=200"],
              r"drive node 1 lost: node 1 TPDO2 \(0x281\) missing \(late or not sent\) 10 SYNCs in a row"),
}


@pytest.mark.parametrize("case", list(FAULTS))
def test_faults_quick_stop_then_disable_voltage_one_line_log_finished(case: str, tmp_path: Path) -> None:
    overrides, message = FAULTS[case]
    args = [a for o in overrides for a in ("--set", o)]
    proc = cli("run", "-c", "pid", "--profile", "cia402", "--out", str(tmp_path), "--set", "experiment.duration=1",
               *args, *PATIENT)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("tdc-hil: fault")]
    assert len(lines) == 1 and re.search(message, lines[0]), proc.stderr
    assert "Traceback" not in proc.stderr
    (log,) = tmp_path.glob("*.mcap")
    info = cli_json("info", str(log))
    data = read_log(str(log))
    summary = json.loads(data.metadata["summary"]["result"])
    assert info["ticks"] == summary["ticks"] == data.ticks.shape[0] and 100 < summary["ticks"] < 1000
    assert info["complete"] and info["fault"]["cause"] == "bench"
    assert data.metadata["fault"]["cause"] == "bench" and re.search(message, data.metadata["fault"]["message"])
    tx = [(f["id"], f["data"]) for f in data.frames if f["direction"] == "tx"]
    rpdo = [struct.unpack("<Hi", d) for fid, d in tx if fid == 0x201]
    assert rpdo[-2:] == [(0x0002, 0), (0x0000, 0)]                  # quick stop, then disable voltage, zero torque
    assert all(cw == 0x000F for cw, _ in rpdo[:-2])
    assert tx[-2:] == [(0x000, b"\x80\x01"), (0x000, b"\x80\x10")]  # then NMT enter pre-operational


# --------------------------------------------------------------------------------- bus load
def test_bus_load_of_the_cia402_frame_set_one_and_two_axes(wire: Frames) -> None:
    """SYNC (1 byte: its counter), per axis RPDO1 (6 bytes) + TPDO1 (6) + TPDO2 (8), the sensor's two
    TPDOs (6 + 6), the heartbeats (one byte per node every 100 ms); lockstep: simulated time."""
    loads = {}
    for path, law, axes in ((S4, "pid", 1), (COOPERATION, "cartesian_tdcivf", 2)):
        ref, _, _ = run_rows(path, law, "tdc", "experiment.duration=1")
        wire.clear()
        result, _, _ = run_rows(path, law, "cia402", "experiment.duration=1")
        load = result.bus_load
        assert load.basis == "simulated" and load.measured_pct == load.nominal_pct
        per_tick = {0x080: 1, **{0x200 + n: 6 for n in range(1, axes + 1)}, **{0x180 + n: 6 for n in range(1, axes + 1)},
                    **{0x280 + n: 8 for n in range(1, axes + 1)}, 0x190: 6, 0x290: 6}
        assert len(per_tick) == 3 + 3 * axes
        # the run's frames: exactly that set each tick, plus heartbeats
        run = [(fid, d) for fid, d, tx in wire if fid in per_tick][-1000 * len(per_tick):]
        assert sorted({fid: len(d) for fid, d in run}.items()) == sorted(per_tick.items())
        frames = 1000 * len(per_tick) + 10 * (axes + 1)
        assert load.frames == frames
        bits = load.bits / 1000
        low = sum(busload.frame_bits(fid, bytes(n), mode="no_stuffing") for fid, n in per_tick.items())
        high = sum(busload.frame_bits(fid, bytes(n), mode="worstcase") for fid, n in per_tick.items())
        assert low < bits < high + (axes + 1) * 65 / 100
        assert load.measured_pct > ref.bus_load.measured_pct
        loads[axes] = load.measured_pct
    assert 55 < loads[1] < 62 and 88 < loads[2] < 95, loads     # README: 58.9 % and 91.3 % at 1 kHz
