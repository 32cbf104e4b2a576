"""``tdc_hil.logs.compare`` and ``tdc_hil.logs.canfile`` on real logs of the embedded bench (made once per module)."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest
from conftest import S4

from tdc_hil.errors import LogFileError, UserError
from tdc_hil.logs.canfile import EXPORT_FORMATS, export_frames, read_frames
from tdc_hil.logs.compare import compare_runs
from tdc_hil.logs.reader import read_log
from tdc_hil.logs.writer import McapSink
from tdc_hil.study.figures import plot_compare
from tdc_hil.study.tables import render_compare

CONTROLLERS = ("pid", "tdcivf")

# How far a timestamp may move through each format (python-can 4.6 writers): asc prints relative
# seconds with 6 decimals, candump -L ``%f`` (6 decimals), blf stores ns offsets, csv repr(float).
# ts_ns / 1e9 near 1.8e9 s is itself only good to ~0.24 us, hence the margin.
TIME_TOLERANCE_S = {"asc": 1.5e-6, "blf": 1.5e-6, "log": 1.5e-6, "csv": 1e-9}
KEEPS_DIRECTION = {"asc": True, "blf": True, "log": True, "csv": False}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    from tdc_hil.config.files import load_experiment
    from tdc_hil.loop.session import run_experiment
    from tdc_hil.wire.ports import parse_bus_spec

    out = tmp_path_factory.mktemp("compare_logs")
    exp = load_experiment(S4, ["experiment.duration=2.0"], CONTROLLERS)
    results, notes, fault = run_experiment(exp, CONTROLLERS, parse_bus_spec(None), "lockstep", out_dir=str(out))
    assert fault is None, (fault, notes)
    assert [r.controller for r in results] == list(CONTROLLERS)
    assert all(r.mcap for r in results)
    return {r.controller: str(r.mcap) for r in results}


@pytest.fixture(scope="module")
def compared(runs: dict[str, str]) -> dict:
    return compare_runs([runs[c] for c in CONTROLLERS])


# ------------------------------------------------------------------------------------------ compare
def test_compare_matches_the_runs_own_summary(runs: dict[str, str], compared: dict) -> None:
    assert [r["controller"] for r in compared["runs"]] == list(CONTROLLERS)
    for row in compared["runs"]:
        log = read_log(row["mcap"], frames=False)
        summary = log.summary
        assert summary is not None
        assert row["mcap"] == runs[row["controller"]]
        assert row["experiment"] == "paper_s4"
        assert row["ticks"] == summary["ticks"] == 2000
        for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad"):
            assert row[key] == pytest.approx(summary[key], abs=1e-12, rel=0)
        timing = row["timing"]
        assert timing["mode"] == "lockstep"
        assert timing["rtt_us"] == summary["timing"]["rtt_us"]
        assert timing["lateness_us"] == summary["timing"]["lateness_us"]  # none in lockstep
        assert timing["lost_replies"] == int(np.isnan(log.column("rtt")).sum())
        assert row["truncated"] is False
        assert row["rms_torque_nm"] > 0
    json.dumps(compared, allow_nan=False)  # the CLI prints it as JSON


def test_peak_ivf_torque_only_for_laws_with_ivf(compared: dict) -> None:
    by = {r["controller"]: r for r in compared["runs"]}
    assert by["pid"]["peak_ivf_torque_nm"] is None
    log = read_log(by["tdcivf"]["mcap"], frames=False)
    peak = by["tdcivf"]["peak_ivf_torque_nm"]
    assert peak > 0
    assert peak == pytest.approx(float(np.abs(log.column("ivf_torque")).max()))


def test_render_compare_names_the_controllers_with_units(compared: dict) -> None:
    text = render_compare(compared)
    for c in CONTROLLERS:
        assert c in text
    header = text.splitlines()[0]
    for unit in ("[rad]", "[Nm]", "[us]"):
        assert unit in header
    by = {r["controller"]: r for r in compared["runs"]}
    assert f"{by['tdcivf']['max_abs_error_rad']:.6f}" in text


def test_plot_compare_writes_a_png_with_labels_and_legend(runs: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "fig12.png"
    fig = plot_compare([runs[c] for c in CONTROLLERS], str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    top, bottom = fig.axes[:2]
    assert top.get_ylabel() == "position [rad]"
    assert bottom.get_ylabel() == "tracking error [rad]"
    assert bottom.get_xlabel() == "time [s]"
    assert top.get_shared_x_axes().joined(top, bottom)
    for ax in (top, bottom):
        legend = ax.get_legend()
        assert legend is not None
        texts = [t.get_text() for t in legend.get_texts()]
        assert all(c in texts for c in CONTROLLERS)
    assert "desired" in [t.get_text() for t in top.get_legend().get_texts()]
    styles = [line.get_linestyle() for line in bottom.get_lines() if line.get_label() in CONTROLLERS]
    assert len(set(styles)) == len(CONTROLLERS)  # runs told apart by line style
    assert fig.texts and fig.texts[0].get_text()  # the suptitle


def test_plot_compare_missing_directory_is_a_user_error(runs: dict[str, str], tmp_path: Path) -> None:
    with pytest.raises(UserError) as info:
        plot_compare([runs["pid"]], str(tmp_path / "nope" / "fig.png"))
    assert "\n" not in str(info.value)


def test_truncated_log_still_compares(runs: dict[str, str], tmp_path: Path) -> None:
    src = Path(runs["tdcivf"])
    cut = tmp_path / "cut.mcap"
    data = src.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    full = compare_runs([str(src)])["runs"][0]
    row = compare_runs([str(cut)])["runs"][0]
    assert row["truncated"] is True
    assert 0 < row["ticks"] < full["ticks"]
    assert row["max_abs_error_rad"] is not None and row["max_abs_error_rad"] <= full["max_abs_error_rad"]
    assert row["controller"] == "tdcivf"
    assert "yes" in render_compare({"runs": [row]})


def test_not_an_mcap_is_a_log_file_error(tmp_path: Path) -> None:
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("hello, this is not MCAP\n")
    with pytest.raises(LogFileError) as info:
        compare_runs([str(bogus)])
    assert "\n" not in str(info.value)
    with pytest.raises(LogFileError):
        export_frames(str(bogus), "csv", str(tmp_path / "x.csv"))


# ------------------------------------------------------------------------------------------- export
def _sorted_frames(path: str, direction: str = "both") -> list[dict]:
    frames = [f for f in read_log(path).frames if direction == "both" or f["direction"] == direction]
    return sorted(frames, key=lambda f: f["ts_ns"])


@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_export_round_trip(runs: dict[str, str], tmp_path: Path, fmt: str) -> None:
    out = tmp_path / f"frames.{fmt}"
    expected = _sorted_frames(runs["tdcivf"])
    n = export_frames(runs["tdcivf"], fmt, str(out))
    assert n == len(expected) > 0
    back = read_frames(str(out))
    assert len(back) == n
    assert [m.arbitration_id for m in back] == [f["id"] for f in expected]
    assert [bytes(m.data) for m in back] == [f["data"] for f in expected]
    assert [m.is_extended_id for m in back] == [f["is_extended"] for f in expected]
    assert [m.dlc for m in back] == [f["dlc"] for f in expected]
    ts = np.array([m.timestamp for m in back])
    want = np.array([f["ts_ns"] for f in expected], dtype=np.int64)
    if fmt == "asc":  # python-can's ASCReader returns times relative to the first frame by default
        want_s = (want - want[0]) / 1e9
    else:
        want_s = want / 1e9
    assert np.max(np.abs(ts - want_s)) <= TIME_TOLERANCE_S[fmt]
    if KEEPS_DIRECTION[fmt]:
        assert [m.is_rx for m in back] == [f["direction"] == "rx" for f in expected]


@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_export_direction_filter(runs: dict[str, str], tmp_path: Path, fmt: str, direction: str) -> None:
    out = tmp_path / f"{direction}.{fmt}"
    expected = _sorted_frames(runs["pid"], direction)
    n = export_frames(runs["pid"], fmt, str(out), direction=direction)
    assert n == len(expected) > 0
    back = read_frames(str(out))
    assert len(back) == n
    assert [m.arbitration_id for m in back] == [f["id"] for f in expected]
    if KEEPS_DIRECTION[fmt]:
        assert all(m.is_rx == (direction == "rx") for m in back)


def test_export_refuses_what_the_user_got_wrong(runs: dict[str, str], tmp_path: Path) -> None:
    for call in (lambda: export_frames(runs["pid"], "mf4", str(tmp_path / "x.mf4")),
                 lambda: export_frames(runs["pid"], "csv", str(tmp_path / "x.csv"), direction="up"),
                 lambda: export_frames(runs["pid"], "csv", str(tmp_path / "no" / "x.csv")),
                 lambda: read_frames(str(tmp_path / "missing.asc"))):
        with pytest.raises(UserError) as info:
            call()
        assert "\n" not in str(info.value)


def test_export_with_a_suffix_that_is_not_the_format(runs: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "frames.bin"
    n = export_frames(runs["pid"], "blf", str(out))
    assert out.read_bytes()[:4] == b"LOGG"
    with pytest.raises(UserError):
        read_frames(str(out))  # LogReader goes by suffix
    assert len(read_frames(str(out), fmt="blf")) == n


def test_export_extended_remote_and_unordered_frames(tmp_path: Path) -> None:
    """Frames the bench itself never sends: 29-bit ids, remote frames, and frames logged out of order."""
    log = tmp_path / "synthetic.mcap"
    fields = ("tick", "t", "theta_d", "theta", "error", "torque", "lateness", "rtt")
    sink = McapSink(str(log), fields, {"controller": "synthetic", "experiment": "frames",
                                       "mode": "lockstep", "fields": json.dumps(fields)})
    t0 = 1_700_000_000.0
    sent = [
        (t0 + 0.002, 0x201, b"\x01\x02", True),
        (t0 + 0.001, 0x701, b"\x05", False),                           # earlier than the one before
        (t0 + 0.003, 0x18FF50E5 | 0x80000000, b"\xaa\xbb\xcc", False),  # 29-bit id
        (t0 + 0.004, 0x123 | 0x40000000, b"", True),                   # remote frame
    ]
    for ts, fid, data, is_tx in sent:
        sink(ts, fid, data, is_tx)
    sink.tick((0.0,) * len(fields))
    assert sink.close() is None
    order = sorted(range(len(sent)), key=lambda i: sent[i][0])
    for fmt in EXPORT_FORMATS:
        out = tmp_path / f"synthetic.{fmt}"
        assert export_frames(str(log), fmt, str(out)) == len(sent)
        back: list[can.Message] = read_frames(str(out))
        assert [m.arbitration_id for m in back] == [sent[i][1] & 0x1FFFFFFF for i in order], fmt
        assert [m.is_extended_id for m in back] == [bool(sent[i][1] & 0x80000000) for i in order], fmt
        assert [m.is_remote_frame for m in back] == [bool(sent[i][1] & 0x40000000) for i in order], fmt
        assert [bytes(m.data) for m in back] == [sent[i][2] for i in order], fmt
        ts = np.array([m.timestamp for m in back])
        assert np.all(np.diff(ts) > 0), fmt  # written in time order, no clamped or absolute stamps
        if KEEPS_DIRECTION[fmt]:
            assert [m.is_rx for m in back] == [not sent[i][3] for i in order], fmt

