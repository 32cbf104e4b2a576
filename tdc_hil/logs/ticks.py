"""The tick row: what one control period records, defined once for the loop, the writer, the reader,
replay and the metrics.

A row is flat float64s: the common fields, then the law's own terms (``ControlLaw.term_names``).

* one joint: ``tick, t, theta_d, thetad_d, thetadd_d, theta, velocity, acceleration, torque,
  interaction_torque, error, lateness, rtt, stale, seq``;
* n joints: ``tick, t, theta_1..n, torque_1..n, force_x, force_y, error, lateness, rtt, stale, seq``
  (``error`` is the tracking error's norm, ``force_*`` the measured end-effector force in the base
  frame, or for n independent links the force the sensor at the last link's tip measures, in its own
  frame; the law's terms carry its desired values and estimates per joint).

Units: rad, rad/s, rad/s^2, Nm, N, seconds (``lateness`` and ``rtt`` too; ``rtt`` is NaN when the
reply was lost); ``stale`` is 1.0 when the tick's reply did not arrive and the previous sample was
held; ``seq`` the command's 16-bit counter.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tdc_hil.laws.base import ControlLaw, Measurement

TICK = "tick"
TIME = "t"
ERROR = "error"
LATENESS = "lateness"
RTT = "rtt"
STALE = "stale"
SEQ = "seq"
DESIRED = "theta_d"
POSITION = "theta"
TORQUE = "torque"
INTERACTION = "interaction_torque"
FORCE = ("force_x", "force_y")
TAIL = (ERROR, LATENESS, RTT, STALE, SEQ)

SINGLE_JOINT_FIELDS = (TICK, TIME, DESIRED, "thetad_d", "thetadd_d", POSITION, "velocity", "acceleration",
                       TORQUE, INTERACTION, *TAIL)
"""The tick fields of a single-joint run, before the law's own terms."""

RowBuilder = Callable[[int, float, Measurement, ControlLaw, Any, float, float, int], tuple[float, ...]]
"""row(tick, t, measurement, law (after its step), torque sent, lateness, rtt, seq)"""


def common_fields(joints: int) -> tuple[str, ...]:
    """The fields before the law's terms, for ``joints`` joints."""
    if joints == 1:
        return SINGLE_JOINT_FIELDS
    return (TICK, TIME, *per_joint(POSITION, joints), *per_joint(TORQUE, joints), *FORCE, *TAIL)


def per_joint(name: str, joints: int) -> tuple[str, ...]:
    """``name`` for one joint, ``name_1 .. name_n`` for n."""
    return (name,) if joints == 1 else tuple(f"{name}_{i + 1}" for i in range(joints))


def _single_row(k: int, t: float, m: Measurement, law: ControlLaw, torque: Any, lateness: float, rtt: float,
                seq: int) -> tuple[float, ...]:
    d = law.desired
    return (k, t, d[0], d[1], d[2], m.position, law.velocity, law.acceleration, torque, m.interaction_torque,
            law.error, lateness, rtt, float(m.stale), seq, *law.terms())


def _joints_row(k: int, t: float, m: Measurement, law: ControlLaw, torque: Any, lateness: float, rtt: float,
                seq: int) -> tuple[float, ...]:
    return (k, t, *m.position.tolist(), *np.asarray(torque).tolist(), *m.force.tolist(), law.error_norm,
            lateness, rtt, float(m.stale), seq, *law.terms())


@dataclass(frozen=True)
class TickLayout:
    """The row of a run with ``joints`` joints and a law with ``terms``."""

    joints: int
    terms: tuple[str, ...]
    fields: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", common_fields(self.joints) + tuple(self.terms))

    @classmethod
    def for_law(cls, law: ControlLaw, joints: int) -> TickLayout:
        return cls(joints, tuple(law.term_names))

    @classmethod
    def from_fields(cls, fields: Sequence[str]) -> TickLayout:
        """The layout a log's field list was written with (the number of joints read off it)."""
        fields = tuple(fields)
        joints = 1 if POSITION in fields else sum(1 for f in fields if f.startswith(POSITION + "_")
                                                   and f[len(POSITION) + 1:].isdigit())
        joints = max(joints, 1)
        common = common_fields(joints)
        if fields[:len(common)] != common:
            raise ValueError(f"tick fields {list(fields[:len(common)])} are not a tdc-hil tick row")
        return cls(joints, fields[len(common):])

    @property
    def row(self) -> RowBuilder:
        """The function that builds one row (chosen once: the loop calls it every tick)."""
        return _single_row if self.joints == 1 else _joints_row

    def index(self, name: str) -> int:
        return self.fields.index(name)

    @property
    def positions(self) -> tuple[str, ...]:
        return per_joint(POSITION, self.joints)

    @property
    def torques(self) -> tuple[str, ...]:
        return per_joint(TORQUE, self.joints)
