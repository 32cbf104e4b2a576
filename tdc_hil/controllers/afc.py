"""Adaptive friction compensation on top of PID, section 4.1, eqs. (35)-(37)."""

from __future__ import annotations

from ..config import AfcConfig
from ..trajectories import Trajectory
from .pid import Pid


class Afc(Pid):
    """PID + AFC (Visioli et al.), eqs. (35)-(37) and the algorithm of section 4.1.

    Friction is modelled as a polynomial of degree h in the joint velocity, with one coefficient
    vector for positive and one for negative velocity (eq. 35). Each period, with the PID output
    u^r as the error signal (step 3), the active vector moves by
    ``dp(k) = eta * u^r(k) * v(k) + alpha * dp(k-1)`` with ``v = [1, qd, ..., qd^h]`` (eq. 37,
    steps 4-5), and the command is ``u^t = p . v + u^r`` (step 6). At exactly zero velocity neither
    branch of eq. (35) applies: no compensation and no adaptation that period. ``velocity_source``
    chooses the eq. (24) estimate (``measured``, as in the chapter) or the desired velocity.

    Coefficients are exposed as ``p_plus_0..h`` and ``p_minus_0..h``.
    """

    name = "afc"
    equations = "eqs. (35)-(37) on eq. (38)"

    def __init__(self, cfg: AfcConfig, period: float, trajectory: Trajectory, command_limit: float,
                 impedance: bool = False) -> None:
        self.eta, self.alpha, self.degree = cfg.eta, cfg.alpha, cfg.degree
        self.use_desired = cfg.velocity_source == "desired"
        self.term_names = ("pid_torque", "friction_estimate") + tuple(
            f"p_{side}_{i}" for side in ("plus", "minus") for i in range(cfg.degree + 1)
        )
        super().__init__(cfg, period, trajectory, command_limit, impedance)

    def _reset_terms(self) -> None:
        super()._reset_terms()
        n = self.degree + 1
        self.coefficients = {1: [0.0] * n, -1: [0.0] * n}
        self._momentum = {1: [0.0] * n, -1: [0.0] * n}
        self.pid_output = 0.0
        self.friction_estimate = 0.0

    def _torque(self) -> float:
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
        estimate = 0.0
        for i, v in enumerate(phi):
            dp[i] = eta_e * v + self.alpha * dp[i]
            p[i] = p[i] + dp[i]
            estimate += p[i] * v
        self.friction_estimate = estimate
        return estimate + u_r

    def terms(self) -> tuple[float, ...]:
        return (self.pid_output, self.friction_estimate, *self.coefficients[1], *self.coefficients[-1])
