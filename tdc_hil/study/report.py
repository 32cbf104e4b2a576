"""``tdc-hil report``: a sweep's report (``report.md`` and PNG figures) from its MCAP logs alone.

``tdc-hil sweep`` calls the same code after its runs, so ``tdc-hil report DIR`` on the logs of a
sweep regenerates the very same table without running anything. Each log is read with
:func:`tdc_hil.logs.reader.read_log`; the case's swept value, law, figure and units come from the
resolved configuration recorded in the log, every number from its tick table.

The markdown has one section per experiment (the cases of a sweep, in the sweep's order): a table
of max/mean/RMS |error|, RMS torque, peak IVF torque and ticks per case and, for an impedance task,
a table of the contact figures (settled interaction torque against the target impedance's static
prediction ``tau_s = -K_d (theta_d - theta)``, the spread, the time in contact and the RMS of the
sliding variable ``s`` of eq. (20), which the chapter calls a measure of impedance error).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tdc_hil.errors import ConfigError, LogFileError, UserError
from tdc_hil.logs.reader import RunLog, read_log

SETTLE_WINDOW_S = 0.5
SYMBOLS = {"plant.coulomb": r"$C_c$", "plant.viscous": r"$C_v$", "controller.gamma": r"$\Gamma$",
           "controller.mbar": r"$\bar{M}$"}
TEXT_SYMBOLS = {"plant.coulomb": "Cc", "plant.viscous": "Cv", "controller.gamma": "Gamma", "controller.mbar": "Mbar"}


# ----------------------------------------------------------------------------------- figures
def case_metrics(log: RunLog) -> dict[str, Any]:
    """A run's figures from its tick table (never from its summary, so a truncated log works too)."""
    from tdc_hil.logs.compare import run_figures

    f = run_figures(log)
    out = {k: f[k] for k in ("rms_torque_nm", "peak_ivf_torque_nm", "ticks")}
    out.update({k: v for k, v in f.items() if k.startswith(("max_abs_error_", "mean_abs_error_", "rms_error_"))})
    out["peak_torque_nm"] = _peak(log, "torque")
    out["peak_injection_torque_nm"] = _peak(log, "injection_torque")
    exp = _experiment(log)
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
    elif log.truncated:
        out["fault"] = f"truncated log ({log.problem})"
    return out


def _peak(log: RunLog, name: str) -> float | None:
    if not log.has(name):
        return None
    a = log.column(name)
    a = a[np.isfinite(a)]
    return float(np.abs(a).max()) if a.size else None


def _experiment(log: RunLog) -> Any:
    from tdc_hil.config.files import experiment_from_dict

    try:
        return experiment_from_dict(log.config, f"{log.path} (recorded config)")
    except (ConfigError, LogFileError):
        return None


def _kd(exp: Any, controller: str) -> float | None:
    """K_d of a single-joint impedance law (eq. 9), or None for the other laws."""
    from tdc_hil.config.experiment import ImpedanceConfig
    from tdc_hil.laws.tdc import impedance_gains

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
    kd = _kd(exp, log.controller)
    n = log.ticks.shape[0]
    if kd is None or n == 0:
        return None
    rate = exp.experiment.rate_hz
    window = SETTLE_WINDOW_S if n / rate >= 2.0 else n / rate / 4.0
    w = max(1, int(round(window * rate)))
    theta, theta_d, tau_s = log.column("theta")[-w:], log.column("theta_d")[-w:], log.column("interaction_torque")[-w:]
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


IMPEDANCE_BAND_S = 0.1


IMPEDANCE_WINDOWS_S = (0.0, 0.01, 0.05, IMPEDANCE_BAND_S)  # reported side by side: 0 = per tick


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
    return np.hypot(ex, ey)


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


