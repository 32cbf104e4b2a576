"""Joint friction that opposes motion: viscous, Coulomb with real stiction, optional Stribeck.

The chapter's eqs. (29)-(30) write ``F_v = -C_v thd`` and ``F_c = -C_c sgn(thd)`` and then *add*
them to the actuator side of eq. (26); taken literally that injects energy. Physically friction
opposes motion, and that is what is modelled here: the friction torque has the sign of the
velocity and is subtracted from the torques that drive the link.

Stiction is Karnopp's model: inside a small velocity band the joint sticks (velocity exactly zero,
friction equal and opposite to the net applied torque) as long as that net torque stays at or
below the break-away level ``F_s``; outside it, kinetic friction applies. Together with the
zero-crossing rule of the integrator (a velocity that would change sign within a substep stops at
zero) this gives stick-slip with no chattering around zero velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Friction:
    viscous: float          # C_v, Nms/rad
    coulomb: float          # C_c, Nm
    breakaway: float        # F_s >= C_c, Nm
    stribeck_velocity: float = 0.0   # v_s, rad/s (0: no Stribeck curve)
    sticking_band: float = 1e-6      # Karnopp band, rad/s

    def kinetic(self, velocity: float) -> float:
        """Friction torque while sliding (sign of the velocity)."""
        level = self.coulomb
        if self.stribeck_velocity > 0.0:
            level += (self.breakaway - self.coulomb) * math.exp(-((velocity / self.stribeck_velocity) ** 2))
        return math.copysign(level, velocity) + self.viscous * velocity

    def sticks(self, velocity: float, net_torque: float) -> bool:
        """Karnopp: at rest (inside the band) and the net torque does not break away."""
        return abs(velocity) < self.sticking_band and abs(net_torque) <= self.breakaway

    def breakaway_friction(self, net_torque: float) -> float:
        """Friction at the instant of breaking away from rest (opposes the net torque)."""
        level = self.breakaway if self.stribeck_velocity > 0.0 else self.coulomb
        return math.copysign(level, net_torque)
