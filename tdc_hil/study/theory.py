"""What linear theory predicts for the bench's single link under IFBIC/TDCIVF: the closed loop's
spectral radius, and the Mbar at which TDE goes unstable.

The TDC literature's condition for the time-delay estimate (continuous-time approximation) is
``|| I - M^-1 Mbar || < 1``: for one link of inertia I, ``0 < Mbar < 2 I``. The bench is discrete, and
so is its prediction here: the loop of one control period T, exactly as the bench runs it,

* the plant linearised about rest (inertia I, viscous C_v, the spring plus gravity's m g l as one
  stiffness), integrated the way :class:`firmware_sim.plant.FrictionArm` integrates it: the torque
  held over the period, semi-implicit Euler in equal substeps (10 per millisecond), so its input
  matrix is the plant's own, not an exact zero-order hold's (the Euler one lets the torque act 0.55
  of a period's worth into the first step instead of 0.5, which moves the boundary);
* a command delay of ``n + f`` periods on the link (the previous torque for f T of each period, as
  :mod:`tdc_hil.wire.impairment` applies it in lockstep) and a measurement delay of whole periods;
* the law of :class:`tdc_hil.laws.tdc.Tdcivf`: velocity and acceleration by eq. (24) backward
  differences of the sampled position, ``tau_k = tau_{k-1} - Mbar thdd + Mbar (u + Gamma s)`` with
  ``u = -K_V thd - K_P th`` (eq. 39, the reference set to zero: stability does not depend on it) and
  ``s`` integrated per eq. (23).

Coulomb friction is left out (it is not linear); on the bench it damps small oscillations, so the
loop with it can only be as stable or more. The pure estimate (no target dynamics, the double
integrator with an exact hold) has the characteristic polynomial ``z^2 - (1 - r/2) z + r/2`` with
``r = Mbar / I``, on the unit circle at ``r = 2`` (poles at +-j: a quarter of the sampling rate):
the continuous condition's boundary, which the plant's Euler integration moves to about 2.2 I.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from tdc_hil.config.experiment import Experiment, PlantConfig, TdcivfConfig
from tdc_hil.laws.base import per_joint
from tdc_hil.laws.tdc import impedance_gains


@dataclass(frozen=True)
class LinearLink:
    """The single link about rest, the loop's period and the plant's integration substep."""

    inertia: float = 1.0
    viscous: float = 10.0
    stiffness: float = 10.0 + 8.163 * 9.8 * 0.35    # K_dist + m g l (sin th ~ th)
    period: float = 0.001
    substep: float = 1e-4
    integrator: str = "euler"                         # "euler": the plant's own; "exact": zero-order hold

    @classmethod
    def of(cls, exp: Experiment, integrator: str = "euler") -> LinearLink:
        p = exp.plant
        if not isinstance(p, PlantConfig):
            raise ValueError("the linear model is of the single link (plant.kind: link)")
        return cls(p.inertia, p.viscous, p.spring + p.mass * p.gravity * p.length, exp.period, 1.0 / p.substep_hz,
                   integrator)

    def hold(self, duration: float) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the torque held for ``duration``: x' = A x + B tau, x = (theta, velocity)."""
        if duration <= 0.0:
            return np.eye(2), np.zeros(2)
        i, c, k = self.inertia, self.viscous, self.stiffness
        if self.integrator == "exact":
            m = np.zeros((3, 3))
            m[0, 1], m[1, 0], m[1, 1], m[1, 2] = 1.0, -k / i, -c / i, 1.0 / i
            e = _expm(m * duration)
            return e[:2, :2], e[:2, 2]
        n = max(1, math.ceil(duration / self.substep - 1e-9))
        h = duration / n
        # one substep of FrictionArm._integrate: acc from the state at its start, velocity, then position
        s = np.array([[1.0 - h * h * k / i, h - h * h * c / i], [-h * k / i, 1.0 - h * c / i]])
        bs = np.array([h * h / i, h / i])
        a, b = np.eye(2), np.zeros(2)
        for _ in range(n):
            a, b = s @ a, s @ b + bs
        return a, b


def _expm(m: np.ndarray) -> np.ndarray:
    """exp(m) of a small matrix: scaling and squaring of a Taylor series."""
    norm = float(np.abs(m).sum())
    squarings = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.0 else 0
    a = m / 2.0**squarings
    out, term = np.eye(m.shape[0]), np.eye(m.shape[0])
    for j in range(1, 24):
        term = term @ a / j
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def closed_loop(link: LinearLink, mbar: float, kp: float, kv: float, gamma: float = 0.0,
                command_delay: float = 0.0, measurement_delay: int = 0) -> np.ndarray:
    """The closed loop's one-period transition matrix (state: plant, the law's memory, the delay lines)."""
    t = link.period
    whole = command_delay / t
    n = math.floor(whole + 1e-9)
    frac = whole - n if whole - n > 1e-9 else 0.0
    a, _ = link.hold(t)
    tail_a, b_new = link.hold((1.0 - frac) * t)     # the period's rest: the torque that arrived
    _, b_head = link.hold(frac * t)                  # its first f T: the one held before
    b_old = tail_a @ b_head
    taus, meas = n + 1, measurement_delay
    ivf = gamma != 0.0
    dim = 2 + 2 + (1 if ivf else 0) + taus + meas

    def step(z: np.ndarray) -> np.ndarray:
        x, p_prev, v_prev = z[:2], z[2], z[3]
        i = 4
        ideal_prev = 0.0
        if ivf:
            ideal_prev, i = z[4], 5
        tau_hist, th_hist = z[i:i + taus], z[i + taus:]
        sampled = np.concatenate([[x[0]], th_hist])     # theta_k, theta_{k-1}, ...
        p = sampled[meas]
        v = (p - p_prev) / t                             # eq. (24)
        acc = (v - v_prev) / t
        u = -kv * v - kp * p
        ideal = ideal_prev + t * u                       # eq. (23)
        tau = tau_hist[0] - mbar * acc + mbar * u + mbar * gamma * (ideal - v)
        all_taus = np.concatenate([[tau], tau_hist])     # tau_k, tau_{k-1}, ..., tau_{k-1-n}
        x_next = a @ x + b_new * all_taus[n] + b_old * all_taus[n + 1]
        memory = [p, v, ideal] if ivf else [p, v]
        return np.concatenate([x_next, memory, all_taus[:taus], sampled[:meas]])

    return np.column_stack([step(e) for e in np.eye(dim)])


