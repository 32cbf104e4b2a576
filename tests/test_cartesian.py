"""Cartesian TDCIVF / IFBIC (eqs. 45, 53, 58-65) and the planar kinematics, in closed loop with the
2-DOF arm (section 6's human-robot cooperation).

Closed loop: ``firmware_sim.planar_arm.Planar2Arm`` directly, 1 kHz, the encoders quantised to 2^20
counts/rev, the F/T force = ``end_effector_force`` + seeded Gaussian noise (0.05 N, the drive's
default). Defaults of ``config.py`` throughout: the arm (links 0.4/0.3 m, masses 8/4 kg, Coulomb
6/3 Nm, viscous 4/2 Nms/rad, no gravity), M_xd = 20 kg, K_xd = (2000, 500) N/m, zeta 1 free / 6 in
contact, Mbar = (0.1, 0.05) kg m^2, Gamma = 50 1/s. The circle is the default one: centre
(0.35, 0.35) m, radius 0.1 m, from -pi/2, one revolution in 4 s; its tip distances from the base,
0.395-0.595 m, keep theta2 within 1.12-1.97 rad (|sin theta2| >= 0.92: far from the singularities at
0 and pi, inside the 0.1-0.7 m annulus the links reach). The arm starts at rest on the circle's
start point (elbow up), so the run starts without a step.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
import pytest

from firmware_sim.planar_arm import Planar2Arm
from tdc_hil.config.experiment import (
    CartesianIfbicConfig,
    CartesianTdcivfConfig,
    CircleTrajectory,
    ControllersConfig,
    Experiment,
    ExperimentInfo,
    ForceProfileConfig,
    Planar2Config,
)
from tdc_hil.laws import CARTESIAN_LAWS, CartesianIfbic, CartesianTdcivf, Measurement, make_law
from tdc_hil.laws.kinematics import (
    base_to_sensor,
    damped_inverse,
    forward,
    inverse,
    jacobian,
    jacobian_dot,
    rotation,
    sensor_to_base,
    tool_angle,
)
from tdc_hil.laws.trajectories import Circle, make_trajectory

L = 1e-3
LENGTHS = (0.4, 0.3)
COUNTS = 1 << 20
QUANTUM = 2.0 * math.pi / COUNTS
CIRCLE = CircleTrajectory()
CONFIGS: dict[str, Any] = {"cartesian_ifbic": CartesianIfbicConfig(), "cartesian_tdcivf": CartesianTdcivfConfig()}

# section 6: after the 4 s circle the arm stands still; from 5 s it is pushed along Y
STEADY_PUSH = ForceProfileConfig(direction=(0.0, 1.0), points=((5.0, 0.0), (6.0, 10.0), (16.0, 10.0)))
FORTH_AND_BACK = ForceProfileConfig(direction=(0.0, 1.0), points=(
    (5.0, 0.0), (6.0, 10.0), (7.0, 10.0), (8.0, 0.0), (9.0, -10.0), (10.0, -10.0), (11.0, 0.0)))


# ---------------------------------------------------------------------------------- kinematics
def test_jacobian_and_its_derivative_are_those_of_forward() -> None:
    th, w, eps = np.array([0.3, 1.2]), np.array([0.7, -1.1]), 1e-6
    j = jacobian(th, LENGTHS)
    numeric = np.column_stack([(forward(th + eps * e, LENGTHS) - forward(th - eps * e, LENGTHS)) / (2 * eps)
                               for e in np.eye(2)])
    assert j == pytest.approx(numeric, abs=1e-9)
    jd = (jacobian(th + eps * w, LENGTHS) - jacobian(th - eps * w, LENGTHS)) / (2 * eps)
    assert jacobian_dot(th, w, LENGTHS) == pytest.approx(jd, abs=1e-8)
    assert forward([0.0, 0.0], LENGTHS).tolist() == [0.7, 0.0]
    assert np.linalg.det(j) == pytest.approx(0.4 * 0.3 * math.sin(1.2))


def test_inverse_kinematics_round_trip_and_reach() -> None:
    for x in ([0.35, 0.25], [0.2, 0.5], [-0.3, 0.1]):
        for elbow in (1.0, -1.0):
            th = inverse(x, LENGTHS, elbow)
            assert forward(th, LENGTHS) == pytest.approx(x, abs=1e-12)
            assert math.copysign(1.0, th[1]) == elbow
    with pytest.raises(ValueError, match="out of reach"):
        inverse([0.8, 0.0], LENGTHS)


def test_sensor_and_base_frames() -> None:
    th = np.array([0.4, 0.9])
    angle = tool_angle(th)
    assert angle == pytest.approx(1.3)
    f_base = np.array([3.0, -4.0])
    f_sensor = base_to_sensor(f_base, angle)
    assert sensor_to_base(f_sensor, angle) == pytest.approx(f_base)
    assert rotation(angle) @ f_sensor == pytest.approx(f_base)
    # the sensor's x axis is along link 2: a force along the link reads as pure x
    along = forward(th, LENGTHS) - forward([th[0], 0.0], [LENGTHS[0], 0.0])
    assert base_to_sensor(along, angle)[1] == pytest.approx(0.0, abs=1e-12)


def test_damped_inverse_is_exact_away_from_and_finite_at_a_singularity() -> None:
    j = jacobian([0.3, 1.2], LENGTHS)
    inv, damped = damped_inverse(j, 0.02 * 0.12, 0.01)
    assert not damped and inv @ j == pytest.approx(np.eye(2), abs=1e-12)
    for th2 in (0.0, 1e-9, 0.01, math.pi):
        inv, damped = damped_inverse(jacobian([0.3, th2], LENGTHS), 0.02 * 0.12, 0.01)
        assert damped and np.all(np.isfinite(inv)) and np.abs(inv).max() < 1e3


# ---------------------------------------------------------------------------------- the law
def law_at(name: str, impedance: bool = True, limit: float = 1e6, **cfg: Any) -> Any:
    config = type(CONFIGS[name])(**cfg) if cfg else CONFIGS[name]
    return CARTESIAN_LAWS[name](config, L, make_trajectory(CIRCLE), limit, impedance, joints=2,
                                link_lengths=LENGTHS)


def test_one_step_is_eq65_and_eq45() -> None:
    law = law_at("cartesian_tdcivf")
    circle = make_trajectory(CIRCLE)
    th0 = inverse(circle.sample(0.0)[0], LENGTHS)
    thetas = [th0, th0 + [1e-4, -2e-4], th0 + [3e-4, -3e-4], th0 + [6e-4, -5e-4]]
    force = np.array([0.5, 3.0])
    prev_sent = np.zeros(2)
    xs = []
    for k, th in enumerate(thetas):
        tau = law.step(Measurement(k * L, th, force=force))
        x = forward(th, LENGTHS)
        xs.append(x)
        xd = (xs[-1] - xs[-2]) / L if k >= 1 else np.zeros(2)
        xd_prev = (xs[-2] - xs[-3]) / L if k >= 2 else np.zeros(2)
        xdd = (xd - xd_prev) / L if k >= 1 else np.zeros(2)
        x_d, xd_d, xdd_d = circle.sample(k * L)
        j = jacobian(th, LENGTHS)
        jinv = np.linalg.inv(j)
        mbar_x = jinv.T @ np.diag([0.1, 0.05]) @ jinv                      # eq. (53)
        b = 2.0 * 6.0 * np.sqrt(np.array([20.0, 20.0]) * [2000.0, 500.0])   # in contact: |F| > 2 N
        u = xdd_d + ([2000.0, 500.0] * (x_d - x) + b * (xd_d - xd) + force) / 20.0
        assert law.x_velocity == pytest.approx(xd) and law.x_acceleration == pytest.approx(xdd, abs=1e-6)
        assert law.tde == pytest.approx(prev_sent - mbar_x @ xdd, rel=1e-9, abs=1e-9)
        assert law.injection == pytest.approx(mbar_x @ u, rel=1e-9)
        assert law.ivf == pytest.approx(mbar_x @ (50.0 * law.sliding), rel=1e-9, abs=1e-12)
        assert law.fu == pytest.approx(law.tde + law.injection + law.ivf)
        assert tau == pytest.approx(j.T @ law.fu)                          # eq. (45)
        assert law.error == pytest.approx(x_d - x) and law.error_norm == pytest.approx(np.hypot(*(x_d - x)))
        e_imp = 20.0 * (xdd_d - xdd) + b * (xd_d - xd) + [2000.0, 500.0] * (x_d - x) + force
        assert law.impedance_error == pytest.approx(e_imp, rel=1e-9)
        prev_sent = law.fu
    terms = dict(zip(law.term_names, law.terms()))
    assert all(type(v) is float for v in terms.values()) and len(terms) == len(law.term_names)
    assert terms["zeta"] == 6.0 and terms["contact"] == 1.0 and terms["singular"] == 0.0
    assert (terms["x"], terms["y"]) == tuple(forward(thetas[-1], LENGTHS).tolist())
    assert terms["e_imp_y"] == law.impedance_error[1]


def test_ifbic_is_tdcivf_with_gamma_zero() -> None:
    a, b = law_at("cartesian_ifbic"), law_at("cartesian_tdcivf", gamma=0.0)
    th0 = inverse(make_trajectory(CIRCLE).sample(0.0)[0], LENGTHS)
    for k in range(200):
        m = Measurement(k * L, th0 + 1e-3 * math.sin(k * 0.05) * np.array([1.0, -1.0]), force=np.array([0.0, 1.0]))
        assert a.step(m).tolist() == b.step(m).tolist()
    assert a.name == "cartesian_ifbic" and a.equations


def test_a_clamped_torque_is_what_the_tde_remembers() -> None:
    law = law_at("cartesian_tdcivf", limit=0.2)
    th = inverse([0.30, 0.30], LENGTHS)  # away from the circle's start: a command beyond the clamp
    tau = law.step(Measurement(0.0, th))
    raw = jacobian(th, LENGTHS).T @ law.fu
    assert np.abs(raw).max() > 0.5 and np.abs(tau).max() == 0.2 and tau == pytest.approx(np.clip(raw, -0.2, 0.2))
    sent = np.linalg.inv(jacobian(th, LENGTHS)).T @ tau                 # J^-T(theta_prev) tau_clamped
    assert law.fu_sent == pytest.approx(sent)
    law.step(Measurement(L, th))                                        # at rest: xdd(t-L) = 0
    assert law.tde == pytest.approx(sent)                               # (F_u)(t-L) as really sent


def test_a_singular_configuration_gives_finite_torques_and_is_flagged() -> None:
    law = law_at("cartesian_tdcivf", limit=250.0)
    for k, th2 in enumerate((0.3, 0.01, 0.0, 0.0, -0.005, 0.3)):
        tau = law.step(Measurement(k * L, np.array([0.2, th2]), force=np.array([1.0, 5.0])))
        assert np.all(np.isfinite(tau)) and all(math.isfinite(v) for v in law.terms())
        assert law.singular == (abs(math.sin(th2)) < 0.02)
        assert dict(zip(law.term_names, law.terms()))["singular"] == float(law.singular)


def test_contact_switches_the_damping_with_a_release_time() -> None:
    law = law_at("cartesian_tdcivf")
    th = inverse(make_trajectory(CIRCLE).sample(0.0)[0], LENGTHS)
    profile = [(0.0, 0.0), (0.1, 1.9), (0.2, 2.5), (0.3, 1.0), (0.6, 1.0), (0.71, 0.0), (0.8, 3.0)]
    zetas = {}
    for t, f in profile:
        law.step(Measurement(t, th, force=np.array([0.0, f])))
        zetas[t] = (law.zeta, law.contact)
    assert zetas[0.0] == zetas[0.1] == (1.0, False)          # at or below 2 N: free space
    assert zetas[0.2] == (6.0, True)                          # above: contact, zeta = 6
    assert zetas[0.3] == zetas[0.6] == (6.0, True)            # below for less than 0.5 s: still contact
    assert zetas[0.71] == (1.0, False)                        # 0.51 s below: released
    assert zetas[0.8] == (6.0, True)
    motion = law_at("cartesian_tdcivf", impedance=False)
    motion.step(Measurement(0.0, th, force=np.array([0.0, 50.0])))
    assert not motion.contact and motion.force.tolist() == [0.0, 0.0]  # motion task: F_s omitted


def test_make_law_builds_the_cartesian_laws_for_the_planar_arm() -> None:
    exp = Experiment(experiment=ExperimentInfo(task="impedance"), plant=Planar2Config(), trajectory=CIRCLE,
                     controllers=ControllersConfig(**CONFIGS))
    for name, cls in (("cartesian_ifbic", CartesianIfbic), ("cartesian_tdcivf", CartesianTdcivf)):
        law = make_law(name, exp)
        assert type(law) is cls and law.impedance and law.link_lengths == LENGTHS
        assert law.step(Measurement(0.0, np.array([0.0, 1.5]), force=np.zeros(2))).shape == (2,)


def test_circle_trajectory_has_exact_derivatives() -> None:
    c = Circle((0.35, 0.35), 0.1, 4.0, -math.pi / 2)
    h = 1e-5
    for t in (0.3, 1.1, 2.0, 2.9, 3.7):
        _, v, a = c.sample(t)
        nv = (c.sample(t + h)[0] - c.sample(t - h)[0]) / (2 * h)
        na = (c.sample(t + h)[1] - c.sample(t - h)[1]) / (2 * h)
        assert v == pytest.approx(nv, rel=1e-6, abs=1e-9) and a == pytest.approx(na, rel=1e-5, abs=1e-7)
        assert np.hypot(*(c.sample(t)[0] - [0.35, 0.35])) == pytest.approx(0.1)
    start, end = c.sample(0.0), c.sample(4.0)
    assert start[0] == pytest.approx([0.35, 0.25]) and end[0] == pytest.approx(start[0])
    assert c.sample(9.0)[1].tolist() == [0.0, 0.0] and c.sample(-1.0)[2].tolist() == [0.0, 0.0]
    assert np.hypot(*c.sample(2.0)[1]) == pytest.approx(0.1 * 2 * math.pi * 1.875 / 4.0)  # peak speed


# ---------------------------------------------------------------------------------- closed loop
@cache
def closed_loop(name: str, duration: float, human: ForceProfileConfig | None, seed: int = 7) -> dict[str, Any]:
    """One run: the law against the arm, 1 kHz; per tick the true tip, the force and the law's terms."""
    trajectory = make_trajectory(CIRCLE)
    start = inverse(trajectory.sample(0.0)[0], LENGTHS)
    plant = Planar2Config(initial_position=(float(start[0]), float(start[1])), human=human)
    arm = Planar2Arm(plant)
    law = CARTESIAN_LAWS[name](CONFIGS[name], L, trajectory, 250.0, True, joints=2,
                               link_lengths=plant.link_lengths)
    rng = np.random.default_rng(seed)
    ticks = int(round(duration / L))
    noise = rng.normal(0.0, 0.05, (ticks, 2))
    rows = []
    for k in range(ticks):
        position = np.round(arm.position / QUANTUM) * QUANTUM        # the encoders
        force = arm.end_effector_force + noise[k]                     # the F/T sensor, base frame
        tau = law.step(Measurement(k * L, position, force=force))
        assert np.all(np.isfinite(tau))
        rows.append([k * L, *arm.end_effector(), *law.terms()])
        arm.advance(tau, L)
    table = np.array(rows)
    out = {c: table[:, i] for i, c in enumerate(("t", "tip_x", "tip_y", *law.term_names))}
    out["tracking_error"] = np.hypot(out["x_d"] - out["tip_x"], out["y_d"] - out["tip_y"])
    return out


