"""Every tick and frame to MCAP; info, offline replay, replay onto a bus; crash safety."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, S4, assert_one_line_error, cli, cli_json

UDP = "udp_multicast:239.74.163.2"


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    out = tmp_path_factory.mktemp("logs")
    runs = cli_json("run", "-e", str(S4), "-c", "pid,afc,tdcivf", "--out", str(out))["runs"]
    return {r["controller"]: r["mcap"] for r in runs}


def plain_reader(path: str):  # type: ignore[no-untyped-def]
    """mcap's own reader with the ROS 2 decoder: no tdc-hil code involved."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    f = open(path, "rb")  # noqa: SIM115
    return f, make_reader(f, decoder_factories=[DecoderFactory()])


def test_six_seconds_is_exactly_6000_ticks_and_every_frame(logs: dict[str, str]) -> None:
    f, reader = plain_reader(logs["tdcivf"])
    with f:
        summary = reader.get_summary()
        counts = {ch.topic: summary.statistics.channel_message_counts[cid] for cid, ch in summary.channels.items()}
        assert counts["/tdc_hil/tick"] == 6000
        frames = list(reader.iter_decoded_messages(topics=["/can/frames"]))
    directions = [m.decoded_message.header.frame_id for _, _, _, m in [(0, 0, 0, x) for x in frames]]
    tx = [x for x in frames if x.decoded_message.header.frame_id == "tx"]
    rx = [x for x in frames if x.decoded_message.header.frame_id == "rx"]
    assert set(directions) == {"tx", "rx"}
    # every command (6000 ticks + enable + disable) and its three replies, plus heartbeats
    # the introduction (not answered: a drive acts on a new master's second command), the enable, 6000
    # ticks and the torque-off
    assert len([x for x in tx if x.decoded_message.id == 0x201]) == 1 + 6002
    assert len([x for x in rx if x.decoded_message.id == 0x181]) == 6002
    assert len([x for x in rx if x.decoded_message.id in (0x290, 0x310)]) == 2 * 6002
    assert counts["/can/frames"] == len(frames)
    first = tx[0].decoded_message
    assert first.dlc == 8 and len(first.data) == 8 and first.is_extended is False


def test_ticks_are_plottable_fields_with_units_of_the_loop(logs: dict[str, str]) -> None:
    f, reader = plain_reader(logs["tdcivf"])
    with f:
        schema, channel, message, decoded = next(reader.iter_decoded_messages(topics=["/tdc_hil/tick"]))
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
        names = set(decoded.__slots__) if hasattr(decoded, "__slots__") else set(vars(decoded))
        for field in ("t", "theta_d", "thetad_d", "thetadd_d", "theta", "velocity", "acceleration", "torque",
                      "interaction_torque", "error", "lateness", "rtt", "tde_estimate", "ivf_torque",
                      "ideal_velocity", "sliding"):
            assert field in names, field
        errors = [m.decoded_message.error for m in reader.iter_decoded_messages(topics=["/tdc_hil/tick"])]
    summary = json.loads({m.name: m for m in _metadata(logs["tdcivf"])}["summary"].metadata["result"])
    assert max(abs(e) for e in errors) == summary["max_abs_error_rad"]


def _metadata(path: str) -> list:  # type: ignore[type-arg]
    f, reader = plain_reader(path)
    with f:
        return list(reader.iter_metadata())


def test_run_metadata(logs: dict[str, str]) -> None:
    meta = {m.name: m.metadata for m in _metadata(logs["afc"])}["run"]
    for key in ("config", "version_tdc_hil", "version_python_can", "version_numpy", "version_mcap", "version_python",
                "host", "bus", "mode", "seed", "start_time", "drive_pid", "controller"):
        assert meta.get(key), key
    config = json.loads(meta["config"])
    assert config["controllers"]["afc"]["eta"] == 0.001 and meta["controller"] == "afc"
    f, reader = plain_reader(logs["afc"])
    with f:
        ticks = next(reader.iter_decoded_messages(topics=["/tdc_hil/tick"]))[3]
    assert hasattr(ticks, "p_plus_0") and hasattr(ticks, "p_minus_1") and hasattr(ticks, "friction_estimate")


def test_log_names_sort_by_time_and_say_the_controller(logs: dict[str, str]) -> None:
    names = [Path(logs[c]).name for c in ("pid", "afc", "tdcivf")]
    assert names == sorted(names)
    for c, n in zip(("pid", "afc", "tdcivf"), names):
        assert re.match(r"^\d{8}T\d{6}\.\d{3}Z_paper_s4_" + c + r"\.mcap$", n), n


