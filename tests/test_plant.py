"""The friction arm: energy, stiction, break-away, the wall, the push."""

from __future__ import annotations

import math

import pytest

from firmware_sim.plant import FrictionArm, push_force
from tdc_hil.config.experiment import PlantConfig, PushConfig, WallConfig


def arm(**kw: object) -> FrictionArm:
    return FrictionArm(PlantConfig(**kw))  # type: ignore[arg-type]


def test_frictionless_pendulum_keeps_its_energy() -> None:
    # 10 s of free swing from 0.5 rad; semi-implicit Euler at 10 kHz keeps the energy bounded.
    # Tolerance: 0.1 % of the initial energy at any sample (measured error is ~3e-4 relative).
    a = arm(viscous=0.0, coulomb=0.0, initial_position=0.5)
    e0 = a.energy()
    worst = 0.0
    for _ in range(10_000):
        a.advance(0.0, 1e-3)
        worst = max(worst, abs(a.energy() - e0) / e0)
    assert worst < 1e-3, worst
    assert a.time == pytest.approx(10.0)


def test_torque_below_coulomb_does_not_move_a_resting_arm() -> None:
    a = arm(gravity=0.0, spring=0.0, viscous=10.0, coulomb=20.0)
    for _ in range(2000):
        a.advance(19.9, 1e-3)
    assert a.position == 0.0 and a.velocity == 0.0 and a.stuck
    assert a.friction_torque == pytest.approx(19.9)  # static friction balances the push


def test_torque_just_above_coulomb_moves_it() -> None:
    a = arm(gravity=0.0, spring=0.0, viscous=10.0, coulomb=20.0)
    for _ in range(2000):
        a.advance(20.1, 1e-3)
    # net 0.1 Nm against I = 1 and C_v = 10: terminal velocity 0.01 rad/s
    assert a.velocity > 0.0 and a.position > 0.0
    assert a.velocity == pytest.approx(0.01, rel=0.05)


def test_stiction_above_coulomb_needs_the_break_away_torque() -> None:
    a = arm(gravity=0.0, spring=0.0, viscous=1.0, coulomb=10.0, stiction=15.0, stribeck_velocity=0.05)
    a.advance(14.0, 0.5)
    assert a.position == 0.0
    a.advance(15.5, 0.5)
    assert a.position > 0.0


def test_the_arm_sticks_without_chattering() -> None:
    # released against gravity: it swings, friction stops it, and it stays stopped
    a = arm(viscous=0.0, coulomb=20.0, initial_position=0.3)
    signs = []
    for _ in range(3000):
        a.advance(0.0, 1e-3)
        signs.append(0 if a.velocity == 0.0 else (1 if a.velocity > 0 else -1))
    tail = signs[-1000:]
    assert all(s == 0 for s in tail), "should have stuck for good"
    changes = sum(1 for x, y in zip(signs, signs[1:]) if x and y and x != y)
    assert changes <= 3
    # mgl sin(th) must be below the break-away torque where it stuck
    c = a.cfg
    assert abs(c.mass * c.gravity * c.length * math.sin(a.position) + c.spring * a.position) <= c.coulomb


def test_friction_opposes_motion() -> None:
    a = arm(gravity=0.0, spring=0.0, viscous=5.0, coulomb=2.0, initial_velocity=1.0)
    e_prev = a.energy()
    for _ in range(200):
        a.advance(0.0, 1e-3)
        assert a.energy() <= e_prev + 1e-12
        e_prev = a.energy()
    assert a.velocity >= 0.0  # slows down, never reverses on its own


def test_the_wall_pushes_back_as_a_spring() -> None:
    wall = WallConfig(position=0.2, stiffness=12000.0, damping=0.4)
    a = arm(gravity=0.0, spring=0.0, viscous=0.0, coulomb=0.0, wall=wall, initial_position=0.25)
    assert a.wall_torque(0.25, 0.0) == pytest.approx(-12000 * 0.05)
    assert a.wall_torque(0.19, 0.0) == 0.0  # unilateral
    assert a.wall_torque(0.2001, -10.0) == 0.0  # never pulls
    # hold it against the wall with 60 Nm: it settles at th_e + 60 / K_e
    a = arm(gravity=0.0, spring=0.0, viscous=5.0, coulomb=0.0, wall=wall, initial_position=0.2)
    for _ in range(3000):
        a.advance(60.0, 1e-3)
    assert a.position == pytest.approx(0.2 + 60.0 / 12000.0, abs=1e-6)
    assert a.interaction_torque == pytest.approx(-60.0, rel=1e-3)


def test_push_profiles() -> None:
    assert push_force(PushConfig(shape="step", start=1.0, amplitude=5.0), 0.5) == 0.0
    assert push_force(PushConfig(shape="step", start=1.0, amplitude=5.0), 9.0) == 5.0
    assert push_force(PushConfig(shape="pulse", start=1.0, duration=1.0, amplitude=5.0), 2.5) == 0.0
    assert push_force(PushConfig(shape="half_sine", start=1.0, duration=2.0, amplitude=5.0), 2.0) == pytest.approx(5.0)
    a = arm(gravity=0.0, spring=0.0, viscous=1.0, coulomb=0.0,
            push=PushConfig(shape="step", start=0.0, amplitude=10.0))
    a.advance(0.0, 0.1)
    assert a.ext_torque == pytest.approx(10.0 * 0.35) and a.velocity > 0


def test_substeps_follow_the_configured_rate_and_the_brake_holds() -> None:
    a = arm(substep_hz=1000.0, viscous=0.0, coulomb=0.0, initial_position=0.5)
    b = arm(substep_hz=10000.0, viscous=0.0, coulomb=0.0, initial_position=0.5)
    a.advance(0.0, 0.01)
    b.advance(0.0, 0.01)
    assert a.position != b.position  # a different substep is a different integration
    c = arm(initial_position=0.5, coulomb=0.0)
    c.advance(100.0, 0.1, brake=True)
    assert c.position == 0.5 and c.velocity == 0.0 and c.time == pytest.approx(0.1)