def test_5a_free_space_circle_tdcivf_tracks_better_than_ifbic() -> None:
    """Fig. 10 (b): the 4 s circle in free space (and the hold to 5 s), max |x_d - x| of the true tip."""
    ifbic = closed_loop("cartesian_ifbic", 12.0, FORTH_AND_BACK)
    tdcivf = closed_loop("cartesian_tdcivf", 12.0, FORTH_AND_BACK)
    free = ifbic["t"] <= 5.0
    e_ifbic, e_tdcivf = ifbic["tracking_error"][free].max(), tdcivf["tracking_error"][free].max()
    # measured: IFBIC 4.3 mm, TDCIVF 0.95 mm
    assert e_tdcivf < 0.5 * e_ifbic, (e_tdcivf, e_ifbic)
    assert np.all(ifbic["contact"][free] == 0.0) and np.all(ifbic["zeta"][free] == 1.0)


def test_5b_a_steady_push_displaces_the_tip_by_f_over_k() -> None:
    """Standing still at the circle's end point, 10 N along Y (ramp 5-6 s, then held): the tip settles
    at F / K_xd[1] = 10 / 500 = 0.02 m. (The contact target M = 20, B = 1200, K = 500 has its slow
    pole at 0.42 1/s: 10 s after the ramp e^-4.2 = 1.5 % of the step is still to come.)"""
    run = closed_loop("cartesian_tdcivf", 16.0, STEADY_PUSH)
    t = run["t"]
    before = run["tip_y"][(t > 4.5) & (t < 5.0)].mean()
    after = run["tip_y"][t > 15.0].mean()
    # measured: 0.01969 m (-1.5 %)
    assert (after - before) == pytest.approx(10.0 / 500.0, rel=0.10), after - before
    assert abs(run["tip_x"][t > 15.0].mean() - run["x_d"][-1]) < 1e-4     # the stiff axis stays put
    assert run["zeta"][-1] == 6.0


