"""The joint-space laws on n joints: the single joint is the n = 1 case of the same code.

* n = 2 with the same settings on both joints and each joint fed its own single-joint input is, joint
  by joint and to the bit, two single-joint laws;
* per-joint gains act per joint; AFC picks each joint's coefficient set by that joint's velocity sign;
* terms are flat floats for n > 1; n = 1 reproduces the numbers recorded before the n-joint change.
"""

from __future__ import annotations

import hashlib
import math
import struct
from typing import Any

import numpy as np
import pytest

from tdc_hil.config.experiment import (
    AfcConfig,
    Eq33Trajectory,
    Experiment,
    ExperimentInfo,
    HoldTrajectory,
    IfbicConfig,
    JointsTrajectory,
    LugreCompensatorConfig,
    PidConfig,
    Planar2Config,
    QuinticTrajectory,
    TdcivfConfig,
    replace,
)
from tdc_hil.errors import ConfigError
from tdc_hil.laws import LAWS, Afc, Measurement, Pid, Tdcivf, make_law, per_joint
from tdc_hil.laws.base import flat_names, joint_torque
from tdc_hil.laws.kinematics import jacobian
from tdc_hil.laws.trajectories import Eq33, Hold, Joints, QuinticSegments

L = 1e-3
CFGS: dict[str, Any] = {
    "pid": PidConfig(k=1000.0, td=0.05, ti=0.2),
    "afc": AfcConfig(eta=0.01, alpha=0.7, degree=2),
    "ifbic": IfbicConfig(mbar=0.1, omega_d=10.0, zeta=1.0),
    "tdcivf": TdcivfConfig(mbar=0.1, gamma=50.0, md=2.0, bd=20.0, kd=100.0),
    "lugre": LugreCompensatorConfig(observer_gain=2.0, feedforward_inertia=0.5),
}


def joint_inputs(k: int) -> tuple[tuple[float, float], tuple[float, float], bool]:
    """Two different joint signals (positions, interaction torques) and a stale flag; joint 2 sits
    still for a while (exactly zero velocity) while joint 1 moves, and the two reverse at other times."""
    p1 = 0.1 * math.sin(k * 0.013) + 1e-6 * (k % 5) - (0.05 if k > 250 else 0.0)
    p2 = 0.0 if 100 <= k < 160 else -0.08 * math.sin(k * 0.021 + 0.4)
    return (p1, p2), (-3.0 * math.cos(k * 0.01), 2.0 * math.sin(k * 0.017)), k % 37 == 5


def singles(name: str, cfg: Any, impedance: bool, limit: float) -> list[Any]:
    trajs = [Eq33(0.15, 5.0), QuinticSegments((0.0, 0.1, -0.1, 0.0), 0.12)]
    return [LAWS[name](cfg, L, traj, limit, impedance) for traj in trajs]


def pair(name: str, cfg: Any, impedance: bool, limit: float) -> Any:
    traj = Joints([Eq33(0.15, 5.0), QuinticSegments((0.0, 0.1, -0.1, 0.0), 0.12)])
    return LAWS[name](cfg, L, traj, limit, impedance, joints=2)  # type: ignore[call-arg]


def step_both(one: list[Any], two: Any, k: int) -> tuple[list[float], np.ndarray]:
    """Tick k of the two single-joint laws and of the two-joint law, on the same joint inputs."""
    pos, tau_s, stale = joint_inputs(k)
    t = k * L
    taus = [law.step(Measurement(t, p, ts, stale)) for law, p, ts in zip(one, pos, tau_s)]
    return taus, two.step(Measurement(t, np.array(pos), np.array(tau_s), stale))


def term_dict(law: Any) -> dict[str, float]:
    return dict(zip(law.term_names, law.terms()))


