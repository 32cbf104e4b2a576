"""Desired trajectories: pure functions of time returning (position, velocity, acceleration).

* :class:`Eq33` -- the section 3 reference, eq. (33).
* :class:`QuinticSegments` -- Table 1 of section 4: quintic point-to-point segments with zero velocity
  and acceleration at both ends of every segment. The chapter lost Table 1's time row; we use equal
  segments (0.75 s each, 8 segments over 0-6 s, as configured).
* :class:`Hold` -- a constant position.
"""

from __future__ import annotations

import math
from typing import Protocol

from .config import Eq33Trajectory, HoldTrajectory, QuinticTrajectory, TrajectoryConfig


class Trajectory(Protocol):
    def sample(self, t: float) -> tuple[float, float, float]:
        """Desired position (rad), velocity (rad/s) and acceleration (rad/s^2) at time ``t`` (s)."""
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

    def sample(self, t: float) -> tuple[float, float, float]:
        if t <= 0.0:
            return self.points[0], 0.0, 0.0
        if t >= self.end_time:
            return self.points[-1], 0.0, 0.0
        big_t = self.segment_duration
        i = min(int(t / big_t), len(self.points) - 2)
        tau = (t - i * big_t) / big_t
        q0, dq = self.points[i], self.points[i + 1] - self.points[i]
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


def make_trajectory(cfg: TrajectoryConfig) -> Trajectory:
    if isinstance(cfg, Eq33Trajectory):
        return Eq33(cfg.amplitude, cfg.period)
    if isinstance(cfg, QuinticTrajectory):
        return QuinticSegments(cfg.points, cfg.segment_duration)
    if isinstance(cfg, HoldTrajectory):
        return Hold(cfg.position)
    raise TypeError(f"unknown trajectory config {cfg!r}")