def test_5c_back_and_forth_push_tdcivf_has_the_smaller_impedance_error() -> None:
    """Figs. 8-10 (d): pushed forth and back along Y after the circle; RMS over 5-12 s of the norm of
    the impedance error e_imp = M_xd (xdd_d - xdd) + B_xd (xd_d - xd) + K_xd (x_d - x) + F_s.

    Per tick the law's e_imp is dominated by the encoder's quantisation: one count moves the tip about
    4 um, i.e. a step of 4 m/s^2 in the doubly differenced xdd, 80 N in M_xd xdd; both laws show
    about 44-46 N RMS of it. The comparison is in the band of the interaction: e_imp averaged over
    0.1 s, which is exactly M_xd (s(t) - s(t - 0.1 s)) / 0.1 s (e_imp = M_xd ds/dt, eq. 20)."""
    ifbic = closed_loop("cartesian_ifbic", 12.0, FORTH_AND_BACK)
    tdcivf = closed_loop("cartesian_tdcivf", 12.0, FORTH_AND_BACK)

    def rms(run: dict[str, Any]) -> float:
        window = np.ones(100) / 100
        ex = np.convolve(run["e_imp_x"], window)[: len(run["t"])]   # causal 0.1 s average
        ey = np.convolve(run["e_imp_y"], window)[: len(run["t"])]
        pushed = run["t"] >= 5.0
        return float(np.sqrt(np.mean(np.hypot(ex, ey)[pushed] ** 2)))

    r_ifbic, r_tdcivf = rms(ifbic), rms(tdcivf)
    # measured: IFBIC 1.05 N, TDCIVF 0.56 N
    assert r_tdcivf < 0.75 * r_ifbic, (r_tdcivf, r_ifbic)
    assert np.any(tdcivf["contact"] == 1.0)
    # the ideal-velocity error s, the chapter's measure of impedance error, is far smaller too
    pushed = tdcivf["t"] >= 5.0
    s = {n: np.sqrt(np.mean(r["s_x"][pushed] ** 2 + r["s_y"][pushed] ** 2)) for n, r in (("i", ifbic), ("t", tdcivf))}
    assert s["t"] < 0.2 * s["i"], s
