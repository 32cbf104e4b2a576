"""``tdc-hil tune EXPERIMENT --controller tdcivf``: the chapter's implementation procedure (section 2.6)
carried out by the bench, and ``--controller afc``: a generic search of AFC's five gains (``--method search`` runs the same
search on TDCIVF's Mbar and Gamma, for comparison).

Section 2.6, as the bench runs it (every candidate a full lockstep run, through the sweep's
executors: :func:`tdc_hil.study.sweep.run_sweep`, the same logs, hashes and resuming):

1. the desired trajectory is the experiment's;
2. M_d and K_d are the experiment's (``md``/``kd``, or ``omega_d`` with M_d = 1, eq. 43);
3. B_d by the critically damped condition: ``bd = 2 sqrt(md kd)`` (``zeta = 1``);
4. Gamma = 0 and Mbar raised from ``mbar_start`` in geometric steps (x ``mbar_factor``) until the joint
   becomes noisy: its torque noise ratio (:func:`tdc_hil.study.measures.torque_noise_ratio`: RMS of
   the commanded torque above ``noise_cutoff_hz`` over its RMS below) exceeds ``noise_threshold``, or
   the run faults or commands the clamp (``experiment.command_limit``: the TDE loop past its stability
   bound saturates there). Mbar is the last quiet value;
5. Gamma raised from zero (``gamma_start``, then x ``gamma_factor``) until the joint's error (max, mean
   or RMS |e|) improves by less than ``min_improvement`` (a fraction) over the previous Gamma, or a
   limit is reached (the noise threshold, a peak torque of ``torque_limit``, a fault). Gamma is the
   last value whose step paid off within the limits.

"The elements of Mbar can be tuned separately": on n joints every joint has its own measure (its own
torque's noise ratio, its own error), the joints rise together and each stops on its own rule, the
others going on. When the vector of every joint's result was not itself a candidate (one joint
stopped a step before another), it is run once more to confirm it (and a joint it makes noisy is
lowered a step).

``--jobs N`` (or Dask) runs the next N steps of a rise at once; the rule is applied in order, and
runs past the stop are counted in the cost like the others (speculation buys wall time with runs).

AFC's gains (K, T_D, T_I of eq. 38, eta, alpha of eq. 37) have no procedure of their own in the
chapter ("trial and error"): :func:`search` is a generic compass search from the experiment's gains,
in log space (alpha through 1 - alpha), with a budget of runs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from tdc_hil.config.files import experiment_from_dict
from tdc_hil.config.paths import apply_overrides, parse_override
from tdc_hil.config.yamlsafe import read_yaml
from tdc_hil.errors import ConfigError, UserError
from tdc_hil.logs.progress import CaseProgress
from tdc_hil.logs.reader import read_log
from tdc_hil.study.measures import NOISE_CUTOFF_HZ, joint_figures
from tdc_hil.study.naming import format_value, safe
from tdc_hil.study.sweep import MODES, Case, make_case, plan_cases, run_sweep
from tdc_hil.study.tables import ERROR_KEYS
from tdc_hil.wire.ports import parse_bus_spec

TUNED_FILE = "tuned.yaml"


@dataclass(frozen=True)
class TuneSettings:
    """The rule's settings (``tdc-hil tune --help`` lists them as options)."""

    noise_threshold: float = 0.1
    noise_cutoff_hz: float = NOISE_CUTOFF_HZ
    mbar_start: float = 0.01
    mbar_factor: float = 2.0
    mbar_steps: int = 14
    gamma_start: float = 5.0
    gamma_factor: float = 2.0
    gamma_steps: int = 12
    min_improvement: float = 0.05
    torque_limit: float | None = None
    error: str = "max"
    budget: int = 30

    def __post_init__(self) -> None:
        if self.error not in ERROR_KEYS:
            raise UserError(f"--error {self.error!r}: expected one of {', '.join(ERROR_KEYS)}")
        for name in ("noise_threshold", "noise_cutoff_hz", "mbar_start", "gamma_start"):
            if not getattr(self, name) > 0.0:
                raise UserError(f"--{name.replace('_', '-')}: must be > 0")
        for name in ("mbar_factor", "gamma_factor"):
            if not getattr(self, name) > 1.0:
                raise UserError(f"--{name.replace('_', '-')}: must be > 1")
        if not 0.0 <= self.min_improvement < 1.0:
            raise UserError("--min-improvement: a fraction in [0, 1)")
        if self.budget < 1 or self.mbar_steps < 1 or self.gamma_steps < 1:
            raise UserError("--budget and the step counts must be at least 1")


