"""Joint friction that opposes motion: the chapter's Karnopp model, and the LuGre model.

The chapter's eqs. (29)-(30) write ``F_v = -C_v thd`` and ``F_c = -C_c sgn(thd)`` and then *add*
them to the actuator side of eq. (26); taken literally that injects energy. Physically friction
opposes motion, and that is what is modelled here: the friction torque has the sign of the
velocity and is subtracted from the torques that drive the link.

**Karnopp** (:class:`Friction`, ``plant.friction: karnopp``, the default). The integrator in
:mod:`firmware_sim.plant` evaluates the model inline (it runs ten times per control period):
kinetic friction ``sgn(v) (C_c + (F_s - C_c) exp(-(v/v_s)^2)) + C_v v`` (the Stribeck term only
when ``v_s > 0``). Stiction is Karnopp's model: inside a small velocity band the joint sticks
(velocity exactly zero, friction equal and opposite to the net applied torque) as long as that net
torque stays at or below the break-away level ``F_s``; outside it, kinetic friction applies.
Together with the zero-crossing rule of the integrator (a velocity that would change sign within a
substep stops at zero) this gives stick-slip with no chattering around zero velocity.

**LuGre** (:class:`LuGre`, ``plant.friction: lugre``): Canudas de Wit, Olsson, Astrom and
Lischinsky, "A new model for control of systems with friction", IEEE TAC 40(3), 1995. See the
class for the equations, the parameters and the integrator.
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

    def step(self, velocity: float, net: float, inertia: float, h: float) -> tuple[float, float, float, bool]:
        """One substep of the link under this friction: ``(new velocity, friction, acceleration, stuck)``.

        The arithmetic of :meth:`firmware_sim.plant.FrictionArm._integrate`'s inline Karnopp loop,
        as a function for the plant paths that call it per substep (backlash)."""
        if -self.sticking_band < velocity < self.sticking_band and -self.breakaway <= net <= self.breakaway:
            return 0.0, net, 0.0, True
        if velocity != 0.0:
            level = self.coulomb
            if self.stribeck_velocity > 0.0:
                level += (self.breakaway - self.coulomb) * math.exp(-((velocity / self.stribeck_velocity) ** 2))
            fric = math.copysign(level, velocity) + self.viscous * velocity
        else:
            fric = self.breakaway_friction(net)
        acc = (net - fric) / inertia
        new = velocity + h * acc
        if velocity != 0.0 and (new > 0.0) != (velocity > 0.0):
            new = 0.0
        return new, fric, acc, False


@dataclass(frozen=True, slots=True)
class LuGre:
    """The LuGre friction model (Canudas de Wit et al. 1995) for one rotational joint.

    The contact is an average bristle of deflection z (rad):

    * the bristle equation: ``dz/dt = v - sigma0 |v| z / g(v)``;
    * the friction torque: ``F = sigma0 z + sigma1 dz/dt + sigma2 v``;
    * the Stribeck parametrisation: ``g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2)`` (``v_s = 0``: g = F_c);
    * hence the steady-state characteristic at constant v:
      ``F_ss(v) = sgn(v) g(v) + sigma2 v``, the Karnopp model's kinetic curve to the bit
      (:class:`Friction` with the same C_c, C_v, F_s, v_s).

    (The paper writes ``sigma0 g(v)`` for our g(v): ours is a torque, theirs a deflection.) Below the
    break-away level the bristles act as a stiff spring (presliding: displacement ~ F/sigma0), at
    constant velocity they settle on F_ss, and with the Stribeck dip a spring-pulled mass shows
    stick-slip; the tests reproduce the paper's properties.

    **Parameters for the chapter's arm** (``configs/experiments/lugre_arm.yaml``). Table I of the
    paper is for a 1 kg mass: sigma0 = 1e5 N/m, sigma1 = sqrt(1e5) Ns/m, sigma2 = 0.4 Ns/m,
    F_c = 1 N, F_s = 1.5 N, v_s = 1e-3 m/s. Its bristles have a natural frequency
    sqrt(sigma0/m) = 316 rad/s and a damping ratio sigma1 / (2 sqrt(sigma0 m)) = 0.5 (not
    critical). The arm has I = 1 kg m^2 and the chapter's C_c = 20 Nm, C_v = 10 Nms/rad. Keeping
    Table I's time scale (the same natural frequency and damping ratio: sigma0 = 1e5 Nm/rad,
    sigma1 = sqrt(sigma0 I) = 316.2 Nms/rad) and multiplying its forces by 20 (F_c = 20 Nm,
    F_s = 1.5 F_c = 30 Nm) multiplies its displacements and velocities by 20 too: the presliding
    range F_c/sigma0 = 0.2 mrad (33 encoder counts) and v_s = 0.02 rad/s. sigma2 stays the arm's
    C_v = 10 Nms/rad, so the arm's steady-state friction is the chapter's C_c + C_v v plus a
    Stribeck bump at low speed.

    **Integration** (:meth:`step`, inlined in :class:`firmware_sim.plant.FrictionArm`). The bristle
    equation is stiff in sliding: z relaxes at the rate ``a = sigma0 |v| / g(v)``, 3000 1/s at the
    chapter's 0.6 rad/s and 50 000 1/s at the drive's 10 rad/s trip, and forward Euler diverges once
    ``a h > 2`` (1 ms: above 0.4 rad/s; the 0.1 ms substep: above 4 rad/s). Over each substep z is
    therefore advanced *exactly* with the substep's starting velocity held,
    ``z' = z_ss + (z - z_ss) exp(-a h)``, ``z_ss = sgn(v) g(v) / sigma0`` (a contraction towards the
    steady state for any h: z stays within max(|z|, F_s / sigma0)); the torque applied over the
    substep is ``sigma0 z' + sigma1 (z' - z)/h + sigma2 v`` (the sigma1 term is the exact mean of
    sigma1 dz/dt over the substep); velocity and position then follow by semi-implicit Euler. What
    is left explicit is the presliding oscillator (stiffness sigma0, damping sigma1 + sigma2 on the
    link inertia I), stable when ``h^2 sigma0 + 2 h (sigma1 + sigma2) < 4 I``: 0.066 < 4 at the
    0.1 ms substep and 2.3 < 4 at 1 ms for the arm, checked when the plant config is read.
    """

    sigma0: float              # bristle stiffness, Nm/rad
    sigma1: float              # bristle damping, Nms/rad
    sigma2: float              # viscous friction, Nms/rad
    coulomb: float             # F_c, Nm
    stiction: float            # F_s >= F_c, Nm
    stribeck_velocity: float   # v_s, rad/s (0: no Stribeck curve)

    def __post_init__(self) -> None:
        if not (self.sigma0 > 0.0 and self.coulomb > 0.0 and self.stiction >= self.coulomb):
            raise ValueError(f"LuGre needs sigma0 > 0, F_c > 0 and F_s >= F_c (got {self.sigma0}, {self.coulomb}, "
                             f"{self.stiction})")

    def level(self, velocity: float) -> float:
        """g(v), the Stribeck parametrisation: the torque the bristles hold when sliding at v."""
        vs = self.stribeck_velocity
        if vs > 0.0:
            r = velocity / vs
            return self.coulomb + (self.stiction - self.coulomb) * math.exp(-(r * r))
        return self.coulomb

    def steady_state(self, velocity: float) -> float:
        """F_ss(v) = sgn(v) g(v) + sigma2 v, the friction at constant velocity (0 at rest)."""
        if velocity == 0.0:
            return 0.0
        return math.copysign(self.level(velocity), velocity) + self.sigma2 * velocity

    def bristle_rate(self, z: float, velocity: float) -> float:
        """dz/dt of the bristle equation."""
        return velocity - self.sigma0 * abs(velocity) * z / self.level(velocity)

    def force(self, z: float, velocity: float) -> float:
        """F = sigma0 z + sigma1 dz/dt + sigma2 v, the friction torque at (z, v)."""
        return self.sigma0 * z + self.sigma1 * self.bristle_rate(z, velocity) + self.sigma2 * velocity

    def relax(self, z: float, velocity: float, h: float) -> float:
        """z after h seconds at the constant velocity v: the exact solution of the bristle equation."""
        if velocity == 0.0:
            return z
        g = self.level(velocity)
        target = math.copysign(g, velocity) / self.sigma0
        return target + (z - target) * math.exp(-abs(velocity) * (self.sigma0 * h) / g)

    def step(self, z: float, velocity: float, net: float, inertia: float, h: float) -> tuple[float, float, float]:
        """One substep of a body of ``inertia`` under ``net`` (every torque but friction):
        ``(new z, new velocity, friction torque applied)``; see the class for the scheme."""
        new_z = self.relax(z, velocity, h)
        fric = self.sigma0 * new_z + self.sigma1 * (new_z - z) / h + self.sigma2 * velocity
        acc = (net - fric) / inertia
        return new_z, velocity + h * acc, fric
