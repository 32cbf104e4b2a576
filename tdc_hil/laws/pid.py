"""PID, eq. (38): u = K (e + T_D de/dt + (1/T_I) integral of e)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tdc_hil.config.experiment import PidConfig
from tdc_hil.laws.base import ControlLaw, per_joint
from tdc_hil.laws.trajectories import Trajectory


class Pid(ControlLaw):
    """The baseline of section 4.2, eq. (38), per joint with diagonal gains K, T_D, T_I.
    de/dt uses the eq. (24) velocity estimate."""

    name = "pid"
    equations = "eq. (38)"
    term_names: tuple[str, ...] = ("p_torque", "i_torque", "d_torque", "error_integral")

    def __init__(self, cfg: PidConfig, period: float, trajectory: Trajectory, command_limit: float,
                 impedance: bool = False, *, joints: int = 1, link_lengths: Sequence[float] | None = None) -> None:
        self.k, self.td = per_joint(cfg.k, joints, "k"), per_joint(cfg.td, joints, "td")
        self.inv_ti = per_joint(0.0, joints) if cfg.ti is None else 1.0 / per_joint(cfg.ti, joints, "ti")
        super().__init__(period, trajectory, command_limit, impedance, joints=joints, link_lengths=link_lengths)

    def _reset_terms(self) -> None:
        self.error_integral: Any = self.zero()
        self.p_torque: Any = self.zero()
        self.i_torque: Any = self.zero()
        self.d_torque: Any = self.zero()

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
