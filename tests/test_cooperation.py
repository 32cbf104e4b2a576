"""Section 6 on the bench: the 2-DOF arm as two drive nodes, Cartesian IFBIC vs TDCIVF, a person
pushing through the F/T frames (``configs/experiments/paper_fig10_cooperation.yaml``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import EXPERIMENTS, cli, cli_json

COOP = EXPERIMENTS / "paper_fig10_cooperation.yaml"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> dict:  # type: ignore[type-arg]
    out = tmp_path_factory.mktemp("coop")
    doc = cli_json("sweep", str(COOP), "--out", str(out), "--jobs", "2", timeout=600)
    return {c["controller"]: c for c in doc["cases"]} | {"_doc": doc}


def test_free_space_circle_tdcivf_tracks_better(sweep: dict) -> None:  # type: ignore[type-arg]
    i, t = (sweep[n]["cooperation"]["free_max_tracking_error_m"] for n in ("cartesian_ifbic", "cartesian_tdcivf"))
    assert t < i, (t, i)  # measured: IFBIC 4.3 mm, TDCIVF 0.96 mm


def test_pushed_tdcivf_has_the_smaller_impedance_error(sweep: dict) -> None:  # type: ignore[type-arg]
    i, t = (sweep[n]["cooperation"]["pushed_rms_impedance_error_n"] for n in ("cartesian_ifbic", "cartesian_tdcivf"))
    assert t < i, (t, i)  # measured: IFBIC 0.70 N, TDCIVF 0.45 N (0.1 s band)


def test_the_impedance_error_is_reported_for_every_window(sweep: dict) -> None:  # type: ignore[type-arg]
    """The 0.1 s band is a choice; the other windows are in the report beside it. Per tick both laws
    show the same quantisation noise (within 5 %); the ordering holds from 50 ms of averaging up."""
    i, t = (sweep[n]["cooperation"] for n in ("cartesian_ifbic", "cartesian_tdcivf"))
    wi, wt = i["pushed_rms_impedance_error_by_window_n"], t["pushed_rms_impedance_error_by_window_n"]
    assert set(wi) == set(wt) == {"0", "0.01", "0.05", "0.1"}
    assert wi["0.1"] == i["pushed_rms_impedance_error_n"] and wt["0.1"] == t["pushed_rms_impedance_error_n"]
    assert abs(wt["0"] - wi["0"]) < 0.05 * wi["0"] and wi["0"] > 10.0    # measured: 43.5 N and 44.6 N
    assert wt["0.05"] < wi["0.05"] and wt["0.1"] < wi["0.1"]              # measured: 0.85 < 0.97, 0.45 < 0.70


@pytest.mark.parametrize("law", ["cartesian_ifbic", "cartesian_tdcivf"])
def test_the_arm_behaves_as_the_target_spring(sweep: dict, law: str) -> None:  # type: ignore[type-arg]
    c = sweep[law]["cooperation"]
    assert c["steady_force_n"] == pytest.approx(10.0, abs=0.1)          # what the F/T frames carried
    assert c["target_displacement_m"] == pytest.approx(10.0 / 500.0, rel=0.01)
    assert c["steady_displacement_m"] == pytest.approx(c["target_displacement_m"], rel=0.10)


def test_two_drive_nodes_on_the_bus_and_the_bus_load(sweep: dict, tmp_path: Path) -> None:  # type: ignore[type-arg]
    log = sweep["cartesian_tdcivf"]["mcap"]
    info = cli_json("info", log)
    assert info["ticks"] == 24000 and info["complete"]
    from tdc_hil.logs.reader import read_log

    run = read_log(log)
    ids = {f["id"] for f in run.frames}
    assert {0x201, 0x202, 0x181, 0x182, 0x290, 0x310, 0x701, 0x702} <= ids   # one node per joint, one F/T
    summary = run.summary
    assert summary is not None and 65.0 < summary["bus_load_pct"] < 80.0     # 6 frames a tick at 1 kHz
    for field in ("theta_1", "theta_2", "torque_1", "torque_2", "force_x", "force_y", "x", "y", "e_imp_x", "s_y"):
        assert run.has(field), field                                          # flattened per joint / axis


def test_offline_replay_and_compare_of_a_multi_joint_run(sweep: dict) -> None:  # type: ignore[type-arg]
    log = sweep["cartesian_tdcivf"]["mcap"]
    out = cli_json("replay", log, "--offline")
    assert out["bit_identical"] and out["max_torque_diff"] == 0.0
    other = cli_json("replay", log, "--offline", "-c", "cartesian_ifbic")
    assert other["max_torque_diff"] > 0.0
    cmp = cli_json("compare", sweep["cartesian_ifbic"]["mcap"], log)
    assert [r["controller"] for r in cmp["runs"]] == ["cartesian_ifbic", "cartesian_tdcivf"]
    assert all(r["max_abs_error_m"] > 0 for r in cmp["runs"])


def test_report_figures(sweep: dict) -> None:  # type: ignore[type-arg]
    report = Path(sweep["_doc"]["report"])
    text = report.read_text()
    for png in ("responses", "circle", "impedance_error"):
        assert (report.parent / f"paper_fig10_cooperation_{png}.png").exists()
    assert "Cooperation (section 6)" in text


def test_dbc_for_two_drives_decodes_both(tmp_path: Path) -> None:
    cantools = pytest.importorskip("cantools")
    proc = cli("dbc", "--nodes", "1,2", "-o", str(tmp_path / "two.dbc"))
    assert proc.returncode == 0
    db = cantools.database.load_file(str(tmp_path / "two.dbc"))
    from tdc_hil.wire.frames import Codec

    c = Codec()
    for node in (1, 2):
        fid, data = c.encoder(node, 3, 2**18, 1)
        assert db.decode_message(fid, data)["position"] == pytest.approx(1.5707963, abs=1e-6)
    json.dumps(db.messages[0].name)
