"""The EDS (electronic data sheet, CiA 306 v1.3 INI format) of an object dictionary.

Generated, never edited by hand: ``configs/tdc_hil_drive.eds`` and ``configs/tdc_hil_ft_sensor.eds``
are :func:`write_eds` of :func:`~tdc_hil.wire.canopen.od.drive_dictionary` and
:func:`~tdc_hil.wire.canopen.od.ft_sensor_dictionary` (``tdc-hil eds``; a test checks they are
current). The function knows nothing of the bench but the dictionary model. :func:`read_eds` reads
an EDS back (any vendor's: a master checks a drive's EDS against what it needs before it touches
the bus).

Sections: [FileInfo], [DeviceInfo], [DummyUsage], [Comments] (the units and scalings, which CiA 306
has no key for), [MandatoryObjects] (0x1000, 0x1001, 0x1018), [OptionalObjects] (the rest of
0x1000-0x1FFF and 0x6000-0xFFFF), [ManufacturerObjects] (0x2000-0x5FFF), then one section per
object and ``<index>sub<n>`` per entry of an ARRAY/RECORD. A node-relative default is written as
``$NODEID+0x...`` (CiA 306 4.6.3.2). No value contains ``;``, which INI readers take for a comment.
"""

from __future__ import annotations

from dataclasses import dataclass

from tdc_hil.errors import CodecError

from .datatypes import SIGNED, DataType
from .od import Entry, Object, ObjectDictionary, ObjectType

MANDATORY = (0x1000, 0x1001, 0x1018)
BAUD_RATES = (10, 20, 50, 125, 250, 500, 800, 1000)


def _hex(value: int, width: int = 4) -> str:
    return f"0x{value:0{width}X}"


def _default(entry: Entry) -> str:
    value = entry.default
    if entry.data_type is DataType.VISIBLE_STRING:
        return str(value)
    if entry.data_type is DataType.REAL32:
        return repr(float(value))
    assert isinstance(value, int)
    if entry.node_relative:
        return f"$NODEID+{_hex(value, 1)}"
    if entry.data_type in SIGNED:
        return str(value)
    return _hex(value, 1)


def _limit(entry: Entry, value: int) -> str:
    return str(value) if entry.data_type in SIGNED else _hex(value, 1)


def _clean(text: str) -> str:
    return " ".join(text.replace(";", ",").split())


def _entry_lines(section: str, entry: Entry) -> list[str]:
    lines = [f"[{section}]", f"ParameterName={_clean(entry.name)}", f"ObjectType={_hex(int(ObjectType.VAR), 1)}",
             f"DataType={_hex(int(entry.data_type))}", f"AccessType={entry.access.value}",
             f"DefaultValue={_default(entry)}", f"PDOMapping={1 if entry.pdo_mappable else 0}"]
    if entry.low is not None:
        lines.append(f"LowLimit={_limit(entry, entry.low)}")
    if entry.high is not None:
        lines.append(f"HighLimit={_limit(entry, entry.high)}")
    return lines + [""]


def _object_lines(obj: Object) -> list[str]:
    if obj.kind is ObjectType.VAR:
        return _entry_lines(f"{obj.index:04X}", obj.entries[0])
    lines = [f"[{obj.index:04X}]", f"ParameterName={_clean(obj.name)}", f"ObjectType={_hex(int(obj.kind), 1)}",
             f"SubNumber={_hex(len(obj.entries), 1)}", ""]
    for entry in obj.entries:
        lines += _entry_lines(f"{obj.index:04X}sub{entry.subindex:X}", entry)
    return lines


def _comments(od: ObjectDictionary) -> list[str]:
    """One comment line per entry with a unit or a note, after the dictionary's description."""
    text = [_clean(line) for line in od.description.strip().splitlines() if line.strip()]
    for entry in od.entries():
        notes = [n for n in (entry.unit and f"unit {entry.unit}", entry.doc) if n]
        if notes:
            text.append(_clean(f"0x{entry.index:04X}sub{entry.subindex:X} {entry.name}: " + ", ".join(notes)))
    return [f"Lines={len(text)}"] + [f"Line{i}={line}" for i, line in enumerate(text, 1)]