@pytest.mark.parametrize("impedance", [False, True])
@pytest.mark.parametrize("name", sorted(LAWS))
def test_two_joints_are_two_single_joints_to_the_bit(name: str, impedance: bool) -> None:
    limit = 40.0  # the clamp acts (per joint) in these runs
    one = singles(name, CFGS[name], impedance, limit)
    two = pair(name, CFGS[name], impedance, limit)
    clamped = 0
    for k in range(400):
        taus, tau2 = step_both(one, two, k)
        assert isinstance(tau2, np.ndarray) and tau2.shape == (2,)
        assert tau2.tolist() == taus, k                       # == on floats: to the bit
        assert two.error.tolist() == [law.error for law in one]
        assert two.velocity.tolist() == [law.velocity for law in one]
        assert two.acceleration.tolist() == [law.acceleration for law in one]
        flat = term_dict(two)
        for j, law in enumerate(one):
            for term, value in term_dict(law).items():
                assert flat[f"{term}_{j + 1}"] == value, (k, term, j)
        clamped += sum(abs(v) == limit for v in taus)
    assert clamped > 0


@pytest.mark.parametrize("name", sorted(LAWS))
def test_per_joint_gains_act_per_joint(name: str) -> None:
    """A tuple setting gives joint j the single-joint law with value j, to the bit."""
    per = {
        "pid": (PidConfig(k=(1000.0, 300.0), td=(0.05, 0.02), ti=(0.2, 0.5)),
                [PidConfig(k=1000.0, td=0.05, ti=0.2), PidConfig(k=300.0, td=0.02, ti=0.5)]),
        "afc": (AfcConfig(k=(1000.0, 300.0), td=(0.05, 0.02), ti=None, eta=0.01, degree=1),
                [AfcConfig(k=1000.0, td=0.05, ti=None, eta=0.01, degree=1),
                 AfcConfig(k=300.0, td=0.02, ti=None, eta=0.01, degree=1)]),
        "ifbic": (IfbicConfig(mbar=(0.1, 0.05), omega_d=(10.0, 6.0), zeta=(1.0, 0.7)),
                  [IfbicConfig(mbar=0.1, omega_d=10.0, zeta=1.0), IfbicConfig(mbar=0.05, omega_d=6.0, zeta=0.7)]),
        "tdcivf": (TdcivfConfig(mbar=(0.1, 0.05), gamma=(50.0, 20.0), md=(1.0, 2.0), bd=(20.0, 5.0), kd=(100.0, 30.0)),
                   [TdcivfConfig(mbar=0.1, gamma=50.0, md=1.0, bd=20.0, kd=100.0),
                    TdcivfConfig(mbar=0.05, gamma=20.0, md=2.0, bd=5.0, kd=30.0)]),
        "lugre": (LugreCompensatorConfig(sigma0=(1e5, 2e4), coulomb=(20.0, 5.0), stiction=(30.0, 5.0),
                                         stribeck_velocity=(0.02, 0.0), observer_gain=(0.05, 1.0)),
                  [LugreCompensatorConfig(sigma0=1e5, coulomb=20.0, stiction=30.0, stribeck_velocity=0.02,
                                          observer_gain=0.05),
                   LugreCompensatorConfig(sigma0=2e4, coulomb=5.0, stiction=5.0, stribeck_velocity=0.0,
                                          observer_gain=1.0)]),
    }
    cfg2, cfg1 = per[name]
    traj = Joints([Eq33(0.15, 5.0), Eq33(0.15, 5.0)])
    two = LAWS[name](cfg2, L, traj, 1e6, True, joints=2)  # type: ignore[call-arg]
    one = [LAWS[name](c, L, Eq33(0.15, 5.0), 1e6, True) for c in cfg1]  # type: ignore[call-arg]
    for k in range(300):
        p = 0.05 * math.sin(k * 0.02)  # the same input on both joints: only the gains differ
        tau2 = two.step(Measurement(k * L, np.array([p, p]), np.array([1.0, 1.0])))
        taus = [law.step(Measurement(k * L, p, 1.0)) for law in one]
        assert tau2.tolist() == taus
    assert tau2[0] != tau2[1]


def test_pid_gain_vector_scales_each_joint() -> None:
    law = Pid(PidConfig(k=(1000.0, 10.0), td=0.0, ti=None), L, Hold(0.01), 1e6, joints=2)
    law.step(Measurement(0.0, np.zeros(2)))
    assert law.p_torque.tolist() == [10.0, 0.1]


