"""The shipped EDS files are the generator's output, and python canopen reads every object from them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import canopen
import pytest

from tdc_hil.wire.canopen.eds import DRIVE_EDS, FT_SENSOR_EDS, shipped_files
from tdc_hil.wire.canopen.od import (
    Access,
    ObjectDictionary,
    ObjectType,
    drive_dictionary,
    ft_sensor_dictionary,
)

ROOT = Path(__file__).resolve().parent.parent
ACCESS = {Access.RO: "ro", Access.WO: "wo", Access.RW: "rw", Access.CONST: "const"}


def test_shipped_eds_files_are_current() -> None:
    for name, text in shipped_files().items():
        assert (ROOT / "configs" / name).read_text() == text, f"configs/{name} is stale: run `make eds`"


@pytest.mark.parametrize(("name", "od", "node"), [(DRIVE_EDS, drive_dictionary(), 3),
                                                   (FT_SENSOR_EDS, ft_sensor_dictionary(), 16)])
def test_python_canopen_reads_every_object(name: str, od: ObjectDictionary, node: int) -> None:
    imported: Any = canopen.objectdictionary.import_od(str(ROOT / "configs" / name), node)
    assert sorted(imported) == sorted(o.index for o in od.objects)
    for obj in od.objects:
        theirs: Any = imported[obj.index]
        kind: Any = {ObjectType.VAR: canopen.objectdictionary.ODVariable, ObjectType.ARRAY: canopen.objectdictionary.ODArray,
                ObjectType.RECORD: canopen.objectdictionary.ODRecord}[obj.kind]
        assert isinstance(theirs, kind), hex(obj.index)
        for entry in obj.entries:
            var: Any = theirs if obj.kind is ObjectType.VAR else theirs[entry.subindex]
            where = f"0x{entry.index:04X}sub{entry.subindex}"
            assert var.data_type == int(entry.data_type), where
            assert var.access_type == ACCESS[entry.access], where
            expected = entry.default_for(node)
            if isinstance(expected, float):
                assert var.default == pytest.approx(expected), where
            else:
                assert var.default == expected, where
            assert var.pdo_mappable == entry.pdo_mappable, where
            if entry.low is not None:
                assert var.min == entry.low, where
            if entry.high is not None:
                assert var.max == entry.high, where
    info = imported.device_information
    assert info.product_number == od.info.product_number and info.nr_of_TXPDO == od.info.nr_of_tx_pdo


def test_the_eds_says_the_torque_scaling() -> None:
    text = (ROOT / "configs" / DRIVE_EDS).read_text()
    assert "0.01 mNm" in text and "per mille" in text and "10000 mNm" in text
    imported: Any = canopen.objectdictionary.import_od(str(ROOT / "configs" / DRIVE_EDS), 1)
    assert "0x2000 target torque high resolution" in imported.comments
    assert imported[0x6076].default == 10_000 and imported[0x2000].data_type == 0x0004
