"""A cia402 run's log read back: replay names its frames as CANopen's (the profile its config records),
not as the tdc frame map's (RPDO1 0x201 is not a TORQUE_CMD, the F/T sensor's TPDO1 0x190 no ENCODER)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import S4, cli_json

from tdc_hil.logs.reader import RunLog, read_log
from tdc_hil.logs.replay import frame_names, log_profile, nodes_answering, replay_to_bus

# every id of a cia402 run of the single arm, node 1 and the F/T sensor node 16, in the profile's words
CIA402_NAMES = ["NMT (0x000)", "SYNC (0x080)", "TPDO1 node 1 (0x181)", "TPDO1 node 16 (0x190)",
                "RPDO1 node 1 (0x201)", "TPDO2 node 1 (0x281)", "TPDO2 node 16 (0x290)",
                "SDO_TX node 1 (0x581)", "SDO_TX node 16 (0x590)", "SDO_RX node 1 (0x601)",
                "SDO_RX node 16 (0x610)", "HEARTBEAT node 1 (0x701)", "HEARTBEAT node 16 (0x710)"]


def short_run(out: Path, profile: str) -> str:
    """A 50-tick lockstep run of PID in the embedded bench, its MCAP's path."""
    doc = cli_json("run", "-e", str(S4), "-c", "pid", "--profile", profile, "--set", "experiment.duration=0.05",
                   "--out", str(out))
    return str(doc["runs"][0]["mcap"])


@pytest.fixture(scope="module")
def cia402_log(tmp_path_factory: pytest.TempPathFactory) -> str:
    return short_run(tmp_path_factory.mktemp("cia402"), "cia402")


def test_a_cia402_log_names_its_frames_as_canopen(cia402_log: str) -> None:
    log = read_log(cia402_log)
    assert log_profile(log) == "cia402"
    names = frame_names({f["id"] for f in log.frames}, log_profile(log))
    assert names == CIA402_NAMES
    assert not any(word in " ".join(names) for word in ("TORQUE_CMD", "ENCODER", "FT_FORCE", "FT_TORQUE"))


def test_replaying_a_cia402_log_onto_a_bus_names_canopen_frames(cia402_log: str) -> None:
    said: list[str] = []
    out = replay_to_bus(cia402_log, "virtual:cia402-replay-names", speed=20.0, direction="both", listen=0,
                        realtime_priority=0, say=said.append)
    assert out["ids"] == CIA402_NAMES
    assert "RPDO1 node 1 (0x201), TPDO2 node 1 (0x281)" in said[0] and "TORQUE_CMD" not in said[0]
    assert out["frames_sent"] == sum(read_log(cia402_log).frame_counts.values())


def test_a_replay_refusal_names_the_cia402_frame_it_heard() -> None:
    class Heard:
        def __init__(self, frames: list[tuple[int, bytes]]) -> None:
            self.frames = frames

        def recv(self, timeout: float) -> tuple[int, bytes, float] | None:
            return (*self.frames.pop(0), 0.0) if self.frames else None

    found = nodes_answering(Heard([(0x201, bytes(7))]), {0x080, 0x201}, 1.0, "cia402")  # type: ignore[arg-type]
    assert list(found.values()) == ["RPDO1 node 1 (0x201) is already being sent by another node"]


def test_a_tdc_log_and_a_log_without_a_profile_keep_the_tdc_names(tmp_path: Path) -> None:
    log = read_log(short_run(tmp_path, "tdc"))
    assert log_profile(log) == "tdc"
    names = frame_names({f["id"] for f in log.frames}, log_profile(log))
    assert "TORQUE_CMD node 1 (0x201)" in names and "ENCODER node 1 (0x181)" in names
    assert frame_names({0x201, 0x190}) == ["ENCODER node 16 (0x190)", "TORQUE_CMD node 1 (0x201)"]
    bare = RunLog(path="old.mcap", metadata={}, fields=(), ticks=log.ticks[:0], tick_times_ns=log.tick_times_ns[:0])
    assert log_profile(bare) == "tdc"
    assert frame_names({0x123}, "cia402") == ["id 0x123"]
