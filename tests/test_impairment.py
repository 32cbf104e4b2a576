"""The link impairment (tdc_hil/wire/impairment.py, link.impairment): the per-frame model, its lockstep
semantics in simulated time (the drive's period run by the link, commands applied from their arrival,
replies a whole tick late), bit-identical repetition, late replies as the newest sample, realtime."""

from __future__ import annotations

import math
import statistics
from typing import Any

import numpy as np
import pytest
from conftest import S4, STALL_TOLERANT

from tdc_hil.config.experiment import DrivePlantFile, PlantConfig
from tdc_hil.config.files import load_experiment
from tdc_hil.config.link import PathImpairmentConfig
from tdc_hil.errors import ConfigError, UserError
from tdc_hil.loop.bench import run_one
from tdc_hil.loop.clock import FakeClock
from tdc_hil.loop.tdc.replies import ReplyTracker
from tdc_hil.wire.frames import ENABLE, Codec, DriveState, FaultCode
from tdc_hil.wire.impairment import PathModel
from tdc_hil.wire.ports import parse_bus_spec

EMBEDDED = parse_bus_spec(None)
T = 0.001
SHORT = "experiment.duration=1.5"


class Rows:
    """A sink that keeps every tick row."""

    def __init__(self, fields: tuple[str, ...]) -> None:
        self.fields = fields
        self.rows: list[tuple[float, ...]] = []

    def tick(self, row: tuple[float, ...]) -> None:
        self.rows.append(row)

    def table(self, leave_out: tuple[str, ...] = ("rtt",)) -> np.ndarray:
        keep = [i for i, f in enumerate(self.fields) if f not in leave_out]
        return np.array(self.rows)[:, keep]


def run(controller: str, *overrides: str, path: Any = S4, mode: str = "lockstep",
        clock: Any = None) -> tuple[Any, Rows]:
    exp = load_experiment(str(path), list(overrides), (controller,))
    sinks: list[Rows] = []

    def factory(fields: tuple[str, ...], pid: int | None) -> Rows:
        sinks.append(Rows(fields))
        return sinks[-1]

    result, _ = run_one(exp, controller, EMBEDDED, mode, sink_factory=factory, clock=clock)  # type: ignore[arg-type]
    return result, sinks[0]


def path_model(**kw: Any) -> PathModel:
    return PathModel(PathImpairmentConfig(**kw), 7, "reply", T)


# --------------------------------------------------------------------------------- the model
def test_bernoulli_loss_rate_and_common_random_numbers() -> None:
    n = 20000
    lost: dict[float, set[int]] = {}
    for p in (0.05, 0.10, 0.20):
        m = path_model(loss=p)
        lost[p] = {i for i in range(n) if m.fate() is None}
        assert abs(len(lost[p]) / n - p) < 0.01, (p, len(lost[p]) / n)
        assert m.counters() == {"frames": n, "lost": len(lost[p]), "reordered": 0}
    # the same stream of draws: the frames lost at 5 % are among those lost at 10 %, and those at 20 %
    assert lost[0.05] <= lost[0.10] <= lost[0.20]


def test_gilbert_elliott_has_the_rate_and_the_mean_burst_it_is_given() -> None:
    m = path_model(loss=0.1, loss_model="gilbert_elliott", burst_length=4.0)
    fates = [m.fate() is None for _ in range(100000)]
    assert abs(sum(fates) / len(fates) - 0.1) < 0.01
    bursts = _bursts(fates)
    assert abs(statistics.mean(bursts) - 4.0) < 0.3, statistics.mean(bursts)
    independent = path_model(loss=0.1)
    assert statistics.mean(_bursts([independent.fate() is None for _ in range(100000)])) < 1.2


def _bursts(fates: list[bool]) -> list[int]:
    out, n = [], 0
    for lost in fates:
        if lost:
            n += 1
        elif n:
            out.append(n)
            n = 0
    return out


def test_jitter_distributions_and_reordering() -> None:
    for kind, mean in (("uniform", 0.5e-3), ("exponential", 1e-3), ("half_normal", 1e-3 * math.sqrt(2 / math.pi))):
        m = path_model(delay=2e-3, jitter=1e-3, jitter_distribution=kind)
        draws = [m.fate() for _ in range(20000)]
        extra = [d - 2e-3 for d in draws if d is not None]
        assert min(extra) >= 0.0 and abs(statistics.mean(extra) - mean) < 0.05 * mean, kind
        if kind == "uniform":
            assert max(extra) <= 1e-3
    m = path_model(reorder=0.1)
    draws = [m.fate() for _ in range(20000)]
    assert set(draws) == {0.0, T} and abs(draws.count(T) / len(draws) - 0.1) < 0.01
    assert m.counters()["reordered"] == draws.count(T)


