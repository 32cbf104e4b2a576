"""What every control law shares: the measurement it gets, eq. (24) differentiation, the clamp.

A law is a pure object: ``step(measurement) -> torque`` and ``reset()``. It owns no clock, bus or
file. Time enters only as the sample time in the measurement and the fixed period ``L`` it was
built with. After a step, the law's internal terms are readable as attributes (for logging), and
``terms()`` returns the law-specific ones in the order of ``term_names``.

The arithmetic is written with operators only, so the same code runs on Python floats (one joint,
fast) and on numpy arrays (n joints, diagonal gains as vectors): the single joint is the n = 1 case
of the same code. :func:`per_joint` turns a config value (a float for every joint, or one per joint)
into a Python float for n = 1 and an array (n,) otherwise.

Terms are flat: for n = 1 ``term_names`` are the per-joint quantities (``tde_estimate``, ...); for
n > 1 each quantity becomes one float per joint, ``<name>_1 .. <name>_n`` (quantity-major), and
``terms()`` returns plain floats in that order.
"""

from __future__ import annotations

import math
import operator
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from tdc_hil.laws.kinematics import joint_torque
from tdc_hil.laws.trajectories import Trajectory


def per_joint(value: Any, n: int, name: str = "value") -> Any:
    """``value`` for n joints: a Python float when n == 1, else an array (n,) (a scalar is broadcast).

    A sequence of the wrong length raises ``ValueError``.
    """
    if isinstance(value, (tuple, list, np.ndarray)):
        if len(value) not in (1, n):
            raise ValueError(f"{name}: {len(value)} values for {n} joint{'s' if n > 1 else ''}")
        if n == 1:
            return float(value[0])
        arr = np.array(value, dtype=float)
        return np.full(n, arr[0]) if arr.shape == (1,) else arr
    if n == 1:
        return float(value)
    return np.full(n, float(value))


def flat_names(names: Sequence[str], n: int) -> tuple[str, ...]:
    """Per-joint quantity names for n joints: the names for n = 1, ``<name>_1 .. <name>_n`` otherwise."""
    if n == 1:
        return tuple(names)
    return tuple(f"{name}_{j + 1}" for name in names for j in range(n))


@dataclass(slots=True)
class Measurement:
    """What the controller knows at a tick: only what the frames carried.

    ``position`` is the encoder reading (rad; an array (n,) for n joints). ``interaction_torque`` is
    tau_s from the F/T sensor (Nm, about the joint) for the single link. ``stale`` is true when this
    tick's reply did not arrive and the previous sample is being held. ``force`` is the measured
    end-effector force F_s in the BASE frame (N, array (2,)) for a planar arm (n > 1); joint-space
    laws then use tau_s = J^T(theta) F_s, Cartesian laws F_s itself. For n > 1 without ``force``,
    joint-space laws take ``interaction_torque`` (an array (n,)) as tau_s.
    """

    t: float
    position: Any
    interaction_torque: Any = 0.0
    stale: bool = False
    force: Any = None


def clip(value: Any, limit: Any) -> Any:
    """Symmetric clamp to +-limit; NaN stays NaN so that the caller can refuse it."""
    if isinstance(value, float):
        if value > limit:
            return float(limit)
        if value < -limit:
            return -float(limit)
        return value
    # per joint; np.maximum/np.minimum propagate NaN
    return np.minimum(np.maximum(value, -limit), limit)


def all_finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    # the array's own all(), not np.all() and its Python-level dispatch: 1.8 against 2.8 µs for six
    # joints (python -m timeit), every tick of an n-joint run; the same answer
    return bool(np.isfinite(value).all())


def as_list(value: Any) -> list[float]:
    """A law's per-joint value as a list of floats: ``[value]`` for one joint, the array's items for n."""
    if isinstance(value, float):
        return [value]
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype == np.float64:
        items: list[float] = value.tolist()   # the same floats as float() of each item: 0.11 against 1.2 µs for six
        return items
    return [float(v) for v in value]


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