def write_eds(od: ObjectDictionary, file_name: str, description: str, date: str = "12-15-2026",
              time: str = "12:00PM", created_by: str = "tdc-hil") -> str:
    """The EDS text of ``od`` (CiA 306). ``date`` (MM-DD-YYYY) and ``time`` (hh:mm(AM|PM)) are fixed
    arguments so that the output is a function of the dictionary alone."""
    info = od.info
    lines = ["[FileInfo]", f"FileName={file_name}", "FileVersion=1", "FileRevision=0", "EDSVersion=4.0",
             f"Description={_clean(description)}", f"CreationTime={time}", f"CreationDate={date}",
             f"CreatedBy={created_by}", f"ModificationTime={time}", f"ModificationDate={date}",
             f"ModifiedBy={created_by}", "",
             "[DeviceInfo]", f"VendorName={info.vendor_name}", f"VendorNumber={_hex(info.vendor_number, 8)}",
             f"ProductName={_clean(info.product_name)}", f"ProductNumber={_hex(info.product_number, 8)}",
             f"RevisionNumber={_hex(info.revision_number, 8)}", f"OrderCode={info.order_code}"]
    lines += [f"BaudRate_{rate}={1 if rate in (125, 250, 500, 1000) else 0}" for rate in BAUD_RATES]
    lines += ["SimpleBootUpMaster=0", "SimpleBootUpSlave=1", "Granularity=8", "DynamicChannelsSupported=0",
              "GroupMessaging=0", f"NrOfRXPDO={info.nr_of_rx_pdo}", f"NrOfTXPDO={info.nr_of_tx_pdo}",
              "LSS_Supported=0", "", "[DummyUsage]"]
    lines += [f"Dummy000{i}=0" for i in range(1, 8)]
    lines += ["", "[Comments]"] + _comments(od) + [""]
    indices = [o.index for o in od.objects]
    groups = [
        ("MandatoryObjects", [i for i in indices if i in MANDATORY]),
        ("OptionalObjects", [i for i in indices if i not in MANDATORY and not 0x2000 <= i <= 0x5FFF]),
        ("ManufacturerObjects", [i for i in indices if 0x2000 <= i <= 0x5FFF]),
    ]
    for name, group in groups:
        lines += [f"[{name}]", f"SupportedObjects={len(group)}"]
        lines += [f"{n}={_hex(index)}" for n, index in enumerate(group, 1)]
        lines.append("")
        for index in group:
            obj = od.object(index)
            assert obj is not None
            lines += _object_lines(obj)
    return "\n".join(lines)


@dataclass(frozen=True)
class EdsEntry:
    """One (index, sub-index) of an EDS as a master checks it."""

    name: str
    data_type: int
    access: str
    default: str
    pdo_mapping: bool

    def default_value(self, node: int) -> int | None:
        """The default as an integer (``$NODEID`` resolved); None when it is not one."""
        text = self.default.strip().upper().replace("$NODEID", str(node))
        try:
            return sum(int(part, 0) for part in text.split("+")) if text else None
        except ValueError:
            return None


def read_eds(path: str) -> tuple[dict[str, str], dict[tuple[int, int], EdsEntry]]:
    """The [DeviceInfo] keys and every entry of an EDS file (CiA 306: a VAR's section is ``IIII``, an
    ARRAY/RECORD's entries ``IIIIsubS``); :class:`~tdc_hil.errors.CodecError` for a file that is not one."""
    import configparser

    parser = configparser.ConfigParser(interpolation=None, strict=False, comment_prefixes=(";",),
                                       inline_comment_prefixes=None)
    parser.optionxform = str  # type: ignore[assignment, method-assign]
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            parser.read_file(f)
    except configparser.Error as exc:
        raise CodecError(f"{path}: not an EDS file: {str(exc).splitlines()[0]}") from exc
    entries: dict[tuple[int, int], EdsEntry] = {}
    for section in parser.sections():
        name = section.upper()
        index_text, _, sub_text = name.partition("SUB")
        if len(index_text) != 4:
            continue
        try:
            index, sub = int(index_text, 16), int(sub_text, 16) if sub_text else 0
        except ValueError:
            continue
        values = parser[section]
        if "DataType" not in values:          # an ARRAY/RECORD's own section
            continue
        try:
            data_type = int(values["DataType"], 0)
        except ValueError as exc:
            raise CodecError(f"{path}: [{section}] DataType {values['DataType']!r} is not a number") from exc
        entries[(index, sub)] = EdsEntry(values.get("ParameterName", ""), data_type,
                                         values.get("AccessType", "").strip().lower(),
                                         values.get("DefaultValue", ""), values.get("PDOMapping", "0").strip() == "1")
    if not entries:
        raise CodecError(f"{path}: not an EDS file (no object sections)")
    info = dict(parser["DeviceInfo"]) if parser.has_section("DeviceInfo") else {}
    return info, entries


DRIVE_EDS = "tdc_hil_drive.eds"
FT_SENSOR_EDS = "tdc_hil_ft_sensor.eds"


def shipped_files() -> dict[str, str]:
    """The EDS files shipped in ``configs/`` (for the default drive configuration), by file name."""
    from .od import drive_dictionary, ft_sensor_dictionary

    return {
        DRIVE_EDS: write_eds(drive_dictionary(), DRIVE_EDS, "tdc-hil simulated servo drive, CiA 402 cyclic "
                             "synchronous torque (one node per axis)"),
        FT_SENSOR_EDS: write_eds(ft_sensor_dictionary(), FT_SENSOR_EDS, "tdc-hil simulated 6-axis force/torque "
                                 "sensor (forces and moments in TPDO1 and TPDO2 on the SYNC)"),
    }


def main(argv: list[str] | None = None) -> int:
    """``python -m tdc_hil.wire.canopen.eds [DIR]``: write the shipped EDS files into DIR (configs/)."""
    import sys
    from pathlib import Path

    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else "configs")
    if not out.is_dir():
        print(f"eds: {out} is not a directory", file=sys.stderr)
        return 2
    for name, text in shipped_files().items():
        (out / name).write_text(text)
        print(out / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
