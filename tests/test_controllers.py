"""The four laws as pure objects: their equations, their terms, reset, and no I/O."""

from __future__ import annotations

import math

import pytest

from tdc_hil.config.experiment import AfcConfig, IfbicConfig, LugreCompensatorConfig, PidConfig, TdcivfConfig
from tdc_hil.laws import LAWS, Afc, BackwardDifference, Ifbic, Measurement, Pid, Tdcivf
from tdc_hil.laws.trajectories import Eq33, Hold

L = 1e-3


def test_backward_difference_is_eq24() -> None:
    d = BackwardDifference(L)
    d.update(0.0)
    d.update(0.001)
    assert d.velocity == pytest.approx(1.0)
    assert d.acceleration == pytest.approx(1000.0)
    d.update(0.003)
    assert d.velocity == pytest.approx(2.0) and d.acceleration == pytest.approx(1000.0)


def test_a_stale_sample_does_not_spike_the_acceleration() -> None:
    d = BackwardDifference(L)
    for k in range(5):
        d.update(k * 1e-3)           # 1 rad/s, steady
    d.update(4e-3, stale=True)       # reply lost: the held sample is not differentiated
    assert d.velocity == pytest.approx(1.0) and abs(d.acceleration) < 1e-6
    d.update(6e-3)                   # next fresh sample is differenced over the 2-period gap
    assert d.velocity == pytest.approx(1.0) and abs(d.acceleration) < 1e-6


def test_pid_is_eq38() -> None:
    law = Pid(PidConfig(k=1000, td=0.05, ti=0.2), L, Hold(0.01), 1e6)
    law.step(Measurement(0.0, 0.0))
    tau = law.step(Measurement(L, 0.0))
    e, integral = 0.01, 2 * 0.01 * L
    assert tau == pytest.approx(1000 * (e + 0.05 * 0.0 + integral / 0.2))
    assert law.p_torque == pytest.approx(10.0) and law.error_integral == pytest.approx(integral)


def test_tdcivf_terms_are_eq22() -> None:
    cfg = TdcivfConfig(mbar=0.1, gamma=50.0, md=1.0, bd=20.0, kd=100.0)
    law = Tdcivf(cfg, L, Eq33(0.15, 5.0), 1e6)
    positions = [0.0, 1e-5, 3e-5, 6e-5]
    for k, p in enumerate(positions):
        prev_torque = law.torque
        tau = law.step(Measurement(k * L, p))
        d_pos, d_vel, d_acc = law.desired
        vel = law.velocity
        u = d_acc + 100.0 * (d_pos - p) + 20.0 * (d_vel - vel)
        assert law.tde_estimate == pytest.approx(prev_torque - 0.1 * law.acceleration)
        assert law.injection_torque == pytest.approx(0.1 * u)
        assert law.sliding == pytest.approx(law.ideal_velocity - vel)
        assert law.ivf_torque == pytest.approx(0.1 * 50.0 * law.sliding)
        assert tau == pytest.approx(law.tde_estimate + law.injection_torque + law.ivf_torque)


def test_ifbic_equals_tdcivf_with_gamma_zero_to_the_bit() -> None:
    a = Ifbic(IfbicConfig(mbar=0.1, md=1, bd=20, kd=100), L, Eq33(0.15, 5.0), 250.0)
    b = Tdcivf(TdcivfConfig(mbar=0.1, md=1, bd=20, kd=100, gamma=0.0), L, Eq33(0.15, 5.0), 250.0)
    for k in range(500):
        p = 0.1 * math.sin(k * 0.01) + 1e-6 * (k % 7)
        assert a.step(Measurement(k * L, p)) == b.step(Measurement(k * L, p))


def test_impedance_task_uses_tau_s_and_motion_task_ignores_it() -> None:
    cfg = TdcivfConfig(mbar=0.1, gamma=0.0, md=2.0, bd=20.0, kd=100.0)
    motion = Tdcivf(cfg, L, Hold(0.0), 1e6, impedance=False)
    imp = Tdcivf(cfg, L, Hold(0.0), 1e6, impedance=True)
    t1 = motion.step(Measurement(0.0, 0.0, interaction_torque=-5.0))
    t2 = imp.step(Measurement(0.0, 0.0, interaction_torque=-5.0))
    assert t1 == 0.0
    assert t2 == pytest.approx(0.1 * (-5.0 / 2.0))  # Mbar * Md^-1 * tau_s  (eq. 14)


def test_afc_adapts_per_velocity_sign() -> None:
    cfg = AfcConfig(k=100, td=0.0, ti=None, eta=0.01, alpha=0.5, degree=1)
    law = Afc(cfg, L, Hold(1.0), 1e6)
    law.step(Measurement(0.0, 0.0))
    law.step(Measurement(L, 0.001))      # moving forward: the + set adapts
    u_r = 100 * (1.0 - 0.001)
    assert law.coefficients[1][0] == pytest.approx(0.01 * u_r)
    assert law.coefficients[1][1] == pytest.approx(0.01 * u_r * 1.0)
    assert law.coefficients[-1] == [0.0, 0.0]
    first = law.coefficients[1][0]
    law.step(Measurement(2 * L, 0.002))  # momentum: dp = eta e v + alpha dp_prev
    u_r2 = 100 * (1.0 - 0.002)
    assert law.coefficients[1][0] == pytest.approx(first + 0.01 * u_r2 + 0.5 * first)
    law.step(Measurement(3 * L, 0.001))  # moving back: the - set
    assert law.coefficients[-1][0] != 0.0
    terms = dict(zip(law.term_names, law.terms()))
    assert terms["p_plus_0"] == law.coefficients[1][0] and "p_minus_1" in terms
    law.step(Measurement(4 * L, 0.001))  # at rest: no compensation
    assert law.friction_estimate == 0.0


def test_clamp_and_nan() -> None:
    law = Pid(PidConfig(k=1e6, td=0.0, ti=None), L, Hold(1.0), 250.0)
    assert law.step(Measurement(0.0, 0.0)) == 250.0
    law = Pid(PidConfig(k=1.0, td=0.0, ti=None), L, Hold(1.0), 250.0)
    assert math.isnan(law.step(Measurement(0.0, float("nan"))))  # refused by the loop, not hidden


@pytest.mark.parametrize("name", sorted(LAWS))
def test_reset_returns_to_the_first_step(name: str) -> None:
    cfgs = {"pid": PidConfig(), "afc": AfcConfig(), "ifbic": IfbicConfig(omega_d=10, zeta=1),
            "tdcivf": TdcivfConfig(omega_d=10, zeta=1), "lugre": LugreCompensatorConfig()}
    law = LAWS[name](cfgs[name], L, Eq33(0.15, 5.0), 250.0)  # type: ignore[call-arg]
    first = [law.step(Measurement(k * L, 1e-4 * k)) for k in range(50)]
    law.reset()
    again = [law.step(Measurement(k * L, 1e-4 * k)) for k in range(50)]
    assert first == again
    assert len(law.terms()) == len(law.term_names)
    assert law.equations and (law.__doc__ or "").strip()