def test_info(logs: dict[str, str]) -> None:
    info = cli_json("info", logs["pid"])
    assert info["ticks"] == 6000 and info["controller"] == "pid" and info["experiment"] == "paper_s4"
    assert info["duration_s"] == pytest.approx(6.0) and info["complete"] is True
    assert info["topics"] == {"/tdc_hil/tick": 6000, "/can/frames": info["frames"]["tx"] + info["frames"]["rx"]}
    text = cli("info", logs["pid"]).stdout
    assert "6000 of 6000" in text and "paper_s4" in text
    # info counts the frames without decoding them (a day-long log's dicts would not fit in memory);
    # the counts are mcap's own reader's
    f, reader = plain_reader(logs["pid"])
    with f:
        seen = {"tx": 0, "rx": 0}
        for m in reader.iter_decoded_messages(topics=["/can/frames"]):
            seen[m.decoded_message.header.frame_id] += 1
    assert info["frames"] == seen and seen["tx"] > 6000 and seen["rx"] > 3 * 6000
    from tdc_hil.logs.reader import read_log

    full = read_log(logs["pid"], frames=True)
    assert full.frame_counts == seen == {d: sum(1 for x in full.frames if x["direction"] == d) for d in seen}


def test_offline_replay_reproduces_the_torques_bit_for_bit(logs: dict[str, str]) -> None:
    for controller, path in logs.items():
        out = cli_json("replay", path, "--offline")
        assert out["max_torque_diff"] == 0.0 and out["bit_identical"], controller
    other = cli_json("replay", logs["tdcivf"], "--offline", "--controller", "tdcivf", "--set", "controller.gamma=0")
    assert other["max_torque_diff"] > 0.1 and not other["bit_identical"]
    pid = cli_json("replay", logs["tdcivf"], "--offline", "-c", "pid")
    assert pid["controller"] == "pid" and pid["recorded_controller"] == "tdcivf" and pid["ticks"] == 6000


def test_replay_onto_a_virtual_bus_keeps_the_timing(logs: dict[str, str]) -> None:
    out = cli_json("replay", logs["pid"], "--bus", UDP, "--direction", "tx", "--speed", "1", isolated=True)
    assert out["frames_sent"] == 1 + 6002 and out["loops"] == 1   # every TORQUE_CMD of the log
    assert out["lateness_us"]["p50"] is not None


def test_replay_paces_at_sched_fifo_and_gives_the_scheduling_back(logs: dict[str, str]) -> None:
    """The send loop runs at SCHED_FIFO where permitted (a note says so where not) and the process's
    scheduling is what it was afterwards (the API's caller, a notebook, goes on)."""
    from tdc_hil.host import rt
    from tdc_hil.logs.replay import replay_to_bus

    before = rt.current_scheduling()
    policies: list[int] = []
    said: list[str] = []

    def probe() -> bool:       # called after each frame sent
        policies.append(os.sched_getscheduler(0))
        return len(policies) >= 200

    out = replay_to_bus(logs["pid"], "virtual:replay-pace", listen=0, stop_requested=probe, say=said.append)
    assert out["frames_sent"] == 200 and out["lateness_us"]["p50"] is not None
    assert rt.current_scheduling() == before
    if not any("SCHED_FIFO" in s and "not permitted" in s for s in said):
        assert set(policies) == {os.SCHED_FIFO}, said
    off: list[int] = []
    replay_to_bus(logs["pid"], "virtual:replay-pace", listen=0, realtime_priority=0,
                  stop_requested=lambda: off.append(os.sched_getscheduler(0)) or len(off) >= 10)
    assert set(off) == {before.policy}


def test_replay_refuses_hardware_without_allow_hardware(logs: dict[str, str]) -> None:
    line = assert_one_line_error(cli("replay", logs["pid"], "--bus", "can0"))
    assert "--allow-hardware" in line
    line = assert_one_line_error(cli("replay", logs["pid"], "--bus", "pcan:PCAN_USBBUS1"))
    assert "--allow-hardware" in line


