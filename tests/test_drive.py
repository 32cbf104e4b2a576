"""The simulated drive as a CAN node: state machine, saturation, limits, watchdog, bad frames."""

from __future__ import annotations

import pytest

from firmware_sim.drive import TRANSITIONS, DriveNode, Event
from tdc_hil.config.experiment import DriveConfig, DrivePlantFile, FaultInjectionConfig, PlantConfig
from tdc_hil.wire.frames import Codec, Control, DriveFault, DriveState, Encoder, FaultCode, FtForce, Status

codec = Codec()


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def make(mode: str = "lockstep", **drive: object):  # type: ignore[no-untyped-def]
    sent: list[tuple[int, bytes]] = []
    clock = FakeClock()
    cfg = DrivePlantFile(PlantConfig(coulomb=0.0, viscous=1.0, gravity=0.0, spring=0.0),
                         DriveConfig(**drive), seed=3, rate_hz=1000.0)  # type: ignore[arg-type]
    node = DriveNode(cfg, lambda i, d: sent.append((i, d)), clock, mode)  # type: ignore[arg-type]
    command(node, 0, 0.0, Control.NONE)   # a master introduces itself: its next command (seq 1) is acted on
    return node, sent, clock


def command(node: DriveNode, seq: int, torque: float, control: int = Control.ENABLE) -> None:
    node.handle_frame(*codec.torque_command(node.node, seq, torque, control))


def replies(sent: list[tuple[int, bytes]]) -> list[object]:
    return [codec.decode(i, d) for i, d in sent]


def test_transition_table_is_the_whole_state_machine() -> None:
    assert TRANSITIONS[(DriveState.DISABLED, Event.ENABLE)] is DriveState.ENABLED
    assert TRANSITIONS[(DriveState.FAULT, Event.RESET)] is DriveState.DISABLED
    assert (DriveState.FAULT, Event.ENABLE) not in TRANSITIONS  # a fault must be reset first


def test_every_command_is_answered_with_encoder_and_ft() -> None:
    node, sent, _ = make()
    command(node, 1, 0.0)
    enc, force, moment = replies(sent)
    assert isinstance(enc, Encoder) and enc.seq == 1 and enc.state is DriveState.ENABLED
    assert isinstance(force, FtForce) and force.seq == 1 and moment.seq == 1  # type: ignore[attr-defined]
    assert node.plant.time == pytest.approx(1e-3)  # lockstep: one period per command


def test_torque_is_saturated_and_flagged() -> None:
    node, sent, _ = make(torque_limit=50.0)
    command(node, 1, 80.0)
    assert node.applied_torque == 50.0
    enc = replies(sent)[0]
    assert enc.status & Status.SATURATED  # type: ignore[attr-defined]
    assert node.counters.saturated == 1


def test_position_limit_faults_and_takes_torque_off() -> None:
    node, sent, _ = make(position_limits=(-0.01, 0.01), torque_limit=300.0)
    for seq in range(1, 200):
        command(node, seq, 100.0)
        if node.state is DriveState.FAULT:
            break
    assert node.state is DriveState.FAULT and node.fault_code is FaultCode.POSITION_LIMIT
    faults = [v for v in replies(sent) if isinstance(v, DriveFault)]
    assert faults and faults[0].code == FaultCode.POSITION_LIMIT
    command(node, seq + 1, 100.0)  # ignored: not enabled
    assert node.applied_torque == 0.0 and node.state is DriveState.FAULT
    command(node, seq + 2, 0.0, Control.FAULT_RESET)
    assert node.state is DriveState.DISABLED


def test_overspeed_faults_before_the_position_limit() -> None:
    """A runaway (full torque, nothing holding the arm back) trips on speed long before the limits."""
    node, sent, _ = make(velocity_limit=2.0, torque_limit=300.0)
    for seq in range(1, 200):
        command(node, seq, 300.0)
        if node.state is DriveState.FAULT:
            break
    assert node.fault_code is FaultCode.OVERSPEED and node.applied_torque == 0.0   # off at the trip
    faults = [v for v in replies(sent) if isinstance(v, DriveFault)]
    assert faults[0].code == FaultCode.OVERSPEED and 2.0 < faults[0].detail / 100 < 2.5
    assert abs(node.plant.position) < 0.05                      # tripped within a few cm of travel
    command(node, seq + 1, 300.0)
    assert node.applied_torque == 0.0                           # torque off, stays off until reset


def test_a_controller_stall_under_the_watchdog_trips_on_speed() -> None:
    """Realtime: a controller that stalls for 90 ms (under the 100 ms watchdog) after commanding a large
    torque leaves it applied for 90 ms; the next command finds the arm too fast and the drive trips."""
    node, sent, clock = make("realtime", velocity_limit=10.0, torque_limit=300.0)
    command(node, 1, 0.0)
    clock.t += 0.001
    command(node, 2, 200.0)
    clock.t += 0.090                                   # the stall: 200 Nm held on a 1 kg m^2 link
    command(node, 3, 200.0)
    assert node.state is DriveState.FAULT and node.fault_code is FaultCode.OVERSPEED
    assert node.applied_torque == 0.0


