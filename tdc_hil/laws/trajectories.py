"""Desired trajectories: pure functions of time returning (position, velocity, acceleration).

* :class:`Eq33` -- the section 3 reference, eq. (33).
* :class:`QuinticSegments` -- Table 1 of section 4: quintic point-to-point segments with zero velocity
  and acceleration at both ends of every segment. The chapter lost Table 1's time row; we use equal
  segments (0.75 s each, 8 segments over 0-6 s, as configured).
* :class:`Hold` -- a constant position.
* :class:`Circle` -- section 6: a Cartesian circle, one revolution with a rest-to-rest quintic phase
  profile, then holding the end point; samples are numpy arrays (2,).
* :class:`Joints` -- one single-joint trajectory per joint (n-joint joint-space laws); samples are
  numpy arrays (n,).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from tdc_hil.config.experiment import (
    CircleTrajectory,
    Eq33Trajectory,
    HoldTrajectory,
    JointsTrajectory,
    QuinticTrajectory,
    TrajectoryConfig,
)


class Trajectory(Protocol):
    def sample(self, t: float) -> tuple[Any, Any, Any]:
        """Desired position, velocity and acceleration at time ``t`` (s): floats (rad, rad/s, rad/s^2)
        for one joint, numpy arrays for several joints (rad...) or a Cartesian path (m, m/s, m/s^2)."""
        ...


class Eq33:
    """theta_d = A [1 - exp(-w t)] sin(w t), w = 2 pi / p  (eq. 33), with exact derivatives."""

    def __init__(self, amplitude: float, period: float) -> None:
        self.amplitude = amplitude
        self.omega = 2.0 * math.pi / period

    def sample(self, t: float) -> tuple[float, float, float]:
        a, w = self.amplitude, self.omega
        if t <= 0.0:
            t = 0.0
        e = math.exp(-w * t)
        s, c = math.sin(w * t), math.cos(w * t)
        g, gd, gdd = 1.0 - e, w * e, -w * w * e  # g = 1 - exp(-w t)
        pos = a * g * s
        vel = a * (gd * s + g * w * c)
        acc = a * (gdd * s + 2.0 * gd * w * c - g * w * w * s)
        return pos, vel, acc


class QuinticSegments:
    """Rest-to-rest quintic segments q(tau) = q0 + dq (10 tau^3 - 15 tau^4 + 6 tau^5), tau = t/T."""

    def __init__(self, points: tuple[float, ...], segment_duration: float) -> None:
        self.points = tuple(points)
        self.segment_duration = segment_duration
        self.end_time = segment_duration * (len(points) - 1)
        # (q0, dq) of each segment, computed once (sample() runs every tick)
        self._segments = tuple((q0, q1 - q0) for q0, q1 in zip(self.points, self.points[1:]))
        self._last = len(self.points) - 2

    def sample(self, t: float) -> tuple[float, float, float]:
        if t <= 0.0:
            return self.points[0], 0.0, 0.0
        if t >= self.end_time:
            return self.points[-1], 0.0, 0.0
        big_t = self.segment_duration
        i = math.floor(t / big_t)   # (t > 0: int(), without the cost of calling a type)
        if i > self._last:
            i = self._last
        tau = (t - i * big_t) / big_t
        q0, dq = self._segments[i]
        tau2 = tau * tau
        tau3 = tau2 * tau
        pos = q0 + dq * (10.0 * tau3 - 15.0 * tau3 * tau + 6.0 * tau3 * tau2)
        vel = dq * (30.0 * tau2 - 60.0 * tau3 + 30.0 * tau3 * tau) / big_t
        acc = dq * (60.0 * tau - 180.0 * tau2 + 120.0 * tau3) / (big_t * big_t)
        return pos, vel, acc


class Hold:
    def __init__(self, position: float) -> None:
        self.position = position

    def sample(self, t: float) -> tuple[float, float, float]:
        return self.position, 0.0, 0.0


def quintic_profile(tau: float) -> tuple[float, float, float]:
    """Rest-to-rest s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its first two derivatives."""
    tau2 = tau * tau
    tau3 = tau2 * tau
    return (10.0 * tau3 - 15.0 * tau3 * tau + 6.0 * tau3 * tau2,
            30.0 * tau2 - 60.0 * tau3 + 30.0 * tau3 * tau,
            60.0 * tau - 180.0 * tau2 + 120.0 * tau3)


class Circle:
    """x_d = c + r (cos phi, sin phi), phi = phi0 + 2 pi s(t / T) with the quintic s of
    :func:`quintic_profile`: one revolution in T, starting and ending at rest at ``phi0``, then held.

    ``xd_d = r phid (-sin, cos)``, ``xdd_d = r phidd (-sin, cos) - r phid^2 (cos, sin)``.
    """

    def __init__(self, center: Sequence[float], radius: float, duration: float, start_angle: float) -> None:
        self.center = (float(center[0]), float(center[1]))
        self.radius = float(radius)
        self.duration = float(duration)
        self.start_angle = float(start_angle)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        big_t = self.duration
        if t <= 0.0 or t >= big_t:
            phi = self.start_angle  # one whole revolution: the end point is the start point
            return (np.array([self.center[0] + self.radius * math.cos(phi),
                              self.center[1] + self.radius * math.sin(phi)]), np.zeros(2), np.zeros(2))
        s, sd, sdd = quintic_profile(t / big_t)
        two_pi = 2.0 * math.pi
        phi = self.start_angle + two_pi * s
        phid = two_pi * sd / big_t
        phidd = two_pi * sdd / (big_t * big_t)
        c, sn = math.cos(phi), math.sin(phi)
        r = self.radius
        return (np.array([self.center[0] + r * c, self.center[1] + r * sn]),
                np.array([-r * phid * sn, r * phid * c]),
                np.array([-r * phidd * sn - r * phid * phid * c, r * phidd * c - r * phid * phid * sn]))


class Joints:
    """One single-joint trajectory per joint; samples are arrays (n,), joint i from trajectory i."""

    def __init__(self, trajectories: Sequence[Trajectory]) -> None:
        if not trajectories:
            raise ValueError("Joints needs one trajectory per joint")
        self.trajectories = tuple(trajectories)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = [traj.sample(t) for traj in self.trajectories]
        pos, vel, acc = zip(*rows)
        return np.array(pos, dtype=float), np.array(vel, dtype=float), np.array(acc, dtype=float)


def make_trajectory(cfg: TrajectoryConfig) -> Trajectory:
    if isinstance(cfg, Eq33Trajectory):
        return Eq33(cfg.amplitude, cfg.period)
    if isinstance(cfg, QuinticTrajectory):
        return QuinticSegments(cfg.points, cfg.segment_duration)
    if isinstance(cfg, HoldTrajectory):
        return Hold(cfg.position)
    if isinstance(cfg, CircleTrajectory):
        return Circle(cfg.center, cfg.radius, cfg.duration, cfg.start_angle)
    if isinstance(cfg, JointsTrajectory):
        return Joints([make_trajectory(j) for j in cfg.joints])
    raise TypeError(f"unknown trajectory config {cfg!r}")
