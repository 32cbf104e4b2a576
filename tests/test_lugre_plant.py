"""LuGre friction (Canudas de Wit, Olsson, Astrom, Lischinsky 1995) in the plant, and the optional plant
terms of the chapter's future work 2 (actuator saturation, backlash).

The LuGre model is checked against the 1995 paper's properties on the model object and on the arm
plant (the same numbers: the plant's inline loop is the model's step to the bit): the integrator
is stable where forward Euler diverges, a spring-pulled mass sticks and slips periodically with
frictional hysteresis (the paper's Fig. 3 setup), below break-away the bristles behave as a spring
with the model's own presliding curve, and at constant velocity the friction is the Stribeck curve.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from firmware_sim.drive import DriveNode
from firmware_sim.friction import Friction, LuGre
from firmware_sim.plant import FrictionArm
from tdc_hil.config.experiment import (
    BacklashConfig,
    DriveConfig,
    DrivePlantFile,
    LugreConfig,
    PlantConfig,
    explicit_oscillator_stable,
)
from tdc_hil.config.files import experiment_from_dict
from tdc_hil.errors import ConfigError
from tdc_hil.wire.frames import Codec, Control, Encoder, Status

# The 1995 paper's Table I (a 1 kg mass; read as rad and Nm on the unit-inertia "arm" below)
TABLE_I = LuGre(sigma0=1e5, sigma1=math.sqrt(1e5), sigma2=0.4, coulomb=1.0, stiction=1.5, stribeck_velocity=0.001)
# The chapter's arm carried over (firmware_sim.friction.LuGre, configs/experiments/lugre_arm.yaml)
ARM = LuGre(sigma0=1e5, sigma1=math.sqrt(1e5), sigma2=10.0, coulomb=20.0, stiction=30.0, stribeck_velocity=0.02)


def plant_for(model: LuGre, **kw: object) -> FrictionArm:
    """A horizontal arm (no gravity, no spring unless given) of unit inertia with ``model``'s friction."""
    cfg = dict(inertia=1.0, mass=0.0, gravity=0.0, spring=0.0, viscous=model.sigma2, coulomb=model.coulomb,
               stiction=model.stiction, stribeck_velocity=model.stribeck_velocity, friction="lugre",
               lugre=LugreConfig(sigma0=model.sigma0, sigma1=model.sigma1))
    cfg.update(kw)
    return FrictionArm(PlantConfig(**cfg))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the integrator
@pytest.mark.parametrize("h, v", [(1e-3, 1.0), (1e-4, 6.0)])
def test_forward_euler_on_the_bristles_diverges_where_the_exact_update_converges(h: float, v: float) -> None:
    """At constant velocity z relaxes at a = sigma0 |v| / g(v); forward Euler multiplies the error by
    1 - a h each step: a h = 5 at 1 ms and 1 rad/s, 3 at the plant's 0.1 ms substep and 6 rad/s
    (the drive trips at 10). The exact update contracts towards z_ss for any h."""
    target = ARM.level(v) / ARM.sigma0
    assert ARM.sigma0 * v * h / ARM.level(v) > 2.0
    euler = exact = 0.0
    euler_errors, exact_errors = [], []
    for _ in range(100):
        euler += h * ARM.bristle_rate(euler, v)
        exact = ARM.relax(exact, v, h)
        euler_errors.append(euler - target)
        exact_errors.append(exact - target)
    assert abs(euler_errors[-1]) > 1e20 * target                        # diverged ...
    assert all(a * b < 0 for a, b in zip(euler_errors, euler_errors[1:]))  # ... oscillating
    assert all(abs(b) <= abs(a) for a, b in zip(exact_errors, exact_errors[1:]))
    assert all(e <= 0.0 for e in exact_errors)                          # monotone, never past z_ss
    assert exact == pytest.approx(target, rel=1e-12)
    assert ARM.force(exact, v) == pytest.approx(ARM.steady_state(v), rel=1e-12)


