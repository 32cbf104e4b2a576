"""The LuGre observer-based friction compensator (law ``lugre``) and the chapter's future work 3 on the
bench: TDCIVF, which uses no friction model, against LuGre model-based control on the arm with LuGre
friction (configs/experiments/lugre_arm.yaml, lugre_compensation.yaml)."""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import pytest
from conftest import EXPERIMENTS, cli_json

from firmware_sim.friction import LuGre
from tdc_hil.config.experiment import LugreCompensatorConfig, PidConfig
from tdc_hil.config.files import load_experiment
from tdc_hil.laws import LugreCompensator, Measurement, Pid, make_law
from tdc_hil.laws.trajectories import Eq33, Hold
from tdc_hil.loop.bench import run_one
from tdc_hil.wire.ports import parse_bus_spec

L = 1e-3
ARM_FILE = EXPERIMENTS / "lugre_arm.yaml"
SWEEP_FILE = EXPERIMENTS / "lugre_compensation.yaml"


def model_of(cfg: LugreCompensatorConfig) -> LuGre:
    """The plant-side model with the law's parameters (times its model_scale), to check the law against."""
    s = cfg.model_scale
    return LuGre(float(cfg.sigma0) * s, float(cfg.sigma1) * s, float(cfg.sigma2) * s,  # type: ignore[arg-type]
                 float(cfg.coulomb) * s, float(cfg.stiction) * s, float(cfg.stribeck_velocity) * s)  # type: ignore[arg-type]


def sliding(law: LugreCompensator, speed: float, ticks: int) -> list[float]:
    """Feed the law an encoder sliding at ``speed`` (rad/s); the bristle estimate after each tick."""
    out = []
    for k in range(ticks):
        law.step(Measurement(k * L, speed * k * L))
        out.append(law.bristle_estimate)
    return out


@pytest.mark.parametrize("scale", [0.7, 1.0, 1.3])
def test_the_observer_is_stable_at_1ms_where_forward_euler_diverges(scale: float) -> None:
    """At 1 rad/s the model's bristles relax at a = sigma0 |v| / g(v) = 5000 1/s (x scale^0: sigma0 and
    g scale alike): a forward-Euler observer at L = 1 ms multiplies its error by 1 - a L = -4 a tick;
    the law's exact update settles monotonically on z_ss, and F_hat on its model's F_ss(v)."""
    cfg = LugreCompensatorConfig(observer_gain=0.0, model_scale=scale)
    model = model_of(cfg)
    law = LugreCompensator(cfg, L, Hold(0.0), 1e6)
    speed = 1.0
    estimates = sliding(law, speed, 60)
    v = law.velocity
    target = model.level(v) / model.sigma0
    # (down to rounding: the eq. (24) velocity of a float ramp wobbles in its last digits)
    errors = [z - target for z in estimates[1:] if abs(z - target) > 1e-12 * target]
    assert len(errors) >= 4
    assert all(abs(b) < 0.01 * abs(a) for a, b in zip(errors, errors[1:])) and all(e < 0.0 for e in errors)
    assert law.bristle_estimate == pytest.approx(target, rel=1e-12)
    assert law.friction_estimate == pytest.approx(model.steady_state(v), rel=1e-12)
    assert law.bristle_rate == pytest.approx(0.0, abs=1e-9)
    euler = 0.0
    for _ in range(58):
        euler += L * model.bristle_rate(euler, v)
    assert model.sigma0 * speed * L / model.level(speed) > 2.0 and abs(euler) > 1e20 * target


def test_model_scale_multiplies_every_model_parameter() -> None:
    """+30 %: the steady-state estimate is 1.3 F_ss with the Stribeck velocity 1.3 v_s as well."""
    for speed in (0.01, 0.03, 0.5):
        exact = LugreCompensator(LugreCompensatorConfig(observer_gain=0.0), L, Hold(0.0), 1e6)
        high = LugreCompensator(LugreCompensatorConfig(observer_gain=0.0, model_scale=1.3), L, Hold(0.0), 1e6)
        for law in (exact, high):
            sliding(law, speed, 3000)
        v = exact.velocity
        fc, fs, vs, s2 = 20.0, 30.0, 0.02, 10.0
        assert exact.friction_estimate == pytest.approx(fc + (fs - fc) * math.exp(-((v / vs) ** 2)) + s2 * v, rel=1e-9)
        assert high.friction_estimate == pytest.approx(
            1.3 * (fc + (fs - fc) * math.exp(-((v / (1.3 * vs)) ** 2)) + s2 * v), rel=1e-9)


def test_the_observer_correction_has_the_papers_sign() -> None:
    """The paper's observer has -k e with e = x - x_d; ours has e = th_d - th, hence + k e. A stuck arm
    (v = 0) short of its target: z_hat grows at k e, so F_hat pushes towards the target, like an
    integral action of sigma0 k (plus sigma1 k e)."""
    k, e = 2.0, 1e-3
    law = LugreCompensator(LugreCompensatorConfig(observer_gain=k), L, Hold(e), 1e6)
    for n in range(1, 101):
        law.step(Measurement(n * L, 0.0))
        assert law.bristle_estimate == pytest.approx(n * L * k * e, rel=1e-9)
        assert law.friction_estimate == pytest.approx(1e5 * n * L * k * e + 316.22776601683796 * k * e, rel=1e-9)
    assert law.friction_estimate > 0.0
    none = LugreCompensator(LugreCompensatorConfig(observer_gain=0.0), L, Hold(e), 1e6)
    none.step(Measurement(0.0, 0.0))
    none.step(Measurement(L, 0.0))
    assert none.friction_estimate == 0.0 and none.bristle_estimate == 0.0