def spectral_radius(link: LinearLink, mbar: float, kp: float, kv: float, gamma: float = 0.0,
                    command_delay: float = 0.0, measurement_delay: int = 0) -> float:
    """The largest |eigenvalue| of :func:`closed_loop`: the loop is stable below 1."""
    return float(np.max(np.abs(np.linalg.eigvals(
        closed_loop(link, mbar, kp, kv, gamma, command_delay, measurement_delay)))))


def mbar_boundary(link: LinearLink, kp: float, kv: float, gamma: float = 0.0, command_delay: float = 0.0,
                  measurement_delay: int = 0, low: float | None = None, high: float | None = None) -> float | None:
    """The Mbar at which the loop's spectral radius crosses 1 (bisection on log Mbar from a stable
    ``low``, by default 0.05 I), or None when it is unstable at ``low`` or stable up to ``high`` (100 I).
    (Far below, at Mbar of a few thousandths of I, the linear loop is slowly unstable again: TDE then
    cancels next to nothing and eq. (22) is an integral controller of tiny gain on the
    spring-and-gravity plant; not the boundary of step 4.)"""
    low = 0.05 * link.inertia if low is None else low
    high = 100.0 * link.inertia if high is None else high

    def unstable(mbar: float) -> bool:
        return spectral_radius(link, mbar, kp, kv, gamma, command_delay, measurement_delay) >= 1.0

    if unstable(low) or not unstable(high):
        return None
    grid = np.geomspace(low, high, 60)             # the first unstable point of a coarse grid, then bisect
    hi = next(float(m) for m in grid if unstable(float(m)))
    lo = float(grid[max(0, int(np.searchsorted(grid, hi)) - 1)])
    for _ in range(50):
        mid = math.sqrt(lo * hi)
        if unstable(mid):
            hi = mid
        else:
            lo = mid
    return lo


def law_gains(exp: Experiment, controller: str) -> tuple[float, float, float]:
    """(K_P, K_V, Gamma) of a single-joint IFBIC/TDCIVF in ``exp`` (eqs. 11, 43)."""
    cfg = exp.controller(controller)
    md, bd, kd = impedance_gains(cfg, 1)
    gamma = float(per_joint(cfg.gamma, 1)) if isinstance(cfg, TdcivfConfig) else 0.0
    return float(kd / md), float(bd / md), gamma


def continuous_boundary(inertia: float) -> float:
    """The TDC literature's ``|1 - Mbar / I| < 1``: Mbar < 2 I."""
    return 2.0 * inertia


def _crossing(unstable: Callable[[float], bool], grid: np.ndarray) -> float | None:
    """The first value of an ascending ``grid`` where ``unstable`` turns true, refined by bisection
    against the grid point before it (None: no crossing on the grid, or unstable from its start)."""
    flags = [unstable(float(g)) for g in grid]
    if flags[0] or not any(flags):
        return None
    i = flags.index(True)
    lo, hi = float(grid[i - 1]), float(grid[i])
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if unstable(mid):
            hi = mid
        else:
            lo = mid
    return lo


def inertia_boundary(link: LinearLink, mbar: float, kp: float, kv: float, gamma: float = 0.0,
                     command_delay: float = 0.0) -> float | None:
    """The plant inertia below which the loop with a fixed Mbar is unstable (the inertia-error view of
    the same boundary: TDE needs I above about Mbar / 2.2)."""
    def unstable(i: float) -> bool:
        return spectral_radius(replace(link, inertia=i), mbar, kp, kv, gamma, command_delay) >= 1.0

    grid = np.geomspace(10.0 * mbar, mbar / 10.0, 60)          # descending inertia = rising Mbar / I
    found = _crossing(lambda x: unstable(1.0 / x), 1.0 / grid)
    return None if found is None else 1.0 / found


def delay_boundary(link: LinearLink, mbar: float, kp: float, kv: float, gamma: float = 0.0,
                   longest: float = 0.01) -> float | None:
    """The command delay (s) at which the loop with these gains goes unstable (None: not up to ``longest``)."""
    return _crossing(lambda d: spectral_radius(link, mbar, kp, kv, gamma, d) >= 1.0,
                     np.linspace(0.0, longest, int(round(longest / link.period * 10)) + 1))