def test_an_unreachable_burst_loss_is_a_config_error() -> None:
    with pytest.raises(ValueError, match="not reachable"):
        PathImpairmentConfig(loss=0.6, loss_model="gilbert_elliott", burst_length=1.0)
    with pytest.raises(ConfigError, match="loss"):
        load_experiment(str(S4), ["link.impairment.reply.loss=1.5"])


# ------------------------------------------------------------------------- lockstep, exactly
def test_a_clean_impaired_link_is_the_plain_link_to_the_bit() -> None:
    plain, a = run("tdcivf", SHORT)
    clean, b = run("tdcivf", SHORT, "link.impairment.seed=5")
    assert plain.fault is None and clean.fault is None and len(a.rows) == 1500
    assert np.array_equal(a.table(), b.table())
    assert clean.frames["link_command_frames"] == 1500 and clean.frames["link_reply_lost"] == 0


IMPAIRED = ("link.impairment.seed=11", "link.impairment.command.delay=0.0013",
            "link.impairment.command.jitter=0.0007", "link.impairment.command.reorder=0.05",
            "link.impairment.command.loss=0.05", "link.impairment.reply.delay=0.0004",
            "link.impairment.reply.jitter=0.0009", "link.impairment.reply.jitter_distribution=exponential",
            "link.impairment.reply.loss=0.08", "link.impairment.reply.loss_model=gilbert_elliott")


def test_an_impaired_lockstep_run_is_bit_identical_when_repeated() -> None:
    first, a = run("tdcivf", SHORT, *IMPAIRED)
    again, b = run("tdcivf", SHORT, *IMPAIRED)
    assert first.fault is None and len(a.rows) == 1500
    assert np.array_equal(a.table(), b.table())
    assert first.frames == again.frames
    f = first.frames
    assert f["link_command_lost"] > 0 and f["link_reply_lost"] > 0 and f["link_command_reordered"] > 0
    assert 0 < int(np.sum(np.array(a.rows)[:, a.fields.index("stale")])) < 1500
    other, c = run("tdcivf", SHORT, *IMPAIRED, "link.impairment.seed=12")
    assert not np.array_equal(a.table(), c.table())  # the seed is the model's, and it matters


def test_reply_delays_count_in_whole_ticks_and_command_delays_in_fractions() -> None:
    """A reply that arrives after a tick's instant is the next tick's sample: half a period of reply
    delay is a whole one, to the bit. A command acts from its arrival in the drive's period: half a
    period lies between none and a whole one. A whole period on either path is the same loop (the arm
    starts at rest, where one more period of zero torque changes nothing)."""
    whole, a = run("tdcivf", SHORT, "link.impairment.reply.delay=0.001")
    half, b = run("tdcivf", SHORT, "link.impairment.reply.delay=0.0005")
    assert np.array_equal(a.table(), b.table())
    command, c = run("tdcivf", SHORT, "link.impairment.command.delay=0.001")
    motion = [a.fields.index(n) for n in ("t", "theta_d", "theta", "velocity", "acceleration", "torque", "error")]
    assert np.array_equal(np.array(a.rows)[:, motion], np.array(c.rows)[:, motion])
    none, _ = run("tdcivf", SHORT, "link.impairment.seed=1")
    frac, _ = run("tdcivf", SHORT, "link.impairment.command.delay=0.0005")
    assert none.tracking.max < frac.tracking.max < command.tracking.max, (none.tracking, frac.tracking, command.tracking)
    assert command.frames["late_replies"] >= 1490 and command.frames["replies"] <= 10


def test_without_using_late_replies_a_whole_period_of_delay_loses_every_reply() -> None:
    held, _ = run("tdcivf", SHORT, "link.impairment.command.delay=0.001", "runtime.late_replies=hold")
    assert held.fault is not None and "replies missed in a row" in held.fault


# --------------------------------------------------------------------------- the drive's period
def drive(**plant: Any) -> Any:
    from firmware_sim.drive import DriveNode

    sent: list[tuple[int, bytes]] = []
    node = DriveNode(DrivePlantFile(PlantConfig(**plant), rate_hz=1000.0), lambda i, d: sent.append((i, bytes(d))),
                     lambda: 0.0, "lockstep")
    return node, sent


