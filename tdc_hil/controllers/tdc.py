"""Time-delay control: IFBIC (eq. 25) and TDCIVF (eqs. 18, 22-24; motion form 39-40)."""

from __future__ import annotations

from typing import Any

from ..config import IfbicConfig, TdcivfConfig
from ..trajectories import Trajectory
from .base import ControlLaw


class Tdcivf(ControlLaw):
    """TDCIVF, eqs. (18), (22)-(24); motion form (39)-(40) when tau_s is omitted (free space).

    ``tau = [tau(t-L) - Mbar thdd(t-L)] + Mbar u + Mbar Gamma (thd_ideal - thd)`` with
    ``u = thdd_d + Md^-1 [Kd (th_d - th) + Bd (thd_d - thd) + tau_s]`` (the target impedance of eq. 9),
    ``thd_ideal(t) = thd_ideal(t-L) + L u`` (eq. 23), velocity and ``thdd(t-L)`` by eq. (24).
    The three terms of eq. (22) are exposed as ``tde_estimate`` (soft nonlinearity cancelling),
    ``injection_torque`` (target dynamics injecting) and ``ivf_torque`` (hard nonlinearity
    suppressing); ``sliding`` is s = thd_ideal - thd (eq. 20).
    """

    name = "tdcivf"
    equations = "eqs. (18), (22)-(24), (39)-(40)"
    term_names = ("tde_estimate", "injection_torque", "ivf_torque", "ideal_velocity", "sliding")

    def __init__(self, cfg: TdcivfConfig | IfbicConfig, period: float, trajectory: Trajectory,
                 command_limit: float, impedance: bool = False) -> None:
        md, bd, kd = cfg.gains
        self.mbar = cfg.mbar
        self.gamma = getattr(cfg, "gamma", 0.0)
        self.inv_md, self.kv, self.kp = 1.0 / md, bd / md, kd / md
        super().__init__(period, trajectory, command_limit, impedance)

    def _reset_terms(self) -> None:
        self.ideal_velocity: Any = 0.0
        self.sliding: Any = 0.0
        self.tde_estimate: Any = 0.0
        self.injection_torque: Any = 0.0
        self.ivf_torque: Any = 0.0

    def _torque(self) -> Any:
        _, thd_d, thdd_d = self.desired
        thd = self.velocity
        u = thdd_d + self.kp * self.error + self.kv * (thd_d - thd) + self.inv_md * self.interaction_torque
        self.ideal_velocity = self.ideal_velocity + self.period * u          # eq. (23)
        self.sliding = self.ideal_velocity - thd                              # s, eq. (20)
        self.tde_estimate = self.torque - self.mbar * self.acceleration       # tau(t-L) - Mbar thdd(t-L)
        self.injection_torque = self.mbar * u
        self.ivf_torque = self.mbar * self.gamma * self.sliding
        return self.tde_estimate + self.injection_torque + self.ivf_torque


class Ifbic(Tdcivf):
    """IFBIC, eq. (25): TDCIVF with Gamma = 0 (TDE plus target impedance injection only)."""

    name = "ifbic"
    equations = "eq. (25)"
