"""Joint friction that opposes motion: viscous, Coulomb with real stiction, optional Stribeck.

The chapter's eqs. (29)-(30) write ``F_v = -C_v thd`` and ``F_c = -C_c sgn(thd)`` and then *add*
them to the actuator side of eq. (26); taken literally that injects energy. Physically friction
opposes motion, and that is what is modelled here: the friction torque has the sign of the
velocity and is subtracted from the torques that drive the link.

The integrator in :mod:`firmware_sim.plant` evaluates the model inline (it runs ten times per
control period): kinetic friction ``sgn(v) (C_c + (F_s - C_c) exp(-(v/v_s)^2)) + C_v v`` (the
Stribeck term only when ``v_s > 0``), and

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

    def breakaway_friction(self, net_torque: float) -> float:
        """Friction at the instant of breaking away from rest (opposes the net torque)."""
        level = self.breakaway if self.stribeck_velocity > 0.0 else self.coulomb
        return math.copysign(level, net_torque)