@pytest.mark.parametrize("stopped_mid_command", [False, True])
def test_a_drive_stopped_itself_faults_on_its_queued_commands_and_applies_none(stopped_mid_command: bool) -> None:
    """Realtime, the drive's own process stopped (SIGSTOP) for 2 s while its master went on commanding:
    when it runs again the first queued command finds the watchdog expired; it and every command after
    it leave the torque off and are answered by no ENABLED encoder. Stopped in the middle of a command
    (its clock read, its reply not yet sent), that one reply goes out late, as computed before the stop,
    and is the only ENABLED one: the queued commands after it fault the drive as before."""
    node, sent, clock = make("realtime", watchdog_periods=250)
    for seq in range(1, 11):
        command(node, seq, 5.0)
        clock.t += 0.001
    if stopped_mid_command:        # the clock is read at the command's start, the stop comes after it
        real = clock.t
        reads = iter([real])
        node.clock = lambda: next(reads, real + 2.0)  # type: ignore[method-assign]
        command(node, 11, 5.0)
        first = 12
    else:
        clock.t += 2.0
        first = 11
    n = len(sent)
    for seq in range(first, first + 250):             # what waited in the drive's socket
        command(node, seq, 5.0)
    later = replies(sent[n:])
    assert isinstance(later[0], DriveFault) and later[0].code == FaultCode.WATCHDOG
    assert not any(isinstance(v, Encoder) and v.state is DriveState.ENABLED for v in later)
    assert node.state is DriveState.FAULT and node.applied_torque == 0.0
    enabled = [v for v in replies(sent) if isinstance(v, Encoder) and v.state is DriveState.ENABLED]
    assert [e.seq for e in enabled] == list(range(1, 12 if stopped_mid_command else 11))  # type: ignore[attr-defined]


def test_watchdog_realtime_takes_torque_off_and_accepts_a_reset() -> None:
    node, sent, clock = make("realtime", watchdog_periods=20)
    command(node, 1, 5.0)
    clock.t += 0.010
    node.poll()
    assert node.state is DriveState.ENABLED
    clock.t += 0.011  # 21 ms since the last command
    node.poll()
    assert node.state is DriveState.FAULT and node.fault_code is FaultCode.WATCHDOG
    assert node.applied_torque == 0.0
    assert any(isinstance(v, DriveFault) and v.code == FaultCode.WATCHDOG for v in replies(sent))
    command(node, 2, 0.0, Control.FAULT_RESET | Control.ENABLE)
    assert node.state is DriveState.ENABLED


def test_stale_duplicate_and_out_of_order_commands_are_dropped() -> None:
    node, sent, _ = make()
    command(node, 1, 1.0)
    command(node, 10, 1.0)      # enabled: a jump within the window (8 commands lost)
    assert node.counters.skipped_commands == 8
    n = len(sent)
    command(node, 10, 1.0)      # duplicate
    command(node, 9, 1.0)       # older
    assert len(sent) == n and node.counters.stale_commands == 2
    command(node, 13, 1.0)      # a gap of two
    assert node.counters.skipped_commands == 8 + 2 and len(sent) == n + 3


def test_junk_frames_are_counted_and_change_nothing() -> None:
    node, sent, _ = make()
    command(node, 1, 2.0)
    before = (node.applied_torque, node.plant.time, len(sent))
    fid, data = codec.torque_command(1, 2, 50.0, Control.ENABLE)
    node.handle_frame(fid, data[:7] + bytes([data[7] ^ 0xFF]))   # bad crc
    node.handle_frame(fid, data[:6])                              # wrong dlc
    node.handle_frame(0x7FF, bytes(8))                            # unknown id
    node.handle_frame(*codec.torque_command(2, 2, 50.0, 1))        # another node's command
    node.handle_frame(0x80000123, bytes(8))                       # extended id
    assert (node.applied_torque, node.plant.time, len(sent)) == before
    c = node.counters
    assert (c.bad_frames, c.unknown_frames, c.foreign_frames) == (2, 2, 1)


def test_fault_injection_drops_and_delays_replies_reproducibly() -> None:
    def run() -> tuple[int, int]:
        node, sent, clock = make("realtime", faults=FaultInjectionConfig(drop_pct=20, delay_pct=10, delay=0.002))
        for seq in range(1, 501):
            command(node, seq, 0.0)
            clock.t += 0.001
            node.poll()
        return node.counters.dropped_replies, node.counters.delayed_replies

    dropped, delayed = run()
    assert 60 < dropped < 140 and 20 < delayed < 80
    assert run() == (dropped, delayed)


def test_brake_holds_a_disabled_arm() -> None:
    node, _, _ = make()
    node.plant.position = 0.5
    command(node, 1, 10.0, Control.NONE)
    assert node.plant.position == 0.5 and node.applied_torque == 0.0


