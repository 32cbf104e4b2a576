"""The friction arm: one rigid link, integrated at a fine substep with the torque held.

    I thdd = tau - m g l sin(th) - K_dist th - F_v(thd) - F_c(thd) + tau_env + tau_ext

(the chapter's eq. (26)-(30) single arm, with friction and the spring given the signs that oppose
motion and restore; see :mod:`firmware_sim.friction`). ``tau_env`` is the unilateral wall of
section 3 (K_e, B_e at th_e): it only pushes, never pulls. ``tau_ext`` is an optional external push
on the tip (force times l). Integration is semi-implicit (symplectic) Euler at ``substep_hz``: the
velocity is updated first and the position with the new velocity, which keeps a frictionless
pendulum's energy bounded (no drift) and is stable against the stiff wall (h * sqrt(K_e/I) = 0.011
at 10 kHz).

The plant is pure: it knows nothing of buses or clocks; :meth:`advance` is told how long to run.
"""

from __future__ import annotations

import math
from typing import Any

from tdc_hil.config.experiment import PlantConfig, PushConfig

from .friction import Friction


def push_force(push: PushConfig | None, t: float) -> float:
    """The external tip force (N) at time t."""
    if push is None or t < push.start:
        return 0.0
    dt = t - push.start
    if push.shape == "step":
        return push.amplitude
    if dt > push.duration:
        return 0.0
    if push.shape == "pulse":
        return push.amplitude
    if push.shape == "sine":
        return push.amplitude * math.sin(2.0 * math.pi * push.frequency * dt)
    return push.amplitude * math.sin(math.pi * dt / push.duration)  # half_sine


def substeps(duration: float, substep: float) -> tuple[int, float]:
    """How a ``duration`` splits into equal integration substeps of at most ``substep`` seconds
    (the 1e-9 keeps 1 ms at 10 kHz from rounding up to 11 substeps)."""
    n = max(1, math.ceil(duration / substep - 1e-9))
    return n, duration / n


class SubsteppedPlant:
    """What every plant's ``advance`` shares: the torque held for ``duration`` seconds, integrated in
    equal substeps of at most ``substep``; with the holding brake engaged (drive disabled or faulted)
    the joints do not move. A plant gives ``_braked()`` (its state at rest under the brake) and
    ``_integrate(torque, n, h)`` (n substeps of h seconds, the hot loop)."""

    substep: float
    time: float

    def advance(self, torque: Any, duration: float, brake: bool = False) -> None:
        if duration <= 0.0:
            return
        if brake:
            self.time += duration
            self._braked()
            return
        n, h = substeps(duration, self.substep)
        self._integrate(torque, n, h)

    def _braked(self) -> None:
        raise NotImplementedError

    def _integrate(self, torque: Any, n: int, h: float) -> None:
        raise NotImplementedError


class FrictionArm(SubsteppedPlant):
    """State (position, velocity, time) and the dynamics of the single link."""

    def __init__(self, cfg: PlantConfig) -> None:
        self.cfg = cfg
        self.friction = Friction(cfg.viscous, cfg.coulomb, cfg.breakaway, cfg.stribeck_velocity)
        self.mgl = cfg.mass * cfg.gravity * cfg.length
        self.substep = 1.0 / cfg.substep_hz
        self.reset()

    def reset(self) -> None:
        self.position = self.cfg.initial_position
        self.velocity = self.cfg.initial_velocity
        self.time = 0.0
        self.acceleration = 0.0
        self.friction_torque = 0.0
        self.env_torque = 0.0
        self.ext_torque = 0.0
        self.stuck = False

    # -- torques other than the actuator's -------------------------------------------------
    def wall_torque(self, position: float, velocity: float) -> float:
        """Unilateral wall: -(K_e (th - th_e) + B_e thd) when in contact, and never pulling."""
        wall = self.cfg.wall
        if wall is None or position <= wall.position:
            return 0.0
        torque = -(wall.stiffness * (position - wall.position) + wall.damping * velocity)
        return torque if torque < 0.0 else 0.0

    @property
    def interaction_torque(self) -> float:
        """tau_s: the torque the environment and the push apply through the tip (what F/T sees)."""
        return self.env_torque + self.ext_torque

    def energy(self) -> float:
        """Kinetic + gravitational + spring energy (J), for checks."""
        c = self.cfg
        return (0.5 * c.inertia * self.velocity**2 + self.mgl * (1.0 - math.cos(self.position))
                + 0.5 * c.spring * self.position**2)

    # -- integration ---------------------------------------------------------------------------
    def _braked(self) -> None:
        self.velocity = 0.0
        self.acceleration = 0.0
        self.env_torque = self.wall_torque(self.position, 0.0)
        self.ext_torque = push_force(self.cfg.push, self.time) * self.cfg.length

    def _integrate(self, torque: float, n: int, h: float) -> None:
        """n substeps of h seconds with ``torque`` (Nm) held: symplectic Euler, Karnopp stiction."""
        c = self.cfg
        f = self.friction
        inertia, mgl, spring, length, push = c.inertia, self.mgl, c.spring, c.length, c.push
        # the friction model's terms, bound to locals: this loop runs 10 times per control period
        band, breakaway, coulomb, viscous, stribeck = (f.sticking_band, f.breakaway, f.coulomb, f.viscous,
                                                        f.stribeck_velocity)
        wall = c.wall
        wall_at = wall.position if wall is not None else math.inf
        sin, copysign, exp = math.sin, math.copysign, math.exp
        th, thd, t = self.position, self.velocity, self.time
        acc = fric = 0.0
        stuck = self.stuck
        for _ in range(n):
            env = self.wall_torque(th, thd) if th > wall_at else 0.0
            ext = push_force(push, t) * length if push is not None else 0.0
            net = torque - mgl * sin(th) - spring * th + env + ext
            if -band < thd < band and -breakaway <= net <= breakaway:
                # Karnopp: stuck; static friction balances the net torque
                thd = 0.0
                fric = net
                acc = 0.0
                stuck = True
            else:
                if thd != 0.0:
                    level = coulomb
                    if stribeck > 0.0:
                        level += (breakaway - coulomb) * exp(-((thd / stribeck) ** 2))
                    fric = copysign(level, thd) + viscous * thd
                else:
                    fric = f.breakaway_friction(net)
                acc = (net - fric) / inertia
                new = thd + h * acc
                if thd != 0.0 and (new > 0.0) != (thd > 0.0):
                    new = 0.0  # the velocity reverses inside this substep: stop at zero
                thd = new
                stuck = False
            th += h * thd
            t += h
        self.stuck = stuck
        self.position, self.velocity, self.time = th, thd, t
        self.acceleration, self.friction_torque = acc, fric
        self.env_torque = self.wall_torque(th, thd)
        self.ext_torque = push_force(push, t) * length if push is not None else 0.0
