"""PID, eq. (38): u = K (e + T_D de/dt + (1/T_I) integral of e)."""

from __future__ import annotations

from typing import Any

from ..config import PidConfig
from ..trajectories import Trajectory
from .base import ControlLaw


class Pid(ControlLaw):
    """The baseline of section 4.2, eq. (38). de/dt uses the eq. (24) velocity estimate."""

    name = "pid"
    equations = "eq. (38)"
    term_names = ("p_torque", "i_torque", "d_torque", "error_integral")

    def __init__(self, cfg: PidConfig, period: float, trajectory: Trajectory, command_limit: float,
                 impedance: bool = False) -> None:
        self.k, self.td = cfg.k, cfg.td
        self.inv_ti = 0.0 if cfg.ti is None else 1.0 / cfg.ti
        super().__init__(period, trajectory, command_limit, impedance)

    def _reset_terms(self) -> None:
        self.error_integral: Any = 0.0
        self.p_torque: Any = 0.0
        self.i_torque: Any = 0.0
        self.d_torque: Any = 0.0

    def pid_torque(self) -> Any:
        e = self.error
        self.error_integral = self.error_integral + e * self.period
        error_rate = self.desired[1] - self.velocity
        self.p_torque = self.k * e
        self.d_torque = self.k * self.td * error_rate
        self.i_torque = self.k * self.inv_ti * self.error_integral
        return self.p_torque + self.d_torque + self.i_torque

    def _torque(self) -> Any:
        return self.pid_torque()
