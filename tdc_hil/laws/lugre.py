"""Model-based friction compensation: PID plus the LuGre friction observer, n joints.

Canudas de Wit, Olsson, Astrom and Lischinsky, "A new model for control of systems with friction",
IEEE TAC 40(3), 1995, section on friction compensation: for ``m x'' = u - F`` with LuGre friction
F, the control ``u = -H(p) e + F_hat`` (e = x - x_d, H a linear controller) with the friction
estimated by an observer of the unmeasurable bristle state,

    dz_hat/dt = v - sigma0 |v| / g(v) z_hat - k e        (the observer)
    F_hat     = sigma0 z_hat + sigma1 dz_hat/dt + sigma2 v  (the estimated friction)

makes the observer error z - z_hat bounded and e -> 0 when ``(sigma1 p + sigma0) / (m p^2 + H(p))``
is strictly positive real: the map from k e to the observer error is passive (its own term
-sigma0 |v| / g(v) (z - z_hat) dissipates), and the loop closes it with that transfer function.
With k = 0 the observer is the friction model run open loop on the measured velocity.

On the bench H is the chapter's PID, eq. (38), with section 4's gains (K = 1000, T_D = 0.05,
T_I = 0.2), so that the comparison with PID and AFC is about the friction compensation alone. With
the arm's model (sigma0 = 1e5, sigma1 = 316, I = 1) that H does not satisfy the condition
(Re of the transfer function dips to -14 near 52 rad/s; a PD would need K T_D >= sigma0 I / sigma1
= 316): the paper's guarantee does not cover these runs, which are stable nonetheless. The
observer gain k defaults to 0.05 1/s: sigma0 k = 5000 Nm/(rad s) is the PID's own integral gain
K / T_I, so the observer's correction adds no more feedback than the PID has. Larger k makes the
correction a high-gain loop of its own (sigma0 k of integral, sigma1 k of proportional action):
the tracking error falls with it (``tdc-hil run -e configs/experiments/lugre_arm.yaml -c lugre
--set controllers.lugre.observer_gain=20``), but that is feedback gain, not friction modelling.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from tdc_hil.config.experiment import LugreCompensatorConfig
from tdc_hil.laws.base import per_joint
from tdc_hil.laws.pid import Pid
from tdc_hil.laws.trajectories import Trajectory


class LugreCompensator(Pid):
    """PID (eq. 38) plus the LuGre observer-based friction compensation (Canudas de Wit et al. 1995),
    with optional inertia feedforward: ``tau = I_hat thdd_d + u_PID + F_hat``.

    Per joint, with its own model (sigma0, sigma1, sigma2, F_c, F_s, v_s, all times ``model_scale``:
    the plant's true parameters are not the law's business), discrete at the period L:

    * v: the eq. (24) backward difference of the encoder positions (as every law here), held over
      the period that just ended; e = th_d - th (our sign: the paper's e is x - x_d, hence ``+ k e``);
    * the observer over that period, solved exactly with v and e held: it is linear in z_hat with
      the rate ``a = sigma0 |v| / g(v)``, so ``z_hat(t) = z_hat(t-L) exp(-a L) + (v + k e)(1 - exp(-a L))/a``
      (``L (v + k e)`` when v = 0). At 1 ms forward Euler would diverge whenever a L > 2, i.e. above
      0.4 rad/s with the arm's model; this update is stable at any speed;
    * ``dz_hat/dt`` in F_hat is the mean rate over the period, ``(z_hat(t) - z_hat(t-L)) / L`` (the
      plant's friction uses the same rule over its substeps); the Stribeck parametrisation
      ``g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2)`` (v_s = 0: g = F_c).

    ``observer_gain`` is k (1/s): in presliding (a ~ 0) it acts as an integral of e through the
    bristle stiffness (sigma0 k Nm per rad s), in sliding as a proportional term sigma0 k / a. The
    single joint runs on Python floats; n joints run the same float code per joint (the observer's
    exp and branches per joint), so two joints are two single joints to the bit.

    Terms: ``pid_torque``, ``friction_estimate`` (F_hat), ``bristle_estimate`` (z_hat, rad) and
    ``bristle_rate`` (dz_hat/dt, rad/s).
    """

    name = "lugre"
    equations = "eq. (38) + LuGre observer (Canudas de Wit et al. 1995)"
    term_names = ("pid_torque", "friction_estimate", "bristle_estimate", "bristle_rate")

    def __init__(self, cfg: LugreCompensatorConfig, period: float, trajectory: Trajectory, command_limit: float,
                 impedance: bool = False, *, joints: int = 1, link_lengths: Sequence[float] | None = None) -> None:
        scale = cfg.model_scale

        def model(value: Any, name: str) -> list[float]:
            v = per_joint(value, joints, name)
            return [float(x) * scale for x in (np.atleast_1d(v) if joints > 1 else [v])]

        self.sigma0, self.sigma1, self.sigma2 = (model(cfg.sigma0, "sigma0"), model(cfg.sigma1, "sigma1"),
                                                 model(cfg.sigma2, "sigma2"))
        self.coulomb, self.stiction = model(cfg.coulomb, "coulomb"), model(cfg.stiction, "stiction")
        self.stribeck_velocity = model(cfg.stribeck_velocity, "stribeck_velocity")
        k = per_joint(cfg.observer_gain, joints, "observer_gain")
        self.observer_gain = [float(x) for x in (np.atleast_1d(k) if joints > 1 else [k])]
        self.feedforward_inertia = per_joint(cfg.feedforward_inertia, joints, "feedforward_inertia")
        super().__init__(cfg, period, trajectory, command_limit, impedance, joints=joints, link_lengths=link_lengths)

    def _reset_terms(self) -> None:
        super()._reset_terms()
        self._z = [0.0] * self.joints
        self.pid_output: Any = self.zero()
        self.friction_estimate: Any = self.zero()
        self.bristle_estimate: Any = self.zero()
        self.bristle_rate: Any = self.zero()

    def observe(self, j: int, velocity: float, error: float) -> tuple[float, float, float]:
        """Joint j's observer over one period: (z_hat, dz_hat/dt, F_hat) after it."""
        L = self.period
        z = self._z[j]
        s0 = self.sigma0[j]
        drive = velocity + self.observer_gain[j] * error
        if velocity != 0.0:
            vs = self.stribeck_velocity[j]
            g = self.coulomb[j]
            if vs > 0.0:
                r = velocity / vs
                g += (self.stiction[j] - self.coulomb[j]) * math.exp(-(r * r))
            rate = s0 * abs(velocity) / g
            shrink = math.expm1(-rate * L)          # exp(-a L) - 1, exact also when a L is small
            new = z * (1.0 + shrink) - drive * shrink / rate
        else:
            new = z + L * drive
        self._z[j] = new
        z_rate = (new - z) / L
        return new, z_rate, s0 * new + self.sigma1[j] * z_rate + self.sigma2[j] * velocity

    def _torque(self) -> Any:
        u_pid = self.pid_torque()
        self.pid_output = u_pid
        if self.joints == 1:
            self.bristle_estimate, self.bristle_rate, self.friction_estimate = self.observe(
                0, self.velocity, self.error)
        else:
            rows = [self.observe(j, v, e) for j, (v, e) in
                    enumerate(zip(np.asarray(self.velocity).tolist(), np.asarray(self.error).tolist()))]
            self.bristle_estimate, self.bristle_rate, self.friction_estimate = (np.array(col) for col in zip(*rows))
        return self.feedforward_inertia * self.desired[2] + u_pid + self.friction_estimate

    def terms(self) -> tuple[Any, ...]:
        if self.joints == 1:
            return (self.pid_output, self.friction_estimate, self.bristle_estimate, self.bristle_rate)
        return self._flat([self.pid_output, self.friction_estimate, self.bristle_estimate, self.bristle_rate])