@dataclass
class Candidate:
    """One run of the procedure: its gains, its case and, once run, its figures per joint."""

    name: str
    step: str                                    # "4", "5", "confirm" or "search"
    gains: dict[str, Any]                        # the settings it ran with (per joint: tuples)
    case: Case
    joints: list[dict[str, float]] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    fault: str | None = None
    resumed: bool = False
    elapsed_s: float = 0.0
    index: int = 0                               # the order in which the procedure ran it (1 = first)
    verdict: str = ""

    def error(self, key: str) -> float:
        """The run's error (the norm over joints for n > 1; inf for a run that failed)."""
        v = self.figures.get(key)
        return math.inf if self.fault or v is None else float(v)

    def joint_error(self, j: int, key: str) -> float:
        return math.inf if self.fault or not self.joints else float(self.joints[j][key])

    def as_json(self) -> dict[str, Any]:
        return {"name": self.name, "step": self.step, "index": self.index, "gains": _plain(self.gains),
                "joints": self.joints, "max_abs_error_rad": self.figures.get("max_abs_error_rad"),
                "mean_abs_error_rad": self.figures.get("mean_abs_error_rad"),
                "rms_error_rad": self.figures.get("rms_error_rad"), "fault": self.fault,
                "resumed": self.resumed, "elapsed_s": self.elapsed_s, "verdict": self.verdict,
                "mcap": self.case.path}


def _plain(gains: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in gains.items()}


def _round(x: float) -> float:
    return float(f"{x:.6g}")


