"""What every control law shares: the measurement it gets, eq. (24) differentiation, the clamp.

A law is a pure object: ``step(measurement) -> torque`` and ``reset()``. It owns no clock, bus or
file. Time enters only as the sample time in the measurement and the fixed period ``L`` it was
built with. After a step, the law's internal terms are readable as attributes (for logging), and
``terms()`` returns the law-specific ones in the order of ``term_names``.

The arithmetic is written with operators only, so the same code runs on Python floats (one joint,
fast) and on numpy arrays (n joints, diagonal gains as vectors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from ..trajectories import Trajectory


@dataclass(slots=True)
class Measurement:
    """What the controller knows at a tick: only what the frames carried.

    ``position`` is the encoder reading (rad). ``interaction_torque`` is tau_s from the F/T sensor
    (Nm, about the joint). ``stale`` is true when this tick's reply did not arrive and the previous
    sample is being held.
    """

    t: float
    position: Any
    interaction_torque: Any = 0.0
    stale: bool = False


def clip(value: Any, limit: Any) -> Any:
    """Symmetric clamp to +-limit; NaN stays NaN so that the caller can refuse it."""
    if isinstance(value, float):
        if value > limit:
            return float(limit)
        if value < -limit:
            return -float(limit)
        return value
    import numpy as np

    return np.where(np.isnan(value), value, np.clip(value, -limit, limit))


def all_finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    import numpy as np

    return bool(np.all(np.isfinite(value)))


class BackwardDifference:
    """Velocity and acceleration by backward differences of positions, eq. (24).

    ``velocity = (theta_t - theta_{t-L}) / L`` and ``acceleration_{t-L} = (v_t - v_{t-L}) / L``.
    A stale (held) sample is not differentiated: velocity and acceleration keep their last values,
    and the next fresh sample is differenced over the whole gap, so a lost reply does not turn into
    a spurious zero velocity and an acceleration spike.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self.reset()

    def reset(self) -> None:
        self.last_position: Any = None
        self.velocity: Any = 0.0
        self.acceleration: Any = 0.0
        self._gap = 1

    def update(self, position: Any, stale: bool = False) -> None:
        if self.last_position is None:
            self.last_position = position
            self.velocity = position * 0.0
            self.acceleration = position * 0.0
            return
        if stale:
            self._gap += 1
            return
        span = self._gap * self.period
        velocity = (position - self.last_position) / span
        self.acceleration = (velocity - self.velocity) / span
        self.velocity = velocity
        self.last_position = position
        self._gap = 1


class ControlLaw:
    """Base of the four laws. Subclasses implement :meth:`_torque` and declare ``term_names``."""

    name: ClassVar[str] = ""
    equations: ClassVar[str] = ""
    term_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, period: float, trajectory: Trajectory, command_limit: float, impedance: bool = False) -> None:
        self.period = period
        self.trajectory = trajectory
        self.command_limit = command_limit
        self.impedance = impedance
        self.diff = BackwardDifference(period)
        self.reset()

    def reset(self) -> None:
        """Back to the state before the first sample."""
        self.diff.reset()
        self.desired: tuple[Any, Any, Any] = (0.0, 0.0, 0.0)
        self.position: Any = 0.0
        self.error: Any = 0.0
        self.interaction_torque: Any = 0.0
        self.torque: Any = 0.0
        self._reset_terms()

    def _reset_terms(self) -> None:
        pass

    @property
    def velocity(self) -> Any:
        return self.diff.velocity

    @property
    def acceleration(self) -> Any:
        return self.diff.acceleration

    def step(self, m: Measurement) -> Any:
        """One control period: the torque to command (clamped to +-command_limit; NaN passes through)."""
        self.diff.update(m.position, m.stale)
        self.desired = self.trajectory.sample(m.t)
        self.position = m.position
        self.error = self.desired[0] - m.position
        self.interaction_torque = m.interaction_torque if self.impedance else m.position * 0.0
        self.torque = clip(self._torque(), self.command_limit)
        return self.torque

    def _torque(self) -> Any:
        raise NotImplementedError  # abstract: every law overrides it

    def terms(self) -> tuple[Any, ...]:
        return tuple(getattr(self, n) for n in self.term_names)