def test_a_pushed_mass_blows_up_under_forward_euler_at_1ms_and_settles_with_the_plants_scheme() -> None:
    """40 Nm on the unit inertia from rest: forward Euler on (z, v) at 1 ms diverges within 0.1 s; the
    plant's scheme at 1 ms (model and arm plant with substep_hz 1000) settles on F_ss(v) = 40 Nm,
    v = 2 rad/s, exactly the steady state of the scheme at 0.1 ms."""
    h, torque = 1e-3, 40.0
    z = v = 0.0
    steps = 0
    while steps < 3000 and abs(v) < 1e6 and math.isfinite(z):
        rate = ARM.bristle_rate(z, v)
        v, z = v + h * (torque - (ARM.sigma0 * z + ARM.sigma1 * rate + ARM.sigma2 * v)), z + h * rate
        steps += 1
    assert steps < 100, "forward Euler should have diverged"
    z = v = 0.0
    for _ in range(3000):
        z, v, fric = ARM.step(z, v, torque, 1.0, h)
    assert v == pytest.approx(2.0, rel=1e-12) and fric == pytest.approx(torque, rel=1e-12)
    for hz in (1000.0, 10000.0):
        arm = plant_for(ARM, substep_hz=hz)
        for _ in range(3000):
            arm.advance(torque, 1e-3)
        assert arm.velocity == pytest.approx(2.0, rel=1e-12)
        assert arm.bristle == pytest.approx(ARM.level(2.0) / ARM.sigma0, rel=1e-12)


def test_the_explicit_part_is_checked_for_stability_when_the_config_is_read() -> None:
    """What stays explicit is the presliding oscillator (sigma0, sigma1 + sigma2 on the inertia): the
    arm is far inside the bound at 10 kHz and inside it at 1 kHz; a small inertia is refused."""
    assert explicit_oscillator_stable(1e-4, 1e5, math.sqrt(1e5) + 10.0, 1.0)
    assert explicit_oscillator_stable(1e-3, 1e5, math.sqrt(1e5) + 10.0, 1.0)
    assert not explicit_oscillator_stable(1e-4, 1e5, math.sqrt(1e5) + 10.0, 0.01)
    # the bound is the scheme's: just inside it a released bristle rings down, just outside it grows
    for inertia, decays in ((0.0166, True), (0.0164, False)):
        assert explicit_oscillator_stable(1e-4, 1e5, math.sqrt(1e5) + 10.0, inertia) is decays
        z, v = 1e-4, 0.0
        for _ in range(20000):
            z, v, _ = ARM.step(z, v, 0.0, inertia, 1e-4)
        assert (abs(z) < 1e-8) is decays
    with pytest.raises(ConfigError, match="unstable at substep_hz 10000"):
        experiment_from_dict({"plant": {"friction": "lugre", "inertia": 0.01}}, "test.yaml")
    with pytest.raises(ConfigError, match="coulomb .* must be > 0"):   # g(v) = 0: infinitely stiff bristles
        experiment_from_dict({"plant": {"friction": "lugre", "coulomb": 0}}, "test.yaml")
    with pytest.raises(ValueError, match="F_c > 0"):
        LuGre(1e5, 316.0, 10.0, 0.0, 30.0, 0.02)
    experiment_from_dict({"plant": {"friction": "lugre", "substep_hz": 1000}}, "test.yaml")


# ------------------------------------------------------------------------------- stick-slip
def pulled_mass(seconds: float, h: float = 1e-4) -> tuple[np.ndarray, ...]:
    """The paper's Fig. 3 setup: Table I's unit mass pulled through a spring k = 2 N/m whose end moves at
    0.1 m/s. Run twice, on the model object and on the arm plant (whose own spring is the pulled
    spring's -k x, the commanded torque its k v_p t); returns (t, x, v, F, spring force)."""
    k, pull = 2.0, 0.1
    arm = plant_for(TABLE_I, spring=k, substep_hz=1.0 / h)
    z = v = x = t = 0.0
    rows = []
    for _ in range(int(round(seconds / h))):
        torque = k * pull * t
        z, v, fric = TABLE_I.step(z, v, torque - k * x, 1.0, h)
        x += h * v
        t += h
        arm.advance(torque, h)
        assert (arm.position, arm.velocity, arm.bristle, arm.friction_torque) == (x, v, z, fric)  # to the bit
        rows.append((t, x, v, fric, k * (pull * t - x)))
    return tuple(np.array(rows).T)


