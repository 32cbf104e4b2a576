"""The 2-DOF planar (SCARA-type) arm of sections 5-6, with per-joint Karnopp friction.

Dynamics (eq. 1 with tau_s = J^T F_ext, eq. 45)::

    M(th) thdd + V(th, thd) + G(th) + F(thd) = tau + J(th)^T F_ext

* ``th = (th1, th2)``: th1 from the base +x axis, th2 relative to link 1 (see :mod:`tdc_hil.laws.kinematics`);
  positive torques and angles are counter-clockwise. Link i: length ``l_i``, mass ``m_i`` at ``lc_i``
  (``cfg.com``) from its joint, inertia ``I_i`` about its centre of mass.
* ``M = [[a1 + 2 a2 c2, a3 + a2 c2], [a3 + a2 c2, a3]]`` with ``a1 = m1 lc1^2 + I1 + m2 (l1^2 + lc2^2) + I2``,
  ``a2 = m2 l1 lc2``, ``a3 = m2 lc2^2 + I2``: symmetric, positive definite (det >= (m1 lc1^2 + I1) a3 > 0).
* ``V = a2 s2 (-(2 thd1 thd2 + thd2^2), thd1^2)`` (Coriolis and centrifugal).
* ``G = g ((m1 lc1 + m2 l1) c1 + m2 lc2 c12, m2 lc2 c12)``: gravity ``g = cfg.gravity`` along -y of the
  plane (0 by default: a horizontal SCARA).
* ``F_ext``: what the person (``cfg.human``) applies at the tip, in the base frame; it is also what
  an F/T sensor at the end effector measures (:attr:`Planar2Arm.end_effector_force`, before any
  rotation into the sensor's own frame).
* ``F``: per joint, the single link's friction (:mod:`firmware_sim.friction`): kinetic
  ``C_c sgn(thd) + C_v thd`` and Karnopp stiction with break-away level ``cfg.breakaway``.

Coupled stick-slip. Inside the sticking band (|thd_i| < 1e-6 rad/s) joint i is a candidate to stick.
The candidates are held (thdd_i = 0, thd_i = 0) and the reduced system is solved for the other
joints' accelerations with their kinetic friction; the static friction each held joint then needs is
``f_i = (tau + J^T F - V - G)_i - (M thdd)_i``. Held joints whose need is within their break-away
level stay stuck; otherwise the joint with the largest need relative to its level slips (friction
``C_c`` opposing the need, i.e. the direction it is pushed), the system is solved again and the
other candidate re-checked. So a stuck joint stays stuck exactly as long as the static friction
that keeps *its* acceleration zero, given what the other joint does, is within its break-away level.

Integration: semi-implicit Euler at ``cfg.substep_hz`` with the torque held (velocity first, then the
position with the new velocity), with the single link's zero-crossing rule on joints with Coulomb
friction: a velocity that would change sign within a substep stops at zero (no chattering).

The hot loop evaluates everything on Python floats (2x2 closed forms): about 40 us of CPU for one
1 ms :meth:`advance` at 10 kHz. The plant is pure: no bus, no clock.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np

from tdc_hil.config.experiment import ForceProfileConfig, Planar2Config
from tdc_hil.laws.kinematics import forward, jacobian

from .plant import SubsteppedPlant

STICKING_BAND = 1e-6  # rad/s, as firmware_sim.friction.Friction.sticking_band


class ForceProfile:
    """``ForceProfileConfig`` as a function of time: F(t) = f(t) d, f piecewise linear, 0 outside."""

    def __init__(self, cfg: ForceProfileConfig | None) -> None:
        if cfg is None or not cfg.points:
            self.times: list[float] = []
            self.values: list[float] = []
            self.direction = (0.0, 0.0)
            return
        dx, dy = float(cfg.direction[0]), float(cfg.direction[1])
        norm = math.hypot(dx, dy)
        self.direction = (dx / norm, dy / norm)
        self.times = [float(p[0]) for p in cfg.points]
        self.values = [float(p[1]) for p in cfg.points]

    def magnitude(self, t: float) -> float:
        """f(t) (N): linear between the points, zero before the first and after the last."""
        times = self.times
        if not times or t < times[0] or t > times[-1]:
            return 0.0
        i = bisect.bisect_right(times, t)
        if i >= len(times):
            return self.values[-1]
        t0, t1 = times[i - 1], times[i]
        f0, f1 = self.values[i - 1], self.values[i]
        return f0 + (f1 - f0) * (t - t0) / (t1 - t0) if t1 > t0 else f1

    def force(self, t: float) -> np.ndarray:
        f = self.magnitude(t)
        return np.array([f * self.direction[0], f * self.direction[1]])


def _solve(m11: float, m12: float, m22: float, r1: float, r2: float, hold1: bool,
           hold2: bool) -> tuple[float, float, float, float]:
    """M a = r with a_i = 0 on held joints: (a1, a2, need1, need2), need_i = r_i - (M a)_i on held ones."""
    if hold1 and hold2:
        return 0.0, 0.0, r1, r2
    if hold1:
        a2 = r2 / m22
        return 0.0, a2, r1 - m12 * a2, 0.0
    if hold2:
        a1 = r1 / m11
        return a1, 0.0, 0.0, r2 - m12 * a1
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det, 0.0, 0.0


class Planar2Arm(SubsteppedPlant):
    """State (``position``, ``velocity`` (2,) arrays, ``time``, ``stuck`` per joint) and the dynamics."""

    def __init__(self, cfg: Planar2Config) -> None:
        self.cfg = cfg
        (l1, l2), (m1, m2), (lc1, lc2), (i1, i2) = cfg.link_lengths, cfg.masses, cfg.com, cfg.inertias
        self.lengths = (float(l1), float(l2))
        self.a1 = m1 * lc1 * lc1 + i1 + m2 * (l1 * l1 + lc2 * lc2) + i2
        self.a2 = m2 * l1 * lc2
        self.a3 = m2 * lc2 * lc2 + i2
        self.g1 = cfg.gravity * (m1 * lc1 + m2 * l1)   # G1 = g1 c1 + g2 c12
        self.g2 = cfg.gravity * m2 * lc2               # G2 = g2 c12
        self.viscous = tuple(float(v) for v in cfg.viscous)
        self.coulomb = tuple(float(v) for v in cfg.coulomb)
        self.breakaway = tuple(float(v) for v in cfg.breakaway)
        self.human = ForceProfile(cfg.human)
        self.substep = 1.0 / cfg.substep_hz
        self.reset()

    def reset(self) -> None:
        self.position = np.array([float(v) for v in self.cfg.initial_position])
        self.velocity = np.zeros(2)
        self.acceleration = np.zeros(2)
        self.friction_torque = np.zeros(2)
        self.time = 0.0
        self.stuck = np.zeros(2, dtype=bool)

    # -- model terms (for checks and for the drive) --------------------------------------------
    def mass_matrix(self, theta: Any = None) -> np.ndarray:
        """M(theta) (2, 2); the current position by default."""
        th = self.position if theta is None else theta
        c2 = math.cos(float(th[1]))
        m12 = self.a3 + self.a2 * c2
        return np.array([[self.a1 + 2.0 * self.a2 * c2, m12], [m12, self.a3]])

    def coriolis(self, theta: Any, theta_dot: Any) -> np.ndarray:
        """V(theta, thd) (2,)."""
        h = self.a2 * math.sin(float(theta[1]))
        w1, w2 = float(theta_dot[0]), float(theta_dot[1])
        return np.array([-h * (2.0 * w1 * w2 + w2 * w2), h * w1 * w1])

    def gravity_torque(self, theta: Any) -> np.ndarray:
        """G(theta) (2,)."""
        c1, c12 = math.cos(float(theta[0])), math.cos(float(theta[0]) + float(theta[1]))
        return np.array([self.g1 * c1 + self.g2 * c12, self.g2 * c12])

    def jacobian(self, theta: Any = None) -> np.ndarray:
        return jacobian(self.position if theta is None else theta, self.lengths)

    def end_effector(self) -> np.ndarray:
        """Tip position (x, y) in the base frame (m)."""
        return forward(self.position, self.lengths)

    @property
    def tool_angle(self) -> float:
        """Orientation of the tool and of the F/T sensor on it: theta1 + theta2 (rad)."""
        return float(self.position[0] + self.position[1])

    @property
    def end_effector_force(self) -> np.ndarray:
        """F_ext (2,), base frame, N: what the person applies at the tip now (what an F/T sensor at
        the end effector measures, before rotation into its own frame)."""
        return self.human.force(self.time)

    @property
    def interaction_torque(self) -> np.ndarray:
        """tau_s = J^T F_ext (2,), Nm: the tip force's torques about the joints."""
        torque: np.ndarray = self.jacobian().T @ self.end_effector_force
        return torque

    def energy(self) -> float:
        """Kinetic + gravitational energy (J), for checks."""
        w = self.velocity
        kinetic = 0.5 * float(w @ self.mass_matrix() @ w)
        th1, th2 = float(self.position[0]), float(self.position[1])
        return kinetic + self.g1 * math.sin(th1) + self.g2 * math.sin(th1 + th2)

    # -- integration ---------------------------------------------------------------------------
    def _braked(self) -> None:
        self.velocity = np.zeros(2)
        self.acceleration = np.zeros(2)

    def _integrate(self, torque: Any, n: int, h: float) -> None:
        """n substeps of h seconds with the joint ``torque`` (2,) held."""
        tau1, tau2 = float(torque[0]), float(torque[1])
        a1c, a2c, a3 = self.a1, self.a2, self.a3
        g1c, g2c = self.g1, self.g2
        l1, l2 = self.lengths
        cv1, cv2 = self.viscous
        cc1, cc2 = self.coulomb
        bk1, bk2 = self.breakaway
        cross1, cross2 = cc1 > 0.0 or bk1 > 0.0, cc2 > 0.0 or bk2 > 0.0  # zero-crossing rule applies
        band = STICKING_BAND
        human = self.human
        has_human = bool(human.times)
        dx, dy = human.direction
        sin, cos, copysign, inf = math.sin, math.cos, math.copysign, math.inf
        th1, th2 = float(self.position[0]), float(self.position[1])
        w1, w2 = float(self.velocity[0]), float(self.velocity[1])
        t = self.time
        acc1 = acc2 = f1 = f2 = 0.0
        hold1 = hold2 = False
        for _ in range(n):
            s1, c1, s2, c2 = sin(th1), cos(th1), sin(th2), cos(th2)
            c12 = c1 * c2 - s1 * s2
            m12 = a3 + a2c * c2
            m11 = a1c + 2.0 * a2c * c2
            hs = a2c * s2
            # everything but friction: b = tau + J^T F - V - G
            b1 = tau1 + hs * (2.0 * w1 * w2 + w2 * w2) - g1c * c1 - g2c * c12
            b2 = tau2 - hs * w1 * w1 - g2c * c12
            if has_human:
                f = human.magnitude(t)
                if f != 0.0:
                    s12 = s1 * c2 + c1 * s2
                    fx, fy = f * dx, f * dy
                    b1 += (-l1 * s1 - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy
                    b2 += -l2 * s12 * fx + l2 * c12 * fy
            hold1 = -band < w1 < band
            hold2 = -band < w2 < band
            f1 = 0.0 if hold1 else copysign(cc1, w1) + cv1 * w1
            f2 = 0.0 if hold2 else copysign(cc2, w2) + cv2 * w2
            acc1, acc2, need1, need2 = _solve(m11, m12, a3, b1 - f1, b2 - f2, hold1, hold2)
            for _release in range(2):
                over1 = hold1 and abs(need1) > bk1
                over2 = hold2 and abs(need2) > bk2
                if not (over1 or over2):
                    break
                if over1 and over2:  # the one pushed hardest relative to its level slips first
                    r1 = abs(need1) / bk1 if bk1 > 0.0 else inf
                    r2 = abs(need2) / bk2 if bk2 > 0.0 else inf
                    over1 = r1 >= r2
                if over1:
                    hold1 = False
                    f1 = copysign(cc1, need1) + cv1 * w1
                else:
                    hold2 = False
                    f2 = copysign(cc2, need2) + cv2 * w2
                acc1, acc2, need1, need2 = _solve(m11, m12, a3, b1 - f1, b2 - f2, hold1, hold2)
            if hold1:
                f1, w1 = need1, 0.0
            else:
                new = w1 + h * acc1
                if cross1 and w1 != 0.0 and (new > 0.0) != (w1 > 0.0):
                    new = 0.0  # the velocity reverses inside this substep: stop at zero
                w1 = new
            if hold2:
                f2, w2 = need2, 0.0
            else:
                new = w2 + h * acc2
                if cross2 and w2 != 0.0 and (new > 0.0) != (w2 > 0.0):
                    new = 0.0
                w2 = new
            th1 += h * w1
            th2 += h * w2
            t += h
        self.position = np.array([th1, th2])
        self.velocity = np.array([w1, w2])
        self.acceleration = np.array([acc1, acc2])
        self.friction_torque = np.array([f1, f2])
        self.stuck = np.array([hold1, hold2])
        self.time = t