def test_afc_selects_the_sign_set_per_joint() -> None:
    cfg = AfcConfig(k=100.0, td=0.0, ti=None, eta=0.01, alpha=0.5, degree=1)
    law = Afc(cfg, L, Joints([Hold(1.0), Hold(-1.0), Hold(0.5)]), 1e6, joints=3)
    assert law.coefficients[1].shape == (3, 2) and law.coefficients[-1].shape == (3, 2)
    law.step(Measurement(0.0, np.zeros(3)))
    law.step(Measurement(L, np.array([0.001, -0.002, 0.0])))   # + on joint 1, - on joint 2, rest on 3
    u_r = np.array([100 * (1.0 - 0.001), 100 * (-1.0 + 0.002), 100 * 0.5])
    plus, minus = law.coefficients[1], law.coefficients[-1]
    assert plus[0, 0] == pytest.approx(0.01 * u_r[0]) and plus[0, 1] == pytest.approx(0.01 * u_r[0] * 1.0)
    assert minus[1, 0] == pytest.approx(0.01 * u_r[1]) and minus[1, 1] == pytest.approx(0.01 * u_r[1] * -2.0)
    assert minus[0].tolist() == [0.0, 0.0] and plus[1].tolist() == [0.0, 0.0]     # the other sets untouched
    assert plus[2].tolist() == [0.0, 0.0] and minus[2].tolist() == [0.0, 0.0]     # at rest: no adaptation
    assert law.friction_estimate[2] == 0.0 and law.torque[2] == u_r[2] * 1.0
    first = plus[0, 0]
    law.step(Measurement(2 * L, np.array([0.002, -0.004, 0.0])))  # momentum: dp = eta e v + alpha dp_prev
    assert plus[0, 0] == pytest.approx(first + 0.01 * 100 * (1.0 - 0.002) + 0.5 * first)
    law.step(Measurement(3 * L, np.array([0.001, -0.003, 0.001])))  # joint 1 reverses: its - set adapts
    assert minus[0, 0] != 0.0 and plus[2, 0] != 0.0
    terms = term_dict(law)
    assert terms["p_plus_0_1"] == plus[0, 0] and terms["p_minus_1_2"] == minus[1, 1]
    assert terms["friction_estimate_3"] == law.friction_estimate[2]


@pytest.mark.parametrize("name", sorted(LAWS))
def test_terms_are_flat_floats(name: str) -> None:
    law = pair(name, CFGS[name], True, 250.0)
    before = law.terms()
    assert len(before) == len(law.term_names) and all(type(v) is float for v in before)
    for k in range(5):
        pos, tau_s, _ = joint_inputs(k)
        law.step(Measurement(k * L, np.array(pos), np.array(tau_s)))
    values = law.terms()
    assert len(values) == len(law.term_names) == len(set(law.term_names))
    assert all(type(v) is float for v in values)
    assert all(n.endswith(("_1", "_2")) for n in law.term_names)
    one = LAWS[name](CFGS[name], L, Eq33(0.15, 5.0), 250.0)  # type: ignore[call-arg]
    assert set(law.term_names) == {f"{n}_{j}" for n in one.term_names for j in (1, 2)}


def test_single_joint_term_names_are_unchanged() -> None:
    names = {name: LAWS[name](CFGS[name], L, Hold(0.0), 1.0).term_names for name in LAWS}  # type: ignore[call-arg]
    assert names["pid"] == ("p_torque", "i_torque", "d_torque", "error_integral")
    assert names["afc"] == ("pid_torque", "friction_estimate", "p_plus_0", "p_plus_1", "p_plus_2",
                            "p_minus_0", "p_minus_1", "p_minus_2")
    assert names["ifbic"] == names["tdcivf"] == ("tde_estimate", "injection_torque", "ivf_torque",
                                                  "ideal_velocity", "sliding")
    assert flat_names(("a", "b"), 1) == ("a", "b")
    assert flat_names(("a", "b"), 2) == ("a_1", "a_2", "b_1", "b_2")