def test_a_spring_pulled_mass_sticks_and_slips_periodically_with_frictional_hysteresis() -> None:
    t, _, v, fric, spring = pulled_mass(21.0)
    pull, fc, fs, vs = 0.1, TABLE_I.coulomb, TABLE_I.stiction, TABLE_I.stribeck_velocity
    onsets = np.flatnonzero((v[1:] >= 0.5 * pull) & (v[:-1] < 0.5 * pull)) + 1
    assert len(onsets) == 3
    periods = np.diff(t[onsets])
    assert periods[0] == pytest.approx(periods[1], rel=1e-3), periods          # a limit cycle
    assert 5.0 < periods[0] < 8.0
    cycle = slice(onsets[1], onsets[2])
    cv, cspring = v[cycle], spring[cycle]
    stuck = np.abs(cv) < 1e-3 * pull
    assert stuck.mean() > 0.3                              # a stick phase of a third of the period or more
    climb = cspring[stuck]
    assert climb.max() - climb.min() > 0.5                 # ... while the spring force builds up ...
    assert fs <= cspring.max() <= 1.02 * fs                # ... to the break-away level, then it slips
    assert cspring.min() < fc                              # the slip overshoots: the spring unloads below F_c
    assert cv.max() > 3.0 * pull                           # slips far faster than the pull
    # hysteresis: at the same low velocity the friction is higher while sliding speeds up than
    # while it slows down (the model's frictional memory; a static map F(v) cannot do this)
    starts = np.flatnonzero((v[1:] >= 1e-4) & (v[:-1] < 1e-4)) + 1
    slip = slice(starts[1], starts[2])
    sv, sf = v[slip], fric[slip]
    peak = int(np.argmax(sv))
    for speed in (0.5 * vs, vs):
        rising = sf[np.flatnonzero(sv[:peak] >= speed)[0]]
        falling = sf[peak + np.flatnonzero(sv[peak:] <= speed)[0]]
        assert rising - falling > 0.2 * fc, (speed, rising, falling)


def test_the_stick_slip_cycle_is_the_same_at_1ms_and_at_0_1ms() -> None:
    """The scheme is not only stable at 1 ms: the cycle's period and peak speed agree with 0.1 ms."""
    periods, peaks = [], []
    for t, _, v, _, _ in (pulled_mass(15.0, 1e-3), pulled_mass(15.0, 1e-4)):
        onsets = np.flatnonzero((v[1:] >= 0.05) & (v[:-1] < 0.05)) + 1
        assert len(onsets) == 2
        periods.append(t[onsets[1]] - t[onsets[0]])
        peaks.append(v.max())
    assert periods[0] == pytest.approx(periods[1], rel=1e-3)
    assert peaks[0] == pytest.approx(peaks[1], rel=1e-3)


# ------------------------------------------------------------------------------- presliding
def presliding_curve(model: LuGre, force: float) -> tuple[float, float]:
    """The model's quasi-static presliding (v -> 0, g = F_s, F = sigma0 z at rest): loading from rest
    to ``force`` moves x = -(F_s/sigma0) ln(1 - f), unloading back to 0 leaves -(F_s/sigma0) ln(1 - f^2)
    (f = force / F_s), from integrating dz/dx = 1 -+ sigma0 z / g."""
    f, scale = force / model.stiction, model.stiction / model.sigma0
    return -scale * math.log(1.0 - f), -scale * math.log(1.0 - f * f)


def ramp_and_release(step: Callable[[float, float], tuple[float, float]], peak: float,
                     h: float) -> tuple[float, float, float]:
    """Ramp the push up to ``peak`` over 2 s, hold 1 s, ramp down over 2 s, hold 1 s: (x loaded, x released,
    max |v|); ``step(torque, h) -> (x, v)`` advances whatever body is tested."""
    x_loaded = 0.0
    x = v = 0.0
    top = 0.0
    n = int(round(1.0 / h))
    for k in range(6 * n):
        t = k * h
        torque = peak * min(t / 2.0, 1.0) if t < 3.0 else peak * max(1.0 - (t - 3.0) / 2.0, 0.0)
        x, v = step(torque, h)
        top = max(top, abs(v))
        if k == 3 * n - 1:
            x_loaded = x
    return x_loaded, x, top