# ----------------------------------------------------------------------------------- records
@dataclass
class CaseRecord:
    name: str
    path: Path
    rel: str
    log: RunLog
    exp: Any
    controller: str
    experiment: str
    description: str
    figure: str
    parameter: str | None
    value: Any
    order: tuple[Any, ...]
    metrics: dict[str, Any]
    label: str = ""
    value_label: str = ""
    kd: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def find_logs(log_dir: str | Path) -> list[Path]:
    """Every ``*.mcap`` below ``log_dir`` (not in hidden folders such as a sweep's ``.partial``)."""
    d = Path(log_dir)
    if not d.exists():
        raise UserError(f"{d}: no such directory")
    if not d.is_dir():
        raise UserError(f"{d}: is not a directory")
    found = sorted(p for p in d.rglob("*.mcap")
                   if p.is_file() and not any(part.startswith(".") for part in p.relative_to(d).parts[:-1]))
    if not found:
        raise UserError(f"{d}: no MCAP logs (*.mcap) below this directory")
    return found


def collect_records(paths: Sequence[str | Path], log_dir: str | Path) -> list[CaseRecord]:
    """Read each log into a record (its case, swept value and figures)."""
    from tdc_hil.study.sweep import format_value, parameter_value

    base = Path(log_dir)
    records = []
    for p in paths:
        path = Path(p)
        log = read_log(path, frames=False)
        config = log.config
        sweep = config.get("sweep") if isinstance(config.get("sweep"), dict) else None
        parameter = sweep.get("parameter") if sweep else None
        value = parameter_value(config, parameter, log.controller)
        order: tuple[Any, ...] = (1 << 30, 1 << 30, path.name)
        if sweep:
            shown = [format_value(v) for v in sweep.get("values") or []]
            laws = list(sweep.get("controllers") or config.get("experiment", {}).get("controllers") or [])
            vi = shown.index(format_value(value)) if parameter and format_value(value) in shown else 0
            ci = laws.index(log.controller) if log.controller in laws else len(laws)
            order = (vi, ci, path.name)
        try:
            rel = str(path.resolve().relative_to(base.resolve()))
        except ValueError:
            rel = str(path)
        exp = _experiment(log)
        records.append(CaseRecord(
            name=path.stem, path=path, rel=rel, log=log, exp=exp, controller=log.controller,
            experiment=log.experiment, description=str(config.get("experiment", {}).get("description", "")),
            figure=str(sweep.get("figure") or "") if sweep else "", parameter=parameter, value=value, order=order,
            metrics=case_metrics(log), kd=_kd(exp, log.controller)))
    return records


def group_records(records: Sequence[CaseRecord]) -> list[tuple[str, list[CaseRecord]]]:
    """Records by experiment (sorted by name), each in its sweep's order; labels filled in."""
    groups: dict[str, list[CaseRecord]] = {}
    for r in records:
        groups.setdefault(r.experiment, []).append(r)
    out = []
    for name in sorted(groups, key=_natural):
        cases = sorted(groups[name], key=lambda r: r.order)
        laws = {r.controller for r in cases}
        for r in cases:
            r.value_label = value_label(r.parameter, r.value, r.controller)
            law = law_label(r.controller)
            r.label = f"{r.value_label}, {law}" if r.value_label and len(laws) > 1 else (r.value_label or law)
        out.append((name, cases))
    return out


def _natural(text: str) -> list[Any]:
    """``paper_fig4`` before ``paper_fig12``."""
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text)]


# ------------------------------------------------------------------------------------ labels
def law_label(name: str) -> str:
    return {"pid": "PID", "afc": "PID + AFC", "ifbic": "IFBIC", "tdcivf": "TDCIVF", "cartesian_ifbic": "Cartesian IFBIC",
            "cartesian_tdcivf": "Cartesian TDCIVF"}.get(name, name)


def parameter_unit(parameter: str | None, controller: str = "tdcivf") -> str:
    """The unit the schema gives the parameter's field (``Nm`` for plant.coulomb), or ''."""
    import dataclasses
    import typing

    from tdc_hil.config.experiment import Experiment

    if not parameter:
        return ""
    parts = parameter.split(".")
    if parts[0] == "controller":
        parts = ["controllers", controller, *parts[1:]]
    tp: Any = Experiment
    meta: Any = {}
    for part in parts:
        options = [a for a in (typing.get_args(tp) or (tp,)) if dataclasses.is_dataclass(a)]
        for cls in options:
            hints = typing.get_type_hints(cls)
            fields = {f.name: f for f in dataclasses.fields(cls)}
            if part in fields:
                tp, meta = hints[part], fields[part].metadata
                break
        else:
            return ""
    return str(meta.get("unit", "")) if meta else ""


