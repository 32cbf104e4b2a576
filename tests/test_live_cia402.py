"""The live view of a ``--profile cia402`` run: ``/tdc_hil/state`` tells the drive's CiA 402 state from its
TPDO1 statusword and its faults from its EMCYs, live and in ``replay LOG --live``, watched by the
project's WebSocket client (:mod:`tdc_hil.logs.live.client`).

The drive is told to fault at SYNC 300 (``drive.faults.fault_at``): with its EMCY 0x6100, or with the
EMCY muted, so that only the statusword says it (a lockstep run publishes at most 1000 ticks a second
of wall time, so the fault's statusword comes with the run's end, not with a tick)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from conftest import S4
from test_live import start, states

from tdc_hil.logs.live.client import watch

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

CASES = {
    "emcy": ("drive.faults.fault_at=300",),
    "statusword": ("drive.faults.fault_at=300", "drive.faults.mute=[emcy]"),
}


def faulting_run(case: str, out: Path) -> tuple[list[dict[str, Any]], str, str]:
    """The cia402 run of ``case`` under --live: the states its client saw, the fault line, the MCAP."""
    sets = [a for o in CASES[case] for a in ("--set", o)]
    proc, url = start("run", "-e", str(S4), "-c", "pid", "--profile", "cia402", "--set", "experiment.duration=0.5",
                      *sets, "--out", str(out), "--live", "127.0.0.1:0", "--live-wait", "60", "--json")
    w = watch(url)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("tdc-hil: fault: ")]
    return states(w), line[len("tdc-hil: fault: "):], json.loads(stdout)["runs"][0]["mcap"]


def check_fault(seen: list[dict[str, Any]], fault: str, case: str) -> None:
    healthy = [s for s in seen if s["run"] == "running" and s["drive_state"] != "FAULT" and not s["drive_fault"]]
    assert "OPERATION ENABLED" in {s["drive_state"] for s in healthy}, seen
    assert {s["drive_node"] for s in seen} - {0} == {1}  # 0: none heard yet; never the F/T sensor (16)
    last = seen[-1]
    assert last["run"] == "fault" and last["fault"] == fault and last["drive_state"] == "FAULT"
    if case == "emcy":
        assert last["drive_fault"] == "EMCY 0x6100 (internal software): INTERNAL (0)"
    else:
        assert last["drive_fault"] == "" and "statusword 0x0228 (FAULT)" in fault


@pytest.mark.parametrize("case", list(CASES))
def test_a_cia402_runs_state_topic_says_its_drives_state_and_fault(case: str, tmp_path: Path) -> None:
    seen, fault, mcap = faulting_run(case, tmp_path)
    check_fault(seen, fault, case)
    if case == "emcy":  # and its log, replayed, says the same
        proc, url = start("replay", mcap, "--live", "127.0.0.1:0", "--live-wait", "60", "--speed", "2", "--json")
        replayed = states(watch(url))
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        check_fault(replayed, fault, case)
