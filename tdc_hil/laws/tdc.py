"""Time-delay control: IFBIC (eq. 25) and TDCIVF (eqs. 18, 22-24; motion form 39-40), n joints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tdc_hil.config.experiment import IfbicConfig, ImpedanceConfig, TdcivfConfig
from tdc_hil.laws.base import ControlLaw, per_joint
from tdc_hil.laws.trajectories import Trajectory


def impedance_gains(cfg: ImpedanceConfig, n: int) -> tuple[Any, Any, Any]:
    """(M_d, B_d, K_d) per joint (floats for n = 1, arrays (n,) otherwise): the configured md/bd/kd,
    or from omega_d and zeta via eq. (43) with M_d = 1 (B_d = 2 zeta omega_d, K_d = omega_d^2)."""
    if cfg.omega_d is not None and cfg.zeta is not None:
        omega_d, zeta = per_joint(cfg.omega_d, n, "omega_d"), per_joint(cfg.zeta, n, "zeta")
        return per_joint(1.0, n), 2.0 * zeta * omega_d, omega_d**2
    assert cfg.md is not None and cfg.bd is not None and cfg.kd is not None
    return per_joint(cfg.md, n, "md"), per_joint(cfg.bd, n, "bd"), per_joint(cfg.kd, n, "kd")


class Tdcivf(ControlLaw):
    """TDCIVF, eqs. (18), (22)-(24); motion form (39)-(40) when tau_s is omitted (free space).

    ``tau = [tau(t-L) - Mbar thdd(t-L)] + Mbar u + Mbar Gamma (thd_ideal - thd)`` with
    ``u = thdd_d + Md^-1 [Kd (th_d - th) + Bd (thd_d - thd) + tau_s]`` (the target impedance of eq. 9),
    ``thd_ideal(t) = thd_ideal(t-L) + L u`` (eq. 23), velocity and ``thdd(t-L)`` by eq. (24).
    Mbar, Md, Bd, Kd and Gamma are diagonal (one value per joint); tau(t-L) is the clamped torque sent.
    The three terms of eq. (22) are exposed as ``tde_estimate`` (soft nonlinearity cancelling),
    ``injection_torque`` (target dynamics injecting) and ``ivf_torque`` (hard nonlinearity
    suppressing); ``sliding`` is s = thd_ideal - thd (eq. 20).
    """

    name = "tdcivf"
    equations = "eqs. (18), (22)-(24), (39)-(40)"
    term_names = ("tde_estimate", "injection_torque", "ivf_torque", "ideal_velocity", "sliding")

    def __init__(self, cfg: TdcivfConfig | IfbicConfig, period: float, trajectory: Trajectory,
                 command_limit: float, impedance: bool = False, *, joints: int = 1,
                 link_lengths: Sequence[float] | None = None) -> None:
        md, bd, kd = impedance_gains(cfg, joints)
        self.mbar = per_joint(cfg.mbar, joints, "mbar")
        self.gamma = per_joint(getattr(cfg, "gamma", 0.0), joints, "gamma")
        self.inv_md, self.kv, self.kp = 1.0 / md, bd / md, kd / md
        super().__init__(period, trajectory, command_limit, impedance, joints=joints, link_lengths=link_lengths)

    def _reset_terms(self) -> None:
        self.ideal_velocity: Any = self.zero()
        self.sliding: Any = self.zero()
        self.tde_estimate: Any = self.zero()
        self.injection_torque: Any = self.zero()
        self.ivf_torque: Any = self.zero()

    def _torque(self) -> Any:
        _, thd_d, thdd_d = self.desired
        diff = self.diff                  # (self.velocity and self.acceleration, without the properties)
        thd = diff.velocity
        u = thdd_d + self.kp * self.error + self.kv * (thd_d - thd) + self.inv_md * self.interaction_torque
        self.ideal_velocity = self.ideal_velocity + self.period * u          # eq. (23)
        self.sliding = self.ideal_velocity - thd                              # s, eq. (20)
        self.tde_estimate = self.torque - self.mbar * diff.acceleration       # tau(t-L) - Mbar thdd(t-L)
        self.injection_torque = self.mbar * u
        self.ivf_torque = self.mbar * self.gamma * self.sliding
        return self.tde_estimate + self.injection_torque + self.ivf_torque


class Ifbic(Tdcivf):
    """IFBIC, eq. (25): TDCIVF with Gamma = 0 (TDE plus target impedance injection only)."""

    name = "ifbic"
    equations = "eq. (25)"
