"""The measurement a law gets each tick, from what the drive's replies carried.

Positions are the encoders' (held when a tick's reply is lost: the law is told the sample is
stale). The interaction: for the single link tau_s = f_y l about the joint, from the F/T sensor's
tangential force; for a planar arm the sensor's force rotated into the base frame at the tool
angle (:func:`tdc_hil.laws.kinematics.sensor_to_base`); for n independent links (motion tasks only)
the force as the sensor at the last link's tip measures it, in its own frame, for the log. What did not
come keeps its last value.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tdc_hil.laws.base import Measurement
from tdc_hil.laws.kinematics import sensor_to_base, tool_angle
from tdc_hil.loop.profile import Reply


class MeasurementSource:
    """Keeps the last positions and interaction; :meth:`update` takes a tick's reply in."""

    def __init__(self, joints: int, lever_arm: float, cartesian: bool = True) -> None:
        self.joints = joints
        self.lever_arm = lever_arm
        self.position: Any = 0.0 if joints == 1 else np.zeros(joints)
        self.interaction_torque = 0.0
        self.force: Any = None if joints == 1 else np.zeros(2)
        self.update = (self._update_single if joints == 1 else
                       self._update_joints if cartesian else self._update_links)

    def _update_single(self, reply: Reply) -> None:
        if reply.positions is not None:
            self.position = reply.positions[0]
        if reply.force is not None:
            self.interaction_torque = reply.force[1] * self.lever_arm

    def _update_joints(self, reply: Reply) -> None:
        if reply.positions is not None:
            self.position = np.array(reply.positions)
        if reply.force is not None:
            self.force = sensor_to_base(reply.force, tool_angle(self.position))

    def _update_links(self, reply: Reply) -> None:
        if reply.positions is not None:
            self.position = np.array(reply.positions)
        if reply.force is not None:
            self.force = np.array(reply.force[:2])

    def at(self, t: float, stale: bool) -> Measurement:
        return Measurement(t, self.position, self.interaction_torque, stale, self.force)
