"""The benchmark suite runs (--quick) and its JSON keeps every raw figure. No timing is judged here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from conftest import ROOT


def test_quick_benchmark_runs_and_has_the_keys(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--json", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = json.loads(out.read_text())
    assert {"machine", "floor_deadline_loop", "micro", "transports", "targets"} <= set(r)
    assert set(r["micro"]["step_us"]) == {"pid", "afc", "ifbic", "tdcivf", "lugre"}
    assert all(v["best"] > 0 for v in r["micro"]["step_us"].values())
    assert {"loop_us_per_tick", "writer_us_per_tick", "bytes_per_tick"} <= set(r["micro"]["logging"])
    assert r["micro"]["embedded_link_us"]["best"] > 0
    for name in ("embedded", "udp_multicast"):
        t = r["transports"][name]
        echo = t["floor_echo"]
        assert echo["rtt_us"]["p50"] is not None and echo["lateness_us"]["p99"] is not None
        run = t["product"]["tdcivf"]["log_on"]
        assert run["ticks"] > 0 and {"p50", "p99", "max"} <= set(run["timing"]["lateness_us"])
        assert run["timing"]["cpu_us_per_tick"]["controller"] > 0 and run["mcap_bytes_per_minute"] > 0
        assert "log_off" in t["product"]["tdcivf"]
        assert t["lockstep"]["ticks_per_s"] > 0 and t["lockstep"]["realtime_factor"] > 0
        assert len(t["lockstep"]["runs"]) == 3                          # the median of three, each kept
        for profile in ("tdc", "cia402"):                             # the two drive profiles side by side
            entry = t["profiles"][profile]
            timing = entry["realtime"]["timing"]
            assert entry["realtime"]["ticks"] > 0
            # an rtt is measured from the replies in time; on this shared host, loaded, a 1 s run once had
            # none (lateness p50 90 ms): then they were counted late or lost
            assert (timing["rtt_us"]["p50"] or 0) > 0 or timing["late_replies"] + timing["lost_replies"] > 0, timing
            assert entry["lockstep"]["ticks_per_s"] > 0
        assert t["profiles"]["lockstep_errors_equal"] is True
        assert set(t["ratios"]) == {"lateness_p99_over_loop_floor", "lateness_p99_over_echo_floor",
                                    "rtt_p50_over_echo_floor", "rtt_p99_over_echo_floor"}
    assert r["transports"]["udp_multicast"]["product"]["tdcivf"]["log_on"]["timing"]["cpu_us_per_tick"]["drive"] > 0
    ab = r["transports"]["udp_multicast"]["logging_ab"]                 # logging on/off, interleaved
    assert len(ab["lateness_p99_us"]["on"]) == len(ab["lateness_p99_us"]["off"]) == ab["pairs"] >= 1
    # measured and sane: a quiet second can have a p99 that rounds to 0.0 us, so no lower bound above 0
    assert ab["ratio_on_over_off"] is None or ab["ratio_on_over_off"] >= 0
    assert any(row["target"].startswith("logging on/off") for row in r["targets"])
    live = r["transports"]["udp_multicast"]["live_ab"]                  # --live with a client on/off, interleaved
    assert len(live["lateness_p99_us"]["live"]) == len(live["lateness_p99_us"]["off"]) == live["pairs"] >= 1
    assert live["ratio_live_over_off"] is None or live["ratio_live_over_off"] >= 0
    for run in live["live_runs"]:   # the client was there: it got ticks, and the view accounted for it
        assert run["client_received"]["/tdc_hil/tick"] > 0 and run["client"]["ticks_sent"] > 0
        assert run["client"]["ticks_dropped"] >= 0 and run["ticks_published"] <= run["ticks"]
    assert r["micro"]["live"]["loop_us_per_tick"] > 0
    assert "live view with a client on/off" in proc.stdout
    assert "socketcan" in r["transports"]
    assert len(r["targets"]) >= 9 and all("met" in t for t in r["targets"])
    assert "| target |" in proc.stdout and "| transport | profile |" in proc.stdout


def test_a_short_soak_reports_its_figures_and_a_complete_log(tmp_path: Path) -> None:
    """The soak's figures are measured and sane (not a timing target: the machine is shared): every tick
    run is in the MCAP, the ticks without their reply are split into the controller's stalls and the
    rest, both processes' resident memory sampled."""
    out = tmp_path / "soak.json"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.soak", "--minutes", "0.1", "--json", str(out),
                           "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert r["ticks"] == 6000 and r["mcap_ticks"] == 6000 and r["mcap_complete"] is True
    assert r["missing_while_controller_stalled"] + r["missing_otherwise"] == r["late_replies"] + r["lost_replies"]
    assert r["missing_while_controller_stalled"] >= 0 and r["missing_otherwise"] >= 0
    for side in ("controller", "drive"):
        assert 10_000 < r["rss_kib"][side]["start"] <= r["rss_kib"][side]["max"] < 2_000_000
    assert "soak 0.1 min" in proc.stdout


