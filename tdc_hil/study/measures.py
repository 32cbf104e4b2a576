"""The figures of one case, computed from its log's tick table (never from its summary, so a truncated
log works too): tracking and torque figures, and for the impedance experiments the contact (section 3)
and cooperation (section 6) figures of merit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tdc_hil.config.experiment import Experiment, ImpedanceConfig
from tdc_hil.config.files import experiment_from_dict
from tdc_hil.errors import ConfigError, LogFileError
from tdc_hil.laws.tdc import impedance_gains
from tdc_hil.laws.trajectories import make_trajectory
from tdc_hil.logs import ticks as tick
from tdc_hil.logs.compare import run_figures
from tdc_hil.logs.reader import RunLog

SETTLE_WINDOW_S = 0.5

IMPEDANCE_BAND_S = 0.1

IMPEDANCE_WINDOWS_S = (0.0, 0.01, 0.05, IMPEDANCE_BAND_S)  # reported side by side: 0 = per tick

NOISE_CUTOFF_HZ = 100.0
"""Where a joint's commanded torque stops being the task's and starts being noise (see
:func:`torque_noise_ratio`)."""


def torque_noise_ratio(torque: np.ndarray, rate_hz: float, cutoff_hz: float = NOISE_CUTOFF_HZ) -> float:
    """How noisy a joint is (section 2.6, step 4: "stop increasing Mbar when robot joints become
    noisy"): the RMS of the commanded torque above ``cutoff_hz`` over its RMS below it (its mean
    removed; one FFT of the whole run, Parseval's split of the energy at the cut-off).

    Why this measure: TDE's noise is the encoder's quantisation differenced twice (eq. 24) and
    scaled by Mbar, ``Mbar q / L^2`` per count, white before the loop shapes it and rising towards the
    Nyquist frequency as the TDE loop's own poles (at fs/4 for the pure estimate) approach the unit
    circle; the torque the task needs (the trajectory, the target dynamics' omega_d, the Coulomb
    reversals) lies below a few tens of Hz. A cut-off of 100 Hz (ten times the Table 1 trajectory's
    content, a fifth of the 500 Hz Nyquist frequency) splits the two, and the ratio is an inverse
    signal-to-noise ratio of the actuator command: 0.1 is noise at a tenth (-20 dB) of the torque
    that does the work. A run without torque below the cut-off (nothing to do) is infinitely noisy
    if it has any above it, and 0 if it has none."""
    x = np.asarray(torque, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 4:
        return 0.0
    spectrum = np.abs(np.fft.rfft(x - x.mean())) ** 2
    freq = np.fft.rfftfreq(x.size, 1.0 / rate_hz)
    high = float(np.sum(spectrum[freq >= cutoff_hz]))
    low = float(np.sum(spectrum[freq < cutoff_hz]))
    if low == 0.0:
        return math.inf if high > 0.0 else 0.0
    return math.sqrt(high / low)


def joint_errors(log: RunLog, exp: Experiment | None = None) -> np.ndarray:
    """The tracking error theta_d - theta per tick and joint, (n ticks, joints): the logged ``error``
    for one joint; for n the recorded trajectory sampled at each tick's t against ``theta_1..n``
    (the log keeps only the error's norm)."""
    layout = log.layout
    if layout.joints == 1:
        return log.column(tick.ERROR)[:, None]
    exp = exp if exp is not None else recorded_experiment(log)
    if exp is None:
        raise LogFileError(f"{log.path}: no readable recorded configuration for the joints' desired positions")
    traj = make_trajectory(exp.trajectory)
    theta = np.column_stack([log.column(name) for name in layout.positions])
    desired = np.array([np.broadcast_to(traj.sample(float(t))[0], (layout.joints,)) for t in log.column("t")])
    return np.asarray(desired - theta)


def joint_figures(log: RunLog, cutoff_hz: float = NOISE_CUTOFF_HZ) -> list[dict[str, float]]:
    """Per joint: max / mean / RMS |error| (rad), the torque noise ratio above ``cutoff_hz`` and the peak
    |torque| (Nm), from the tick table."""
    t = log.column("t")
    rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1000.0
    errors = joint_errors(log)
    out = []
    for j, name in enumerate(log.layout.torques):
        e = np.abs(errors[:, j])
        tau = log.column(name)
        out.append({"max_abs_error_rad": float(e.max()) if e.size else math.nan,
                    "mean_abs_error_rad": float(e.mean()) if e.size else math.nan,
                    "rms_error_rad": float(np.sqrt(np.mean(e * e))) if e.size else math.nan,
                    "noise_ratio": torque_noise_ratio(tau, rate, cutoff_hz),
                    "peak_torque_nm": float(np.nanmax(np.abs(tau))) if tau.size else math.nan})
    return out


def case_metrics(log: RunLog) -> dict[str, Any]:
    """A run's figures from its tick table (never from its summary, so a truncated log works too)."""
    f = run_figures(log)
    out = {k: f[k] for k in ("rms_torque_nm", "peak_ivf_torque_nm", "ticks")}
    out.update({k: v for k, v in f.items() if k.startswith(("max_abs_error_", "mean_abs_error_", "rms_error_"))})
    out["peak_torque_nm"] = _peak(log, tick.TORQUE)
    out["peak_injection_torque_nm"] = _peak(log, "injection_torque")
    if log.ticks.shape[0] > 1 and not log.controller.startswith("cartesian"):
        rate = 1.0 / float(np.median(np.diff(log.column("t"))))
        out["torque_noise_ratio"] = max(torque_noise_ratio(log.column(n), rate) for n in log.layout.torques)
    exp = recorded_experiment(log)
    if exp is not None and log.controller.startswith("cartesian"):
        coop = cooperation_metrics(log, exp)
        if coop is not None:
            out["cooperation"] = coop
    elif exp is not None and exp.experiment.task == "impedance" and exp.plant.joints == 1:
        contact = contact_metrics(log, exp)
        if contact is not None:
            out["contact"] = contact
    if log.fault is not None:
        out["fault"] = log.fault.get("message") or log.fault.get("cause") or "fault"
    elif log.truncated or log.damaged:
        out["fault"] = f"{'damaged' if log.damaged else 'truncated'} log ({log.problem})"
    return out

def _peak(log: RunLog, name: str) -> float | None:
    if not log.has(name):
        return None
    a = log.column(name)
    a = a[np.isfinite(a)]
    return float(np.abs(a).max()) if a.size else None

def recorded_experiment(log: RunLog) -> Experiment | None:
    try:
        return experiment_from_dict(log.config, f"{log.path} (recorded config)")
    except (ConfigError, LogFileError):
        return None

def impedance_stiffness(exp: Any, controller: str) -> float | None:
    """K_d of a single-joint impedance law (eq. 9), or None for the other laws."""
    cfg = getattr(exp.controllers, controller, None) if exp is not None else None
    if not isinstance(cfg, ImpedanceConfig):
        return None
    return float(impedance_gains(cfg, 1)[2])

def contact_metrics(log: RunLog, exp: Any) -> dict[str, Any] | None:
    """How the run's contact compares with the target impedance (eq. 9) once it has settled.

    At rest in contact eq. (9) reduces to ``K_d (theta_d - theta) + tau_s = 0``: the F/T frames'
    interaction torque should equal ``-K_d (theta_d - theta)``. Over the last ``SETTLE_WINDOW_S``
    (a quarter of the run if it is shorter than 2 s): the mean measured and predicted ``tau_s``,
    the mean |residual|, the standard deviation of ``tau_s`` and the fraction of ticks in contact;
    over the whole run: the most negative ``tau_s`` and the RMS of the sliding variable ``s``.
    """
    kd = impedance_stiffness(exp, log.controller)
    n = log.ticks.shape[0]
    if kd is None or n == 0:
        return None
    rate = exp.experiment.rate_hz
    window = SETTLE_WINDOW_S if n / rate >= 2.0 else n / rate / 4.0
    w = max(1, int(round(window * rate)))
    theta, theta_d, tau_s = log.column(tick.POSITION)[-w:], log.column(tick.DESIRED)[-w:], log.column(tick.INTERACTION)[-w:]
    predicted = -kd * (theta_d - theta)
    out: dict[str, Any] = {
        "kd_nm_per_rad": kd,
        "settle_window_s": w / rate,
        "interaction_torque_settled_nm": float(np.mean(tau_s)),
        "predicted_interaction_torque_nm": float(np.mean(predicted)),
        "impedance_residual_nm": float(np.mean(np.abs(tau_s - predicted))),
        "interaction_torque_std_nm": float(np.std(tau_s)),
        "peak_interaction_torque_nm": float(np.min(log.column("interaction_torque"))),
        "rms_sliding_rad_s": None,
        "contact_fraction": None,
    }
    if log.has("sliding"):
        s = log.column("sliding")
        out["rms_sliding_rad_s"] = float(math.sqrt(float(np.mean(s * s))))
    wall = exp.plant.wall
    if wall is not None:
        out["contact_fraction"] = float(np.mean(theta > wall.position))
    return out

def impedance_error_norm(log: RunLog, band: float = IMPEDANCE_BAND_S) -> np.ndarray:
    """|e_imp| per tick, e_imp = M_xd (xdd_d - xdd) + B_xd (xd_d - xd) + K_xd (x_d - x) + F_s, averaged
    over the last ``band`` s (causal; 0: per tick). Per tick it is dominated by the double differencing
    of quantised encoder positions (one count moves the tip ~4 um: ~80 N of M_xd xdd); since
    e_imp = M_xd ds/dt (eq. 20), the 0.1 s average is M_xd (s(t) - s(t - 0.1 s)) / 0.1 s, the band of
    the interaction."""
    rate = 1.0 / float(np.median(np.diff(log.column("t")))) if log.ticks.shape[0] > 1 else 1000.0
    w = max(1, int(round(band * rate)))
    window = np.ones(w) / w
    n = log.ticks.shape[0]
    ex = np.convolve(log.column("e_imp_x"), window)[:n]
    ey = np.convolve(log.column("e_imp_y"), window)[:n]
    norm: np.ndarray = np.hypot(ex, ey)
    return norm

def cooperation_phases(exp: Any) -> dict[str, tuple[float, float]]:
    """Free space (the circle and the rest after it, until the person first pushes), the push, and the
    last second of the longest constant push (where the arm should sit at F / K_xd)."""
    end = exp.experiment.duration
    human = exp.plant.human
    points = list(human.points) if human is not None else []
    first = next((t for t, f in points if f != 0.0), end)
    start = max((t for t, _ in points if t < first), default=first)
    free = (0.0, start)
    holds = [(a[0], b[0], a[1]) for a, b in zip(points, points[1:]) if a[1] == b[1] and a[1] != 0.0]
    steady = max(holds, key=lambda h: h[1] - h[0], default=None)
    out = {"free": free, "pushed": (start, end)}
    if steady is not None:
        out["steady"] = (max(steady[0], steady[1] - 1.0), steady[1])
    return out

def cooperation_metrics(log: RunLog, exp: Any) -> dict[str, Any] | None:
    """Section 6's figures of merit from the tick table: the circle's max tracking error in free space
    (Fig. 10b), the RMS impedance error while pushed (Fig. 10d), and the steady displacement along
    the push against the target spring's F / K_xd."""
    if not (log.has("x") and log.has("e_imp_x")) or log.ticks.shape[0] == 0:
        return None
    t = log.column("t")
    x, y, xd, yd = (log.column(n) for n in ("x", "y", "x_d", "y_d"))
    phases = cooperation_phases(exp)
    out: dict[str, Any] = {"phases_s": phases}
    a, b = phases["free"]
    free = (t >= a) & (t < b)
    err = np.hypot(xd - x, yd - y)
    out["free_max_tracking_error_m"] = float(err[free].max()) if free.any() else None
    a, b = phases["pushed"]
    pushed = (t >= a) & (t < b)
    # every averaging window, so that the choice of the 0.1 s band is visible, not hidden
    by_window = {f"{band:g}": float(np.sqrt(np.mean(impedance_error_norm(log, band)[pushed] ** 2)))
                 for band in IMPEDANCE_WINDOWS_S} if pushed.any() else None
    out["pushed_rms_impedance_error_n"] = by_window[f"{IMPEDANCE_BAND_S:g}"] if by_window else None
    out["pushed_rms_impedance_error_by_window_n"] = by_window
    if log.has("s_x"):
        s = np.hypot(log.column("s_x"), log.column("s_y"))
        out["pushed_rms_sliding_m_s"] = float(np.sqrt(np.mean(s[pushed] ** 2))) if pushed.any() else None
    if "steady" in phases and exp.plant.human is not None:
        a, b = phases["steady"]
        hold = (t >= a) & (t <= b)
        d = np.array(exp.plant.human.direction, dtype=float)
        d /= np.linalg.norm(d)
        stiffness = np.array(getattr(exp.controllers, log.controller).stiffness, dtype=float)
        force = np.array([log.column("force_x")[hold].mean(), log.column("force_y")[hold].mean()])
        disp = np.array([(x - xd)[hold].mean(), (y - yd)[hold].mean()])
        along = float(disp @ d)
        expected = float((force / stiffness) @ d)
        out.update({"steady_force_n": float(force @ d), "steady_displacement_m": along,
                    "target_displacement_m": expected, "steady_relative_error": along / expected - 1.0})
    return out
