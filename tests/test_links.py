"""The n-axis bench (issue 17): ``plant.kind: links``, n independent copies of the chapter's link, one
drive node per joint; configs for 1, 2, 4 and 6 axes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import EXPERIMENTS, S4, assert_one_line_error, cli, cli_json

import tdc_hil
from tdc_hil.config.experiment import LinksConfig, PlantConfig
from tdc_hil.errors import ConfigError
from tdc_hil.wire.busload import frame_bits
from tdc_hil.wire.frames import Function, classify

SHORT = ["experiment.duration=1.5"]
WALL_CLOCK = {"rtt", "lateness"}


def links(n: int) -> Path:
    return EXPERIMENTS / f"links{n}.yaml"


def _log(path: Path | str, law: str, out: Path, profile: str = "tdc") -> tdc_hil.Log:
    runs = tdc_hil.run(path, law, overrides=[*SHORT, f"drive.profile={profile}"], out=out)
    assert runs.fault is None and runs.results[0].ticks == 1500
    return tdc_hil.open_log(runs.results[0].mcap)


@pytest.mark.parametrize("law", ["pid", "afc", "tdcivf"])
def test_one_link_is_the_chapters_arm_to_the_bit(tmp_path: Path, law: str) -> None:
    """links1.yaml is paper_s4.yaml's plant as ``kind: links``: every tick and every frame the same."""
    a, b = _log(S4, law, tmp_path / "s4"), _log(links(1), law, tmp_path / "links1")
    same = [f for f in a.fields if f not in WALL_CLOCK]
    assert a.fields == b.fields and np.array_equal(a.ticks[same], b.ticks[same])
    assert np.array_equal(a.frames[["id", "dlc", "data", "is_tx"]], b.frames[["id", "dlc", "data", "is_tx"]])


@pytest.mark.parametrize("profile", ["tdc", "cia402"])
def test_each_of_four_axes_tracks_as_the_chapters_arm(tmp_path: Path, profile: str) -> None:
    """Joint i is the chapter's link scaled by s_i with its gains scaled alike, so each joint's loop is
    the chapter's: joints 1 and 2 (s = 1) follow paper_s4's run to the bit, on the n-joint law's arrays;
    the scaled joints within a few encoder counts (the torque's 1e-5 Nm step is coarser relative to
    their torque), their torques s_i times the chapter's within what those counts make of it."""
    one = _log(S4, "tdcivf", tmp_path / "s4", profile)
    four = _log(links(4), "tdcivf", tmp_path / "links4", profile)
    exp = tdc_hil.load_experiment(links(4))
    assert isinstance(exp.plant, LinksConfig)
    scale = [link.inertia for link in exp.plant.links]
    assert scale == [1.0, 1.0, 0.5, 0.25]
    count = 2 * np.pi / exp.drive.encoder_counts_per_rev
    for j, s in enumerate(scale, start=1):
        gap = np.abs(four.ticks[f"theta_{j}"] - one.ticks["theta"]).max()
        if s == 1.0:
            assert gap == 0.0, j
            assert np.array_equal(four.ticks[f"torque_{j}"], one.ticks["torque"]), j
        else:
            assert 0.0 < gap <= 3 * count, (j, gap / count)
            # a count off in the TDE's second difference is Mbar count / T^2 of torque (0.3 Nm at s = 0.5)
            mbar = 0.1 * s
            off = np.abs(four.ticks[f"torque_{j}"] - s * one.ticks["torque"]).max()
            assert off <= 4 * mbar * count / exp.period ** 2, (j, off)
    if profile == "tdc":   # each node gets the single arm's commands (the ticks', the enable's, the disable's)
        def sent(log: tdc_hil.Log, fid: int) -> int:
            return int((log.frames["id"][log.frames["is_tx"]] == fid).sum())

        def heard(log: tdc_hil.Log, fid: int) -> int:
            return int((log.frames["id"][~log.frames["is_tx"]] == fid).sum())

        assert [sent(four, 0x200 + n) for n in range(1, 6)] == [sent(one, 0x201)] * 4 + [0]
        assert [heard(four, 0x180 + n) for n in range(1, 5)] == [heard(one, 0x181)] * 4
        assert heard(four, 0x290) == heard(one, 0x290) and heard(four, 0x310) == heard(one, 0x310)


