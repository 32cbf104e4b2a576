"""The friction arm: one rigid link, integrated at a fine substep with the torque held.

    I thdd = tau - m g l sin(th) - K_dist th - F_v(thd) - F_c(thd) + tau_env + tau_ext

(the chapter's eq. (26)-(30) single arm, with friction and the spring given the signs that oppose
motion and restore; see :mod:`firmware_sim.friction`). ``tau_env`` is the unilateral wall of
section 3 (K_e, B_e at th_e): it only pushes, never pulls. ``tau_ext`` is an optional external push
on the tip (force times l). Integration is semi-implicit (symplectic) Euler at ``substep_hz``: the
velocity is updated first and the position with the new velocity, which keeps a frictionless
pendulum's energy bounded (no drift) and is stable against the stiff wall (h * sqrt(K_e/I) = 0.011
at 10 kHz).

``F`` is Karnopp's model (the default, inline below) or the LuGre model (``plant.friction: lugre``,
its bristle deflection z the plant's one extra state, advanced exactly over each substep; see
:class:`firmware_sim.friction.LuGre`). Two optional terms of the chapter's future work 2, off by
default, take a path of their own so that the chapter's loop runs as it always did:

* ``actuator_saturation``: the torque the motor produces is clamped to +-limit. The drive's
  ``torque_limit`` is the drive's own clamp, flagged SATURATED in its replies; this one is the
  machine's, and nothing tells the controller, so a TDE law's tau(t-L) is the command, not what
  acted (the error TDE makes under saturation).
* ``backlash``: the gear's play. The motor (``motor_inertia``, with the actuator torque) drives the
  link (the rest of ``inertia``, with gravity, the spring, friction, wall and push) through a mesh
  that only touches outside a dead band of total width 2b: on each flank a stiff, damped contact
  ``K_g (|th_m - th| - b) + B_g d/dt(th_m - th)`` that, like the wall, pushes and never pulls. On a
  reversal the motor crosses the band before the link follows: lost motion 2b (plus the mesh's
  compliance, load / K_g per flank). A contact, not a kinematic dead band, because the link has
  its own loads and inertia (a loaded link falls through the play, a frictional one stays); a
  mesh, not an impact law, so the step is the same semi-implicit Euler. The encoder reads the
  link; friction acts on the link (on a real joint part of it sits on the motor side). The mesh is
  checked for stability at the substep when the plant config is read.

The plant is pure: it knows nothing of buses or clocks; :meth:`advance` is told how long to run.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

from mypy_extensions import mypyc_attr

from tdc_hil.config.experiment import PlantConfig, PushConfig

from .friction import Friction, LuGre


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


@mypyc_attr(allow_interpreted_subclasses=True)   # a plant of your own (tdc_hil.host.native)
class SubsteppedPlant(ABC):
    """What every plant's ``advance`` shares: the torque held for ``duration`` seconds, integrated in
    equal substeps of at most ``substep``; with the holding brake engaged (drive disabled or faulted)
    the joints do not move. A plant gives ``_braked()`` (its state at rest under the brake) and
    ``_integrate(torque, n, h)`` (n substeps of h seconds, the hot loop)."""

    substep: float
    time: float
    # (duration, substep, n, h) of the last advance: a run advances by one period at a time, so the
    # split is computed once, not every period
    _split: tuple[float, float, int, float] = (math.nan, math.nan, 1, 0.0)

    def advance(self, torque: Any, duration: float, brake: bool = False) -> None:
        if duration <= 0.0:
            return
        if brake:
            self.time += duration
            self._braked()
            return
        split = self._split
        if duration != split[0] or self.substep != split[1]:
            split = self._split = (duration, self.substep, *substeps(duration, self.substep))
        self._integrate(torque, split[2], split[3])

    @abstractmethod
    def _braked(self) -> None:
        """The state at rest under the brake (velocities and accelerations zero, the tip's torques)."""

    @abstractmethod
    def _integrate(self, torque: Any, n: int, h: float) -> None:
        """``n`` substeps of ``h`` seconds with ``torque`` held."""


@mypyc_attr(allow_interpreted_subclasses=True)   # an arm of your own (tdc_hil.host.native)
class FrictionArm(SubsteppedPlant):
    """State (position, velocity, time) and the dynamics of the single link."""

    def __init__(self, cfg: PlantConfig) -> None:
        self.cfg = cfg
        self.friction = Friction(cfg.viscous, cfg.coulomb, cfg.breakaway, cfg.stribeck_velocity)
        self.lugre = (LuGre(cfg.lugre.sigma0, cfg.lugre.sigma1, cfg.viscous, cfg.coulomb, cfg.breakaway,
                            cfg.stribeck_velocity) if cfg.friction == "lugre" else None)
        # anything but the chapter's plant leaves the inline Karnopp loop on one test per advance
        self.options = self.lugre is not None or cfg.actuator_saturation is not None or cfg.backlash is not None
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
        self.bristle = 0.0                  # LuGre: the bristles' deflection z, rad
        self.motor_position = self.position  # backlash: the motor side, centred in the play
        self.motor_velocity = self.velocity
        self.mesh_torque = 0.0               # backlash: what the gear passes from motor to link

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

    @property
    def tip_torque(self) -> float:
        """What the F/T sensor at the tip measures (the plants' common name; a property of its own, not
        an alias of ``interaction_torque``: mypyc compiles no class attribute bound to a property)."""
        return self.interaction_torque

    def energy(self) -> float:
        """Kinetic + gravitational + spring energy (J), for checks."""
        c = self.cfg
        return (0.5 * c.inertia * self.velocity**2 + self.mgl * (1.0 - math.cos(self.position))
                + 0.5 * c.spring * self.position**2)

    # -- integration ---------------------------------------------------------------------------
    def _braked(self) -> None:
        self.velocity = 0.0
        self.motor_velocity = 0.0
        self.acceleration = 0.0
        self.env_torque = self.wall_torque(self.position, 0.0)
        self.ext_torque = push_force(self.cfg.push, self.time) * self.cfg.length

    def _integrate(self, torque_in: Any, n: int, h: float) -> None:
        """n substeps of h seconds with ``torque`` (Nm) held: symplectic Euler, Karnopp stiction."""
        torque: float = torque_in   # the base's signature (Any: n joints take arrays), a float from here
        if self.options:
            limit = self.cfg.actuator_saturation
            if limit is not None:
                torque = min(max(torque, -limit), limit)
            if self.cfg.backlash is not None:
                self._integrate_backlash(torque, n, h)
                return
            if self.lugre is not None:
                self._integrate_lugre(torque, n, h)
                return
        c = self.cfg
        f = self.friction
        inertia, mgl, spring, length, push = c.inertia, self.mgl, c.spring, c.length, c.push
        # the friction model's terms, bound to locals: this loop runs 10 times per control period
        band, breakaway, coulomb, viscous, stribeck = (f.sticking_band, f.breakaway, f.coulomb, f.viscous,
                                                        f.stribeck_velocity)
        neg_band, neg_breakaway = -band, -breakaway
        wall = c.wall
        wall_at = wall.position if wall is not None else math.inf
        sin, copysign, exp = math.sin, math.copysign, math.exp
        th, thd, t = self.position, self.velocity, self.time
        acc = fric = 0.0
        stuck = self.stuck
        env = ext = 0.0   # without a wall and a push they stay 0 (and are added all the same: to the bit)
        varying = wall is not None or push is not None
        if not varying and stribeck <= 0.0:
            # the loop below without a wall, a push and the Stribeck term (the chapter's runs: ten substeps
            # a period, a third of a lockstep tick's bytecode): the branches on them gone, and
            # ``+ env + ext`` as one ``+ 0.0`` (the same bits: x + 0.0 is never -0.0, and 0.0 added to
            # anything else leaves it as it is)
            # copysign(coulomb, thd) by the sign of thd: +|coulomb| or -|coulomb|, the same bits without a
            # call (two C calls a substep were a fifth of it)
            up = math.fabs(coulomb)
            down = -up
            for _ in range(n):
                net = torque - mgl * sin(th) - spring * th + 0.0
                if neg_band < thd < band and neg_breakaway <= net <= breakaway:
                    thd = 0.0
                    fric = net
                    acc = 0.0
                    stuck = True
                else:
                    if thd > 0.0:
                        fric = up + viscous * thd
                        acc = (net - fric) / inertia
                        new = thd + h * acc
                        if not new > 0.0:
                            new = 0.0  # the velocity reverses inside this substep: stop at zero
                    elif thd < 0.0:
                        fric = down + viscous * thd
                        acc = (net - fric) / inertia
                        new = thd + h * acc
                        if new > 0.0:
                            new = 0.0
                    elif thd == 0.0:
                        fric = f.breakaway_friction(net)
                        acc = (net - fric) / inertia
                        new = thd + h * acc
                    else:   # NaN: the general loop's arithmetic
                        fric = copysign(coulomb, thd) + viscous * thd
                        acc = (net - fric) / inertia
                        new = thd + h * acc
                        if (new > 0.0) != (thd > 0.0):
                            new = 0.0
                    thd = new
                    stuck = False
                th += h * thd
                t += h
            n = 0   # (the general loop below runs no substep)
        for _ in range(n):
            if varying:
                env = self.wall_torque(th, thd) if th > wall_at else 0.0
                ext = push_force(push, t) * length if push is not None else 0.0
            net = torque - mgl * sin(th) - spring * th + env + ext
            if neg_band < thd < band and neg_breakaway <= net <= breakaway:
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
        self.env_torque = self.wall_torque(th, thd) if wall is not None else 0.0
        self.ext_torque = push_force(push, t) * length if push is not None else 0.0

    def _integrate_lugre(self, torque: float, n: int, h: float) -> None:
        """n substeps with LuGre friction: z exactly over each substep at the substep's starting velocity,
        then symplectic Euler (the arithmetic of :meth:`firmware_sim.friction.LuGre.step`, inline)."""
        c = self.cfg
        lugre = self.lugre
        assert lugre is not None
        inertia, mgl, spring, length, push = c.inertia, self.mgl, c.spring, c.length, c.push
        s0, s1, s2, fc, vs = lugre.sigma0, lugre.sigma1, lugre.sigma2, lugre.coulomb, lugre.stribeck_velocity
        bump, s0h = lugre.stiction - lugre.coulomb, s0 * h
        wall = c.wall
        wall_at = wall.position if wall is not None else math.inf
        sin, exp = math.sin, math.exp
        th, thd, t, z = self.position, self.velocity, self.time, self.bristle
        acc = fric = 0.0
        for _ in range(n):
            env = self.wall_torque(th, thd) if th > wall_at else 0.0
            ext = push_force(push, t) * length if push is not None else 0.0
            net = torque - mgl * sin(th) - spring * th + env + ext
            if thd != 0.0:
                if vs > 0.0:
                    r = thd / vs
                    g = fc + bump * exp(-(r * r))
                else:
                    g = fc
                if thd > 0.0:
                    target = g / s0
                    new_z = target + (z - target) * exp(-thd * s0h / g)
                else:
                    target = -g / s0
                    new_z = target + (z - target) * exp(thd * s0h / g)
            else:
                new_z = z
            fric = s0 * new_z + s1 * (new_z - z) / h + s2 * thd
            z = new_z
            acc = (net - fric) / inertia
            thd = thd + h * acc
            th += h * thd
            t += h
        self.position, self.velocity, self.time, self.bristle = th, thd, t, z
        self.acceleration, self.friction_torque = acc, fric
        self.env_torque = self.wall_torque(th, thd)
        self.ext_torque = push_force(push, t) * length if push is not None else 0.0

    def _integrate_backlash(self, torque: float, n: int, h: float) -> None:
        """n substeps of the motor and the link coupled through the play (see the module docstring):
        the mesh torque from the substep's start, then each side by symplectic Euler, the link under
        its friction model (one call per substep: this path is not the chapter's hot loop)."""
        c = self.cfg
        play = c.backlash
        assert play is not None
        motor = play.motor_inertia
        link = c.inertia - motor
        half, stiffness, damping = 0.5 * play.width, play.stiffness, play.damping
        mgl, spring, length, push = self.mgl, c.spring, c.length, c.push
        lugre, karnopp = self.lugre, self.friction
        wall = c.wall
        wall_at = wall.position if wall is not None else math.inf
        th, thd, t, z = self.position, self.velocity, self.time, self.bristle
        thm, thdm = self.motor_position, self.motor_velocity
        acc = fric = mesh = 0.0
        stuck = self.stuck
        for _ in range(n):
            gap = thm - th
            if gap > half:
                mesh = max(stiffness * (gap - half) + damping * (thdm - thd), 0.0)
            elif gap < -half:
                mesh = min(stiffness * (gap + half) + damping * (thdm - thd), 0.0)
            else:
                mesh = 0.0
            env = self.wall_torque(th, thd) if th > wall_at else 0.0
            ext = push_force(push, t) * length if push is not None else 0.0
            net = mesh - mgl * math.sin(th) - spring * th + env + ext
            if lugre is not None:
                z, new, fric = lugre.step(z, thd, net, link, h)
                acc = (new - thd) / h
                stuck = False
            else:
                new, fric, acc, stuck = karnopp.step(thd, net, link, h)
            thd = new
            th += h * thd
            thdm += h * (torque - mesh) / motor
            thm += h * thdm
            t += h
        self.position, self.velocity, self.time, self.bristle, self.stuck = th, thd, t, z, stuck
        self.motor_position, self.motor_velocity, self.mesh_torque = thm, thdm, mesh
        self.acceleration, self.friction_torque = acc, fric
        self.env_torque = self.wall_torque(th, thd)
        self.ext_torque = push_force(push, t) * length if push is not None else 0.0
