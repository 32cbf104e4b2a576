"""The report of ``tdc-hil tune``: ``report.md`` and its figures, from the procedure's document.

Figures (matplotlib's object API, the conventions of :mod:`tdc_hil.study.figures`): step 4's noise
ratio and error against Mbar with the noise threshold and the chosen Mbar, step 5's error and noise
against Gamma with the chosen Gamma, and the error reached against the runs spent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tdc_hil.errors import UserError
from tdc_hil.study.figures import finish, new_figure, save
from tdc_hil.study.naming import law_label
from tdc_hil.study.report import md_table
from tdc_hil.study.tables import error_key, fmt

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MARKERS = "os^d"


def _gain(c: dict[str, Any], key: str, j: int) -> float:
    v = c["gains"][key]
    return float(v[j] if isinstance(v, list) else v)


def _joints(doc: dict[str, Any]) -> int:
    return len(doc["result"]["joints"]) or 1


def best_so_far(doc: dict[str, Any], key: str) -> list[float]:
    """The error reached after each run of a procedure (in the order run): the best of the runs so far
    that kept its limits (no fault, every joint's noise ratio at most the threshold, its peak torque
    below the torque limit: a run ahead of a stop that broke them reached nothing)."""
    threshold = doc["settings"]["noise_threshold"]
    limit = doc["torque_limit_nm"]
    out, best = [], math.inf
    for c in sorted(doc["candidates"], key=lambda c: c["index"]):
        v = c.get(key)
        feasible = not c.get("fault") and bool(c["joints"]) and all(
            j["noise_ratio"] <= threshold and j["peak_torque_nm"] < limit * (1.0 - 1e-9) for j in c["joints"])
        if v is not None and feasible:
            best = min(best, float(v))
        out.append(best)
    return out


def step4_figure(doc: dict[str, Any]) -> Figure:
    """Noise ratio and error against Mbar (Gamma = 0), per joint; the threshold and the chosen Mbar."""
    fig = new_figure((10.0, 4.2))
    ax_noise, ax_err = fig.subplots(1, 2)
    n = _joints(doc)
    key = error_key(doc["error"])
    chosen = doc["mbar"] if isinstance(doc["mbar"], list) else [doc["mbar"]]
    for j in range(n):
        pts = sorted(((_gain(c, "mbar", j), c["joints"][j]) for c in doc["step4"] if c["joints"]), key=lambda p: p[0])
        x = [p[0] for p in pts]
        label = f"joint {j + 1}" if n > 1 else "TDCIVF, Gamma = 0"
        ax_noise.plot(x, [p[1]["noise_ratio"] for p in pts], marker=MARKERS[j % 4], color=f"C{j}", label=label)
        ax_err.plot(x, [p[1][key] for p in pts], marker=MARKERS[j % 4], color=f"C{j}", label=label)
        for ax in (ax_noise, ax_err):
            ax.axvline(chosen[j], color=f"C{j}", linestyle=":", linewidth=1.0,
                       label=rf"chosen $\bar{{M}}$ = {chosen[j]:g}" + (f" (joint {j + 1})" if n > 1 else ""))
    ax_noise.axhline(doc["settings"]["noise_threshold"], color="black", linestyle="--", linewidth=1.0,
                     label=f"noise threshold {doc['settings']['noise_threshold']:g}")
    ax_noise.set_ylabel(f"torque noise ratio (RMS > {doc['settings']['noise_cutoff_hz']:g} Hz / below) [-]")
    ax_err.set_ylabel(f"{doc['error']} |e| [rad]")
    ax_noise.set_title("(a) step 4: how noisy the joint is")
    ax_err.set_title("(b) step 4: tracking error")
    for ax in (ax_noise, ax_err):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"TDE inertia $\bar{M}$ [kg m$^2$]")
        finish(ax)
    fig.suptitle(f"{doc['experiment']}: section 2.6 step 4 (Gamma = 0, Mbar raised until noisy)")
    return fig


def step5_figure(doc: dict[str, Any]) -> Figure:
    """Error and noise ratio against Gamma (Mbar of step 4), per joint; the chosen Gamma."""
    fig = new_figure((10.0, 4.2))
    ax_err, ax_noise = fig.subplots(1, 2)
    n = _joints(doc)
    key = error_key(doc["error"])
    chosen = doc["gamma"] if isinstance(doc["gamma"], list) else [doc["gamma"]]
    for j in range(n):
        pts = sorted(((_gain(c, "gamma", j), c["joints"][j]) for c in doc["step5"] if c["joints"]),
                     key=lambda p: p[0])
        x = [p[0] for p in pts]
        label = f"joint {j + 1}" if n > 1 else "TDCIVF"
        ax_err.plot(x, [p[1][key] for p in pts], marker=MARKERS[j % 4], color=f"C{j}", label=label)
        ax_noise.plot(x, [p[1]["noise_ratio"] for p in pts], marker=MARKERS[j % 4], color=f"C{j}", label=label)
        for ax in (ax_err, ax_noise):
            ax.axvline(chosen[j], color=f"C{j}", linestyle=":", linewidth=1.0,
                       label=rf"chosen $\Gamma$ = {chosen[j]:g}" + (f" (joint {j + 1})" if n > 1 else ""))
    ax_noise.axhline(doc["settings"]["noise_threshold"], color="black", linestyle="--", linewidth=1.0,
                     label=f"noise threshold {doc['settings']['noise_threshold']:g}")
    ax_err.set_ylabel(f"{doc['error']} |e| [rad]")
    ax_noise.set_ylabel("torque noise ratio [-]")
    ax_err.set_title("(a) step 5: tracking error")
    ax_noise.set_title("(b) step 5: noise")
    for ax in (ax_err, ax_noise):
        ax.set_xscale("symlog", linthresh=doc["settings"]["gamma_start"])
        ax.set_xlabel(r"IVF gain $\Gamma$ [1/s]")
        finish(ax)
    fig.suptitle(f"{doc['experiment']}: section 2.6 step 5 (Gamma raised from zero)")
    return fig


def cost_figure(docs: Sequence[dict[str, Any]], key: str, title: str,
                references: Sequence[tuple[str, float]] = ()) -> Figure:
    """The error reached (best so far) against the runs spent, one line per procedure; hand gains as
    horizontal lines."""
    fig = new_figure((8.0, 4.5))
    ax = fig.add_subplot()
    for i, d in enumerate(docs):
        y = best_so_far(d, key)
        ax.step(np.arange(1, len(y) + 1), y, where="post", color=f"C{i}", marker=MARKERS[i % 4], markersize=3,
                label=f"{law_label(d['controller'])}: {d['procedure']}")
    for i, (label, value) in enumerate(references):
        ax.axhline(value, color=f"C{len(docs) + i}", linestyle="--", linewidth=1.0, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("runs spent [-]")
    ax.set_ylabel(f"best {key.split('_')[0]} |e| so far [rad]")
    ax.set_title(title)
    finish(ax)
    return fig


def _joint_cells(c: dict[str, Any], key: str) -> list[str]:
    if not c["joints"]:
        return ["-", "-"]
    return [" / ".join(fmt(j["noise_ratio"], ".4f") for j in c["joints"]),
            " / ".join(fmt(j[key], ".6f") for j in c["joints"])]


def render(doc: dict[str, Any], figures: Sequence[tuple[str, str]]) -> str:
    """``report.md`` of one procedure."""
    key = error_key(doc["error"])
    s = doc["settings"]
    cost = doc["cost"]
    r, start = doc["result"], doc["start"]
    lines = [f"# tdc-hil tune: {law_label(doc['controller'])} on {doc['experiment']} ({doc['procedure']})", "",
             f"From `{doc['source']}`; every candidate a full lockstep run (logs in `{doc['out']}`); the error "
             f"judged is the {doc['error']} |e| per joint.", "",
             f"**Cost**: {cost['runs']} runs ({cost['ran']} run now, {cost['resumed']} resumed from their logs), "
             f"{cost['run_seconds']:.1f} s of runs, {cost['wall_seconds']:.1f} s wall.", "",
             f"**Result**: {', '.join(f'{k} = {v}' for k, v in doc['gains'].items())}: max |e| "
             f"{fmt(r['max_abs_error_rad'])} rad, mean |e| {fmt(r['mean_abs_error_rad'])} rad, RMS "
             f"{fmt(r['rms_error_rad'])} rad (the first candidate: max |e| {fmt(start['max_abs_error_rad'])} rad). "
             f"The tuned experiment file: `{doc['tuned_file']}` (`tdc-hil run -e` reproduces the run).", ""]
    if doc["procedure"] == "section 2.6":
        lines += ["## Steps 1-3", "",
                  f"1. The desired trajectory of the experiment. 2.-3. {doc['impedance']}.", "",
                  "## Step 4: Gamma = 0, Mbar raised until the joint becomes noisy", "",
                  f"Mbar from {s['mbar_start']:g}, x{s['mbar_factor']:g} per step. *Noisy*: the commanded torque's "
                  f"RMS above {s['noise_cutoff_hz']:g} Hz over its RMS below (the noise ratio) above "
                  f"{s['noise_threshold']:g}, or a fault, or a command at the clamp (TDE past its stability "
                  "bound saturates there). See `torque_noise_ratio` for why this measure.", "",
                  md_table(["#", "case", "Mbar", "noise ratio", f"{doc['error']} \\|e\\| [rad]", "verdict"],
                           [[str(c["index"]), f"`{c['name']}`", str(c["gains"]["mbar"]), *_joint_cells(c, key),
                             c["verdict"]] for c in doc["step4"]]), "",
                  f"Stopped: {'; '.join(doc['mbar_stop'])}. **Mbar = {doc['mbar']}**.", "",
                  "## Step 5: Gamma raised from zero", "",
                  f"Gamma 0, then from {s['gamma_start']:g}, x{s['gamma_factor']:g} per step, while the error improves "
                  f"by more than {100 * s['min_improvement']:g} % per step and the limits hold (noise threshold, "
                  f"peak torque {doc['torque_limit_nm']:g} Nm, no fault).", "",
                  md_table(["#", "case", "Gamma", "noise ratio", f"{doc['error']} \\|e\\| [rad]", "verdict"],
                           [[str(c["index"]), f"`{c['name']}`", str(c["gains"]["gamma"]), *_joint_cells(c, key),
                             c["verdict"]] for c in doc["step5"]]), "",
                  f"Stopped: {'; '.join(doc['gamma_stop'])}. **Gamma = {doc['gamma']}**.", ""]
    else:
        lines += ["## The search", "",
                  f"A compass search of {', '.join(doc['parameters'])} from the experiment's values (log space; "
                  f"alpha through 1 - alpha), budget {s['budget']} runs.", "",
                  md_table(["#", "case", *doc["parameters"], f"{doc['error']} \\|e\\| [rad]", "verdict"],
                           [[str(c["index"]), f"`{c['name']}`", *(str(c["gains"][p]) for p in doc["parameters"]),
                             fmt(c["joints"][0][key] if c["joints"] else None), c["verdict"]]
                            for c in doc["candidates"]]), ""]
    for png, caption in figures:
        lines += [f"![{caption}]({png})", ""]
    return "\n".join(lines).rstrip("\n") + "\n"


def write_tune_report(doc: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """Write ``report.md`` and the PNGs of a procedure into ``out_dir``."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out_dir}: cannot create directory: {exc.strerror}") from exc
    key = error_key(doc["error"])
    built = []
    if doc["procedure"] == "section 2.6":
        built += [("step4.png", "step 4: noise ratio and error against Mbar", step4_figure(doc)),
                  ("step5.png", "step 5: error and noise against Gamma", step5_figure(doc))]
    built.append(("cost.png", "error reached against runs spent",
                  cost_figure([doc], key, f"{doc['experiment']}: error reached against runs spent")))
    written = []
    for png, _, fig in built:
        try:
            save(fig, str(out_dir / png))
        except (OSError, ValueError) as exc:
            raise UserError(f"{out_dir / png}: cannot write the figure: {exc}") from exc
        written.append(str(out_dir / png))
    path = out_dir / "report.md"
    path.write_text(render(doc, [(png, caption) for png, caption, _ in built]), encoding="utf-8")
    return {"report": str(path), "figures": written}


