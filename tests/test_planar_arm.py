"""The 2-DOF planar arm: rigid-body model, energy, coupled stick-slip, the push, the brake."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.planar_arm import ForceProfile, Planar2Arm
from tdc_hil.config.experiment import ForceProfileConfig, Planar2Config
from tdc_hil.laws.kinematics import forward, jacobian, tool_angle


def arm(**kw: object) -> Planar2Arm:
    kw.setdefault("initial_position", (0.0, 1.5))  # the pose these tests were worked out for
    return Planar2Arm(Planar2Config(**kw))  # type: ignore[arg-type]


FREE = {"viscous": (0.0, 0.0), "coulomb": (0.0, 0.0)}


def kinetic_energy_of_the_links(cfg: Planar2Config, th: np.ndarray, w: np.ndarray) -> float:
    """Independent of the plant's M: 1/2 m v_com^2 + 1/2 I omega^2 of each link."""
    (l1, _), (m1, m2), (lc1, lc2), (i1, i2) = cfg.link_lengths, cfg.masses, cfg.com, cfg.inertias
    t1, t12 = th[0], th[0] + th[1]
    w1, w12 = w[0], w[0] + w[1]
    v1 = lc1 * w1 * np.array([-math.sin(t1), math.cos(t1)])
    v2 = l1 * w1 * np.array([-math.sin(t1), math.cos(t1)]) + lc2 * w12 * np.array([-math.sin(t12), math.cos(t12)])
    return 0.5 * (m1 * v1 @ v1 + i1 * w1**2 + m2 * v2 @ v2 + i2 * w12**2)


