"""Adaptive friction compensation on top of PID, section 4.1, eqs. (35)-(37), n joints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tdc_hil.config.experiment import AfcConfig
from tdc_hil.laws.pid import Pid
from tdc_hil.laws.trajectories import Trajectory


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
    picks its own set by the sign of its own velocity (numpy masks, no loop over joints). The single
    joint keeps a float path (the same equations on Python floats: fast, and the numbers of the
    n-joint path to the bit). Terms: ``pid_torque``, ``friction_estimate``, ``p_plus_0..h``,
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
            self._phi = np.ones((joints, cfg.degree + 1))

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
        if qd > 0.0:
            side = 1
        elif qd < 0.0:
            side = -1
        else:
            self.friction_estimate = 0.0
            return u_r
        phi = [1.0]
        for _ in range(self.degree):
            phi.append(phi[-1] * qd)
        p, dp = self.coefficients[side], self._momentum[side]
        eta_e = self.eta * u_r
        limit = self.estimate_limit
        if limit is not None:
            return self._bounded_step(p, dp, phi, eta_e, limit) + u_r
        estimate = 0.0
        for i, v in enumerate(phi):
            dp[i] = eta_e * v + self.alpha * dp[i]
            p[i] = p[i] + dp[i]
            estimate += p[i] * v
        self.friction_estimate = estimate
        return estimate + u_r

    def _bounded_step(self, p: list[float], dp: list[float], phi: list[float], eta_e: float, limit: float) -> float:
        """Eq. (37) with conditional adaptation: the step is taken only if it keeps |p . v| <= limit.
        (Computed as the vector path computes it, so that both give the same numbers to the bit.)"""
        steps = [eta_e * v + self.alpha * d for v, d in zip(phi, dp)]
        new = [c + s for c, s in zip(p, steps)]
        estimate = new[0] + 0.0
        for c, v in zip(new[1:], phi[1:]):
            estimate = estimate + c * v
        if -limit <= estimate <= limit:
            p[:], dp[:] = new, steps
        else:
            dp[:] = [0.0] * len(dp)
            estimate = p[0] + 0.0
            for c, v in zip(p[1:], phi[1:]):
                estimate = estimate + c * v
            estimate = max(-limit, min(limit, estimate))
        self.friction_estimate = estimate
        return estimate

    def _torque_joints(self) -> Any:
        """The same steps for n joints at once: each joint's set chosen by the sign of its velocity with
        masks (no loop over joints); the only loop is over the polynomial's h+1 terms."""
        u_r = self.pid_torque()
        self.pid_output = u_r
        qd = self.desired[1] if self.use_desired else self.velocity
        if not isinstance(qd, np.ndarray):
            qd = np.full(self.joints, float(qd))
        plus = qd > 0.0
        minus = qd < 0.0
        moving = plus | minus
        on_plus, on_minus = plus[:, None], minus[:, None]
        phi = self._phi
        phi[:, 1:] = qd[:, None]
        if self.degree > 1:
            np.multiply.accumulate(phi, axis=1, out=phi)   # [1, qd, qd^2, ...] by repeated products
        coef, mom = self._coef, self._mom
        dp = (self.eta * u_r)[:, None] * phi + self.alpha * np.where(on_plus, mom[0], mom[1])
        p = np.where(on_plus, coef[0], coef[1]) + dp
        limit = self.estimate_limit
        if limit is not None:                              # conditional adaptation, per joint
            over = (np.abs(self._estimate(p, phi)) > limit)[:, None]
            p = np.where(over, np.where(on_plus, coef[0], coef[1]), p)
            dp = np.where(over, 0.0, dp)
        # a joint at exactly zero velocity neither adapts nor compensates
        np.copyto(coef[0], p, where=on_plus)
        np.copyto(coef[1], p, where=on_minus)
        np.copyto(mom[0], dp, where=on_plus)
        np.copyto(mom[1], dp, where=on_minus)
        estimate = self._estimate(p, phi)
        if limit is not None:
            estimate = np.clip(estimate, -limit, limit)
        self.friction_estimate = np.where(moving, estimate, 0.0)
        return np.where(moving, estimate + u_r, u_r)

    def terms(self) -> tuple[Any, ...]:
        if self.joints == 1:
            return (self.pid_output, self.friction_estimate, *self.coefficients[1], *self.coefficients[-1])
        return self._flat([self.pid_output, self.friction_estimate, self._coef[0].T.ravel(), self._coef[1].T.ravel()])

    def _estimate(self, p: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """p . v per joint, summed in the float loop's order (the same numbers to the bit)."""
        estimate = p[:, 0] + 0.0
        for i in range(1, self.degree + 1):
            estimate = estimate + p[:, i] * phi[:, i]
        return estimate
