"""Rogue frames and rogue nodes: a flood of random frames on every id changes nothing a run does; a
second node answering for our drive's id is refused at bring-up and stops a running bench."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, S4, STALL_TOLERANT, assert_one_line_error

from tdc_hil.host.netns import isolated_command
from tdc_hil.logs.reader import read_log

pytestmark = pytest.mark.multiprocess
UDP = "udp_multicast:239.74.163.9"
PY = sys.executable
LISTEN = f"{PY} tests/bus_listener.py {UDP} 100"   # --until-EVENT: waits for it, not for a fixed sleep
# lockstep over a bus still has the drive's wall-clock watchdog (2 s): a loaded host must not trip it
PATIENT = ["--set", "drive.watchdog_periods=5000"]


def _sh(script: str, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isolated_command(["sh", "-c", script]), capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def _run_json(proc: subprocess.CompletedProcess[str]) -> dict:
    out = proc.stdout
    return json.loads(out[out.index("{"):out.rindex("}") + 1])["runs"][0]


def _ticks_without_timing(path: str) -> np.ndarray:
    log = read_log(path, frames=False)
    keep = [i for i, f in enumerate(log.fields) if f not in ("rtt", "lateness")]
    return log.ticks[:, keep]


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("clean")
    proc = _sh(f"{PY} -m tdc_hil run -e {S4} -c tdcivf --bus {UDP} --mode lockstep --set experiment.duration=2 "
               f"{' '.join(PATIENT)} --out {out} --json")
    assert proc.returncode == 0, proc.stderr
    return _run_json(proc)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_flood_of_random_frames_leaves_a_lockstep_run_equal_to_the_clean_run(clean: dict, seed: int,
                                                                                tmp_path: Path) -> None:
    script = (f"{PY} tests/flood_sender.py {UDP} 30 8000 {seed} & FLOOD=$!; sleep 0.5; "
              f"{PY} -m tdc_hil run -e {S4} -c tdcivf --bus {UDP} --mode lockstep --set experiment.duration=2 "
              f"{' '.join(PATIENT)} --out {tmp_path} --json; S=$?; kill $FLOOD; wait $FLOOD; exit $S")
    proc = _sh(script)
    assert proc.returncode == 0, proc.stderr
    run = _run_json(proc)
    for key in ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad", "ticks"):
        assert run[key] == clean[key], key                                  # to the bit
    assert np.array_equal(_ticks_without_timing(run["mcap"]), _ticks_without_timing(clean["mcap"]))
    f = run["frames"]
    assert f["bad_frames"] > 5 and f["unknown_frames"] > 5 and f["foreign_frames"] > 5, f    # heard, rejected
    assert f["bad_frames"] == f["bad_crc"] + f["bad_length"] + f["bad_content"] and f["id_conflicts"] == 0


def test_a_realtime_run_under_a_flood_finishes_with_the_rejections_counted(tmp_path: Path) -> None:
    # the rate a 1 Mbit/s bus has left beside the bench's own frames (about half of it)
    script = (f"{PY} tests/flood_sender.py {UDP} 30 4000 4 & FLOOD=$!; sleep 0.5; "
              f"{PY} -m tdc_hil run -e {S4} -c tdcivf --bus {UDP} --mode realtime --set experiment.duration=2 "
              f"{shlex.join(STALL_TOLERANT)} --out {tmp_path} --json; S=$?; kill $FLOOD; wait $FLOOD; exit $S")
    proc = _sh(script)
    assert proc.returncode == 0, proc.stderr
    run = _run_json(proc)
    assert run["ticks"] == 2000 and "fault" not in run
    assert run["frames"]["bad_frames"] > 5 and run["frames"]["unknown_frames"] > 5
    summary = read_log(run["mcap"], frames=False).summary
    assert summary is not None and summary["frames"]["bad_crc"] == run["frames"]["bad_crc"]   # in the MCAP too


def test_two_drives_with_one_node_id_are_refused_before_anything_is_enabled(tmp_path: Path) -> None:
    drive = f"{PY} -m firmware_sim --bus {UDP} --plant {S4} --mode lockstep"
    script = (f"{drive} 2> {tmp_path}/a.txt & A=$!; {drive} 2> {tmp_path}/b.txt & B=$!; {LISTEN} --until-two-drives; "
              f"{PY} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode lockstep --drive external --no-log; S=$?; "
              f"kill $A $B; wait $A $B; exit $S")
    proc = _sh(script)
    line = assert_one_line_error(proc, 2)
    assert "refusing" in line and ("second node" in line or "two nodes" in line), line
    for name in ("a", "b"):   # neither drive acted on a command: nothing was enabled
        text = (tmp_path / f"{name}.txt").read_text()
        assert "node 1 stopped: 0 commands" in text, text


def test_a_second_drive_appearing_mid_run_stops_the_bench_safely(tmp_path: Path) -> None:
    second = f"{PY} -m firmware_sim --bus {UDP} --plant {S4} --mode realtime"
    script = (f"{PY} -m tdc_hil run -e {S4} -c pid --bus {UDP} --mode realtime --set experiment.duration=8 "
              f"{shlex.join(STALL_TOLERANT)} --out {tmp_path} --json > {tmp_path}/run.json & RUN=$!; "
              f"{LISTEN} --until-ticking; sleep 1; {second} 2> /dev/null & B=$!; wait $RUN; S=$?; kill $B; wait $B; exit $S")
    started = time.monotonic()
    proc = _sh(script)
    assert time.monotonic() - started < 60
    line = assert_one_line_error(proc, 1)
    assert "id conflict" in line, line
    run = json.loads((tmp_path / "run.json").read_text())["runs"][0]
    assert run["ticks"] < 8000 and run["frames"]["id_conflicts"] >= 1
    log = read_log(run["mcap"], frames=False)
    assert log.fault is not None and "id conflict" in log.fault["message"] and log.ticks.shape[0] == run["ticks"]