def value_label(parameter: str | None, value: Any, controller: str) -> str:
    """``$C_c$ = 20 Nm`` (mathtext for the figures)."""
    from tdc_hil.study.sweep import format_value

    if parameter is None:
        return ""
    symbol = SYMBOLS.get(parameter, parameter.split(".")[-1])
    unit = parameter_unit(parameter, controller)
    shown = format_value(value) or str(value)
    return f"{symbol} = {shown}{' ' + unit if unit else ''}"


def axis_label(parameter: str, controller: str) -> str:
    unit = parameter_unit(parameter, controller) or "-"
    name = {"plant.coulomb": "Coulomb friction", "plant.viscous": "viscous friction",
            "controller.gamma": "IVF gain", "controller.mbar": "TDE inertia"}.get(parameter, parameter)
    return f"{name} {SYMBOLS.get(parameter, '')} [{unit}]".replace("  ", " ")


def figure_numbers(figure: str) -> set[int]:
    """The chapter's figure numbers a ``sweep.figure`` text names (``"Fig. 4b, 4c"`` -> {4})."""
    return {int(n) for n in re.findall(r"\d+", figure)}


# ---------------------------------------------------------------------------------- markdown
def _f(v: Any, spec: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else format(v, spec)
    return str(v)


def _status(r: CaseRecord) -> str:
    fault = r.metrics.get("fault")
    return "ok" if not fault else f"fault: {str(fault).replace('|', '/')}"


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" if i < 2 else "---:" for i in range(len(headers))) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def case_table(cases: Sequence[CaseRecord]) -> str:
    param = next((c.parameter for c in cases if c.parameter), None)
    headers = ["case", "law"]
    if param:
        unit = parameter_unit(param, cases[0].controller)
        headers.append(f"{param}{f' [{unit}]' if unit else ''}")
    from tdc_hil.logs.metrics import tracking

    unit = tracking(cases[0].metrics)[3] if cases else "rad"
    headers += [rf"max \|e\| [{unit}]", rf"mean \|e\| [{unit}]", f"RMS e [{unit}]", "RMS torque [Nm]",
                r"peak \|IVF\| [Nm]", "ticks", "status"]
    rows = []
    for c in cases:
        from tdc_hil.study.sweep import format_value

        m = c.metrics
        row = [f"`{c.name}`", law_label(c.controller)]
        if param:
            row.append(format_value(c.value) or str(c.value))
        mx, mean, rms, _ = tracking(m)
        row += [_f(mx, ".6f"), _f(mean, ".6f"), _f(rms, ".6f"),
                _f(m["rms_torque_nm"], ".3f"), _f(m["peak_ivf_torque_nm"], ".3f"), str(m["ticks"]), _status(c)]
        rows.append(row)
    return _md_table(headers, rows)


def contact_table(cases: Sequence[CaseRecord]) -> str:
    headers = ["case", "law", r"settled $\tau_s$ [Nm]", r"predicted $-K_d(\theta_d-\theta)$ [Nm]",
               r"mean \|residual\| [Nm]", r"std $\tau_s$ [Nm]", "in contact [%]", r"min $\tau_s$ [Nm]",
               "RMS s [rad/s]"]
    rows = []
    for c in cases:
        k = c.metrics.get("contact")
        if not k:
            continue
        frac = k["contact_fraction"]
        rows.append([f"`{c.name}`", law_label(c.controller), _f(k["interaction_torque_settled_nm"], ".3f"),
                     _f(k["predicted_interaction_torque_nm"], ".3f"), _f(k["impedance_residual_nm"], ".3f"),
                     _f(k["interaction_torque_std_nm"], ".3f"), _f(100.0 * frac if frac is not None else None, ".1f"),
                     _f(k["peak_interaction_torque_nm"], ".2f"), _f(k["rms_sliding_rad_s"], ".4f")])
    return _md_table(headers, rows) if rows else ""


def cooperation_table(cases: Sequence[CaseRecord]) -> str:
    headers = ["case", "law", "free space: max \\|x_d - x\\| [mm]", "pushed: RMS \\|e_imp\\| (0.1 s) [N]",
               "the same per tick / 10 ms / 50 ms [N]", "pushed: RMS \\|s\\| [mm/s]", "steady push [N]", "displacement [mm]", "F / K_xd [mm]", "error [%]"]
    rows = []
    for c in cases:
        k = c.metrics.get("cooperation")
        if not k:
            continue
        rel = k.get("steady_relative_error")

        def mm(v: float | None) -> float | None:
            return None if v is None else 1000.0 * v

        def windows(w: dict[str, float] | None) -> str:
            return " / ".join(_f(w.get(band), ".2f") for band in ("0", "0.01", "0.05")) if w else "-"

        rows.append([f"`{c.name}`", law_label(c.controller), _f(mm(k["free_max_tracking_error_m"]), ".3f"),
                     _f(k["pushed_rms_impedance_error_n"], ".3f"), windows(k.get("pushed_rms_impedance_error_by_window_n")),
                     _f(mm(k.get("pushed_rms_sliding_m_s")), ".3f"),
                     _f(k.get("steady_force_n"), ".2f"), _f(mm(k.get("steady_displacement_m")), ".3f"),
                     _f(mm(k.get("target_displacement_m")), ".3f"), _f(None if rel is None else 100.0 * rel, ".1f")])
    return _md_table(headers, rows) if rows else ""


def _group_header(name: str, cases: Sequence[CaseRecord]) -> list[str]:
    from tdc_hil.study.sweep import format_value

    first = cases[0]
    title = f"## {name}" + (f" ({first.figure})" if first.figure else "")
    out = [title, ""]
    if first.description:
        out += [first.description, ""]
    cfg = first.log.config
    exp_cfg = cfg.get("experiment", {})
    bits = []
    if first.parameter:
        values = list(dict.fromkeys(format_value(c.value) or str(c.value) for c in cases))
        unit = parameter_unit(first.parameter, first.controller)
        bits.append(f"swept `{first.parameter}` over {', '.join(values)}{' ' + unit if unit else ''}")
    bits.append("laws " + ", ".join(dict.fromkeys(law_label(c.controller) for c in cases)))
    duration, rate = (format_value(exp_cfg.get(k)) or "?" for k in ("duration", "rate_hz"))
    bits.append(f"{duration} s at {rate} Hz, task {exp_cfg.get('task', '?')}")
    bits.append(f"mode {first.log.run.get('mode', '?')}, bus {first.log.run.get('bus', '?')}")
    source = first.log.run.get("experiment_file")
    if source:
        bits.append(f"from `{source}`")
    out += ["; ".join(bits) + ".", ""]
    return out


def render_markdown(groups: Sequence[tuple[str, list[CaseRecord]]],
                    figures: dict[str, list[tuple[str, str]]]) -> str:
    """``report.md``: per experiment, the case table, the contact table and the figures."""
    total = sum(len(c) for _, c in groups)
    lines = ["# tdc-hil report", "",
             f"{total} run{'s' if total != 1 else ''} in {len(groups)} experiment{'s' if len(groups) != 1 else ''}, "
             "every figure computed from the MCAP tick tables (`tdc-hil report DIR` regenerates this file).", ""]
    for name, cases in groups:
        lines += _group_header(name, cases)
        lines += [case_table(cases), ""]
        coop = cooperation_table(cases)
        if coop:
            lines += ["Cooperation (section 6): free space = the circle and the rest after it; pushed = while the "
                      "person pushes; the impedance error averaged over 0.1 s (see `impedance_error_norm`); steady "
                      "= the last second of the longest constant push, against the target spring F / K_xd:", "",
                      coop, ""]
        contact = contact_table(cases)
        if contact:
            lines += ["Contact against the target impedance (settled: the last "
                      f"{_f(cases[0].metrics.get('contact', {}).get('settle_window_s'), '.2f')} s; residual "
                      r"$\tau_s + K_d(\theta_d-\theta)$, zero at rest on the target impedance, eq. 9; "
                      "s of eq. 20 over the whole run):", "", contact, ""]
        for png, caption in figures.get(name, []):
            lines += [f"![{caption}]({png})", ""]
        lines += ["Logs: " + ", ".join(f"`{c.rel}`" for c in cases), ""]
    return "\n".join(lines).rstrip("\n") + "\n"


# ----------------------------------------------------------------------------------- figures
def build_figures(groups: Sequence[tuple[str, list[CaseRecord]]]) -> list[tuple[str, str, str, Any]]:
    """(experiment, file name, caption, Figure) for every figure of every experiment."""
    from tdc_hil.study import figures as F
    from tdc_hil.study.sweep import _safe

    out: list[tuple[str, str, str, Any]] = []
    for name, cases in groups:
        first = cases[0]
        stem = _safe(name)
        label = first.figure or name
        nums = figure_numbers(first.figure)
        task = first.exp.experiment.task if first.exp is not None else "motion"
        if first.controller.startswith("cartesian"):
            out.append((name, f"{stem}_responses.png", f"{label}: position and force responses (Figs. 8, 9)",
                        F.cooperation_figure(cases, f"{label}: position and force responses")))
            out.append((name, f"{stem}_circle.png", f"{label}: the circle in free space (Fig. 10b)",
                        F.circle_figure(cases, f"{label}: free-space circle")))
            out.append((name, f"{stem}_impedance_error.png", f"{label}: impedance error (Fig. 10d)",
                        F.impedance_error_figure(cases, f"{label}: impedance error")))
            continue
        if task == "impedance":
            out.append((name, f"{stem}_contact.png", f"{label}: position against the wall and interaction torque",
                        F.contact_figure(cases, f"{label}: {name}, impedance control against the wall")))
            continue
        if first.parameter is not None:  # without a parameter the Fig. 12 figure below has the errors
            out.append((name, f"{stem}_errors.png", f"{label}: tracking error against time",
                        F.errors_figure(cases, f"{label}: tracking error, {name}")))
        numeric = {float(c.value) for c in cases if isinstance(c.value, (int, float)) and not isinstance(c.value, bool)}
        if first.parameter and len(numeric) >= 2:
            out.append((name, f"{stem}_metrics.png", f"{label}: max and mean |error| against {first.parameter}",
                        F.metrics_figure(cases, f"{label}: {name}", axis_label(first.parameter, first.controller))))
        if 7 in nums:
            out.append((name, f"{stem}_ivf.png", f"{label}: injection and IVF torque against time",
                        F.ivf_figure([c for c in cases if c.log.has("ivf_torque")], f"{label}: TDCIVF control input")))
        if first.parameter is None:
            out.append((name, f"{stem}_trajectory.png", f"{label}: desired trajectory and tracking errors",
                        F.trajectory_figure(cases, f"{label}: {name}")))
    return out


def write_report(records: Sequence[CaseRecord], out_dir: str | Path) -> dict[str, Any]:
    """Write ``report.md`` and the PNGs into ``out_dir``; returns their paths (and notes)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create directory: {exc.strerror}") from exc
    groups = group_records(records)
    notes: list[str] = []
    captions: dict[str, list[tuple[str, str]]] = {}
    written: list[str] = []
    try:
        import matplotlib  # noqa: F401 - only to know whether the figures can be drawn
    except ImportError:
        notes.append("the report's PNG figures need matplotlib (pip install 'tdc-hil[plot]'); wrote the tables only")
    else:
        from tdc_hil.study.figures import save

        for name, png, caption, fig in build_figures(groups):
            try:
                save(fig, str(out / png))
            except (OSError, ValueError) as exc:
                raise UserError(f"{out / png}: cannot write the figure: {getattr(exc, 'strerror', None) or exc}") from exc
            captions.setdefault(name, []).append((png, caption))
            written.append(str(out / png))
    path = out / "report.md"
    try:
        path.write_text(render_markdown(groups, captions), encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror}") from exc
    return {"report": str(path), "figures": written, "notes": notes}


def report_command(log_dir: str, out: str | None = None) -> dict[str, Any]:
    """``tdc-hil report LOG_DIR [--out DIR]``: the report from the logs below LOG_DIR."""
    paths = find_logs(log_dir)
    records = collect_records(paths, log_dir)
    result = write_report(records, out or Path(log_dir) / "report")
    result["logs"] = [str(p) for p in paths]
    result["cases"] = [{"experiment": r.experiment, "name": r.name, "controller": r.controller,
                        "params": {r.parameter: r.value} if r.parameter else {}, **{k: v for k, v in r.metrics.items()},
                        "mcap": str(r.path)} for _, g in group_records(records) for r in g]
    return result
