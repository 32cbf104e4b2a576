"""Progress on long work: shown on a terminal (a pseudo-terminal here), silent without one or with
--json; the loop's side only counts, and the bar says ticks, time left, worst lateness and lost
replies."""

from __future__ import annotations

import io
import math
import os
import pty
import subprocess
import sys
from pathlib import Path

from conftest import EXPERIMENTS, ROOT, S4, STALL_TOLERANT, cli

from tdc_hil.logs.progress import CaseProgress, RunProgress, wanted
from tdc_hil.logs.ticks import LATENESS, RTT, SINGLE_JOINT_FIELDS

SHORT = ("--set", "experiment.duration=0.3")


def on_pty(*args: str) -> tuple[int, str, str]:
    """``tdc-hil ARGS`` with stderr on a pseudo-terminal: (status, stdout, what the terminal showed)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "tdc_hil", *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    shown = bytearray()
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the terminal's other side closed, the command ended
            break
        if not data:
            break
        shown += data
    os.close(master)
    out, _ = proc.communicate(timeout=120)
    return proc.returncode, out.decode(), shown.decode(errors="replace")


def test_a_run_shows_its_progress_on_a_terminal() -> None:
    status, out, shown = on_pty("run", "-e", str(S4), "-c", "pid", *SHORT, "--no-log")
    assert status == 0, shown
    assert "pid" in shown and "300/300 ticks" in shown and "lost 0" in shown, shown
    assert "0.032787" not in shown and "max|e|" in out  # the table still goes to stdout, the bar to stderr


def test_a_realtime_run_shows_its_worst_lateness() -> None:
    status, _, shown = on_pty("run", "-e", str(S4), "-c", "pid", *SHORT, "--mode", "realtime", *STALL_TOLERANT,
                              "--no-log")
    assert status == 0, shown
    assert "300/300 ticks" in shown and "worst late" in shown and "lost" in shown, shown


def test_progress_is_silent_with_json_on_a_terminal_and_without_a_terminal() -> None:
    status, out, shown = on_pty("run", "-e", str(S4), "-c", "pid", *SHORT, "--no-log", "--json")
    assert status == 0 and "ticks" not in shown and '"runs"' in out, shown
    proc = cli("run", "-e", str(S4), "-c", "pid", *SHORT, "--no-log")  # stderr a pipe
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_progress_can_be_asked_for_with_json() -> None:
    status, out, shown = on_pty("run", "-e", str(S4), "-c", "pid", *SHORT, "--no-log", "--json", "--progress")
    assert status == 0 and "300/300 ticks" in shown and '"runs"' in out


def test_the_bar_counts_ticks_worst_lateness_and_lost_replies() -> None:
    stream = io.StringIO()
    fields = SINGLE_JOINT_FIELDS
    bar = RunProgress("tdcivf", 4, fields, realtime=True, stream=stream)
    lat, rtt = fields.index(LATENESS), fields.index(RTT)
    for k, (late, trip) in enumerate([(1e-5, 2e-4), (3e-3, math.nan), (2e-4, 2e-4), (0.0, math.nan)]):
        row = [0.0] * len(fields)
        row[0], row[lat], row[rtt] = k, late, trip
        bar.tick(tuple(row))
    assert (bar.done, bar.worst, bar.lost) == (4, 3e-3, 2)
    bar.close()
    text = stream.getvalue()
    assert "tdcivf" in text and "4/4 ticks" in text and "worst late 3.00 ms, lost 2" in text, text


def test_a_sweeps_bar_and_when_it_is_wanted() -> None:
    stream = io.StringIO()
    bar = CaseProgress(2, "paper_fig12_afc", stream, enabled=True)
    bar.case_done("pid", "ok", ticks=6000)
    bar.case_done("afc", "ok", ticks=6000)
    bar.close()
    text = stream.getvalue()
    assert "paper_fig12_afc" in text and "2/2 cases" in text and "12000 ticks, lost 0; afc ok" in text, text
    assert "worst late" not in text  # lockstep cases: no deadlines, no lateness to show
    quiet = io.StringIO()
    silent = CaseProgress(2, "x", quiet)  # a StringIO is not a terminal
    silent.case_done("pid", "ok")
    silent.close()
    assert quiet.getvalue() == ""
    assert not wanted(json_output=False, stream=io.StringIO()) and wanted(json_output=True, forced=True)


def test_a_sweeps_bar_adds_up_worst_lateness_and_lost_replies_over_its_cases() -> None:
    stream = io.StringIO()
    bar = CaseProgress(3, "robust_bus", stream, enabled=True)
    bar.case_done("a", "ok", ticks=100, worst_lateness=2e-4, lost=1)
    bar.case_done("b", "ok", ticks=100, worst_lateness=3e-3, lost=0)
    bar.case_done("c", "FAULT", ticks=50, worst_lateness=1e-3, lost=2)
    bar.close()
    assert (bar.ticks, bar.worst, bar.lost) == (250, 3e-3, 3)
    assert "250 ticks, worst late 3.00 ms, lost 3; c FAULT" in stream.getvalue(), stream.getvalue()


def test_a_realtime_sweep_shows_its_cases_worst_lateness_and_lost_replies_on_a_terminal(tmp_path: Path) -> None:
    status, out, shown = on_pty("sweep", str(EXPERIMENTS / "paper_fig12_afc.yaml"), "--set", "experiment.duration=0.1",
                                "--mode", "realtime", *STALL_TOLERANT, "--out", str(tmp_path))
    assert status == 0, shown
    assert "paper_fig12_afc" in shown and "3/3 cases" in shown and "300 ticks, worst late " in shown, shown
    assert ", lost " in shown and "max|e|" in out


def test_tune_shows_its_bar_on_a_terminal_and_none_with_json(tmp_path: Path) -> None:
    """0.1 s candidates: step 4 runs one and stops (noisy already at the first Mbar: a one-line error, no
    report to draw), so the bar is all there is to see; the second time the candidate is up to date."""
    args = ("tune", str(S4), "-c", "tdcivf", "--set", "experiment.duration=0.1", "--out", str(tmp_path))
    status, _, shown = on_pty(*args)
    assert status == 2 and "noisy already at Mbar = 0.01" in shown, shown
    assert "paper_s4 step 4" in shown and "1/1 cases" in shown and "100 ticks, lost 0" in shown, shown
    status, _, shown = on_pty(*args, "--json")
    assert status == 2 and "noisy already at Mbar = 0.01" in shown, shown
    assert "cases" not in shown and "ticks" not in shown and len(shown.strip().splitlines()) == 1, shown


def test_a_study_shows_its_bars_on_a_terminal_and_none_with_json(tmp_path: Path) -> None:
    """``tdc-hil study tuning`` runs the tuner first: with 0.1 s candidates it stops at its first
    (noisy already at the first Mbar, one line), which is enough to see whether a bar was drawn."""
    args = ("study", "tuning", "--set", "experiment.duration=0.1", "--out", str(tmp_path))
    status, _, shown = on_pty(*args)
    assert status == 2 and "noisy already at Mbar = 0.01" in shown, shown
    assert "1/1 cases" in shown and "100 ticks, lost 0" in shown, shown
    status, _, shown = on_pty(*args, "--json")
    assert status == 2 and "noisy already at Mbar = 0.01" in shown, shown
    assert "cases" not in shown and "ticks" not in shown and len(shown.strip().splitlines()) == 1, shown
