"""Adaptive friction compensation on top of PID, section 4.1, eqs. (35)-(37), n joints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tdc_hil.config.experiment import AfcConfig
from tdc_hil.laws.pid import Pid
from tdc_hil.laws.trajectories import Trajectory


def regressor(qd: float, degree: int) -> list[float]:
    """v = [1, qd, qd^2, ..., qd^h] of eq. (35), by repeated products."""
    phi = [1.0]
    for _ in range(degree):
        phi.append(phi[-1] * qd)
    return phi


def adapt(p: list[float], dp: list[float], phi: list[float], eta_e: float, alpha: float,
          limit: float | None) -> float:
    """One period of eq. (37) on the active coefficient set ``p`` (and its last steps ``dp``), in place:
    ``dp(k) = eta u^r(k) v(k) + alpha dp(k-1)``, ``p(k) = p(k-1) + dp(k)``; returns ``p . v``, the
    friction estimate of eq. (35). ``eta_e`` is ``eta * u^r(k)``.

    With ``limit`` (conditional adaptation) the step is taken only if it keeps |p . v| <= limit;
    otherwise p stays, its momentum is dropped and the estimate is clipped to the limit. This is the
    only place eq. (37) is written: one joint and each of n joints both call it."""
    steps = [eta_e * v + alpha * d for v, d in zip(phi, dp)]
    new = [c + s for c, s in zip(p, steps)]
    estimate = _dot(new, phi)
    if limit is None or -limit <= estimate <= limit:
        p[:], dp[:] = new, steps
        return estimate
    dp[:] = [0.0] * len(dp)
    return max(-limit, min(limit, _dot(p, phi)))


def _dot(p: list[float], phi: list[float]) -> float:
    """p . v, summed from the constant term up (phi[0] is 1)."""
    estimate = p[0] + 0.0
    for c, v in zip(p[1:], phi[1:]):
        estimate = estimate + c * v
    return estimate


class Afc(Pid):
    """PID + AFC (Visioli et al.), eqs. (35)-(37) and the algorithm of section 4.1, for each joint i.

    Friction is modelled as a polynomial of degree h in the joint velocity, with one coefficient
    vector for positive and one for negative velocity (eq. 35). Each period, with the PID output
    u^r as the error signal (step 3), the active vector moves by
    ``dp(k) = eta * u^r(k) * v(k) + alpha * dp(k-1)`` with ``v = [1, qd, ..., qd^h]`` (eq. 37,
    steps 4-5), and the command is ``u^t = p . v + u^r`` (step 6). At exactly zero velocity neither
    branch of eq. (35) applies: no compensation and no adaptation that period. ``velocity_source``
    chooses the eq. (24) estimate (``measured``, as in the chapter) or the desired velocity.

    ``coefficients[1]`` and ``coefficients[-1]`` hold the + and - vectors (and ``_momentum`` their
    last steps): lists of h+1 floats for one joint, arrays (n, h+1) for n joints, where each joint
    picks its own set by the sign of its own velocity. Eq. (37) is written once (:func:`adapt`, on
    floats) and runs per joint, so n joints are n single joints to the bit. Terms: ``pid_torque``, ``friction_estimate``, ``p_plus_0..h``,
    ``p_minus_0..h`` for one joint; for n joints ``pid_torque_1..n``, ``friction_estimate_1..n``,
    ``p_plus_<i>_<joint>`` and ``p_minus_<i>_<joint>`` (coefficient-major).

    ``estimate_limit`` (off by default: the chapter's law is unbounded) is the bound a real drive
    wants: a step of eq. (37) that would carry |p . v| past it is not taken (its momentum is
    dropped), and the compensation is clipped to it. Without it, one wrong velocity (a controller
    stall makes eq. (24) see many periods of motion as one) can wind the coefficients up for good.
    """

    name = "afc"
    equations = "eqs. (35)-(37) on eq. (38)"

    def __init__(self, cfg: AfcConfig, period: float, trajectory: Trajectory, command_limit: float,
                 impedance: bool = False, *, joints: int = 1, link_lengths: Sequence[float] | None = None) -> None:
        self.eta, self.alpha, self.degree = cfg.eta, cfg.alpha, cfg.degree
        self.use_desired = cfg.velocity_source == "desired"
        self.estimate_limit = cfg.estimate_limit
        coefficient_names = tuple(f"p_{side}_{i}" for side in ("plus", "minus") for i in range(cfg.degree + 1))
        self.term_names = ("pid_torque", "friction_estimate") + coefficient_names
        super().__init__(cfg, period, trajectory, command_limit, impedance, joints=joints, link_lengths=link_lengths)
        if joints > 1:
            self.term_names = tuple(f"{name}_{j + 1}" for name in ("pid_torque", "friction_estimate")
                                    for j in range(joints)) + tuple(
                f"{name}_{j + 1}" for name in coefficient_names for j in range(joints))

    def _reset_terms(self) -> None:
        super()._reset_terms()
        n = self.degree + 1
        if self.joints == 1:
            self.coefficients: dict[int, Any] = {1: [0.0] * n, -1: [0.0] * n}
            self._momentum: dict[int, Any] = {1: [0.0] * n, -1: [0.0] * n}
        else:
            # [0]: the + set, [1]: the - set; coefficients[+-1] are views of these
            self._coef = np.zeros((2, self.joints, n))
            self._mom = np.zeros((2, self.joints, n))
            self.coefficients = {1: self._coef[0], -1: self._coef[1]}
            self._momentum = {1: self._mom[0], -1: self._mom[1]}
        self.pid_output: Any = self.zero()
        self.friction_estimate: Any = self.zero()

    def _torque(self) -> Any:
        if self.joints > 1:
            return self._torque_joints()
        u_r = self.pid_torque()
        self.pid_output = u_r
        qd = self.desired[1] if self.use_desired else self.velocity
        side = 1 if qd > 0.0 else -1 if qd < 0.0 else 0
        if side == 0:
            self.friction_estimate = 0.0
            return u_r
        estimate = adapt(self.coefficients[side], self._momentum[side], regressor(qd, self.degree), self.eta * u_r,
                         self.alpha, self.estimate_limit)
        self.friction_estimate = estimate
        return estimate + u_r

    def _torque_joints(self) -> Any:
        """The same steps for each joint, its set chosen by the sign of its own velocity (the joints do
        not interact through eq. (37); a loop over at most a few joints costs less than numpy's calls)."""
        u_r = self.pid_torque()
        self.pid_output = u_r
        qd = self.desired[1] if self.use_desired else self.velocity
        velocities = np.broadcast_to(np.asarray(qd, dtype=float), (self.joints,)).tolist()
        drive = (self.eta * u_r).tolist()
        estimate = [0.0] * self.joints
        moving = np.zeros(self.joints, dtype=bool)
        for j, v in enumerate(velocities):
            if v == 0.0:       # neither branch of eq. (35): no compensation, no adaptation
                continue
            s = 0 if v > 0.0 else 1
            p, dp = self._coef[s][j], self._mom[s][j]
            coefficients, steps = p.tolist(), dp.tolist()
            estimate[j] = adapt(coefficients, steps, regressor(v, self.degree), drive[j], self.alpha,
                                self.estimate_limit)
            p[:], dp[:] = coefficients, steps
            moving[j] = True
        est = np.array(estimate)
        self.friction_estimate = est
        return np.where(moving, est + u_r, u_r)

    def terms(self) -> tuple[Any, ...]:
        if self.joints == 1:
            return (self.pid_output, self.friction_estimate, *self.coefficients[1], *self.coefficients[-1])
        return self._flat([self.pid_output, self.friction_estimate, self._coef[0].T.ravel(), self._coef[1].T.ravel()])
