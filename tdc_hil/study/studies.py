"""``tdc-hil study NAME``: the chapter's open claims on the bench (issue 14), one command and one report
each, every case a sweep case (:func:`tdc_hil.study.sweep.run_sweep`: logs, hashes, resuming,
``--jobs`` and Dask).

* ``tuning``: section 2.6's procedure for TDCIVF against the chapter's hand gains (Mbar = 0.1,
  Gamma = 50), and AFC's five gains (and TDCIVF's two) by a generic search with the same budget of
  runs; per joint on the 2-DOF arm.
* ``inertia``: the plant's inertia from 0.25x to 4x with every law's gains fixed, and below the TDE
  bound (the inertia at which Mbar = 0.1 stops being below about 2.2 I).
* ``tde-boundary``: Mbar swept past the bound at three inertias and with a command delay; the bench's
  first unstable Mbar against the continuous condition (Mbar < 2 I) and the discrete one for this
  plant and its integration (:mod:`tdc_hil.study.theory`).
* ``bus``: the link impaired (:mod:`tdc_hil.wire.impairment`): command and reply delay, jitter,
  independent and bursty loss, reordering; and the tuned TDCIVF against delay (its L = 1 ms is not
  the loop's true delay) with theory's delay margin.
* ``machine``: realtime runs' own timing next to the lockstep jitter curve: how much of the error
  the machine's timing costs.

Reports: ``OUT/study_<name>/report.md`` and its PNGs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from tdc_hil.config.files import load_experiment
from tdc_hil.errors import UserError
from tdc_hil.logs import ticks as tick
from tdc_hil.logs.progress import CaseProgress
from tdc_hil.logs.reader import read_log
from tdc_hil.study import theory
from tdc_hil.study.curves import Mark, Series, law_color, law_series, parameter_figure, unstable
from tdc_hil.study.figures import save
from tdc_hil.study.naming import law_label
from tdc_hil.study.report import md_table
from tdc_hil.study.sweep import plan_sweep, run_sweep
from tdc_hil.study.tables import fmt

EXPERIMENTS = Path(__file__).resolve().parents[2] / "configs" / "experiments"
S4 = EXPERIMENTS / "paper_s4.yaml"
BUS = EXPERIMENTS / "robust_bus.yaml"
INERTIA = EXPERIMENTS / "robust_inertia.yaml"
BOUNDARY = EXPERIMENTS / "robust_tde_boundary.yaml"
LAWS = ("pid", "afc", "ifbic", "tdcivf", "lugre")
MS = 1000.0
MAX = "max_abs_error_rad"
MEAN = "mean_abs_error_rad"


@dataclass
class Context:
    """How a study runs its cases (the command line's options)."""

    out: Path
    jobs: int = 1
    executor: str = "local"
    scheduler: str | None = None
    force: bool = False
    stop_requested: Callable[[], bool] = lambda: False
    overrides: list[str] = field(default_factory=list)
    progress: bool = True
    """a bar of each sweep's and tuning's cases on stderr (the command line: a terminal, no --json)"""
    notes: list[str] = field(default_factory=list)
    runs: int = 0
    ran: int = 0
    seconds: float = 0.0

    def sweep(self, path: Path, overrides: Sequence[str] = (), mode: str = "lockstep") -> dict[str, Any]:
        """Run (or resume) one sweep file with ``overrides``; its ``--json`` document."""
        plan = plan_sweep(str(path), [*self.overrides, *overrides], str(self.out), mode)
        bar = CaseProgress(len(plan.cases), plan.experiment, enabled=None if self.progress else False)
        doc = run_sweep(plan, jobs=self.jobs if mode == "lockstep" else 1, executor=self.executor if mode == "lockstep"
                        else "local", scheduler=self.scheduler, force=self.force, stop_requested=self.stop_requested,
                        report=False, progress=bar)
        if doc["not_run"]:
            raise _Interrupted()
        self.notes.extend(doc["notes"])
        self.runs += len(doc["cases"])
        self.ran += doc["ran"]
        self.seconds += sum(c.get("elapsed_s", 0.0) for c in doc["cases"] if not c["resumed"])
        return doc


class _Interrupted(Exception):
    pass


def _values(values: Sequence[float]) -> str:
    return f"sweep.values={json.dumps([float(f'{v:.6g}') for v in values])}"


def _md(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A markdown table; ``|e|`` in a header escaped so that it stays one cell."""
    return md_table([h.replace("|e|", r"\|e\|") for h in headers], rows)


def _write(out: Path, lines: list[str], figures: Sequence[tuple[str, str, Any]]) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for png, caption, fig in figures:
        save(fig, str(out / png))
        written.append(str(out / png))
        lines += [f"![{caption}]({png})", ""]
    (out / "report.md").write_text("\n".join(lines).rstrip("\n") + "\n", encoding="utf-8")
    return {"report": str(out / "report.md"), "figures": written}


def _case(doc: dict[str, Any], controller: str, value: float | None = None) -> dict[str, Any]:
    """The case of ``controller`` at the swept ``value`` (to 6 significant digits, as the values were given)."""
    for c in doc["cases"]:
        if c["controller"] != controller:
            continue
        v = c["params"].get(doc["parameter"])
        if value is None or (v is not None and abs(float(v) - value) <= 1e-6 * max(abs(value), 1e-9)):
            result: dict[str, Any] = c
            return result
    raise KeyError((controller, value))


# ---------------------------------------------------------------------------------- inertia
INERTIA_VALUES = (0.25, 0.354, 0.5, 0.707, 1.0, 1.414, 2.0, 2.828, 4.0)
INERTIA_LOW = (0.02, 0.025, 0.03, 0.035, 0.04, 0.045, 0.05, 0.06, 0.08)
LIMIT_CYCLE = 0.5
"""The torque noise ratio above which a light link's TDE loop is in its friction-bounded limit cycle."""


def study_inertia(ctx: Context) -> dict[str, Any]:
    """The plant's inertia 0.25x-4x, every law's gains fixed; then below the TDE bound."""
    wide = ctx.sweep(INERTIA)
    low = ctx.sweep(INERTIA, ["experiment.name=robust_inertia_low", _values(INERTIA_LOW),
                              "sweep.controllers=[ifbic, tdcivf]"])
    exp = load_experiment(INERTIA)
    clamp = float(exp.experiment.command_limit)
    link = theory.LinearLink.of(exp)
    predicted = {}
    for law in ("ifbic", "tdcivf"):
        kp, kv, gamma = theory.law_gains(exp, law)
        mbar = float(exp.controller(law).mbar)
        predicted[law] = {"continuous": mbar / 2.0, "discrete": theory.inertia_boundary(link, mbar, kp, kv, gamma),
                          "exact_hold": theory.inertia_boundary(replace(link, integrator="exact"), mbar, kp, kv,
                                                                gamma)}
    found = {law: _first_unstable(low, law, clamp, True, LIMIT_CYCLE) for law in ("ifbic", "tdcivf")}
    rows = []
    for law in LAWS:
        vals = [_case(wide, law, v)[MAX] for v in INERTIA_VALUES]
        nominal = _case(wide, law, 1.0)[MAX]
        rows.append([law_label(law), *(fmt(v, ".6f") for v in vals), f"{max(vals) / nominal:.2f}x"])
    table = _md(["law", *(f"I = {v:g}" for v in INERTIA_VALUES), "worst / nominal"], rows)
    low_rows = []
    for law in ("ifbic", "tdcivf"):
        p, f = predicted[law], found[law]
        low_rows.append([law_label(law), f"{p['continuous']:.4f}", fmt(p["exact_hold"], ".4f"), fmt(p["discrete"], ".4f"),
                         fmt(f[0]), fmt(f[1]), _agreement(f, p["discrete"], _grid_step(low, law, f))])
    series, _ = law_series(wide["cases"], "plant.inertia", MAX, clamp=clamp)
    mean_series, _ = law_series(wide["cases"], "plant.inertia", MEAN, clamp=clamp)
    low_series, _ = law_series(low["cases"], "plant.inertia", "torque_noise_ratio", clamp=clamp, noise=LIMIT_CYCLE)
    marks = [[Mark(1.0, "the gains' plant (I = 1)", style=":", color="grey")]] * 2
    low_marks = [[Mark(float(predicted[law]["discrete"] or math.nan), f"predicted bound, {law_label(law)}", style="--",
                       color=law_color(law)) for law in ("ifbic", "tdcivf")]
                 + [Mark(0.05, r"continuous: $\bar M$ / 2", style=":", color="black")]]
    figs = [("inertia.png", "every law against the plant's inertia, gains fixed",
             parameter_figure([("max |e|", series), ("mean |e|", mean_series)], r"plant inertia $I$ [kg m$^2$]",
                              ["max |e| [rad]", "mean |e| [rad]"], "robust_inertia: gains fixed, inertia 0.25x-4x",
                              marks, logy=True, logx=True)),
            ("inertia_low.png", "IFBIC and TDCIVF below the TDE bound",
             parameter_figure([("torque noise ratio (x: unstable)", low_series)], r"plant inertia $I$ [kg m$^2$]",
                              ["torque noise ratio (RMS > 100 Hz / below) [-]"],
                              r"TDE at $\bar M$ = 0.1 on lighter and lighter links", low_marks, logy=True))]
    lines = ["# Study: inertia error", "",
             "The section 4 arm and trajectory (`configs/experiments/robust_inertia.yaml`), every law with the "
             "chapter's gains fixed, the plant's inertia I from 0.25 to 4 kg m^2 (the gains were chosen for "
             "I = 1). Max |e| [rad]:", "", table, "",
             "TDE's condition (continuous-time approximation) is |1 - Mbar / I| < 1: with Mbar = 0.1 it fails only "
             "for I < Mbar / 2 = 0.05, far below 0.25x. Below it (`robust_inertia_low`: I from 0.02 to 0.08), the "
             "inertia at which the loop goes unstable, against the prediction. On so light a link the unstable "
             "loop does not reach the clamp: Coulomb friction (20 Nm on 0.04 kg m^2) bounds its oscillation in "
             "a limit cycle (peak torques of about 70 Nm). It shows in the torque instead: unstable here is a "
             f"noise ratio above {LIMIT_CYCLE:g}, ten times the quiet runs' 0.02-0.08. The prediction "
             "(`tdc_hil/study/theory.py`): the plant linearised, integrated as the plant integrates it; "
             "the exact zero-order hold for comparison:", "",
             _md(["law", "continuous Mbar/2", "discrete, exact hold", "discrete, the plant's Euler",
                  "bench: last stable I", "bench: first unstable I",
                  "the Euler prediction against the bench's transition"], low_rows), ""]
    doc = {"wide": wide, "low": low, "predicted": predicted, "found": found}
    doc.update(_write(ctx.out / "study_inertia", lines, figs))
    return doc


def _first_unstable(doc: dict[str, Any], law: str, clamp: float, descending: bool = False,
                    noise: float | None = None) -> tuple[float | None, float | None]:
    """(the last stable value, the first unstable one) of a law's cases, walking the swept values up (or
    down): unstable = a fault, a command at the clamp (or a noise ratio above ``noise``)."""
    pts = sorted(((float(c["params"][doc["parameter"]]), unstable(c, clamp, noise))
                  for c in doc["cases"] if c["controller"] == law and c["params"]), reverse=descending)
    last = None
    for value, bad in pts:
        if bad:
            return last, value
        last = value
    return last, None


def _grid_step(doc: dict[str, Any], law: str, found: tuple[float | None, float | None]) -> float | None:
    """The swept values' spacing at the bench's transition (from the last stable to the first unstable)."""
    if found[0] is None or found[1] is None:
        return None
    return abs(found[1] - found[0])


def _agreement(found: tuple[float | None, float | None], predicted: float | None, step: float | None) -> str:
    """Where the prediction lies against the bench's transition (last stable, first unstable], in grid steps."""
    stable, unstable = found
    if predicted is None or stable is None or unstable is None or not step:
        return "-"
    lo, hi = min(stable, unstable), max(stable, unstable)
    if lo <= predicted <= hi:
        return "inside"
    off = (lo - predicted) / step if predicted < lo else (predicted - hi) / step
    return f"{off:.2f} step {'below' if predicted < lo else 'above'}"


# ------------------------------------------------------------------------------ TDE boundary
RATIOS = (1.5, 1.8, 1.9, 2.0, 2.05, 2.1, 2.15, 2.2, 2.25, 2.3, 2.5)
DELAYED_RATIOS = (0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0, 1.2)
BOUNDARY_CASES = ((0.5, 0.0), (1.0, 0.0), (2.0, 0.0), (1.0, 0.001))


def study_tde_boundary(ctx: Context) -> dict[str, Any]:
    """Mbar swept past the TDE bound: the bench's first unstable Mbar against the prediction."""
    base = load_experiment(BOUNDARY)
    clamp = float(base.experiment.command_limit)
    rows, panels, marks, subs = [], [], [], []
    for inertia, delay in BOUNDARY_CASES:
        ratios = RATIOS if delay == 0.0 else DELAYED_RATIOS
        name = f"robust_tde_boundary_I{inertia:g}" + (f"_delay{delay * MS:g}ms" if delay else "")
        over = [f"experiment.name={name}", f"plant.inertia={inertia}", _values([r * inertia for r in ratios]),
                f"link.impairment.command.delay={delay}"]
        doc = ctx.sweep(BOUNDARY, over)
        exp = load_experiment(BOUNDARY, over)
        link = theory.LinearLink.of(exp)
        subs.append({"inertia": inertia, "delay": delay, "sweep": doc})
        series, _ = law_series(doc["cases"], "controller.mbar", MAX, 1.0 / inertia, clamp)
        m: list[Mark] = [Mark(2.0, r"continuous: $\bar M$ = 2 I", style=":", color="black")] if not delay else []
        for law in ("ifbic", "tdcivf"):
            kp, kv, gamma = theory.law_gains(exp, law)
            pred = theory.mbar_boundary(link, kp, kv, gamma, delay)
            exact = theory.mbar_boundary(replace(link, integrator="exact"), kp, kv, gamma, delay)
            found = _first_unstable(doc, law, clamp)
            if pred is not None:
                m.append(Mark(pred / inertia, f"predicted, {law_label(law)}", style="--", color=law_color(law)))
            step = _grid_step(doc, law, found)
            rows.append([f"{inertia:g}", f"{delay * MS:g}", law_label(law), f"{2 * inertia:g}" if not delay else "-",
                         fmt(exact, ".4f"), fmt(pred, ".4f"), fmt(found[0], ".4g"), fmt(found[1], ".4g"),
                         _agreement(found, pred, step)])
        ref = [c for c in doc["cases"] if c.get("reference")]
        for c in ref:
            m.append(Mark(c[MAX], f"{law_label(c['controller'])} (no Mbar)", axis="y", style=":", color="grey"))
        panels.append((f"I = {inertia:g} kg m^2" + (f", command delay {delay * MS:g} ms" if delay else ""), series))
        marks.append(m)
    figs = [("tde_boundary.png", "max |e| against Mbar / I, the predicted bounds, unstable runs marked",
             parameter_figure(panels, r"$\bar M$ / I [-]", ["max |e| [rad]"],
                              "TDE's stability bound: the bench against the prediction", marks, logy=True))]
    lines = ["# Study: where TDE goes unstable", "",
             "IFBIC and TDCIVF on the section 4 arm (`configs/experiments/robust_tde_boundary.yaml`), Mbar swept "
             "past the TDE condition at I = 0.5, 1 and 2 kg m^2, and at I = 1 with a command delay of 1 ms on the "
             "link. A run is unstable when its commanded torque reaches the clamp (the loop past its bound grows "
             "until it saturates there; near the bound the amplified encoder noise gets there a little first). "
             "Predictions (`tdc_hil/study/theory.py`): the continuous condition |1 - Mbar / I| < 1; the discrete "
             "loop with an exact zero-order hold; the discrete loop with the plant integrated as the bench "
             "integrates it (semi-implicit Euler, 10 substeps per period).", "",
             _md(["I [kg m^2]", "delay [ms]", "law", "continuous 2I", "discrete, exact hold",
                       "discrete, the plant's Euler", "bench: last stable Mbar", "bench: first unstable Mbar",
                       "the Euler prediction against the bench's transition"], rows), "",
             "The Euler prediction lies inside the bench's transition or within one grid step of it in every "
             "case; the continuous condition and the exact hold are two to four steps off (they miss the "
             "discretisation the bench has). Where the bench goes unstable a little before the prediction "
             "(large Mbar), the amplified encoder noise, Mbar q / L^2 per count, reaches the clamp while the "
             "linear loop is still just stable.", ""]
    out = {"cases": subs, "table": rows}
    out.update(_write(ctx.out / "study_tde_boundary", lines, figs))
    return out


# ---------------------------------------------------------------------------------------- bus
@dataclass(frozen=True)
class BusSweep:
    key: str
    parameter: str
    values: tuple[float, ...]
    scale: float
    xlabel: str
    title: str
    extra: tuple[str, ...] = ()

    @property
    def unit(self) -> str:
        return "ms" if self.scale == MS else "%"


BUS_SWEEPS = (
    BusSweep("command_delay", "link.impairment.command.delay", tuple(i * 0.0005 for i in range(11)), MS,
             "command delay [ms]", "command delay (the drive applies each command that late)"),
    BusSweep("reply_delay", "link.impairment.reply.delay", tuple(i * 0.0005 for i in range(7)), MS,
             "reply delay [ms]", "reply delay (a sample misses every tick it arrives after)"),
    BusSweep("jitter", "link.impairment.command.jitter", tuple(i * 0.00025 for i in range(9)), MS,
             "command jitter, uniform on [0, J] [ms]", "command jitter"),
    BusSweep("reply_loss", "link.impairment.reply.loss", tuple(i * 0.025 for i in range(9)), 100.0,
             "reply frames lost, independently [%]", "reply loss, Bernoulli"),
    BusSweep("burst_loss", "link.impairment.reply.loss", tuple(i * 0.025 for i in range(9)), 100.0,
             "reply frames lost, in bursts of 4 on average [%]", "reply loss, Gilbert-Elliott",
             ("link.impairment.reply.loss_model=gilbert_elliott", "link.impairment.reply.burst_length=4")),
    BusSweep("command_loss", "link.impairment.command.loss", tuple(i * 0.025 for i in range(9)), 100.0,
             "command frames lost, independently [%]", "command loss, Bernoulli"),
    BusSweep("reorder", "link.impairment.command.reorder", tuple(i * 0.025 for i in range(9)), 100.0,
             "command frames held back a period (overtaken) [%]", "command reordering"),
)
TUNED = ("controllers.tdcivf.mbar=0.64", "controllers.tdcivf.gamma=160", "controllers.ifbic.mbar=0.64")


def study_bus(ctx: Context) -> dict[str, Any]:
    """Every law against each impairment; the tuned TDE laws against delay, with theory's margin."""
    exp = load_experiment(BUS)
    clamp = float(exp.experiment.command_limit)
    docs: dict[str, dict[str, Any]] = {}
    figs = []
    summary = []
    for b in BUS_SWEEPS:
        doc = ctx.sweep(BUS, [f"experiment.name=robust_bus_{b.key}", f"sweep.parameter={b.parameter}",
                              _values(b.values), *b.extra])
        docs[b.key] = doc
        series, _ = law_series(doc["cases"], b.parameter, MAX, b.scale, clamp)
        relative = [Series(s.label, s.controller, s.x, [y / _case(doc, s.controller, b.values[0])[MAX] for y in s.y],
                           s.unstable) for s in series]
        figs.append((f"bus_{b.key}.png", b.title,
                     parameter_figure([("max |e|", series), ("max |e| against no impairment", relative)], b.xlabel,
                                      ["max |e| [rad]", "max |e| / max |e| at 0 [-]"], f"robust_bus: {b.title}",
                                      [[], [Mark(1.0, "no impairment", axis="y", style=":", color="grey")]],
                                      logy=False)))
        for law in LAWS:
            first, last = _case(doc, law, b.values[0]), _case(doc, law, b.values[-1])
            summary.append([b.key.replace("_", " "), law_label(law), fmt(first[MAX]),
                            f"{b.values[-1] * b.scale:g} {b.unit}", fmt(last[MAX]),
                            f"{100 * (last[MAX] / first[MAX] - 1):+.1f} %", fmt(last[MEAN])])
    # the tuned gains (tuned at no delay) against delay, with theory's delay margin
    tuned = ctx.sweep(BUS, ["experiment.name=robust_bus_tuned_delay", *TUNED, "sweep.controllers=[ifbic, tdcivf]",
                            _values(BUS_SWEEPS[0].values)])
    tuned_exp = load_experiment(BUS, list(TUNED))
    link = theory.LinearLink.of(tuned_exp)
    margins = []
    marks: list[Mark] = []
    for law, e in (("ifbic", exp), ("tdcivf", exp), ("ifbic", tuned_exp), ("tdcivf", tuned_exp)):
        kp, kv, gamma = theory.law_gains(e, law)
        mbar = float(e.controller(law).mbar)
        margin = theory.delay_boundary(link, mbar, kp, kv, gamma)
        which = "hand" if e is exp else "tuned"
        d = docs["command_delay"] if e is exp else tuned
        found = _first_unstable(d, law, clamp)
        margins.append([law_label(law), which, f"{mbar:g}", f"{gamma:g}", fmt(None if margin is None else margin * MS,
                                                                              ".3f"),
                        fmt(None if found[0] is None else found[0] * MS, ".3g"),
                        fmt(None if found[1] is None else found[1] * MS, ".3g")])
        if margin is not None and margin <= BUS_SWEEPS[0].values[-1]:
            marks.append(Mark(margin * MS, f"predicted delay margin, {law_label(law)} ({which})", style="--",
                              color=law_color(law)))
    tuned_series, _ = law_series(tuned["cases"], "link.impairment.command.delay", MAX, MS, clamp, " (tuned)")
    hand_series = [s for s in law_series(docs["command_delay"]["cases"], "link.impairment.command.delay", MAX, MS,
                                         clamp, " (hand)")[0] if s.controller in ("ifbic", "tdcivf")]
    for s in tuned_series:
        s.style = "-"
    for s in hand_series:
        s.style = ":"
    figs.append(("bus_tuned_delay.png", "hand and tuned TDE gains against the command delay",
                 parameter_figure([("max |e|", hand_series + tuned_series)], "command delay [ms]", ["max |e| [rad]"],
                                  "L = 1 ms against the loop's true delay: hand gains vs tuned", [marks], logy=True)))
    lines = ["# Study: the bus", "",
             "Every law on the section 4 arm (`configs/experiments/robust_bus.yaml`) over an impaired link "
             "(`link.impairment`, lockstep: the model acts in simulated time, each run exact and repeatable). "
             "Command delays act from their arrival inside the drive's period (fractional periods count); a "
             "reply that arrives after a tick's instant is the next tick's sample (reply delays act in whole "
             "periods); a late reply is the newest sample (`runtime.late_replies: use`). The laws keep their "
             "L = 1 ms whatever the loop's true delay. Max |e| at no impairment and at the sweep's largest value:",
             "", _md(["impairment", "law", "max |e| at 0 [rad]", "largest", "max |e| there [rad]", "change",
                           "mean |e| there [rad]"], summary), "",
             "What happens when the law's L is not the loop's true delay: the TDE pairs tau(t - L) with an "
             "acceleration that the torque of t - L - delay produced, and its stability bound on Mbar shrinks "
             "(2.19 I at no delay, 0.84 I at 1 ms, 0.53 I at 2 ms for IFBIC). The chapter's hand gains "
             "(Mbar = 0.1) have a wide margin; the tuned ones (Mbar = 0.64, Gamma = 160, tuned at no delay by "
             "`tdc-hil tune`) trade it for accuracy. The delay at which each goes unstable, predicted "
             "(`theory.delay_boundary`) and on the bench (a run at the command clamp):", "",
             _md(["law", "gains", "Mbar", "Gamma", "predicted delay margin [ms]", "bench: last stable [ms]",
                       "bench: first unstable [ms]"], margins), ""]
    out = {"sweeps": docs, "tuned": tuned, "margins": margins, "summary": summary}
    out.update(_write(ctx.out / "study_bus", lines, figs))
    return out


# ------------------------------------------------------------------------------------ machine
MACHINE_LAWS = ("pid", "afc", "tdcivf")
STALL_TOLERANT = ("drive.watchdog_periods=500", "runtime.max_missed_replies=500", "drive.velocity_limit=1000",
                  "drive.position_limits=[-1000, 1000]")


def study_machine(ctx: Context, repeats: int = 3) -> dict[str, Any]:
    """Realtime runs (embedded bench, 1 kHz) of PID, AFC and TDCIVF: their measured timing and error
    against the lockstep run and the lockstep jitter curve."""
    rt = ctx.sweep(BUS, ["experiment.name=robust_machine_realtime", "sweep.parameter=experiment.seed",
                         f"sweep.values={list(range(1, repeats + 1))}", f"sweep.controllers=[{', '.join(MACHINE_LAWS)}]",
                         "link.impairment=null", "runtime.late_replies=null", *STALL_TOLERANT], mode="realtime")
    jitter = ctx.sweep(BUS, ["experiment.name=robust_bus_jitter", f"sweep.parameter={BUS_SWEEPS[2].parameter}",
                             _values(BUS_SWEEPS[2].values)])
    rows = []
    budget = []
    for law in MACHINE_LAWS:
        lock = _case(jitter, law, 0.0)[MAX]
        curve = sorted((float(c["params"][jitter["parameter"]]), c[MAX]) for c in jitter["cases"]
                       if c["controller"] == law)
        for c in (c for c in rt["cases"] if c["controller"] == law):
            timing = _timing(c["mcap"]) if c.get("mcap") else {}
            j_eq = timing.get("uniform_equivalent_s")
            on_curve = float(np.interp(j_eq, [p[0] for p in curve], [p[1] for p in curve])) if j_eq is not None else None
            beyond = j_eq is not None and j_eq > curve[-1][0]
            rows.append([law_label(law), str(c["params"].get("experiment.seed")), fmt(c.get(MAX)),
                         fmt(timing.get("lateness_p50_us"), ".1f"), fmt(timing.get("lateness_p99_us"), ".1f"),
                         fmt(timing.get("lateness_max_us"), ".0f"), fmt(timing.get("late_over_1ms_pct"), ".2f"),
                         fmt(None if j_eq is None else j_eq * 1e6, ".1f"),
                         fmt(on_curve) + (" (beyond the curve)" if beyond else ""), fmt(lock),
                         f"{100 * (c[MAX] / lock - 1):+.1f} %" if c.get(MAX) else "-",
                         f"{100 * max(0.0, 1 - lock / c[MAX]):.0f} %" if c.get(MAX) else "-", c.get("fault") or ""])
            budget.append({"controller": law, "seed": c["params"].get("experiment.seed"), "realtime": c.get(MAX),
                           "lockstep": lock, "jitter_curve_at_machine": on_curve, **timing})
    series, _ = law_series([c for c in jitter["cases"] if c["controller"] in MACHINE_LAWS], jitter["parameter"], MAX, 1e6)
    marks = [[Mark(b["uniform_equivalent_s"] * 1e6, f"machine, {law_label(b['controller'])} seed {b['seed']}",
                   style=":", color=law_color(b["controller"])) for b in budget
              if b.get("uniform_equivalent_s") is not None and b["uniform_equivalent_s"] <= BUS_SWEEPS[2].values[-1]]]
    rt_series = [Series(f"{law_label(law)}, realtime runs", law,
                        [b["uniform_equivalent_s"] * 1e6 for b in budget if b["controller"] == law and b.get("realtime")],
                        [b["realtime"] for b in budget if b["controller"] == law and b.get("realtime")], style="none")
                 for law in MACHINE_LAWS]
    figs = [("machine.png", "the lockstep jitter curves and the realtime runs at the machine's own jitter",
             parameter_figure([("max |e|", series + [s for s in rt_series if s.x])],
                              "command jitter, uniform on [0, J] [us]", ["max |e| [rad]"],
                              "the machine's timing against the jitter curve", marks, logy=True, symlogx=250.0))]
    lines = ["# Study: the machine's own timing", "",
             f"{repeats} realtime runs of each of PID, AFC and TDCIVF on the embedded bench (drive in a thread, "
             "1 kHz, absolute deadlines; the drive integrates the wall time between commands), with the drive's "
             "trips widened as the benchmarks do (a host stall must not end the run being measured). Lateness: "
             "how late each tick started. The uniform-jitter equivalent J = 2 x mean lateness (a command late by "
             "U[0, J] has that mean) places each run on the lockstep jitter curve (`tdc-hil study bus`'s jitter "
             "sweep); the last columns say what the machine's timing cost against the lockstep run.", "",
             _md(["law", "seed", "realtime max |e| [rad]", "lateness p50 [us]", "p99 [us]", "max [us]",
                       "ticks > 1 ms late [%]", "uniform equivalent J [us]", "jitter curve at J [rad]",
                       "lockstep max |e| [rad]", "realtime vs lockstep", "the machine's share of the error", "fault"],
                      rows), "",
             "The machine's share of the error is 1 - lockstep / realtime: what of the realtime run's max |e| "
             "the lockstep run (the same law, plant and trajectory, perfect timing) does not have. The lockstep "
             "jitter curve (uniform jitter up to 2 ms: +1 to +7 % for every law) covers a machine that meets "
             "its deadlines to within a couple of milliseconds; a run whose J lies beyond it had stalls of "
             "tens of milliseconds (the p99 and max columns), which the curve does not reach.", ""]
    out = {"realtime": rt, "jitter": jitter, "budget": budget}
    out.update(_write(ctx.out / "study_machine", lines, figs))
    return out


def _timing(mcap: str) -> dict[str, float]:
    """A realtime log's lateness (us percentiles, the share of ticks more than a period late) and its
    uniform-jitter equivalent (s)."""
    log = read_log(mcap, frames=False)
    late = log.column(tick.LATENESS)
    late = late[np.isfinite(late)]
    if late.size == 0:
        return {}
    p50, p99 = np.percentile(late, [50, 99])
    return {"lateness_p50_us": float(p50 * 1e6), "lateness_p99_us": float(p99 * 1e6),
            "lateness_max_us": float(late.max() * 1e6), "late_over_1ms_pct": float(100 * np.mean(late > 1e-3)),
            "uniform_equivalent_s": float(2.0 * late.mean())}


# ------------------------------------------------------------------------------------- tuning
PLANAR = EXPERIMENTS / "planar2_joints.yaml"


def study_tuning(ctx: Context) -> dict[str, Any]:
    """Section 2.6 for TDCIVF against the hand gains, and the generic search with the same budget."""
    from tdc_hil.study.tune import TuneSettings, tune
    from tdc_hil.study.tune_report import best_so_far, cost_figure

    common = {"out": str(ctx.out / "tune"), "jobs": ctx.jobs, "executor": ctx.executor, "scheduler": ctx.scheduler,
              "force": ctx.force, "stop_requested": ctx.stop_requested, "overrides": ctx.overrides,
              "progress": ctx.progress}
    procedure = tune(str(S4), "tdcivf", TuneSettings(), **common)  # type: ignore[arg-type]
    if procedure.get("interrupted"):
        raise _Interrupted()
    budget = procedure["cost"]["runs"]
    afc = tune(str(S4), "afc", TuneSettings(budget=budget), method="search", **common)  # type: ignore[arg-type]
    tdc_search = tune(str(S4), "tdcivf", TuneSettings(budget=budget), method="search", **common)  # type: ignore[arg-type]
    planar = tune(str(PLANAR), "tdcivf", TuneSettings(), **common)  # type: ignore[arg-type]
    hand = ctx.sweep(EXPERIMENTS / "paper_fig12_afc.yaml")
    for d in (afc, tdc_search, planar):
        if d.get("interrupted"):
            raise _Interrupted()
    for d in (procedure, afc, tdc_search, planar):
        ctx.runs += d["cost"]["runs"]
        ctx.ran += d["cost"]["ran"]
        ctx.seconds += d["cost"]["run_seconds"]
    hand_err = {c["controller"]: c for c in hand["cases"]}
    rows = [[law_label("pid"), "hand (section 4.2)", "-", fmt(hand_err["pid"][MAX]), fmt(hand_err["pid"][MEAN]),
             "K = 1000, T_D = 0.05, T_I = 0.2"],
            [law_label("afc"), "hand (section 4.2)", "-", fmt(hand_err["afc"][MAX]), fmt(hand_err["afc"][MEAN]),
             "as PID, eta = 0.001, alpha = 0.7"],
            [law_label("tdcivf"), "hand (section 4.2)", "-", fmt(hand_err["tdcivf"][MAX]), fmt(hand_err["tdcivf"][MEAN]),
             "Mbar = 0.1, Gamma = 50"]]
    for d, what in ((procedure, "section 2.6 procedure"), (tdc_search, "compass search, same budget"),
                    (afc, "compass search, same budget")):
        r = d["result"]
        rows.append([law_label(d["controller"]), what, str(d["cost"]["runs"]), fmt(r["max_abs_error_rad"]),
                     fmt(r["mean_abs_error_rad"]), ", ".join(f"{k} = {v}" for k, v in d["gains"].items())])
    checkpoints = sorted({1, 4, 8, 12, budget} | {n for n in (16, 20) if n <= budget})
    spent = []
    for d, what in ((procedure, "TDCIVF, section 2.6"), (tdc_search, "TDCIVF, search"), (afc, "AFC, search")):
        curve = best_so_far(d, MAX)
        spent.append([what, *(fmt(curve[n - 1]) if n <= len(curve) else "-" for n in checkpoints)])
    refs = [(f"{law_label(k)}, hand gains", hand_err[k][MAX]) for k in ("afc", "tdcivf")]
    figs = [("tuning_cost.png", "error reached against runs spent",
             cost_figure([procedure, tdc_search, afc], MAX, "paper_s4: error reached against runs spent", refs))]
    pr = planar["result"]
    lines = ["# Study: the tuning claim", "",
             "Section 4's arm and trajectory (`paper_s4.yaml`). TDCIVF tuned by section 2.6's procedure "
             "(`tdc-hil tune configs/experiments/paper_s4.yaml -c tdcivf`), against the chapter's hand gains, "
             f"and AFC's five gains (K, T_D, T_I, eta, alpha) by a generic compass search from the hand gains with "
             f"the same budget of runs ({budget}) and the same limits (noise ratio, torque clamp); TDCIVF's two by "
             "the same search, for comparison:", "",
             _md(["law", "gains from", "runs", "max |e| [rad]", "mean |e| [rad]", "gains"], rows), "",
             "Error reached against runs spent (the best max |e| [rad] after n runs, of the runs that kept the "
             "limits):", "",
             _md(["procedure", *(f"n = {n}" for n in checkpoints)], spent), "",
             f"Per joint on the 2-DOF arm (`planar2_joints.yaml`): Mbar = {planar['mbar']}, Gamma = {planar['gamma']} "
             f"in {planar['cost']['runs']} runs: max |e| {fmt(pr['max_abs_error_rad'])} rad (the file's gains, "
             "Mbar = [0.1, 0.01], Gamma = 50: see `tdc-hil run -e configs/experiments/planar2_joints.yaml`).", "",
             "Reports of each procedure: " + ", ".join(f"`{d['report']}`" for d in (procedure, tdc_search, afc, planar)),
             ""]
    out = {"procedure": procedure, "afc_search": afc, "tdcivf_search": tdc_search, "planar": planar,
           "hand": hand, "rows": rows, "spent": spent}
    out.update(_write(ctx.out / "study_tuning", lines, figs))
    return out


STUDIES: dict[str, Callable[[Context], dict[str, Any]]] = {
    "tuning": study_tuning, "inertia": study_inertia, "tde-boundary": study_tde_boundary, "bus": study_bus,
    "machine": study_machine}


def run_study(name: str, ctx: Context) -> dict[str, Any]:
    """``tdc-hil study NAME``: the study's document (its sweeps, tables and report)."""
    if name not in STUDIES:
        raise UserError(f"study {name!r}: expected one of {', '.join(STUDIES)}")
    try:
        doc = STUDIES[name](ctx)
    except _Interrupted:
        return {"study": name, "interrupted": True, "out": str(ctx.out)}
    doc["study"] = name
    doc["cost"] = {"runs": ctx.runs, "ran": ctx.ran, "run_seconds": round(ctx.seconds, 3)}
    doc["notes"] = list(dict.fromkeys(ctx.notes))
    return doc