def test_the_torque_is_the_pid_plus_the_estimate_plus_the_feedforward() -> None:
    """tau = I_hat thdd_d + u_PID + F_hat, the PID part being eq. (38) with the same gains to the bit."""
    cfg = LugreCompensatorConfig(observer_gain=0.5)
    traj = Eq33(0.15, 5.0)
    law = LugreCompensator(cfg, L, traj, 1e6)
    fed = LugreCompensator(LugreCompensatorConfig(observer_gain=0.5, feedforward_inertia=0.8), L, traj, 1e6)
    pid = Pid(PidConfig(k=cfg.k, td=cfg.td, ti=cfg.ti), L, traj, 1e6)
    for k in range(800):
        theta = 0.15 * math.sin(k * 0.004) + 3e-4 * math.sin(k * 0.05)   # a lagging, vibrating arm
        m = Measurement(k * L, theta, 0.0, k % 41 == 7)
        tau, tau_fed, tau_pid = law.step(m), fed.step(m), pid.step(m)
        assert law.pid_output == tau_pid
        assert tau == tau_pid + law.friction_estimate
        assert tau_fed == pytest.approx(tau + 0.8 * law.desired[2], rel=1e-12, abs=1e-12)
        assert fed.friction_estimate == law.friction_estimate
    terms = dict(zip(law.term_names, law.terms()))
    assert set(terms) == {"pid_torque", "friction_estimate", "bristle_estimate", "bristle_rate"}
    assert terms["friction_estimate"] == law.friction_estimate != 0.0


def test_make_law_builds_it_from_the_experiment_and_refuses_a_bad_model() -> None:
    exp = load_experiment(ARM_FILE, ["controllers.lugre.model_scale=1.3"], ("lugre",))
    law = make_law("lugre", exp)
    assert isinstance(law, LugreCompensator) and law.sigma0 == [1.3e5] and law.stiction == [pytest.approx(39.0)]
    from tdc_hil.errors import ConfigError

    with pytest.raises(ConfigError, match="stiction .* must be >= coulomb"):
        load_experiment(ARM_FILE, ["controllers.lugre.stiction=10"], ("lugre",))


# ------------------------------------------------------------------------------ on the bench
EMBEDDED = parse_bus_spec(None)


@cache
def errors(controller: str, *overrides: str) -> tuple[float, float, float]:
    """(max |e|, rms e, mean |e|) of a lockstep run on the LuGre arm."""
    exp = load_experiment(ARM_FILE, list(overrides), (controller,))
    result, _ = run_one(exp, controller, EMBEDDED, "lockstep")
    assert result.fault is None and result.ticks == exp.ticks
    e = result.tracking
    assert e.unit == "rad" and e.max is not None and e.rms is not None and e.mean is not None
    return e.max, e.rms, e.mean


def test_the_compensator_with_the_exact_model_beats_pid_on_the_lugre_arm() -> None:
    lugre, pid = errors("lugre"), errors("pid")
    assert lugre[0] < 0.1 * pid[0] and lugre[1] < 0.1 * pid[1], (lugre, pid)
    assert errors("lugre") == lugre      # deterministic (lockstep): the cached and a fresh run agree
    exp = load_experiment(ARM_FILE, [], ("lugre",))
    again, _ = run_one(exp, "lugre", EMBEDDED, "lockstep")
    assert again.tracking.max == lugre[0] and again.tracking.rms == lugre[1]


def test_a_30_percent_model_error_costs_the_compensator_its_lead_over_tdcivf() -> None:
    """The chapter's future work 3 on this bench: with its model exact the LuGre compensator tracks
    better than TDCIVF (max and RMS error); with every model parameter 30 % low or high it tracks
    worse than TDCIVF, which needs no model, and still better than PID."""
    exact, tdcivf, pid = errors("lugre"), errors("tdcivf"), errors("pid")
    assert exact[0] < tdcivf[0] and exact[1] < tdcivf[1]
    for scale in ("0.7", "1.3"):
        off = errors("lugre", f"controllers.lugre.model_scale={scale}")
        assert tdcivf[0] < off[0] < pid[0] and tdcivf[1] < off[1] < pid[1], (scale, off, tdcivf, pid)
        assert off[0] > 3.0 * exact[0]


def test_run_dash_c_lugre_works_from_the_command_line(tmp_path: Any) -> None:
    doc = cli_json("run", "--experiment", str(ARM_FILE), "-c", "lugre", "--no-log")
    (run,) = doc["runs"]
    assert run["controller"] == "lugre" and run["ticks"] == 6000
    assert run["max_abs_error_rad"] == errors("lugre")[0]


def test_the_comparison_is_one_sweep() -> None:
    """lugre_compensation.yaml: the compensator for model_scale 0.7, 1 and 1.3 and, since PID and TDCIVF
    have no model_scale, one reference case each (their settings as the file has them)."""
    from tdc_hil.study.sweep import plan_sweep

    plan = plan_sweep(str(SWEEP_FILE))
    assert [c.name for c in plan.cases] == ["pid_reference", "tdcivf_reference",
                                            *(f"model_scale={v}_lugre" for v in ("0.7", "1", "1.3"))]
    assert [c.reference for c in plan.cases] == [True, True, False, False, False]
    assert [c.value for c in plan.cases] == [None, None, 0.7, 1.0, 1.3]
    for c in plan.cases:
        assert c.config["plant"]["friction"] == "lugre"
        assert c.config["controllers"]["lugre"]["model_scale"] == (c.value if c.controller == "lugre" else 1.0)