def test_an_axis_adds_its_command_and_its_encoder_to_the_bus_load(tmp_path: Path) -> None:
    """The bus load of n axes, counted from the frames the run sent and heard (the exact bits of each,
    as canframelen counts them), is what the run reports; past three axes a classic 1 Mbit/s bus
    cannot carry the frame set at 1 kHz, and the run says so in a note."""
    loads = {}
    for n in (1, 2, 4, 6):
        proc = cli("run", "-e", str(links(n)), "-c", "pid", "--set", SHORT[0], "--out", str(tmp_path / str(n)),
                   "--json")
        assert proc.returncode == 0, proc.stderr
        run = json.loads(proc.stdout)["runs"][0]
        log = tdc_hil.open_log(run["mcap"])
        bits = sum(frame_bits(int(i), bytes(d)[:int(c)]) for i, c, d in
                   zip(log.frames["id"], log.frames["dlc"], log.frames["data"], strict=True))
        cyclic = [int(i) for i in log.frames["id"] if classify(int(i)) is not None
                  and classify(int(i))[0] in (Function.TORQUE_CMD, Function.ENCODER)]
        assert len(cyclic) >= 2 * n * 1500
        loads[n] = run["bus_load_nominal_pct"]
        # the run's own count is these frames' bits: the log holds every frame of the run, from
        # before the first tick (the handshake) to after the last (the disable); the ticks' own more
        assert 0.98 * run["bus_load_pct"] * 1e6 * 1.5 / 100 <= bits, (bits, run["bus_load_pct"])
        said = "classic CAN bus" in proc.stderr and "would not carry it" in proc.stderr
        assert said == (loads[n] > 100.0), (n, loads[n], proc.stderr)
    step = loads[2] - loads[1]
    assert step > 0 and abs((loads[6] - loads[4]) - 2 * step) < 0.5, loads    # linear in the axes
    assert loads[2] < 100.0 < loads[4]


def test_six_axes_run_in_lockstep_and_say_what_they_cost(tmp_path: Path) -> None:
    doc = cli_json("run", "-e", str(links(6)), "-c", "pid,afc,tdcivf", "--set", SHORT[0], "--no-log")
    for run in doc["runs"]:
        assert run["ticks"] == 1500 and run["timing"]["lost_replies"] == 0, run
        assert run["max_abs_error_rad"] < 0.1, run
        assert run["timing"]["rate_hz"] > 0


def test_links_config_errors_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="1 to 15 links"):
        LinksConfig(links=())
    with pytest.raises(ValueError, match="1 to 15 links"):
        LinksConfig(links=(PlantConfig(),) * 16)
    proc = cli("run", "-e", str(links(2)), "-c", "tdcivf", "--set", "experiment.task=impedance")
    line = assert_one_line_error(proc, 2)
    assert "independent links" in line and "Jacobian" in line, line
    bad = tmp_path / "bad.yaml"
    bad.write_text(links(2).read_text().replace("inertia: 1,", "inertia: -1,", 1))
    line = assert_one_line_error(cli("run", "-e", str(bad), "-c", "pid"), 2)
    assert "plant.links[0].inertia: must be > 0" in line, line
    with pytest.raises(ConfigError):
        tdc_hil.load_experiment(bad)