@pytest.mark.parametrize("th2", np.linspace(-math.pi, math.pi, 13))
def test_mass_matrix_is_symmetric_positive_definite_and_the_links_kinetic_energy(th2: float) -> None:
    a = arm()
    th = np.array([0.3, th2])
    m = a.mass_matrix(th)
    assert m[0, 1] == m[1, 0]
    assert np.all(np.linalg.eigvalsh(m) > 0.0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        w = rng.normal(size=2)
        assert 0.5 * w @ m @ w == pytest.approx(kinetic_energy_of_the_links(a.cfg, th, w), rel=1e-12)


def test_coriolis_and_gravity_follow_from_the_lagrangian() -> None:
    """V = Mdot thd - 1/2 d/dth (thd^T M thd) and G = dU/dth, by central differences."""
    a = arm(gravity=9.81)
    th, w, eps = np.array([0.4, 1.1]), np.array([0.7, -1.3]), 1e-6
    mdot = sum((a.mass_matrix(th + eps * e) - a.mass_matrix(th - eps * e)) / (2 * eps) * wi
               for e, wi in zip(np.eye(2), w))
    dk = np.array([(w @ a.mass_matrix(th + eps * e) @ w - w @ a.mass_matrix(th - eps * e) @ w) / (2 * eps)
                   for e in np.eye(2)])
    assert a.coriolis(th, w) == pytest.approx(mdot @ w - 0.5 * dk, rel=1e-6)

    def potential(q: np.ndarray) -> float:
        a.position = q
        a.velocity = np.zeros(2)
        return a.energy()

    du = np.array([(potential(th + eps * e) - potential(th - eps * e)) / (2 * eps) for e in np.eye(2)])
    assert a.gravity_torque(th) == pytest.approx(du, rel=1e-6)


@pytest.mark.parametrize(("gravity", "start", "speed"), [
    (0.0, (0.3, 1.0), (2.0, -3.0)),                   # SCARA: tip speeds near 1 m/s
    (9.81, (-math.pi / 2 + 0.5, 0.5), (1.0, -1.0)),   # vertical: a double-pendulum swing
])
def test_frictionless_arm_conserves_energy(gravity: float, start: tuple[float, float],
                                           speed: tuple[float, float]) -> None:
    """10 s of free motion. Semi-implicit Euler with the configuration-dependent M is first order:
    the energy error drifts slowly (measured after 10 s at 10 kHz: 0.14 % of the kinetic energy
    without gravity, 0.10 % of the peak kinetic energy in the swing). Tolerance: 0.5 % of the
    (peak) kinetic energy at every sample; and halving the substep halves the error (it is the
    integrator's, not the model's).
    """
    worst = {}
    for hz in (10000.0, 20000.0):
        a = arm(**FREE, gravity=gravity, initial_position=start, substep_hz=hz)
        a.velocity = np.array(speed)
        e0 = a.energy()
        error = kinetic = 0.0
        for _ in range(10_000):
            a.advance(np.zeros(2), 1e-3)
            error = max(error, abs(a.energy() - e0))
            kinetic = max(kinetic, 0.5 * a.velocity @ a.mass_matrix() @ a.velocity)
        worst[hz] = error / kinetic
        assert a.time == pytest.approx(10.0)
    assert worst[10000.0] < 5e-3, worst
    assert 0.4 < worst[20000.0] / worst[10000.0] < 0.6, worst


def test_a_torque_below_coulomb_does_not_move_a_resting_arm() -> None:
    a = arm()  # Cc = (6, 3) Nm
    tau = np.array([5.9, -2.9])
    for _ in range(1000):
        a.advance(tau, 1e-3)
    assert a.position.tolist() == [0.0, 1.5] and a.velocity.tolist() == [0.0, 0.0]
    assert a.stuck.all()
    assert a.friction_torque == pytest.approx(tau)  # static friction balances the torques


def test_a_torque_just_above_coulomb_moves_that_joint() -> None:
    a = arm()
    for _ in range(2000):
        a.advance(np.array([6.1, 0.0]), 1e-3)
    # joint 1 slides: terminal velocity about 0.1 Nm / Cv1 = 0.025 rad/s; joint 2's reaction is tiny
    assert a.velocity[0] > 0.0 and a.position[0] > 0.0
    assert a.velocity[0] == pytest.approx(0.1 / 4.0, rel=0.05)
    assert a.stuck.tolist() == [False, True] and a.position[1] == 1.5
    b = arm()
    for _ in range(2000):
        b.advance(np.array([0.0, -3.1]), 1e-3)
    assert b.velocity[1] < 0.0 and b.position[0] == 0.0


def test_coupled_stick_slip_solves_the_reduced_system() -> None:
    """Torque on joint 2 only. Joint 1 stays stuck while the static friction that keeps its
    acceleration zero, -M12 thdd2 with thdd2 = (tau2 - Cc2) / M22, is within its break-away level;
    beyond it, joint 1 is dragged along (backwards) although no torque acts on it; and it sticks again
    once joint 2's viscous friction has lowered thdd2 enough."""
    m = arm().mass_matrix()
    limit = 6.0 * m[1, 1] / m[0, 1] + 3.0           # tau2 at which |M12 thdd2| reaches Cc1
    below, above = arm(), arm()
    below.advance(np.array([0.0, 0.9 * limit]), 1e-4)  # one substep, from rest
    need = -m[0, 1] * (0.9 * limit - 3.0) / m[1, 1]
    assert below.friction_torque[0] == pytest.approx(need, rel=1e-12)   # static friction on joint 1
    assert below.stuck.tolist() == [True, False] and abs(need) < 6.0
    above.advance(np.array([0.0, 1.1 * limit]), 1e-3)
    assert above.velocity[1] > 0.0 and above.velocity[0] < 0.0 and not above.stuck.any()
    for _ in range(20):
        below.advance(np.array([0.0, 0.9 * limit]), 1e-3)
        above.advance(np.array([0.0, 1.1 * limit]), 1e-3)
    assert below.velocity[1] > 0.0 and below.velocity[0] == 0.0 and below.stuck[0]
    assert above.velocity[1] > 0.0 and above.velocity[0] == 0.0 and above.stuck.tolist() == [True, False]
    assert abs(m[0, 1] * (1.1 * limit - 3.0 - 2.0 * above.velocity[1]) / m[1, 1]) < 6.0 * 1.05


def test_the_arm_sticks_without_chattering() -> None:
    a = arm(initial_position=(0.0, 1.5))
    a.velocity = np.array([1.0, -2.0])
    signs = []
    for _ in range(2000):
        a.advance(np.zeros(2), 1e-3)
        signs.append(np.sign(a.velocity))
    assert a.stuck.all() and a.velocity.tolist() == [0.0, 0.0]
    s = np.array(signs)
    changes = [int(np.sum((s[1:, j] * s[:-1, j]) < 0)) for j in range(2)]
    assert max(changes) <= 3, changes


def test_static_joint_torques_under_a_tip_force_are_j_transpose_f() -> None:
    """A constant tip force, the joints held by a stiff PD (frictionless joints, so that the PD alone
    holds): at rest the PD's torques are -J^T F, i.e. the joints carry J^T F."""
    push = ForceProfileConfig(direction=(0.6, 0.8), points=((0.0, 20.0), (10.0, 20.0)))
    a = arm(viscous=(2.0, 1.0), coulomb=(0.0, 0.0), human=push)
    hold = np.array([0.0, 1.5])
    kp, kd = 2000.0, 40.0
    for _ in range(3000):
        tau = kp * (hold - a.position) - kd * a.velocity
        a.advance(tau, 1e-3)
    f = a.end_effector_force
    assert f == pytest.approx([12.0, 16.0])
    jtf = jacobian(a.position, (0.4, 0.3)).T @ f
    assert tau == pytest.approx(-jtf, rel=1e-4)
    assert a.interaction_torque == pytest.approx(jtf)
    assert np.abs(a.velocity).max() < 1e-6


def test_a_push_moves_the_tip_along_it() -> None:
    """From rest, frictionless, no torque: the tip accelerates as J M^-1 J^T F (the Cartesian mobility,
    positive definite), so it moves with the push (positive work) and reverses with it."""
    moved = {}
    for sign in (1.0, -1.0):
        push = ForceProfileConfig(direction=(sign * 1.0, sign * 2.0), points=((0.0, 5.0), (1.0, 5.0)))
        a = arm(**FREE, human=push)
        x0 = a.end_effector()
        j, m = a.jacobian(), a.mass_matrix()
        f = a.end_effector_force
        assert f == pytest.approx(sign * 5.0 * np.array([1.0, 2.0]) / math.sqrt(5.0))
        a.advance(np.zeros(2), 0.01)
        dx = a.end_effector() - x0
        assert dx == pytest.approx(0.5 * 0.01**2 * (j @ np.linalg.solve(m, j.T @ f)), rel=0.03)
        assert dx @ f > 0.0
        moved[sign] = dx
    assert moved[1.0] == pytest.approx(-moved[-1.0], rel=2e-3)  # up to the velocity-squared terms
    # with friction the same push along y of the SCARA (from rest) slides the tip along +y
    a = arm(human=ForceProfileConfig(points=((0.0, 0.0), (0.2, 60.0), (2.0, 60.0))))
    y0 = a.end_effector()[1]
    for _ in range(400):
        a.advance(np.zeros(2), 1e-3)
    assert a.end_effector()[1] > y0 + 1e-3


def test_force_profile_is_piecewise_linear_and_zero_outside() -> None:
    prof = ForceProfile(ForceProfileConfig(direction=(0.0, 2.0), points=((1.0, 0.0), (2.0, 10.0), (4.0, -10.0))))
    assert [prof.magnitude(t) for t in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 4.5)] == [0.0, 0.0, 5.0, 10.0, 0.0, -10.0, 0.0]
    assert prof.force(1.5).tolist() == [0.0, 5.0]
    assert ForceProfile(None).force(1.0).tolist() == [0.0, 0.0]


def test_brake_holds_and_the_state_api() -> None:
    a = arm(human=ForceProfileConfig(points=((0.0, 50.0), (10.0, 50.0))), initial_position=(0.2, 1.2))
    a.advance(np.array([30.0, -20.0]), 0.5, brake=True)
    assert a.position.tolist() == [0.2, 1.2] and a.velocity.tolist() == [0.0, 0.0]
    assert a.time == pytest.approx(0.5)
    assert a.tool_angle == pytest.approx(tool_angle(a.position)) == pytest.approx(1.4)
    assert a.end_effector() == pytest.approx(forward(a.position, (0.4, 0.3)))
    a.advance(np.array([30.0, -20.0]), 0.01)          # released: it moves
    assert a.position.tolist() != [0.2, 1.2]
    a.reset()
    assert a.position.tolist() == [0.2, 1.2] and a.time == 0.0 and not a.stuck.any()


def test_substeps_follow_the_configured_rate() -> None:
    a = arm(**FREE, substep_hz=1000.0)
    b = arm(**FREE, substep_hz=10000.0)
    for p in (a, b):
        p.advance(np.array([1.0, 0.5]), 0.01)
    assert a.position.tolist() != b.position.tolist()