@pytest.mark.parametrize("fraction", [0.05, 0.1, 0.2])
def test_below_break_away_the_bristles_are_a_spring(fraction: float) -> None:
    """A push below break-away deflects the bristles like a spring of stiffness sigma0 (x ~ F/sigma0,
    to first order in F/F_s), along the model's own presliding curve, and the displacement returns
    when the push is released (all but the curve's permanent set, of order f^2); no gross sliding."""
    peak = fraction * TABLE_I.stiction
    state = {"z": 0.0, "v": 0.0, "x": 0.0}

    def model_step(torque: float, h: float) -> tuple[float, float]:
        state["z"], state["v"], _ = TABLE_I.step(state["z"], state["v"], torque, 1.0, h)
        state["x"] += h * state["v"]
        return state["x"], state["v"]

    loaded, released, top = ramp_and_release(model_step, peak, 1e-4)
    curve_loaded, curve_released = presliding_curve(TABLE_I, peak)
    assert loaded == pytest.approx(curve_loaded, rel=1e-3)
    assert loaded == pytest.approx(peak / TABLE_I.sigma0, rel=1.2 * fraction)   # the spring, to first order
    assert released == pytest.approx(curve_released, rel=0.02)
    assert abs(released) < 1.1 * fraction * loaded                              # it comes back
    assert top < 0.01 * TABLE_I.stribeck_velocity                               # creep, never a slide
    assert loaded < TABLE_I.stiction / TABLE_I.sigma0


def test_presliding_on_the_arm_plant() -> None:
    """The same on the arm (F_s = 30 Nm, sigma0 = 1e5 Nm/rad): 3 Nm moves it 32 urad (5 encoder counts)."""
    arm = plant_for(ARM)

    def arm_step(torque: float, h: float) -> tuple[float, float]:
        arm.advance(torque, h)
        return arm.position, arm.velocity

    peak = 0.1 * ARM.stiction
    loaded, released, top = ramp_and_release(arm_step, peak, 1e-3)
    curve_loaded, curve_released = presliding_curve(ARM, peak)
    assert loaded == pytest.approx(curve_loaded, rel=1e-3)
    assert released == pytest.approx(curve_released, rel=0.02)
    assert top < 0.01 * ARM.stribeck_velocity


# ----------------------------------------------------------------------------- steady state
def stribeck(model: LuGre, v: float) -> float:
    """F_ss(v) = sgn(v) (F_c + (F_s - F_c) exp(-(v/v_s)^2)) + sigma2 v, written out independently."""
    return math.copysign(model.coulomb + (model.stiction - model.coulomb) * math.exp(-((v / model.stribeck_velocity)
                                                                                       ** 2)), v) + model.sigma2 * v


@pytest.mark.parametrize("v", [-1.0, -0.02, -1e-3, 1e-4, 1e-3, 0.005, 0.02, 0.05, 0.6, 3.0])
def test_steady_state_friction_at_constant_velocity_is_the_stribeck_curve(v: float) -> None:
    """Held at constant v (the Stribeck dip included, where a free mass could not stay), z settles and
    the friction is F_ss(v), for Table I and for the arm; so is the Karnopp model's kinetic friction.
    (200 s in steps of 10 ms: the bristles settle at the rate sigma0 |v| / g(v), 0.3 1/s at 0.1 mrad/s
    on the arm; the exact update takes any step.)"""
    for model in (TABLE_I, ARM):
        z = 0.0
        for _ in range(20000):
            z = model.relax(z, v, 1e-2)
        assert model.bristle_rate(z, v) == pytest.approx(0.0, abs=1e-9 * abs(v))
        assert model.force(z, v) == pytest.approx(stribeck(model, v), rel=1e-9)
        assert model.steady_state(v) == pytest.approx(stribeck(model, v), rel=1e-12)
        karnopp = Friction(model.sigma2, model.coulomb, model.stiction, model.stribeck_velocity)
        assert karnopp.step(v, 0.0, 1.0, 0.0)[1] == pytest.approx(stribeck(model, v), rel=1e-12)


@pytest.mark.parametrize("torque", [-40.0, -25.0, 21.0, 25.0, 40.0])
def test_the_arm_under_constant_torque_slides_at_the_velocity_of_the_stribeck_curve(torque: float) -> None:
    """The arm plant (10 kHz substeps) pushed by a constant torque on the rising part of F_ss settles at
    the v with F_ss(v) = torque, the same v as the Karnopp plant with the same curve."""
    guess = math.copysign((abs(torque) - ARM.coulomb) / ARM.sigma2, torque)
    lugre = plant_for(ARM, initial_velocity=guess)
    karnopp = plant_for(ARM, initial_velocity=guess, friction="karnopp")
    for _ in range(3000):
        lugre.advance(torque, 1e-3)
        karnopp.advance(torque, 1e-3)
    assert stribeck(ARM, lugre.velocity) == pytest.approx(torque, rel=1e-9)
    assert lugre.friction_torque == pytest.approx(torque, rel=1e-9)
    assert lugre.velocity == pytest.approx(karnopp.velocity, rel=1e-9)


