"""Cartesian TDCIVF (eqs. 58-65) and Cartesian IFBIC (Gamma = 0) for the planar two-link arm.

Per tick, from the encoder positions theta only:

* ``x = forward(theta)``; ``xd`` and ``xdd(t-L)`` by eq. (24) backward differences of x;
* ``Mbar_x(theta) = J^-T Mbar J^-1`` (eq. 53), Mbar the constant diagonal joint inertia;
* ``u_x = xdd_d + M_xd^-1 [K_xd (x_d - x) + B_xd (xd_d - xd) + F_s]`` (eq. 59), and
  ``xd_ideal(t) = xd_ideal(t-L) + L u_x`` (eq. 64 integrated like eq. 23);
* ``F_u = [(F_u)(t-L) - Mbar_x xdd(t-L)] + Mbar_x u_x + Mbar_x Gamma (xd_ideal - xd)`` (eq. 65; eq. 61
  of the chapter misprints xdd(t-L) as x(t-L)), and ``tau = J^T F_u`` (eq. 45), clamped per joint.

``(F_u)(t-L)`` is the previous command as actually sent: ``F_u`` itself, or, when the torque was
clamped, ``J^-T(theta_prev) tau_clamped``. ``F_s`` is the measured end-effector force in the base
frame (``Measurement.force``) in an impedance task, zero in a motion task (or without a force).

Damping switch. ``B_xd = 2 zeta sqrt(M_xd K_xd)`` per axis, with ``zeta = zeta_free`` in free space and
``zeta_contact`` in contact. Contact starts at the first tick with ``|F_s| > contact_threshold`` and
ends once ``|F_s|`` has stayed at or below the threshold for ``contact_release`` s (measured on the
measurement clock, from the last tick above it); the new B_xd applies from the tick of the switch.

Singularities. ``det J = l1 l2 sin(theta2)``. Where ``|det J| < SINGULAR_DET l1 l2`` (|sin theta2| below
0.02, about 1.1 deg from stretched or folded), J^-1 is replaced by the damped least-squares inverse of
:func:`tdc_hil.laws.kinematics.damped_inverse` (damping up to ``SINGULAR_DAMPING``), which is finite at
the singularity and continuous at the threshold; the term ``singular`` is 1 on such ticks.

Terms (flat floats): ``x, y`` (position), ``x_d, y_d``, ``xd_d, yd_d`` (desired velocity),
``xd, yd`` (estimated velocity), ``fu_x, fu_y`` (F_u), ``tde_x, tde_y`` ((F_u)(t-L) - Mbar_x xdd(t-L)),
``injection_x, injection_y`` (Mbar_x u_x), ``ivf_x, ivf_y`` (Mbar_x Gamma s), ``ideal_xd, ideal_yd``,
``s_x, s_y`` (s = xd_ideal - xd), ``e_imp_x, e_imp_y`` (impedance error
``M_xd (xdd_d - xdd) + B_xd (xd_d - xd) + K_xd (x_d - x) + F_s``, the quantity of Fig. 10d, with the
latest acceleration estimate, eq. 24's xdd(t-L)), ``zeta`` (in use), ``contact`` and ``singular`` (0/1).
After a step, ``error`` is x_d - x (array (2,)) and ``error_norm`` its norm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from tdc_hil.config.experiment import CartesianIfbicConfig, CartesianTdcivfConfig
from tdc_hil.laws.base import BackwardDifference, ControlLaw, Measurement, clip, per_joint
from tdc_hil.laws.kinematics import damped_inverse, forward, jacobian
from tdc_hil.laws.trajectories import Trajectory


class CartesianTdcivf(ControlLaw):
    """Cartesian TDCIVF, eqs. (45), (53), (58)-(65), on the planar two-link arm (see the module doc)."""

    name = "cartesian_tdcivf"
    equations = "eqs. (45), (53), (58)-(65)"
    term_names = ("x", "y", "x_d", "y_d", "xd_d", "yd_d", "xd", "yd", "fu_x", "fu_y", "tde_x", "tde_y",
                  "injection_x", "injection_y", "ivf_x", "ivf_y", "ideal_xd", "ideal_yd", "s_x", "s_y",
                  "e_imp_x", "e_imp_y", "zeta", "contact", "singular")

    SINGULAR_DET = 0.02      # |det J| / (l1 l2) = |sin theta2| below which J^-1 is damped
    SINGULAR_DAMPING = 0.01  # m: the damped least-squares lambda at the singularity itself

    def __init__(self, cfg: CartesianTdcivfConfig | CartesianIfbicConfig, period: float, trajectory: Trajectory,
                 command_limit: float, impedance: bool = False, *, joints: int = 2,
                 link_lengths: Sequence[float] | None = None) -> None:
        if joints != 2:
            raise ValueError(f"{self.name} needs the planar two-link arm (2 joints), not {joints}")
        if link_lengths is None:
            raise ValueError(f"{self.name} needs the link lengths")
        self.mbar = per_joint(cfg.mbar, 2, "mbar")
        self.gamma = per_joint(getattr(cfg, "gamma", 0.0), 2, "gamma")
        self.mass = per_joint(cfg.mass, 2, "mass")
        self.stiffness = per_joint(cfg.stiffness, 2, "stiffness")
        self.inv_mass = 1.0 / self.mass
        root = np.sqrt(self.mass * self.stiffness)
        self.zeta_free, self.zeta_contact = float(cfg.zeta_free), float(cfg.zeta_contact)
        self.damping_free = 2.0 * self.zeta_free * root
        self.damping_contact = 2.0 * self.zeta_contact * root
        self.contact_threshold, self.contact_release = float(cfg.contact_threshold), float(cfg.contact_release)
        self.xdiff = BackwardDifference(period)
        super().__init__(period, trajectory, command_limit, impedance, joints=2, link_lengths=link_lengths)
        self.joint_terms = ()
        self.term_names = type(self).term_names
        l1, l2 = self.link_lengths  # type: ignore[misc]
        self.singular_det = self.SINGULAR_DET * l1 * l2

    def _reset_terms(self) -> None:
        self.xdiff.reset()
        z = np.zeros
        self.x, self.x_velocity, self.x_acceleration = z(2), z(2), z(2)
        self.force = z(2)
        self.fu, self.fu_sent = z(2), z(2)
        self.tde, self.injection, self.ivf = z(2), z(2), z(2)
        self.ideal_velocity, self.sliding, self.impedance_error = z(2), z(2), z(2)
        self.contact = False
        self.singular = False
        self.zeta = self.zeta_free
        self.damping = self.damping_free
        self._last_over = -math.inf

    def step(self, m: Measurement) -> Any:
        """One control period: joint torques (2,) = J^T F_u, clamped to +-command_limit per joint."""
        theta = m.position
        lengths = self.link_lengths
        self.diff.update(theta, m.stale)        # joint velocity and acceleration, for the log
        x = forward(theta, lengths)
        xdiff = self.xdiff
        xdiff.update(x, m.stale)
        xd, xdd = xdiff.velocity, xdiff.acceleration
        self.desired = x_d, xd_d, xdd_d = self.trajectory.sample(m.t)
        self.position = theta
        self.x, self.x_velocity, self.x_acceleration = x, xd, xdd
        self.error = x_d - x
        f_s = m.force if (self.impedance and m.force is not None) else None
        f_s = np.zeros(2) if f_s is None else np.asarray(f_s, dtype=float)
        self.force = f_s
        # contact: on above the threshold, off after contact_release s at or below it
        if math.hypot(f_s[0], f_s[1]) > self.contact_threshold:
            self.contact = True
            self._last_over = m.t
        elif self.contact and m.t - self._last_over >= self.contact_release:
            self.contact = False
        self.zeta = self.zeta_contact if self.contact else self.zeta_free
        b = self.damping = self.damping_contact if self.contact else self.damping_free
        raw = self._torque()
        self.torque = tq = clip(raw, self.command_limit)
        if tq[0] == raw[0] and tq[1] == raw[1]:
            self.fu_sent = self.fu
        else:                                   # clamped (or NaN): what was really commanded, as F_u
            self.fu_sent = self._jinv.T @ self.torque
        self.interaction_torque = self._jac.T @ f_s
        self.impedance_error = self.mass * (xdd_d - xdd) + b * (xd_d - xd) + self.stiffness * self.error + f_s
        return self.torque

    def _torque(self) -> Any:
        """Eqs. (53), (59), (61), (64), (65) and (45): the joint torques before the clamp."""
        theta, lengths = self.position, self.link_lengths
        _, xd_d, xdd_d = self.desired
        xd, xdd, f_s, b = self.x_velocity, self.x_acceleration, self.force, self.damping
        self._jac = jac = jacobian(theta, lengths)
        jinv, self.singular = damped_inverse(jac, self.singular_det, self.SINGULAR_DAMPING)
        self._jinv = jinv
        mbar_x = jinv.T @ (self.mbar[:, None] * jinv)                 # eq. (53)
        k, e = self.stiffness, self.error
        u = xdd_d + self.inv_mass * (k * e + b * (xd_d - xd) + f_s)   # eq. (59)
        self.ideal_velocity = self.ideal_velocity + self.period * u   # eq. (64), integrated as eq. (23)
        self.sliding = self.ideal_velocity - xd
        self.tde = self.fu_sent - mbar_x @ xdd                        # eq. (61), with xdd(t-L)
        self.injection = mbar_x @ u
        self.ivf = mbar_x @ (self.gamma * self.sliding)
        self.fu = self.tde + self.injection + self.ivf                # eq. (65)
        return jac.T @ self.fu                                        # eq. (45)

    def terms(self) -> tuple[float, ...]:
        x_d, xd_d, _ = self.desired
        return tuple(np.concatenate([self.x, x_d, xd_d, self.x_velocity, self.fu, self.tde, self.injection,
                                     self.ivf, self.ideal_velocity, self.sliding, self.impedance_error,
                                     (self.zeta, float(self.contact), float(self.singular))]).tolist())


class CartesianIfbic(CartesianTdcivf):
    """Cartesian IFBIC: eq. (65) with Gamma = 0 (TDE plus target impedance injection only)."""

    name = "cartesian_ifbic"
    equations = "eqs. (45), (53), (58)-(61), (65) with Gamma = 0"