# Recorded with the single-joint laws as they were before the n-joint change (git HEAD at the time):
# the last torque (hex) and the first 32 hex digits of a sha256 over every tick's torque, error,
# velocity, acceleration and terms (400 ticks: clamp at 40 Nm, impedance task, stale samples).
RECORDED = {
    "pid": ("0x1.4000000000000p+5", "624f778ff6c86e0e12b6259d17cf15d1"),
    "afc": ("-0x1.4000000000000p+5", "8f95f4a3876e41c30e3807808f251d2a"),
    "ifbic": ("0x1.0b148b96087fdp+5", "950e692cb708275e9aeddb8f5d05f980"),
    "tdcivf": ("0x1.4000000000000p+5", "f0e34a278b9d84d91d3135c0be0ea79c"),
    "lugre": ("0x1.4000000000000p+5", "e78c75ee1cfae345c53d4ff90da3defe"),   # recorded when the law was added
}


@pytest.mark.parametrize("name", sorted(LAWS))
def test_single_joint_numbers_are_the_recorded_ones(name: str) -> None:
    law = LAWS[name](CFGS[name], L, Eq33(0.15, 5.0), 40.0, True)  # type: ignore[call-arg]
    h = hashlib.sha256()
    tau = 0.0
    for k in range(400):
        p = 0.1 * math.sin(k * 0.013) + 1e-6 * (k % 5) - (0.05 if k > 250 else 0.0)
        tau = law.step(Measurement(k * L, p, -3.0 * math.cos(k * 0.01), k % 37 == 5))
        assert type(tau) is float
        vals = (tau, law.error, law.velocity, law.acceleration, *law.terms())
        h.update(struct.pack(f"<{len(vals)}d", *vals))
    assert (tau.hex(), h.hexdigest()[:32]) == RECORDED[name]
    assert law.error_norm == abs(law.error)


def test_per_joint_helper() -> None:
    assert per_joint(3, 1) == 3.0 and type(per_joint(3, 1)) is float
    assert type(per_joint((2.5,), 1)) is float
    assert per_joint(2.0, 3).tolist() == [2.0, 2.0, 2.0]
    assert per_joint((1.0, 2.0), 2).tolist() == [1.0, 2.0]
    assert per_joint((1.5,), 2).tolist() == [1.5, 1.5]
    with pytest.raises(ValueError):
        per_joint((1.0, 2.0), 3)
    with pytest.raises(ValueError):
        per_joint((1.0, 2.0), 1)


def test_error_norm() -> None:
    law = Pid(PidConfig(), L, Joints([Hold(0.3), Hold(0.0)]), 1e6, joints=2)
    law.step(Measurement(0.0, np.array([0.0, 0.4])))
    assert law.error.tolist() == [0.3, -0.4]
    assert type(law.error_norm) is float and law.error_norm == pytest.approx(0.5)


def test_force_becomes_joint_torque_in_an_impedance_task() -> None:
    """n > 1: tau_s = J^T(theta) F_s with F_s the measured end-effector force in the base frame."""
    lengths = (0.4, 0.3)
    cfg = TdcivfConfig(mbar=(0.1, 0.05), gamma=0.0, md=1.0, bd=20.0, kd=100.0)
    law = Tdcivf(cfg, L, Joints([Hold(0.2), Hold(1.4)]), 1e6, True, joints=2, link_lengths=lengths)
    theta, force = np.array([0.2, 1.4]), np.array([3.0, -4.0])
    tau = law.step(Measurement(0.0, theta, force=force))
    expected = jacobian(theta, lengths).T @ force
    assert law.interaction_torque == pytest.approx(expected, abs=1e-12)
    assert joint_torque(theta, force, lengths) == pytest.approx(expected, abs=1e-12)
    assert tau == pytest.approx(law.mbar * expected)      # Mbar Md^-1 tau_s at rest on target (eq. 14)
    motion = Tdcivf(cfg, L, Joints([Hold(0.2), Hold(1.4)]), 1e6, False, joints=2, link_lengths=lengths)
    assert motion.step(Measurement(0.0, theta, force=force)).tolist() == [0.0, 0.0]