def test_watchdog_shorter_than_the_heartbeat_is_not_delayed_by_it() -> None:
    node, sent, clock = make("realtime", watchdog_periods=20, heartbeat_interval=0.5)
    node.poll()                  # an idle drive: next timer is the heartbeat, 0.5 s away
    clock.t += 0.05
    command(node, 1, 1.0)        # enabled now; its watchdog is 20 ms
    clock.t += 0.025
    node.poll()
    assert node.state.name == "FAULT" and node.fault_code.name == "WATCHDOG"


# ------------------------------------------------------------------ which commands are acted on
def _fresh(mode: str = "lockstep", **drive: object):  # type: ignore[no-untyped-def]
    """A drive that has heard nothing yet."""
    sent: list[tuple[int, bytes]] = []
    clock = FakeClock()
    cfg = DrivePlantFile(PlantConfig(coulomb=0.0, viscous=1.0, gravity=0.0, spring=0.0),
                         DriveConfig(**drive), seed=3, rate_hz=1000.0)  # type: ignore[arg-type]
    return DriveNode(cfg, lambda i, d: sent.append((i, d)), clock, mode), sent  # type: ignore[arg-type]


def test_a_single_valid_command_never_enables_the_drive() -> None:
    """A frame that passes every check (a rogue node, a lucky random frame) is only heard: a master is
    taken on with two consecutive commands, the second acted on."""
    node, sent = _fresh()
    command(node, 4711, 100.0)
    assert node.state is DriveState.DISABLED and node.applied_torque == 0.0 and sent == []
    assert node.plant.time == 0.0 and node.counters.unconfirmed_commands == 1
    command(node, 9, 100.0)                      # not the next one either
    assert node.state is DriveState.DISABLED and sent == []
    command(node, 10, 100.0)                     # the second of two consecutive: a master
    assert node.state is DriveState.ENABLED and node.applied_torque == pytest.approx(100.0) and len(sent) == 3


def test_a_flood_of_random_frames_on_the_command_id_applies_no_torque() -> None:
    """Random payloads on the drive's own command id: the CRC and the control bits stop almost all; the
    few that pass carry random seqs, which only a consecutive pair (1 in 65 536) could act on."""
    import random

    rng = random.Random(5)
    node, sent = _fresh()
    fid = codec.torque_command(1, 0, 0.0, 0)[0]
    for _ in range(50000):
        node.handle_frame(fid, bytes(rng.randrange(256) for _ in range(rng.choice((8, 8, 8, 7, 3)))))
    c = node.counters
    assert c.commands == 0 and node.applied_torque == 0.0 and node.plant.time == 0.0 and sent == []
    assert c.bad_frames > 49000 and c.unconfirmed_commands + c.stale_commands == 50000 - c.bad_frames


def test_a_second_master_while_enabled_faults_the_drive_and_copies_do_not() -> None:
    node, sent, _ = make()
    for seq in range(1, 6):
        command(node, seq, 5.0)
    for seq in range(1, 6):
        command(node, seq, 5.0)                  # copies of what was acted on: stale, harmless
    assert node.state is DriveState.ENABLED and node.counters.stale_commands == 5
    command(node, 30000, 50.0)                   # another stream, far ahead of ours
    assert node.state is DriveState.ENABLED and node.applied_torque == 5.0
    command(node, 30001, 50.0)                   # ... and its next command: two masters
    assert node.state is DriveState.FAULT and node.fault_code is FaultCode.ID_CONFLICT
    assert node.applied_torque == 0.0
    assert any(isinstance(v, DriveFault) and v.code == FaultCode.ID_CONFLICT for v in replies(sent))


def test_a_plant_that_diverges_faults_the_drive_and_reports_its_last_state() -> None:
    sent: list[tuple[int, bytes]] = []
    clock = FakeClock()
    # the configuration refuses a plant its integrator cannot step stably: made valid, then shrunk to a
    # 1e-12 kg m^2 link behind its back, the way a plant that diverges anyway would
    plant = PlantConfig(coulomb=0.0, viscous=10.0, gravity=0.0, spring=0.0)
    object.__setattr__(plant, "inertia", 1e-12)
    cfg = DrivePlantFile(plant,
                         DriveConfig(torque_limit=300.0, position_limits=(-1e30, 1e30), velocity_limit=1e30),
                         seed=3, rate_hz=1000.0)
    node = DriveNode(cfg, lambda i, d: sent.append((i, d)), clock, "lockstep")
    command(node, 0, 0.0, Control.NONE)
    for seq in range(1, 50):
        command(node, seq, 100.0)
    assert node.state is DriveState.FAULT and node.fault_code is FaultCode.DIVERGED
    decoded = replies(sent)
    assert any(isinstance(v, DriveFault) and v.code == FaultCode.DIVERGED for v in decoded)
    encoders = [v for v in decoded if isinstance(v, Encoder)]
    assert encoders[-1].state is DriveState.FAULT
    command(node, 50, 0.0, Control.FAULT_RESET)   # a diverged plant cannot be reset back into service
    assert node.state is DriveState.FAULT