def test_compare_trees_measures_both_checkouts(tmp_path: Path) -> None:
    """The old-against-new throughput comparison runs each tree's own CLI, interleaved (here: this
    checkout against itself, two short rounds): figures measured and sane, not a target."""
    out = tmp_path / "cmp.json"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.compare_trees", str(ROOT), str(ROOT), "--rounds", "2",
                           "--seconds", "0.5", "--json", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    for side in ("old", "new"):
        assert len(r[side]["rates"]) == 2 and all(100 < x < 1e6 for x in r[side]["rates"])
        assert 0 < r[side]["cpu_us_min"] <= r[side]["cpu_us_median"] < 10_000


def test_the_cost_of_an_axis_is_measured_for_1_2_4_6_axes(tmp_path: Path) -> None:
    """benchmarks.axes: every figure measured and sane for each axis count and bus (not a target: the
    machine is shared), the bus load linear in the axes, the classic bus full past two, CAN FD and two
    classic buses carrying six, the figure drawn."""
    out, png = tmp_path / "axes.json", tmp_path / "axes.png"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.axes", "--quick", "--seconds", "0.5", "--json", str(out),
                           "--figure", str(png)], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    loads: dict[str, list[float]] = {}
    for name, axes in (("classic", ("1", "2", "4", "6")), ("fd", ("1", "2", "4", "6")),
                       ("classic_two_buses", ("2", "4", "6"))):
        loads[name] = []
        for n in axes:
            a = r["buses"][name]["axes"][n]
            lock, rt = a["lockstep_embedded"], a["realtime_udp_multicast"]
            assert lock["ticks"] == 500 and 10 < lock["ticks_per_s"] < 1e6 and 0 < lock["cpu_us_per_tick"] < 1e5, lock
            assert rt["ticks"] == 500 and 0 < rt["rtt_us"]["p50"] <= rt["rtt_us"]["p99"], (name, rt)
            assert rt["cpu_us_per_tick"]["controller"] > 0 and rt["cpu_us_per_tick"]["drive"] > 0, (name, rt)
            loads[name].append(a["bus_load_nominal_pct"])
        assert loads[name] == sorted(loads[name]), (name, loads)
    classic = loads["classic"]
    assert classic[1] < 100.0 < classic[2] and r["classic_saturates_at_axes"] == 4
    assert r["buses"]["fd"]["saturates_at_axes"] is None and loads["fd"][3] < 100.0
    assert all(f < c for f, c in zip(loads["fd"], classic))
    assert r["buses"]["classic_two_buses"]["saturates_at_axes"] is None      # three axes a bus at most
    assert r["buses"]["classic_two_buses"]["axes"]["6"]["realtime_udp_multicast"]["bus_load_nominal_pct_per_bus"]
    assert png.stat().st_size > 10_000
    assert "classic: carries the frame set at 1 kHz up to 2 axes; not 4" in proc.stdout
    assert "fd: carries the frame set at 1 kHz up to 6 axes" in proc.stdout


def test_replay_timing_measures_both_replayers(tmp_path: Path) -> None:
    """benchmarks.replay_timing on a 1 s realtime run: tdc-hil's replay and python-can's can.player of
    the same frames (exported as BLF) captured by a third process; each captured frame matched to its
    recorded one, the offset errors measured (figures sane, not a target: the machine is shared)."""
    out = tmp_path / "replay.json"
    proc = subprocess.run([sys.executable, "-m", "benchmarks.replay_timing", "--seconds", "1", "--sittings", "2",
                           "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert r["recorded_frames"] > 1000                      # every command of 1000 ticks, and their replies
    for name in ("tdc_hil_replay", "tdc_hil_replay_no_fifo", "can_player"):
        e = r[name]
        # a loaded host may make the capture miss frames (CI: 240 of 4039 once): sane, not complete
        assert e["matched"] >= 0.5 * r["recorded_frames"] and e["matched"] + e["unmatched"] == e["captured"], (name, e)
        a = e["about_median_us"]
        assert 0 <= a["p50"] <= a["p99"] <= a["max"] and 0 <= e["within_100us_pct"] <= 100, (name, e)
        assert isinstance(e["first_frame_late_us"], float), (name, e)
    assert len(r["by_sitting"]) == 2 and r["by_sitting"][0] == {n: r[n] for n in r["by_sitting"][0]}
    assert r["by_sitting"][1]["can_player"]["matched"] >= 0.5 * r["recorded_frames"]
    assert r["tdc_hil_replay"]["own_lateness_us"]["p50"] is not None
    # the CPU rests a SCHED_FIFO replayer took (none when it keeps a 1 kHz log's pace; some on a slow host)
    assert isinstance(r["tdc_hil_replay"]["rests"], int) and r["tdc_hil_replay_no_fifo"]["rests"] == 0
    assert "sitting 2:" in proc.stdout
    assert "tdc_hil_replay" in proc.stdout and "can_player" in proc.stdout