def planar_experiment(name: str, trajectory: Any, **controllers: Any) -> Experiment:
    from tdc_hil.config.experiment import ControllersConfig

    return Experiment(experiment=ExperimentInfo(task="impedance"), plant=Planar2Config(), trajectory=trajectory,
                      controllers=ControllersConfig(**{name: controllers.get(name, CFGS.get(name))}))


@pytest.mark.parametrize("name", sorted(LAWS))
def test_make_law_takes_the_joints_from_the_plant(name: str) -> None:
    traj = JointsTrajectory(joints=(Eq33Trajectory(), QuinticTrajectory()))
    law = make_law(name, planar_experiment(name, traj))
    assert law.joints == 2 and law.link_lengths == (0.4, 0.3) and law.impedance
    tau = law.step(Measurement(0.0, np.array([0.0, 1.5]), force=np.array([0.0, 1.0])))
    assert tau.shape == (2,)
    # a single-joint trajectory on two joints goes to both; the single link stays on floats
    law = make_law(name, planar_experiment(name, HoldTrajectory(position=0.1)))
    assert law.step(Measurement(0.0, np.zeros(2))).shape == (2,)
    single = make_law(name, replace(Experiment(), controllers=planar_experiment(name, traj).controllers,
                                    trajectory=JointsTrajectory(joints=(Eq33Trajectory(),))))
    assert single.joints == 1 and type(single.step(Measurement(0.0, 0.0))) is float


def test_make_law_refuses_shapes_that_do_not_fit() -> None:
    from tdc_hil.config.experiment import CartesianTdcivfConfig, CircleTrajectory

    with pytest.raises(ConfigError, match="3 trajectories for 2 joints"):
        make_law("pid", planar_experiment("pid", JointsTrajectory(joints=(HoldTrajectory(),) * 3)))
    with pytest.raises(ConfigError, match="Cartesian trajectory"):
        make_law("tdcivf", planar_experiment("tdcivf", CircleTrajectory()))
    with pytest.raises(ConfigError, match="3 values for 2 joints"):
        make_law("pid", planar_experiment("pid", HoldTrajectory(), pid=PidConfig(k=(1.0, 2.0, 3.0))))
    with pytest.raises(ConfigError, match="planar arm"):
        exp = replace(Experiment(), controllers=planar_experiment(
            "cartesian_tdcivf", CircleTrajectory(), cartesian_tdcivf=CartesianTdcivfConfig()).controllers)
        make_law("cartesian_tdcivf", exp)


def test_bounded_afc_two_joints_are_two_single_joints_to_the_bit() -> None:
    """estimate_limit (conditional adaptation) on both paths: the same numbers, and the bound holds."""
    cfg = replace(CFGS["afc"], eta=0.05, estimate_limit=2.0)
    one = singles("afc", cfg, False, 40.0)
    two = pair("afc", cfg, False, 40.0)
    held = 0
    for k in range(400):
        taus, tau2 = step_both(one, two, k)
        assert tau2.tolist() == taus, k
        assert two.friction_estimate.tolist() == [law.friction_estimate for law in one]
        assert all(abs(law.friction_estimate) <= 2.0 for law in one)
        held += sum(abs(law.friction_estimate) == 2.0 for law in one)
    assert held > 0                                   # the bound acted in this run


def test_bounded_afc_does_not_wind_up_on_a_velocity_spike() -> None:
    """A controller stall: eq. (24) sees 100 ms of motion as one period. Unbounded, eq. (37) winds the
    coefficients up; bounded, the step is refused and the compensation stays within the bound."""
    def run(limit: float | None) -> Afc:
        law = Afc(replace(CFGS["afc"], degree=1, estimate_limit=limit), L, Hold(0.0), 1e6)
        law.step(Measurement(0.0, 0.0))
        law.step(Measurement(L, 0.0))
        for k in range(2, 6):
            law.step(Measurement(k * L, -0.5 - 0.001 * k))   # 0.5 rad in "one period": 500 rad/s
        return law
    free, bounded = run(None), run(20.0)
    assert abs(free.friction_estimate) > 1e3
    assert abs(bounded.friction_estimate) <= 20.0
    assert max(abs(c) for side in (1, -1) for c in bounded.coefficients[side]) < 1e3