def introduce(node: Any, codec: Codec) -> None:
    """A master takes the drive on as the controller does (protocol v3): a command the drive hears but
    does not act on, then the enable right after it."""
    node.cycle([(0.0, *codec.torque_command(1, 1, 0.0, 0))])
    node.cycle([(0.0, *codec.torque_command(1, 2, 0.0, ENABLE))])


def test_a_command_acts_from_its_arrival_in_the_period() -> None:
    from firmware_sim.plant import FrictionArm

    codec = Codec()
    node, sent = drive(coulomb=0.0)
    introduce(node, codec)
    assert node.state is DriveState.ENABLED
    sent.clear()
    node.cycle([(0.0003, *codec.torque_command(1, 3, 40.0, ENABLE))])
    ref = FrictionArm(PlantConfig(coulomb=0.0))
    ref.advance(0.0, 0.001)     # the introduction's period (not acted on: the torque held is zero)
    ref.advance(0.0, 0.001)     # the enable's
    ref.advance(0.0, 0.0003)
    ref.advance(40.0, 0.001 - 0.0003)  # the rest of the period
    assert node.plant.position == ref.position and node.plant.velocity == ref.velocity
    assert [codec.decode(i, d).seq for i, d in sent] == [3, 3, 3]  # answered, at the period's end


def test_periods_without_a_command_trip_the_watchdog_in_simulated_time() -> None:
    codec = Codec()
    node, sent = drive()
    introduce(node, codec)
    for _ in range(node.cfg.drive.watchdog_periods - 1):
        node.cycle([])
    assert node.state is DriveState.ENABLED
    node.cycle([])
    assert node.state is DriveState.FAULT and node.fault_code is FaultCode.WATCHDOG


# ----------------------------------------------------------------------------- late replies
def test_a_late_reply_stands_in_for_the_awaited_one_when_newer() -> None:
    codec = Codec()
    for use in (True, False):
        t = ReplyTracker(codec, [1], 0x10, use_late=use)
        t.expect(5)
        for fid, data in (codec.encoder(1, 3, 1000, int(DriveState.ENABLED)), codec.ft_force(0x10, 3, 0.0, 1.0, 0.0)):
            assert not t.take(fid, data)
        assert t.sample.positions == ([codec.position(1000)] if use else None)
        t.expect(6)
        t.take(*codec.encoder(1, 2, 2000, int(DriveState.ENABLED)))  # older than the sample used: ignored
        t.take(*codec.ft_force(0x10, 2, 0.0, 1.0, 0.0))
        assert t.sample.positions is None
        for fid, data in (codec.encoder(1, 6, 3000, int(DriveState.ENABLED)), codec.ft_force(0x10, 6, 0.0, 2.0, 0.0)):
            done = t.take(fid, data)
        assert done and t.sample.positions == [codec.position(3000)]
        assert t.frames()["late_replies"] == 2


# ---------------------------------------------------------------------------- where it runs
def test_lockstep_impairment_needs_the_embedded_bench_and_realtime_the_real_clock() -> None:
    exp = load_experiment(str(S4), ["link.impairment.command.delay=0.001"])
    with pytest.raises(UserError, match="embedded bench"):
        run_one(exp, "pid", parse_bus_spec("virtual:impaired"), "lockstep")
    with pytest.raises(UserError, match="simulated clock"):
        run_one(exp, "pid", EMBEDDED, "realtime", clock=FakeClock())


def test_a_realtime_impaired_run_adds_its_delay_to_the_machines() -> None:
    stall = [s for s in STALL_TOLERANT if s != "--set"]
    result, rows = run("tdcivf", "experiment.duration=1.0", "link.impairment.command.delay=0.002", *stall,
                       mode="realtime")
    assert result.fault is None and result.ticks == 1000
    assert result.frames["link_command_frames"] >= 1000
    stale = np.array(rows.rows)[:, rows.fields.index("stale")]
    assert result.frames["late_replies"] > 500      # 2 ms of command delay: answers come two ticks on
    # and stand in as the newest sample: without them every tick would be stale (its own reply is two
    # ticks away); a loaded host leaves more ticks without any (52.6 % in one CI-like run), so the margin
    # is wide
    assert float(np.mean(stale)) < 0.9
