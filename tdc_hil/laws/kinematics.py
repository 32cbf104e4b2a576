"""Planar two-link kinematics (sections 5-6): pure functions, shared by the plant and the controller.

Conventions (right-handed plane, angles counter-clockwise):

* ``theta = (theta1, theta2)``: theta1 is link 1's angle from the base +x axis, theta2 is link 2's
  angle relative to link 1 (the elbow). ``lengths = (l1, l2)``.
* End effector ``x = (l1 c1 + l2 c12, l1 s1 + l2 s12)`` with ``c12 = cos(theta1 + theta2)``.
* ``J = dx/dtheta``; ``xd = J thd``, ``xdd = J thdd + Jdot thd``; a tip force F does joint work
  ``tau = J^T F`` (eq. 45). ``det J = l1 l2 sin(theta2)``: singular with the arm stretched
  (theta2 = 0) or folded (theta2 = pi).
* The tool (and the F/T sensor on it) points along link 2: ``tool_angle = theta1 + theta2``. A vector
  with components ``v_s`` in the sensor frame is ``v_b = R(tool_angle) v_s`` in the base frame.

The functions take anything indexable with two numbers and return numpy arrays; they evaluate with
``math`` on floats (two-element numpy ufunc calls cost more than the arithmetic).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "base_to_sensor",
    "damped_inverse",
    "forward",
    "inverse",
    "jacobian",
    "jacobian_dot",
    "joint_torque",
    "rotation",
    "sensor_to_base",
    "tool_angle",
]


def forward(theta: Any, lengths: Any) -> np.ndarray:
    """End-effector position ``x (2,)`` in the base frame (m)."""
    t1, t12 = float(theta[0]), float(theta[0]) + float(theta[1])
    l1, l2 = float(lengths[0]), float(lengths[1])
    return np.array([l1 * math.cos(t1) + l2 * math.cos(t12), l1 * math.sin(t1) + l2 * math.sin(t12)])


def jacobian(theta: Any, lengths: Any) -> np.ndarray:
    """``J(theta) = dx/dtheta`` (2, 2): column i is the tip velocity per unit velocity of joint i."""
    t1, t12 = float(theta[0]), float(theta[0]) + float(theta[1])
    l1, l2 = float(lengths[0]), float(lengths[1])
    s1, c1, s12, c12 = math.sin(t1), math.cos(t1), math.sin(t12), math.cos(t12)
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def joint_torque(theta: Any, force: Any, lengths: Any) -> np.ndarray:
    """``tau = J^T(theta) F`` (2,): the joint torques a tip force ``F`` (base frame) does work with (eq. 45)."""
    jac = jacobian(theta, lengths)
    fx, fy = float(force[0]), float(force[1])
    return np.array([jac[0, 0] * fx + jac[1, 0] * fy, jac[0, 1] * fx + jac[1, 1] * fy])


def jacobian_dot(theta: Any, theta_dot: Any, lengths: Any) -> np.ndarray:
    """``dJ/dt`` (2, 2) at joint velocity ``theta_dot``; ``xdd = J thdd + Jdot thd``."""
    t1, t12 = float(theta[0]), float(theta[0]) + float(theta[1])
    w1, w12 = float(theta_dot[0]), float(theta_dot[0]) + float(theta_dot[1])
    l1, l2 = float(lengths[0]), float(lengths[1])
    s1, c1, s12, c12 = math.sin(t1), math.cos(t1), math.sin(t12), math.cos(t12)
    return np.array([[-l1 * c1 * w1 - l2 * c12 * w12, -l2 * c12 * w12],
                     [-l1 * s1 * w1 - l2 * s12 * w12, -l2 * s12 * w12]])


def tool_angle(theta: Any) -> float:
    """Orientation of the tool (link 2) in the base frame: theta1 + theta2 (rad)."""
    return float(theta[0]) + float(theta[1])


def inverse(x: Any, lengths: Any, elbow: float = 1.0) -> np.ndarray:
    """Joint angles that put the tip at ``x``; ``elbow > 0``: theta2 in (0, pi), else in (-pi, 0).

    A point out of reach raises ``ValueError``.
    """
    px, py = float(x[0]), float(x[1])
    l1, l2 = float(lengths[0]), float(lengths[1])
    c2 = (px * px + py * py - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"point ({px}, {py}) is out of reach of links ({l1}, {l2})")
    t2 = math.copysign(math.acos(c2), elbow)
    t1 = math.atan2(py, px) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
    return np.array([t1, t2])


def damped_inverse(jac: Any, threshold: float, damping: float) -> tuple[np.ndarray, bool]:
    """``J^-1`` of a 2x2 Jacobian, or near a singularity a damped least-squares inverse.

    With ``w = |det J|`` and ``w < threshold``: ``J^T (J J^T + lambda^2 I)^-1`` with
    ``lambda^2 = damping^2 (1 - w / threshold)^2`` (Nakamura and Hanafusa), which is continuous at
    ``w = threshold`` and finite at ``w = 0``. Returns ``(inverse, damped)``.
    """
    a, b = float(jac[0][0]), float(jac[0][1])
    c, d = float(jac[1][0]), float(jac[1][1])
    det = a * d - b * c
    if abs(det) >= threshold:
        return np.array([[d / det, -b / det], [-c / det, a / det]]), False
    lam2 = (damping * (1.0 - abs(det) / threshold)) ** 2
    # A = J J^T + lambda^2 I (symmetric), J^# = J^T A^-1
    p, q, r = a * a + b * b + lam2, a * c + b * d, c * c + d * d + lam2
    dA = p * r - q * q
    i11, i12, i22 = r / dA, -q / dA, p / dA
    return np.array([[a * i11 + c * i12, a * i12 + c * i22],
                     [b * i11 + d * i12, b * i12 + d * i22]]), True


def rotation(angle: float) -> np.ndarray:
    """``R(angle)`` (2, 2): the sensor frame's axes, as base-frame columns, for a tool at ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def sensor_to_base(v_sensor: Any, angle: float) -> np.ndarray:
    """A vector measured in the tool/sensor frame, in the base frame: ``R(angle) v``."""
    c, s = math.cos(angle), math.sin(angle)
    x, y = float(v_sensor[0]), float(v_sensor[1])
    return np.array([c * x - s * y, s * x + c * y])


def base_to_sensor(v_base: Any, angle: float) -> np.ndarray:
    """A base-frame vector in the tool/sensor frame: ``R(angle)^T v``."""
    c, s = math.cos(angle), math.sin(angle)
    x, y = float(v_base[0]), float(v_base[1])
    return np.array([c * x + s * y, -s * x + c * y])