class ControlLaw(ABC):
    """Base of the laws. Subclasses implement :meth:`_torque` and declare ``term_names`` (the per-joint
    quantities; flattened per joint for n > 1).

    ``joints``: n (1: Python floats throughout). ``link_lengths``: the planar arm's (l1, l2), needed
    when an n > 1 impedance task measures the end-effector force (tau_s = J^T F_s).
    """

    name: ClassVar[str] = ""
    equations: ClassVar[str] = ""
    term_names: tuple[str, ...] = ()

    def __init__(self, period: float, trajectory: Trajectory, command_limit: float, impedance: bool = False,
                 *, joints: int = 1, link_lengths: Sequence[float] | None = None) -> None:
        if joints < 1:
            raise ValueError(f"joints must be >= 1, got {joints}")
        self.joints = joints
        self.link_lengths = None if link_lengths is None else (float(link_lengths[0]), float(link_lengths[1]))
        self.joint_terms = tuple(self.term_names)
        if joints > 1:
            self.term_names = flat_names(self.joint_terms, joints)
        self.period = period
        self.trajectory = trajectory
        self.command_limit = command_limit
        self.impedance = impedance
        self.diff = BackwardDifference(period)
        self.reset()

    def zero(self) -> Any:
        """0.0 for one joint, a fresh zero array (n,) for n joints."""
        return 0.0 if self.joints == 1 else np.zeros(self.joints)

    def reset(self) -> None:
        """Back to the state before the first sample."""
        self.diff.reset()
        zero = self.zero
        self.desired: tuple[Any, Any, Any] = (zero(), zero(), zero())
        self.position: Any = zero()
        self.error: Any = zero()
        self.interaction_torque: Any = zero()
        self.torque: Any = zero()
        names = tuple(self.term_names)
        self._get_terms: Callable[[Any], tuple[Any, ...]]
        if len(names) > 1:
            self._get_terms = operator.attrgetter(*names)   # one C call per tick instead of a getattr each
        else:
            self._get_terms = lambda law: tuple(getattr(law, n) for n in names)
        self._reset_terms()

    def _reset_terms(self) -> None:  # noqa: B027 - a hook: laws without internal state keep nothing
        """Reset the law's own internal terms (a hook for subclasses)."""

    @property
    def velocity(self) -> Any:
        return self.diff.velocity

    @property
    def acceleration(self) -> Any:
        return self.diff.acceleration

    @property
    def error_norm(self) -> float:
        """|error| for one joint, the Euclidean norm of the error vector otherwise."""
        e = self.error
        if isinstance(e, np.ndarray):
            return math.hypot(*e.tolist())
        return abs(float(e))

    def step(self, m: Measurement) -> Any:
        """One control period: the torque to command (clamped to +-command_limit per joint; NaN passes)."""
        self.diff.update(m.position, m.stale)
        self.desired = self.trajectory.sample(m.t)
        self.position = m.position
        self.error = self.desired[0] - m.position
        if not self.impedance:
            self.interaction_torque = m.position * 0.0
        elif m.force is None or self.joints == 1:
            self.interaction_torque = m.interaction_torque
        else:
            self.interaction_torque = self._force_torque(m.position, m.force)
        torque = self._torque()
        limit = self.command_limit
        if isinstance(torque, float):   # one joint: clip() inline (this runs every tick)
            if torque > limit:
                torque = float(limit)
            elif torque < -limit:
                torque = -float(limit)
        else:
            torque = clip(torque, limit)
        self.torque = torque
        return torque

    def _force_torque(self, position: Any, force: Any) -> Any:
        if self.link_lengths is None:
            raise ValueError(f"{self.name}: a measured end-effector force needs the link lengths")
        return joint_torque(position, force, self.link_lengths)

    @abstractmethod
    def _torque(self) -> Any:
        """The law's torque for the measurement just taken in (before the clamp)."""

    def terms(self) -> tuple[Any, ...]:
        """The law's terms in the order of ``term_names``: floats (flattened per joint for n > 1)."""
        if self.joints == 1:
            return self._get_terms(self) if self.term_names else ()
        return self._flat([getattr(self, name) for name in self.joint_terms])

    def _flat(self, values: list[Any]) -> tuple[float, ...]:
        """Arrays (n,) (or anything that broadcasts to them) -> one tuple of Python floats."""
        try:
            return tuple(np.concatenate(values).tolist())
        except ValueError:  # a scalar among them (before the first step)
            n = self.joints
            return tuple(np.concatenate([np.broadcast_to(np.asarray(v, dtype=float).ravel(), (n,))
                                         if np.size(v) == 1 else np.ravel(v) for v in values]).tolist())