def test_karnopp_stays_the_default_and_on_its_own_loop() -> None:
    assert PlantConfig().friction == "karnopp" and PlantConfig().backlash is None
    arm = FrictionArm(PlantConfig())
    assert arm.lugre is None and not arm.options
    assert FrictionArm(PlantConfig(friction="lugre")).options


# ------------------------------------------------------------------ saturation and backlash
def test_actuator_saturation_clamps_what_the_motor_applies() -> None:
    """With the motor's limit at 30 Nm, commanding 100 (or -100) moves the arm exactly as 30 (-30) does."""
    for sign in (1.0, -1.0):
        limited = FrictionArm(PlantConfig(actuator_saturation=30.0))
        plain = FrictionArm(PlantConfig())
        for _ in range(300):
            limited.advance(sign * 100.0, 1e-3)
            plain.advance(sign * 30.0, 1e-3)
        assert (limited.position, limited.velocity) == (plain.position, plain.velocity)
        assert abs(limited.position) > 0.01
    inside = FrictionArm(PlantConfig(actuator_saturation=30.0))
    free = FrictionArm(PlantConfig())
    for _ in range(300):
        inside.advance(25.0, 1e-3)
        free.advance(25.0, 1e-3)
    assert inside.position == free.position   # below the limit nothing changes


def test_the_drive_does_not_see_the_actuators_saturation() -> None:
    """The drive's torque_limit clamps and flags SATURATED; the machine's own limit is silent, so a
    law's tau(t-L) is the command, not what acted."""
    codec = Codec()
    sent: list[tuple[int, bytes]] = []
    cfg = DrivePlantFile(PlantConfig(gravity=0.0, spring=0.0, actuator_saturation=30.0), DriveConfig(), 1, 1000.0)
    node = DriveNode(cfg, lambda i, d: sent.append((i, d)), lambda: 0.0, "lockstep")
    node.handle_frame(*codec.torque_command(node.node, 0, 0.0, Control.NONE))   # the master introduces itself
    for seq in range(1, 101):
        node.handle_frame(*codec.torque_command(node.node, seq, 100.0, Control.ENABLE))
    encoders = [r for r in (codec.decode(i, d) for i, d in sent) if isinstance(r, Encoder)]
    assert len(encoders) == 100 and not any(r.status & Status.SATURATED for r in encoders)
    assert node.counters.saturated == 0 and node.applied_torque == pytest.approx(100.0)
    reference = FrictionArm(PlantConfig(gravity=0.0, spring=0.0))
    for _ in range(100):
        reference.advance(30.0, 1e-3)
    assert node.plant.position == reference.position


def backlash_arm(**kw: object) -> FrictionArm:
    play = BacklashConfig(width=0.002, motor_inertia=0.1, stiffness=1e5, damping=20.0)
    cfg = dict(gravity=0.0, spring=0.0, viscous=1.0, coulomb=20.0, backlash=play)
    cfg.update(kw)
    return FrictionArm(PlantConfig(**cfg))  # type: ignore[arg-type]


def test_backlash_is_a_dead_band_the_motor_crosses_before_the_link_moves() -> None:
    """A torque below the link's friction turns the motor through the play onto a flank and no further;
    reversed, the motor crosses back to the other flank: lost motion 2b (plus the mesh's compliance
    under that torque, torque / K_g per flank) while the link, held by its friction, does not move."""
    arm = backlash_arm()
    torque, width, stiffness = 1.0, 0.002, 1e5
    for _ in range(1000):
        arm.advance(torque, 1e-3)
    forward = arm.motor_position - arm.position
    assert forward == pytest.approx(0.5 * width + torque / stiffness, rel=1e-9)
    assert arm.position == 0.0 and arm.stuck and arm.mesh_torque == pytest.approx(torque, rel=1e-9)
    crossing = []
    for _ in range(1000):
        arm.advance(-torque, 1e-3)
        crossing.append(arm.motor_position - arm.position)
    backward = arm.motor_position - arm.position
    assert backward == pytest.approx(-0.5 * width - torque / stiffness, rel=1e-9)
    assert forward - backward == pytest.approx(width + 2.0 * torque / stiffness, rel=1e-9)
    assert arm.position == 0.0                     # the link never moved: the whole travel was lost motion
    assert any(abs(g) < 0.5 * width for g in crossing)   # the motor did pass through the band