@pytest.mark.multiprocess
def test_four_axes_realtime_over_udp_multicast(tmp_path: Path) -> None:
    """Two processes, one drive node per axis: the run completes (a shared host may lose a reply to a
    stall, trips widened; the timing targets are the benchmark's)."""
    from conftest import STALL_TOLERANT

    proc = cli("run", "-e", str(links(4)), "-c", "tdcivf", "--bus", "udp_multicast:239.74.163.17", "--set",
               "experiment.duration=2", *STALL_TOLERANT, "--no-log", "--json", isolated=True)
    assert proc.returncode == 0, proc.stderr
    run = json.loads(proc.stdout)["runs"][0]
    assert run["ticks"] == 2000 and run["mode"] == "realtime"
    # complete replies (every encoder of the four nodes and the F/T force of one seq) came, and nothing
    # the bench rejected; no tracking or timing figure: on this shared host a stall of either process
    # decides those (the benchmark measures them)
    assert run["frames"]["replies"] > 0, run
    assert run["frames"]["bad_frames"] == 0 and run["frames"]["id_conflicts"] == 0, run["frames"]


def test_independent_links_step_as_their_single_links() -> None:
    """The plant: joint i is a FrictionArm of links[i], stepped with torque i, the others untouched by it."""
    from firmware_sim.links import IndependentLinks, build_plant
    from firmware_sim.plant import FrictionArm

    cfg = tdc_hil.load_experiment(links(4)).plant
    assert isinstance(cfg, LinksConfig)
    plant, lever = build_plant(cfg)
    assert isinstance(plant, IndependentLinks) and lever == cfg.links[-1].length
    singles = [FrictionArm(link) for link in cfg.links]
    torques = [30.0, -5.0, 12.5, 0.0]
    for k in range(200):
        plant.advance(np.array(torques) * np.sin(k / 20.0), 0.001)
        for arm, tau in zip(singles, torques, strict=True):
            arm.advance(float(tau * np.sin(k / 20.0)), 0.001)
    assert plant.position.tolist() == [a.position for a in singles]
    assert plant.velocity.tolist() == [a.velocity for a in singles]
    assert plant.time == singles[0].time and plant.energy() == sum(a.energy() for a in singles)
    with pytest.raises(ValueError, match="3 torques for 4 links"):
        plant.advance([1.0, 2.0, 3.0], 0.001)
    one, _ = build_plant(LinksConfig(links=(cfg.links[0],)))
    assert isinstance(one, FrictionArm)       # one link is the chapter's arm itself


def test_a_drive_of_n_axes_runs_a_tick_once_every_axis_commanded_it() -> None:
    """The drive collects one command per axis with one seq; a newer seq before the set is complete
    runs the old set with the missing axis's torque held (counted), a second command for an axis in
    one set is stale."""
    from firmware_sim.drive import DriveNode
    from tdc_hil.config.files import load_drive_file
    from tdc_hil.wire.frames import ENABLE, Codec

    cfg = load_drive_file(links(4))
    sent: list[tuple[int, bytes]] = []
    node = DriveNode(cfg, lambda fid, data: sent.append((fid, data)), lambda: 0.0, "lockstep")
    codec = Codec(cfg.drive.encoder_counts_per_rev)

    def tick(seq: int, torques: dict[int, float]) -> None:
        for axis, tau in torques.items():
            node.handle_frame(*codec.torque_command(1 + axis, seq, tau, ENABLE))

    every = {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0}
    tick(1, every)
    tick(2, every)                               # taken on as master, enabled
    assert node.counters.commands == 1 and node.applied_torque == pytest.approx([1.0, 2.0, 3.0, 4.0])
    sent.clear()
    tick(3, {0: 5.0, 1: 6.0, 3: 8.0})            # axis 2's command of seq 3 never comes
    assert node.counters.commands == 1 and not sent
    tick(4, every)                               # seq 4 begins: seq 3 runs with axis 2's torque held
    assert node.counters.incomplete_sets == 1 and node.counters.commands == 3
    encoders = [(fid, data) for fid, data in sent if 0x181 <= fid <= 0x184]
    assert len(encoders) == 8 and node.applied_torque == pytest.approx([1.0, 2.0, 3.0, 4.0])
    tick(5, {0: 1.0})
    tick(5, {0: 9.0})                            # axis 0 twice in one set
    assert node.counters.stale_commands == 1
    tick(5, {1: 2.0, 2: 3.0, 3: 4.0})
    assert node.counters.commands == 4 and node.applied_torque == pytest.approx([1.0, 2.0, 3.0, 4.0])
