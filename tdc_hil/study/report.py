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

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tdc_hil.config.experiment import Experiment
from tdc_hil.config.paths import CONTROLLER_SHORTHAND, exists, for_controller, unit_of, value_at
from tdc_hil.errors import UserError
from tdc_hil.logs.metrics import TrackingError
from tdc_hil.logs.reader import RunLog, read_log
from tdc_hil.study import figures as F
from tdc_hil.study.measures import case_metrics, impedance_stiffness, recorded_experiment
from tdc_hil.study.naming import axis_label, figure_numbers, format_value, law_label, safe, value_label
from tdc_hil.study.tables import fmt


@dataclass
class CaseRecord:
    name: str
    path: Path
    rel: str
    log: RunLog
    exp: Experiment | None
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
    reference: bool = False
    """A law without the swept ``controller.KEY``: run once, drawn as a horizontal line."""
    extra: dict[str, Any] = field(default_factory=dict)

def lacks_parameter(parameter: str, controller: str) -> bool:
    """Whether the swept ``controller.KEY`` names nothing of this law (a reference case of the sweep)."""
    return parameter.split(".")[0] == CONTROLLER_SHORTHAND and not exists(for_controller(parameter, controller))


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
    base = Path(log_dir)
    records = []
    for p in paths:
        path = Path(p)
        log = read_log(path, frames=False)
        config = log.config
        sweep = config.get("sweep") if isinstance(config.get("sweep"), dict) else None
        parameter = sweep.get("parameter") if sweep else None
        reference = bool(parameter) and lacks_parameter(str(parameter), log.controller)
        value = value_at(config, for_controller(parameter, log.controller)) if parameter and not reference else None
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
        exp = recorded_experiment(log)
        records.append(CaseRecord(
            name=path.stem, path=path, rel=rel, log=log, exp=exp, controller=log.controller,
            experiment=log.experiment, description=str(config.get("experiment", {}).get("description", "")),
            figure=str(sweep.get("figure") or "") if sweep else "", parameter=parameter, value=value, order=order,
            metrics=case_metrics(log), kd=impedance_stiffness(exp, log.controller), reference=reference))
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

def _status(r: CaseRecord) -> str:
    fault = r.metrics.get("fault")
    return "ok" if not fault else f"fault: {str(fault).replace('|', '/')}"

def md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" if i < 2 else "---:" for i in range(len(headers))) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)

def case_table(cases: Sequence[CaseRecord]) -> str:
    param = next((c.parameter for c in cases if c.parameter), None)
    headers = ["case", "law"]
    if param:
        unit = unit_of(param, cases[0].controller)
        headers.append(f"{param}{f' [{unit}]' if unit else ''}")
    unit = TrackingError.from_json(cases[0].metrics).unit if cases else "rad"
    headers += [rf"max \|e\| [{unit}]", rf"mean \|e\| [{unit}]", f"RMS e [{unit}]", "RMS torque [Nm]",
                r"peak \|IVF\| [Nm]", "ticks", "status"]
    rows = []
    for c in cases:
        m = c.metrics
        row = [f"`{c.name}`", law_label(c.controller)]
        if param:
            row.append("reference" if c.reference else format_value(c.value) or str(c.value))
        e = TrackingError.from_json(m)
        row += [fmt(e.max, ".6f"), fmt(e.mean, ".6f"), fmt(e.rms, ".6f"),
                fmt(m["rms_torque_nm"], ".3f"), fmt(m["peak_ivf_torque_nm"], ".3f"), str(m["ticks"]), _status(c)]
        rows.append(row)
    return md_table(headers, rows)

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
        rows.append([f"`{c.name}`", law_label(c.controller), fmt(k["interaction_torque_settled_nm"], ".3f"),
                     fmt(k["predicted_interaction_torque_nm"], ".3f"), fmt(k["impedance_residual_nm"], ".3f"),
                     fmt(k["interaction_torque_std_nm"], ".3f"), fmt(100.0 * frac if frac is not None else None, ".1f"),
                     fmt(k["peak_interaction_torque_nm"], ".2f"), fmt(k["rms_sliding_rad_s"], ".4f")])
    return md_table(headers, rows) if rows else ""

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
            return " / ".join(fmt(w.get(band), ".2f") for band in ("0", "0.01", "0.05")) if w else "-"

        rows.append([f"`{c.name}`", law_label(c.controller), fmt(mm(k["free_max_tracking_error_m"]), ".3f"),
                     fmt(k["pushed_rms_impedance_error_n"], ".3f"), windows(k.get("pushed_rms_impedance_error_by_window_n")),
                     fmt(mm(k.get("pushed_rms_sliding_m_s")), ".3f"),
                     fmt(k.get("steady_force_n"), ".2f"), fmt(mm(k.get("steady_displacement_m")), ".3f"),
                     fmt(mm(k.get("target_displacement_m")), ".3f"), fmt(None if rel is None else 100.0 * rel, ".1f")])
    return md_table(headers, rows) if rows else ""

def _group_header(name: str, cases: Sequence[CaseRecord]) -> list[str]:
    first = cases[0]
    title = f"## {name}" + (f" ({first.figure})" if first.figure else "")
    out = [title, ""]
    if first.description:
        out += [first.description, ""]
    cfg = first.log.config
    exp_cfg = cfg.get("experiment", {})
    bits = []
    if first.parameter:
        values = list(dict.fromkeys(format_value(c.value) or str(c.value) for c in cases if not c.reference))
        unit = unit_of(first.parameter, first.controller)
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
                      f"{fmt(cases[0].metrics.get('contact', {}).get('settle_window_s'), '.2f')} s; residual "
                      r"$\tau_s + K_d(\theta_d-\theta)$, zero at rest on the target impedance, eq. 9; "
                      "s of eq. 20 over the whole run):", "", contact, ""]
        for png, caption in figures.get(name, []):
            lines += [f"![{caption}]({png})", ""]
        lines += ["Logs: " + ", ".join(f"`{c.rel}`" for c in cases), ""]
    return "\n".join(lines).rstrip("\n") + "\n"

def build_figures(groups: Sequence[tuple[str, list[CaseRecord]]]) -> list[tuple[str, str, str, Any]]:
    """(experiment, file name, caption, Figure) for every figure of every experiment."""
    out: list[tuple[str, str, str, Any]] = []
    for name, cases in groups:
        first = cases[0]
        stem = safe(name)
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
        for name, png, caption, fig in build_figures(groups):
            try:
                F.save(fig, str(out / png))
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