def test_backlash_shows_as_lost_motion_of_its_width_on_every_reversal() -> None:
    """The motor position-servoed (a PD in the test) along a slow triangle of +-20 mrad: the link follows
    it through the play and travels 2b less than the motor on every stroke (plus the mesh's compliance
    under the link's friction, F_c / K_g per flank); the mesh only pushes (>= 0 on the + flank,
    <= 0 on the - flank, nothing inside the band)."""
    arm = backlash_arm(coulomb=5.0)
    width, stiffness, friction = 0.002, 1e5, 5.0
    motor, link = [], []
    for k in range(6000):
        t = k * 1e-3
        phase = (t % 2.0) / 2.0
        ref = 0.02 * (4.0 * phase - 1.0 if phase < 0.5 else 3.0 - 4.0 * phase)
        arm.advance(2000.0 * (ref - arm.motor_position) - 40.0 * arm.motor_velocity, 1e-3)
        gap = arm.motor_position - arm.position
        if abs(gap) <= 0.5 * width:
            assert arm.mesh_torque == 0.0
        else:
            assert arm.mesh_torque * gap >= 0.0
        if t >= 4.0:   # the last period, after the start-up stroke
            motor.append(arm.motor_position)
            link.append(arm.position)
    stroke_motor, stroke_link = max(motor) - min(motor), max(link) - min(link)
    assert stroke_motor > 0.03
    lost = stroke_motor - stroke_link
    assert width <= lost <= width + 2.05 * friction / stiffness, lost


def test_backlash_without_play_and_with_a_stiff_mesh_is_the_rigid_arm() -> None:
    """The chapter's arm (gravity, spring, Karnopp friction) under a torque that makes it stick and slip
    both ways: with a vanishing play and a stiff mesh (1e6 Nm/rad, 100 kHz substeps) the two-inertia
    path follows the rigid arm's 0.27 rad of motion to within 20 microradians (5 measured)."""
    stiff = BacklashConfig(width=1e-9, motor_inertia=0.1, stiffness=1e6, damping=60.0)
    split = FrictionArm(PlantConfig(backlash=stiff, substep_hz=100000.0))
    rigid = FrictionArm(PlantConfig(substep_hz=100000.0))
    worst, stuck, reach = 0.0, 0, 0.0
    for k in range(1500):
        torque = 45.0 * math.sin(2 * math.pi * k / 750.0)
        split.advance(torque, 1e-3)
        rigid.advance(torque, 1e-3)
        worst = max(worst, abs(split.position - rigid.position))
        stuck += rigid.stuck
        reach = max(reach, abs(rigid.position))
    assert reach > 0.2 and stuck > 100 and worst < 2e-5, (reach, stuck, worst)


def test_backlash_with_lugre_friction_and_checks() -> None:
    """The two options together: the link under LuGre friction behind the play; and the config refuses
    a motor inertia that leaves no link, or a mesh too stiff for the substep."""
    arm = backlash_arm(friction="lugre", coulomb=20.0, stiction=30.0, stribeck_velocity=0.02, viscous=10.0)
    for _ in range(1000):
        arm.advance(50.0, 1e-3)
    assert arm.velocity > 0.5 and arm.bristle == pytest.approx(arm.lugre.level(arm.velocity) / 1e5, rel=1e-3)  # type: ignore[union-attr]
    assert arm.motor_position - arm.position == pytest.approx(0.001 + arm.mesh_torque / 1e5, abs=1e-5)
    with pytest.raises(ConfigError, match="motor_inertia"):
        experiment_from_dict({"plant": {"backlash": {"motor_inertia": 1.0}}}, "test.yaml")
    with pytest.raises(ConfigError, match="mesh .* unstable"):
        experiment_from_dict({"plant": {"backlash": {"stiffness": 1e9}}}, "test.yaml")