def _shown(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return "+".join(format_value(float(v)) or str(v) for v in value)
    return format_value(value) or str(value)


class Runner:
    """Runs candidates as sweep cases of one experiment (``OUT/<experiment>_tune_<law>/``), in rounds."""

    def __init__(self, path: str, overrides: Sequence[str], out: str | None, mode: str, bus: str | None,
                 controller: str, *, jobs: int = 1, executor: str = "local", scheduler: str | None = None,
                 force: bool = False, stop_requested: Callable[[], bool] = lambda: False,
                 progress: bool = True, label: str = "tune") -> None:
        if mode not in MODES:
            raise UserError(f"--mode {mode!r}: expected one of {', '.join(MODES)}")
        self.path = str(path)
        self.overrides = list(overrides)
        raw = read_yaml(path)
        if not isinstance(raw, dict):
            raise ConfigError(f"{path}: the top level must be a mapping of sections")
        raw.pop("sweep", None)
        self.file_raw = raw
        self.raw = apply_overrides(raw, [parse_override(o) for o in self.overrides])
        self.exp = experiment_from_dict(self.raw, self.path if not self.overrides else f"{path} (with --set)")
        self.exp.controller(controller)
        self.controller = controller
        self.mode = mode
        self.bus = str(parse_bus_spec(bus))
        self.out_dir = Path(out or "logs/tune").absolute() / safe(f"{self.exp.experiment.name}_{label}_{controller}")
        self.jobs, self.executor, self.scheduler, self.force = jobs, executor, scheduler, force
        self.stop_requested = stop_requested
        self.progress = progress
        self.ran: list[Candidate] = []
        self.started = time.perf_counter()
        self.notes: list[str] = []
        self.cutoff = NOISE_CUTOFF_HZ

    @property
    def joints(self) -> int:
        return self.exp.plant.joints

    @property
    def batch(self) -> int:
        return max(1, self.jobs) if self.executor == "local" else max(2, self.jobs)

    def candidate(self, step: str, gains: dict[str, Any]) -> Candidate:
        """The candidate with ``gains`` (``{controller KEY: value}``); its name says its gains."""
        parts = "_".join(f"{k}={_shown(v)}" for k, v in gains.items())
        name = safe(f"{parts}_{self.controller}")
        settings = [(f"controllers.{self.controller}.{k}", list(v) if isinstance(v, tuple) else v)
                    for k, v in gains.items()]
        case = make_case(self.path, self.raw, name, self.controller, settings, self.out_dir, self.mode, self.bus,
                         self.overrides)
        return Candidate(name, step, dict(gains), case)

    def run(self, candidates: Sequence[Candidate], what: str) -> list[Candidate]:
        """Run (or resume) the candidates not run before; every candidate comes back with its figures."""
        if self.stop_requested():
            raise _Stopped()
        done = {c.name: c for c in self.ran}
        todo = [c for c in candidates if c.name not in done]
        if todo:
            plan = plan_cases(self.path, self.exp.experiment.name, self.exp.experiment.description,
                              [c.case for c in todo], self.out_dir, self.mode, self.bus)
            prog = CaseProgress(len(todo), f"{self.exp.experiment.name} {what}", enabled=None if self.progress else False)
            doc = run_sweep(plan, jobs=self.jobs, executor=self.executor, scheduler=self.scheduler, force=self.force,
                            stop_requested=self.stop_requested, progress=prog, report=False)
            self.notes.extend(doc["notes"])
            entries = {e["name"]: e for e in doc["cases"]}
            if doc["not_run"]:
                raise _Stopped()
            for c in todo:
                e = entries[c.name]
                c.resumed = bool(e["resumed"])
                c.elapsed_s = float(e.get("elapsed_s", 0.0))
                c.fault = e.get("fault")
                c.figures = e
                if e.get("mcap"):
                    c.joints = joint_figures(read_log(e["mcap"], frames=False), self.cutoff)
                c.index = len(self.ran) + 1
                self.ran.append(c)
                done[c.name] = c
        return [done[c.name] for c in candidates]

    def cost(self) -> dict[str, Any]:
        ran = [c for c in self.ran if not c.resumed]
        return {"runs": len(self.ran), "ran": len(ran), "resumed": len(self.ran) - len(ran),
                "run_seconds": round(sum(c.elapsed_s for c in ran), 3),
                "wall_seconds": round(time.perf_counter() - self.started, 3)}


class _Stopped(Exception):
    """The user stopped the procedure (SIGINT/SIGTERM): what ran is kept and resumed next time."""


# ------------------------------------------------------------------------- section 2.6, TDCIVF
def critically_damped(cfg: Any, joints: int) -> tuple[dict[str, Any], str]:
    """Steps 2-3: the settings that make the target impedance critically damped, and what they are."""
    def per(value: Any) -> tuple[float, ...]:
        vals = tuple(float(v) for v in value) if isinstance(value, (tuple, list)) else (float(value),)
        return vals * joints if len(vals) == 1 else vals

    if cfg.omega_d is not None:
        wd = per(cfg.omega_d)
        shown = ", ".join(f"{w:g}" for w in wd)
        return {"zeta": 1.0}, (f"M_d = 1 and K_d = omega_d^2 with omega_d = {shown} rad/s (eq. 43); B_d = 2 omega_d "
                               f"(zeta = 1): {', '.join(f'{2 * w:g}' for w in wd)} Nms/rad")
    md, kd = per(cfg.md), per(cfg.kd)
    bd = tuple(_round(2.0 * math.sqrt(m * k)) for m, k in zip(md, kd))
    return ({"bd": bd if joints > 1 else bd[0]},
            f"M_d = {', '.join(f'{m:g}' for m in md)} kg m^2, K_d = {', '.join(f'{k:g}' for k in kd)} Nm/rad as the "
            f"file gives them; B_d = 2 sqrt(M_d K_d) = {', '.join(f'{b:g}' for b in bd)} Nms/rad (zeta = 1)")


@dataclass
class Rise:
    """One gain rising geometrically on every joint, each joint stopping on its own rule."""

    start: float
    factor: float
    steps: int
    joints: int
    exponent: list[int] = field(default_factory=list)     # the next value to try: start * factor**e
    final: list[int | None] = field(default_factory=list)  # the exponent a joint stopped at (None: still rising)
    why: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.exponent = [0] * self.joints
        self.final = [None] * self.joints
        self.why = [""] * self.joints

    def value(self, e: int) -> float:
        return _round(self.start * self.factor**e)

    @property
    def done(self) -> bool:
        return all(f is not None for f in self.final)

    def chosen(self) -> list[float]:
        """Every joint's result: the value it stopped at (0 for an exponent below the first value)."""
        return [self.value(f) if f is not None and f >= 0 else 0.0 for f in self.final]

    def vector(self, ahead: int = 0) -> list[int]:
        """Every joint's exponent ``ahead`` steps on (a stopped joint stays where it stopped)."""
        return [f if f is not None else e + ahead for e, f in zip(self.exponent, self.final)]


def tune_tdcivf(runner: Runner, settings: TuneSettings) -> dict[str, Any]:
    """Steps 1-5 of section 2.6 for the runner's law (tdcivf); returns the procedure's document."""
    n = runner.joints
    cfg = runner.exp.controller(runner.controller)
    if not hasattr(cfg, "gamma") or not hasattr(cfg, "mbar"):
        raise UserError(f"tune: --controller {runner.controller} is not TDCIVF (section 2.6 tunes Mbar and Gamma)")
    damping, impedance_text = critically_damped(cfg, n)
    error_key = ERROR_KEYS[settings.error]
    limit = settings.torque_limit if settings.torque_limit is not None else runner.exp.experiment.command_limit
    clamp = runner.exp.experiment.command_limit

    def gains(mbar: Sequence[float], gamma: Sequence[float]) -> dict[str, Any]:
        g: dict[str, Any] = {"mbar": tuple(mbar) if n > 1 else mbar[0], "gamma": tuple(gamma) if n > 1 else gamma[0]}
        g.update(damping)
        return g

    def noisy(c: Candidate, j: int) -> str:
        if c.fault:
            return f"fault ({c.fault})"
        if not c.joints:
            return "no log"
        f = c.joints[j]
        if f["peak_torque_nm"] >= clamp * (1.0 - 1e-9):
            return f"at the command clamp ({clamp:g} Nm)"
        if f["noise_ratio"] > settings.noise_threshold:
            return f"noisy (noise ratio {f['noise_ratio']:.3f} > {settings.noise_threshold:g})"
        return ""

    # ---- step 4: Gamma = 0, Mbar up until the joint becomes noisy
    rise = Rise(settings.mbar_start, settings.mbar_factor, settings.mbar_steps, n)
    zero = [0.0] * n
    while not rise.done:
        ahead = [a for a in range(runner.batch) if max(rise.vector(a)) < settings.mbar_steps]
        batch = [runner.candidate("4", gains([rise.value(e) for e in rise.vector(a)], zero)) for a in ahead]
        if not batch:
            for j in range(n):
                if rise.final[j] is None:
                    rise.final[j] = rise.exponent[j] - 1
                    rise.why[j] = f"quiet up to the last step ({settings.mbar_steps} steps)"
            break
        for c in runner.run(batch, "step 4"):
            c.verdict = "; ".join(filter(None, (noisy(c, j) for j in range(n)))) or "quiet"
            moved = False
            for j in range(n):
                if rise.final[j] is not None:
                    continue
                why = noisy(c, j)
                if why:
                    rise.final[j] = rise.exponent[j] - 1
                    rise.why[j] = why
                    moved = True
                else:
                    rise.exponent[j] += 1
            if moved:  # the rest of the batch assumed that joint still rising
                break
    if any(f is None or f < 0 for f in rise.final):
        bad = [j + 1 for j, f in enumerate(rise.final) if f is None or f < 0]
        raise UserError(f"tune: joint(s) {bad} noisy already at Mbar = {settings.mbar_start:g} "
                        f"({'; '.join(rise.why[j - 1] for j in bad)}): lower --mbar-start or raise --noise-threshold")
    base = _confirm(runner, lambda r: gains(r.chosen(), zero), noisy, rise, "4", 0,
                    "confirmation of step 4's Mbar (the joints stopped at different steps)")
    mbar = rise.chosen()

    # ---- step 5: Gamma up from zero while the error improves by more than the fraction
    def limited(c: Candidate, j: int) -> str:
        if c.fault:
            return f"fault ({c.fault})"
        f = c.joints[j]
        if f["peak_torque_nm"] >= limit * (1.0 - 1e-9):
            return f"torque limit ({f['peak_torque_nm']:.1f} >= {limit:g} Nm)"
        if f["noise_ratio"] > settings.noise_threshold:
            return f"noisy (noise ratio {f['noise_ratio']:.3f} > {settings.noise_threshold:g})"
        return ""

    grow = Rise(settings.gamma_start, settings.gamma_factor, settings.gamma_steps, n)
    previous = base
    while not grow.done:
        ahead = [a for a in range(runner.batch) if max(grow.vector(a)) < settings.gamma_steps]
        if not ahead:
            for j in range(n):
                if grow.final[j] is None:
                    grow.final[j] = grow.exponent[j] - 1
                    grow.why[j] = f"still improving at the last step ({settings.gamma_steps} steps)"
            break
        batch = []
        for a in ahead:
            gam = [grow.chosen()[j] if grow.final[j] is not None else grow.value(e)
                   for j, e in enumerate(grow.vector(a))]
            batch.append(runner.candidate("5", gains(mbar, gam)))
        for c in runner.run(batch, "step 5"):
            moved = False
            verdicts = []
            for j in range(n):
                if grow.final[j] is not None:
                    continue
                before, after = previous.joint_error(j, error_key), c.joint_error(j, error_key)
                gain = (before - after) / before if math.isfinite(before) and before > 0 else -math.inf
                why = limited(c, j)
                if not why and not gain > settings.min_improvement:
                    why = (f"improved by {100 * gain:.1f} % <= {100 * settings.min_improvement:g} %"
                           if math.isfinite(gain) else "no improvement")
                if why:
                    grow.final[j] = grow.exponent[j] - 1
                    grow.why[j] = why
                    moved = True
                    verdicts.append(f"joint {j + 1}: stop, {why}" if n > 1 else f"stop: {why}")
                else:
                    grow.exponent[j] += 1
                    verdicts.append(f"joint {j + 1}: improved {100 * gain:.1f} %" if n > 1
                                    else f"improved {100 * gain:.1f} %")
            c.verdict = "; ".join(verdicts)
            previous = c
            if moved:
                break
    result = _confirm(runner, lambda r: gains(mbar, r.chosen()), limited, grow, "confirm", -1,
                      "the tuned gains, confirmed (the joints stopped at different steps)")
    chosen = grow.chosen()
    final_gains = result.gains
    for c in runner.ran:
        if not c.verdict:
            c.verdict = "run ahead of the stop (--jobs), counted in the cost"
    first = runner.ran[0]
    step4 = [c for c in runner.ran if c.step == "4"]
    step5 = [base] + [c for c in runner.ran if c.step == "5"]
    return {
        "controller": runner.controller, "procedure": "section 2.6", "settings": settings.__dict__,
        "impedance": impedance_text, "error": settings.error, "torque_limit_nm": limit,
        "mbar": mbar if n > 1 else mbar[0], "gamma": chosen if n > 1 else chosen[0],
        "mbar_stop": rise.why, "gamma_stop": grow.why, "gains": _plain(final_gains),
        "result": result.as_json(), "start": first.as_json(), "step4": [c.as_json() for c in step4],
        "step5": [c.as_json() for c in step5],
        "candidates": [c.as_json() for c in runner.ran],
    }


def _confirm(runner: Runner, gains: Callable[[Rise], dict[str, Any]], check: Callable[[Candidate, int], str],
             rise: Rise, step: str, floor: int, verdict: str) -> Candidate:
    """The step's result as one run (run already, or once more to confirm it), each joint it puts past
    the step's limit lowered a step (the joints are coupled) until none is; ``floor`` is the lowest
    exponent a joint may reach (0: the first value; -1: the gain's zero before the first)."""
    while True:
        want = gains(rise)
        found = next((c for c in runner.ran if c.gains == want), None)
        if found is None:
            found = runner.run([runner.candidate(step, want)], f"step {step} confirm")[0]
            found.verdict = verdict
        lowered = False
        for j in range(runner.joints):
            why = check(found, j)
            f = rise.final[j]
            if why and f is not None and f - 1 >= floor:
                found.verdict += f"; joint {j + 1}: {why}: lowered a step"
                rise.final[j] = f - 1
                rise.why[j] = f"{rise.why[j]}; lowered a step: {why} with the other joints' gains"
                lowered = True
            elif why:
                raise UserError(f"tune: joint {j + 1}: {why} at its lowest gain")
        if not lowered:
            return found


# --------------------------------------------------------------------------------- generic search
AFC_PARAMETERS = ("k", "td", "ti", "eta", "alpha")
SEARCH_PARAMETERS = {"afc": AFC_PARAMETERS, "tdcivf": ("mbar", "gamma")}


def _to_search(name: str, value: float) -> float:
    """Search space: log of the gain (alpha through log(1 - alpha): it must stay below 1)."""
    return math.log(1.0 - value) if name == "alpha" else math.log(value)


def _from_search(name: str, x: float) -> float:
    return _round(1.0 - math.exp(x)) if name == "alpha" else _round(math.exp(x))


def search(runner: Runner, settings: TuneSettings, parameters: Sequence[str] = AFC_PARAMETERS,
           step: float = math.log(2.0), min_step: float = math.log(2.0) / 16) -> dict[str, Any]:
    """A compass (pattern) search of ``parameters`` from the experiment's values: each round runs every
    parameter a step up and a step down (in search space) from the best point; the best improvement
    moves the point, no improvement halves the step. Stops at ``settings.budget`` runs or the smallest
    step. A generic method, not the chapter's: what the "trial and error" of section 4.2 amounts to
    when a machine does it."""
    cfg = runner.exp.controller(runner.controller)
    if runner.joints != 1:
        raise UserError("tune: the generic search is for one joint")
    error_key = ERROR_KEYS[settings.error]
    limit = settings.torque_limit if settings.torque_limit is not None else runner.exp.experiment.command_limit
    x = {p: _to_search(p, float(getattr(cfg, p))) for p in parameters}

    def score(c: Candidate) -> float:
        """The error, or inf past the limits step 5 has (fault, noise threshold, peak torque): the same
        constraints as the procedure's, so that the two reach comparable gains."""
        if c.fault or not c.joints:
            return math.inf
        j = c.joints[0]
        if j["noise_ratio"] > settings.noise_threshold or j["peak_torque_nm"] >= limit * (1.0 - 1e-9):
            return math.inf
        return c.error(error_key)

    def at(point: dict[str, float], what: str) -> Candidate:
        return runner.candidate(what, {p: _from_search(p, v) for p, v in point.items()})

    best = runner.run([at(x, "search")], "search")[0]
    best.verdict = "start (the experiment's gains)"
    history = [best]
    while len(runner.ran) < settings.budget and step >= min_step:
        room = settings.budget - len(runner.ran)
        trials: list[tuple[Candidate, dict[str, float]]] = []
        for p in parameters:
            for sign in (1.0, -1.0):
                y = dict(x)
                y[p] += sign * step
                if p == "alpha" and y[p] >= 0.0:
                    continue
                c = at(y, "search")
                if all(c.name != r.name for r in runner.ran) and all(c.name != t.name for t, _ in trials):
                    trials.append((c, y))
        trials = trials[:room]
        if not trials:
            step /= 2.0
            continue
        results = runner.run([c for c, _ in trials], "search")
        history.extend(results)
        winner = min(zip(results, (y for _, y in trials)), key=lambda r: score(r[0]))
        for c in results:
            c.verdict = ("best so far" if c is winner[0] and score(c) < score(best) else
                         "past the limits" if not math.isfinite(score(c)) else "")
        if score(winner[0]) < score(best):
            best, x = winner[0], winner[1]
        else:
            step /= 2.0
    return {"controller": runner.controller, "procedure": "compass search", "settings": settings.__dict__,
            "error": settings.error, "torque_limit_nm": limit, "parameters": list(parameters), "gains": _plain(best.gains),
            "result": best.as_json(), "start": history[0].as_json(),
            "candidates": [c.as_json() for c in runner.ran]}


# ------------------------------------------------------------------------------------- output
def write_tuned(runner: Runner, doc: dict[str, Any]) -> Path:
    """The tuned gains as an experiment file: the input file with the law's gains replaced (and the
    target impedance critically damped), loadable by ``tdc-hil run -e``."""
    raw = apply_overrides(runner.file_raw, [parse_override(o) for o in runner.overrides])
    for key, value in doc["gains"].items():
        raw = apply_overrides(raw, [(f"controllers.{runner.controller}.{key}", value)])
    info = raw.setdefault("experiment", {})
    info["name"] = f"{runner.exp.experiment.name}_tuned_{runner.controller}"
    info["controllers"] = [runner.controller]
    info["description"] = (f"{runner.controller} gains tuned by tdc-hil tune ({doc['procedure']}) on "
                           f"{runner.exp.experiment.name}")
    experiment_from_dict(raw, "tuned gains")  # it must load
    r = doc["result"]
    header = (f"# Tuned by: tdc-hil tune {runner.path} --controller {runner.controller}"
              f"{''.join(f' --set {o}' for o in runner.overrides)}\n"
              f"# Procedure: {doc['procedure']}; {doc['cost']['runs']} runs. Gains: "
              f"{', '.join(f'{k} = {v}' for k, v in doc['gains'].items())}.\n"
              f"# The tuned run: max|e| {r['max_abs_error_rad']:.6f} rad, mean|e| {r['mean_abs_error_rad']:.6f} rad "
              f"(tdc-hil run -e this file reproduces it).\n")
    path = runner.out_dir / TUNED_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(header + yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    return path


def tune(path: str, controller: str, settings: TuneSettings, *, method: str = "procedure", overrides: Sequence[str] = (),
         out: str | None = None, mode: str = "lockstep", bus: str | None = None, jobs: int = 1,
         executor: str = "local", scheduler: str | None = None, force: bool = False,
         stop_requested: Callable[[], bool] = lambda: False, progress: bool = True,
         report: bool = True) -> dict[str, Any]:
    """``tdc-hil tune``: section 2.6 for TDCIVF, the generic search for AFC; the tuned file, the
    report and the cost."""
    if controller not in SEARCH_PARAMETERS:
        raise UserError(f"tune: --controller {controller}: tdcivf (section 2.6, or a search) or afc (a search)")
    if method not in ("procedure", "search") or (method == "procedure" and controller != "tdcivf"):
        raise UserError(f"tune: --method {method}: section 2.6's procedure is TDCIVF's; --method search for "
                        f"{controller}")
    runner = Runner(path, overrides, out, mode, bus, controller, jobs=jobs, executor=executor, scheduler=scheduler,
                    force=force, stop_requested=stop_requested, progress=progress,
                    label="tune" if method == "procedure" else "search")
    runner.cutoff = settings.noise_cutoff_hz
    try:
        if method == "procedure":
            doc = tune_tdcivf(runner, settings)
        else:
            doc = search(runner, settings, SEARCH_PARAMETERS[controller])
    except _Stopped:
        return {"interrupted": True, "out": str(runner.out_dir), "cost": runner.cost(), "notes": runner.notes}
    doc["experiment"] = runner.exp.experiment.name
    doc["source"] = runner.path
    doc["out"] = str(runner.out_dir)
    doc["cost"] = runner.cost()
    doc["tuned_file"] = str(write_tuned(runner, doc))
    doc["notes"] = list(dict.fromkeys(runner.notes))
    if report:
        from tdc_hil.study.tune_report import write_tune_report

        doc.update(write_tune_report(doc, runner.out_dir / "report"))
    return doc
