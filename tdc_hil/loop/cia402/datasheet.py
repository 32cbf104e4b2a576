"""The drive's EDS (``drive.eds``) checked against what the profile needs, before the bus is touched.

Every object the profile reads must be there with the data type it expects; every object it writes
must be writable (rw or wo); what it maps must be PDO-mappable; 0x6502's default must offer mode 10.
Which torque objects count is decided as on the bus: a tdc-hil drive (the EDS's [DeviceInfo] vendor 0,
product 0x402) the high-resolution 0x2000/0x2001, any other CiA 402's 0x6071/0x6077. A mismatch is a
:class:`~tdc_hil.errors.DriveConfigError` naming the file, the nodes and the object: nothing was sent.
The nodes themselves are checked again when the profile reads them (:mod:`.bringup`): an EDS says
what a product offers, not what the node on the bus is.
"""

from __future__ import annotations

from tdc_hil.errors import CodecError, DriveConfigError
from tdc_hil.loop.cia402 import objects as o
from tdc_hil.loop.cia402.objects import Obj
from tdc_hil.wire.canopen.eds import read_eds

READ = (*o.AXIS_REQUIRED, o.RATED_TORQUE)
WRITTEN = (o.HEARTBEAT_TIME, o.INTERPOLATION_VALUE, o.INTERPOLATION_INDEX, o.MAX_TORQUE, o.MODES, o.CONTROLWORD)
RPDO_MAPPED = (o.CONTROLWORD,)
TPDO_MAPPED = (o.STATUSWORD, o.POSITION_ACTUAL, o.VELOCITY_ACTUAL)


def _pdo_records() -> list[Obj]:
    """The communication and mapping entries of RPDO1, TPDO1, TPDO2 the profile writes."""
    out = []
    for com, mapping, kind in ((0x1400, 0x1600, "RPDO1"), (0x1800, 0x1A00, "TPDO1"), (0x1801, 0x1A01, "TPDO2")):
        out += [Obj(com, 1, f"{kind} COB-ID", o.U32), Obj(com, 2, f"{kind} transmission type", o.U8),
                Obj(mapping, 0, f"{kind} number of mapped objects", o.U8),
                Obj(mapping, 1, f"{kind} mapped object 1", o.U32), Obj(mapping, 2, f"{kind} mapped object 2", o.U32)]
    return out


def check_eds(path: str, nodes: list[int], standard: bool) -> None:
    """Refuse an EDS that does not offer what the profile needs (see the module)."""
    who = f"drive node {nodes[0]}" if len(nodes) == 1 else f"drive nodes {nodes[0]}-{nodes[-1]}"

    def refuse(obj: Obj, problem: str) -> DriveConfigError:
        return DriveConfigError(f"{path}: {who}: {obj}: {problem}; nothing was enabled")

    try:
        info, entries = read_eds(path)
    except OSError as exc:
        raise DriveConfigError(f"drive.eds {path}: cannot read: {exc.strerror}") from exc
    except CodecError as exc:
        raise DriveConfigError(f"drive.eds {exc}") from exc
    try:
        vendor, product = int(info.get("VendorNumber", "-1"), 0), int(info.get("ProductNumber", "-1"), 0)
    except ValueError:
        vendor = product = -1
    torque = o.HIGH_RESOLUTION if o.is_tdc_hil_drive(vendor, product) and not standard else o.standard_torque(1)
    need: dict[Obj, set[str]] = {}
    for obj in READ + (torque.actual, torque.target):
        need.setdefault(obj, set()).add("read")
    for obj in WRITTEN + (torque.target,) + tuple(_pdo_records()):
        need.setdefault(obj, set()).add("write")
    for obj in RPDO_MAPPED + (torque.target,):
        need.setdefault(obj, set()).add("rpdo")
    for obj in TPDO_MAPPED + (torque.actual,):
        need.setdefault(obj, set()).add("tpdo")
    for obj, uses in need.items():
        entry = entries.get((obj.index, obj.subindex))
        if entry is None:
            raise refuse(obj, "not in the EDS")
        if entry.data_type != int(obj.data_type):
            raise refuse(obj, f"data type 0x{entry.data_type:04X} in the EDS, the profile needs "
                              f"0x{int(obj.data_type):04X} ({obj.data_type.name})")
        readable, writable = entry.access in ("ro", "rw", "rwr", "rww", "const"), entry.access in ("rw", "wo", "rwr",
                                                                                                      "rww")
        if uses & {"read", "tpdo"} and not readable:
            raise refuse(obj, f"access {entry.access!r} in the EDS cannot be read")
        if uses & {"write", "rpdo"} and not writable:
            raise refuse(obj, f"access {entry.access!r} in the EDS cannot be written")
        if uses & {"rpdo", "tpdo"} and not entry.pdo_mapping:
            raise refuse(obj, "not PDO-mappable in the EDS (PDOMapping=0)")
    modes = entries[(o.SUPPORTED_MODES.index, 0)].default_value(nodes[0])
    if modes is not None and not modes & o.CST_BIT:
        raise refuse(o.SUPPORTED_MODES, f"DefaultValue 0x{modes:08X} has no cyclic synchronous torque (mode 10, bit 9)")