@pytest.mark.parametrize("make", ["empty", "text", "truncated_header", "garbage_after_magic", "directory", "missing"])
def test_bad_logs_are_one_line_errors(tmp_path: Path, logs: dict[str, str], make: str) -> None:
    p = tmp_path / "bad.mcap"
    if make == "empty":
        p.write_bytes(b"")
    elif make == "text":
        p.write_text("hello, I am not MCAP\n")
    elif make == "truncated_header":
        p.write_bytes(Path(logs["pid"]).read_bytes()[:40])
    elif make == "garbage_after_magic":
        p.write_bytes(b"\x89MCAP0\r\n" + os.urandom(5000))
    elif make == "directory":
        p.mkdir()
    for args in (["info", str(p)], ["replay", str(p), "--offline"], ["compare", str(p)],
                 ["export", str(p), "-f", "csv", "-o", str(tmp_path / "x.csv")]):
        line = assert_one_line_error(cli(*args))
        assert str(p) in line, line


def test_truncated_log_still_gives_its_ticks(tmp_path: Path, logs: dict[str, str]) -> None:
    data = Path(logs["tdcivf"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    info = cli_json("info", str(cut))
    assert info["truncated"] is True and 1000 < info["ticks"] < 6000
    out = cli_json("replay", str(cut), "--offline")
    assert out["max_torque_diff"] == 0.0 and out["ticks"] == info["ticks"]


def _drive_commands(stderr: str) -> int:
    m = re.search(r"node 1 stopped: (\d+) commands", stderr)
    assert m, stderr
    return int(m.group(1))


@pytest.mark.parametrize("victim", ["controller", "process_group"])
def test_sigkill_loses_at_most_the_last_second(tmp_path: Path, victim: str) -> None:
    """SIGKILL the controller (the writer then finishes the file) or its whole process group (writer too).

    An external drive counts the commands it received: that is how many ticks the controller did.
    The kill comes 1 s after the run is under way (its drive answers with torque on) in a 60 s lockstep
    run: no race decides the outcome, only how far it got.
    """
    from tdc_hil.host.netns import isolated_command

    out = tmp_path / "logs"
    script = (
        f"{sys.executable} -m firmware_sim --bus {UDP} --plant {S4} --mode lockstep 2> {tmp_path}/drive.err & D=$!; "
        f"setsid {sys.executable} -m tdc_hil run -e {S4} -c tdcivf --bus {UDP} --mode lockstep --drive external "
        f"--out {out} --set experiment.duration=60 > /dev/null 2>&1 & C=$!; "
        f"{sys.executable} tests/bus_listener.py {UDP} 60 --until-ticking; sleep 1; "
        + ("kill -KILL $C; " if victim == "controller" else "kill -KILL -- -$C; ")
        # the drive stops once it has answered every command queued for it (on a loaded host it may be
        # behind: stopped at a fixed time, it would count fewer commands than the log has ticks)
        + f"{sys.executable} tests/bus_listener.py {UDP} 60 --until-quiet; kill -TERM $D; wait $D; exit 0"
    )
    proc = subprocess.run(isolated_command(["sh", "-c", script]), cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr
    drive_said = (tmp_path / "drive.err").read_text()
    commands = _drive_commands(drive_said)
    (log,) = list(out.glob("*.mcap"))
    for _ in range(50):  # the orphaned writer finishes on its own; give it a moment
        info = cli_json("info", str(log))
        if victim != "controller" or info["complete"]:
            break
        time.sleep(0.1)
    ticks = info["ticks"]
    done = commands - 1  # the enable command is not a tick
    assert 0 < ticks <= done, (ticks, drive_said)  # how many ran before the kill is the host's (494 loaded)
    if victim == "controller":
        assert info["complete"] and ticks >= done - 1   # the writer saw EOF and finished the file
    else:
        assert ticks >= done - 1000                        # at most the last second at 1 kHz


def test_sigterm_finishes_the_log_and_says_interrupted(tmp_path: Path) -> None:
    # lockstep, so that the machine's load cannot end the run before the signal does
    proc = subprocess.Popen([sys.executable, "-m", "tdc_hil", "run", "-e", str(S4), "-c", "pid", "--mode", "lockstep",
                             "--set", "experiment.duration=120", "--out", str(tmp_path), "--json"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "interrupted by SIGTERM" in stderr and "Traceback" not in stderr
    run = json.loads(stdout)["runs"][0]
    info = cli_json("info", run["mcap"])
    assert info["complete"] and info["ticks"] == run["ticks"] > 100
    assert info["fault"]["cause"] == "interrupted"
    shutil.rmtree(tmp_path, ignore_errors=True)
