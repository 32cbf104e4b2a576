"""``tdc-hil sweep``: every case of an experiment's ``sweep:`` section, one full run and one MCAP each.

A case is one (value, controller) of the sweep: the experiment file, the command line's ``--set``
overrides, then ``parameter=value`` applied for that controller alone (so ``controller.gamma``
means ``controllers.<case's controller>.gamma``). A law that has no such key (PID in a sweep of
``controller.mbar``) runs once, as the file has it: a reference case (``<law>_reference``, drawn as a
horizontal line against the swept value). Each case is an ordinary run through
:func:`tdc_hil.loop.session.run_experiment` (its own drive, its own MCAP writer), written to a private
``.partial/`` folder and moved into place as ``OUT/<experiment>/<case>.mcap`` when it is finished,
so a log under its case name is always a whole run.

Resuming: a case whose log exists, is complete (a summary, no fault, every planned tick) and whose
recorded configuration hashes to the case's hash is not run again; its figures are read from the
log. The hash covers the case's resolved configuration (less the ``sweep`` section, the
``experiment.controllers`` list and the settings of other controllers, none of which change the
run), the controller, the mode and the bus; it is computed from the ``config`` metadata every log
carries, so nothing beyond the ordinary run metadata needs to be stored.

Executors: ``local`` runs cases in this process (``--jobs 1``) or in a pool of processes
(``--jobs N``); ``dask`` submits them to a Dask distributed scheduler (``--scheduler ADDRESS``),
whose workers must see ``OUT`` on a shared file system. Only lockstep cases on the embedded bench
are independent of each other, so those are the only ones that run concurrently.

Every figure (JSON and report) is computed from the logs, so a resumed case, a fresh one, a case
run by a pool or by a Dask worker give the same numbers bit for bit.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import json
import multiprocessing
import os
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tdc_hil.config.experiment import CONTROLLER_NAMES
from tdc_hil.config.files import experiment_from_dict
from tdc_hil.config.paths import apply_overrides, parse_override
from tdc_hil.config.yamlsafe import read_yaml
from tdc_hil.errors import ConfigError, LogFileError, UserError
from tdc_hil.logs.metrics import TrackingError
from tdc_hil.logs.progress import CaseProgress
from tdc_hil.logs.reader import RunLog, read_log
from tdc_hil.logs.ticks import LATENESS, RTT
from tdc_hil.loop.session import run_experiment
from tdc_hil.study.measures import case_metrics
from tdc_hil.study.naming import case_name, reference_case_name, safe
from tdc_hil.study.report import collect_records, lacks_parameter, write_report
from tdc_hil.study.tables import case_status
from tdc_hil.wire.ports import parse_bus_spec

DEFAULT_SWEEP_DIR = os.path.join("logs", "sweeps")
PARTIAL_DIR = ".partial"
REPORT_DIR = "report"
MODES = ("lockstep", "realtime")
EXECUTORS = ("local", "dask")

CASE_KEYS = ("max_abs_error_rad", "mean_abs_error_rad", "rms_error_rad", "max_abs_error_m", "mean_abs_error_m",
             "rms_error_m", "rms_torque_nm", "peak_torque_nm", "peak_ivf_torque_nm", "peak_injection_torque_nm",
             "torque_noise_ratio", "ticks")










def case_hash(config: dict[str, Any], controller: str, mode: str, bus: str) -> str:
    """What makes a case's run what it is: its resolved config, controller, mode and bus."""
    c = json.loads(json.dumps(config))
    c.pop("sweep", None)
    if isinstance(c.get("experiment"), dict):
        c["experiment"].pop("controllers", None)
    if isinstance(c.get("controllers"), dict):
        c["controllers"] = {controller: c["controllers"].get(controller)}
    blob = json.dumps({"config": c, "controller": controller, "mode": mode, "bus": bus}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


# -------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Case:
    name: str
    controller: str
    parameter: str | None
    value: Any
    config: dict[str, Any]
    hash: str
    path: str
    ticks: int
    overrides: tuple[str, ...]
    reference: bool = False
    """A law without the swept ``controller.KEY``: one case at the first value, nothing overridden (a
    horizontal reference line in the report)."""

    def spec(self, source: str, mode: str, bus: str) -> dict[str, Any]:
        """Everything a worker needs (plain data: pickles for a process pool and for Dask)."""
        return {"name": self.name, "controller": self.controller, "config": self.config, "hash": self.hash,
                "path": self.path, "source": source, "mode": mode, "bus": bus, "overrides": list(self.overrides)}


@dataclass
class SweepPlan:
    source: str
    experiment: str
    description: str
    figure: str
    parameter: str | None
    values: tuple[Any, ...]
    controllers: tuple[str, ...]
    mode: str
    bus: str
    out_dir: Path
    cases: list[Case] = field(default_factory=list)


def plan_sweep(path: str, overrides: list[str] | None = None, out: str | None = None,
               mode: str = "lockstep", bus: str | None = None) -> SweepPlan:
    """Read the sweep file and resolve every case; every config error surfaces here, before any run."""

    if mode not in MODES:
        raise UserError(f"--mode {mode!r}: expected one of {', '.join(MODES)}")
    spec = parse_bus_spec(bus)
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    parsed = [parse_override(o) for o in (overrides or [])]
    raw = apply_overrides(raw, parsed)
    label = str(path) if not parsed else f"{path} (with --set)"
    base = experiment_from_dict(raw, label)
    sweep = base.sweep
    if sweep is None:
        raise ConfigError(f"{path}: no sweep: section (a sweep file needs sweep: with parameter, values "
                          "and/or controllers)")
    controllers = sweep.controllers or base.experiment.controllers or tuple(
        n for n in CONTROLLER_NAMES if getattr(base.controllers, n) is not None)
    if not controllers:
        raise ConfigError(f"{path}: sweep: no controllers (give sweep.controllers or controllers settings)")
    for name in controllers:
        if name not in CONTROLLER_NAMES:
            raise ConfigError(f"{path}: sweep.controllers: unknown controller {name!r} "
                              f"(known: {', '.join(CONTROLLER_NAMES)})")
        base.controller(name)
    values: tuple[Any, ...] = sweep.values if sweep.parameter is not None else (None,)
    exp_dir = Path(out or DEFAULT_SWEEP_DIR).absolute() / safe(base.experiment.name)
    plan = SweepPlan(str(path), base.experiment.name, base.experiment.description, sweep.figure, sweep.parameter,
                     tuple(sweep.values), tuple(controllers), mode, str(spec), exp_dir)
    seen: dict[str, int] = {}
    for index, value in enumerate(values):
        for controller in controllers:
            reference = sweep.parameter is not None and lacks_parameter(sweep.parameter, controller)
            if reference and index > 0:
                continue
            settings = [(sweep.parameter, value)] if sweep.parameter is not None and not reference else []
            name = reference_case_name(controller) if reference else case_name(sweep.parameter, value, controller,
                                                                                 index)
            if name in seen:
                raise ConfigError(f"{path}: sweep.values: two cases would be named {name!r} "
                                  f"(values {index} and {seen[name]})")
            seen[name] = index
            try:
                case = make_case(str(path), raw, name, controller, settings, exp_dir, mode, str(spec),
                                 list(overrides or []), sweep.parameter, None if reference else value, reference)
            except ConfigError as exc:
                if not settings:
                    raise
                raise ConfigError(f"{path}: sweep.parameter {sweep.parameter!r}: "
                                  f"{str(exc).removeprefix('--set ')}") from None
            plan.cases.append(case)
    if sweep.parameter is not None and all(c.reference for c in plan.cases):
        raise ConfigError(f"{path}: sweep.parameter {sweep.parameter!r}: no selected controller "
                          f"({', '.join(controllers)}) has it")
    return plan


def make_case(source: str, raw: dict[str, Any], name: str, controller: str, settings: Sequence[tuple[str, Any]],
              exp_dir: Path, mode: str, bus: str, overrides: Sequence[str] = (), parameter: str | None = None,
              value: Any = None, reference: bool = False) -> Case:
    """One case: ``raw`` (the file with the command line's ``overrides`` applied) with ``settings``
    (dotted paths, ``controller.KEY`` meaning this case's law) applied, validated and hashed."""
    case_raw = apply_overrides(raw, list(settings), (controller,)) if settings else raw
    exp = experiment_from_dict(case_raw, f"{source} (case {name})")
    config = exp.to_dict()
    shown = [f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in settings]
    return Case(name, controller, parameter, value, config, case_hash(config, controller, mode, bus),
                str(exp_dir / f"{name}.mcap"), exp.ticks, (*overrides, *shown), reference)


def plan_cases(source: str, experiment: str, description: str, cases: Sequence[Case], out_dir: Path,
               mode: str, bus: str) -> SweepPlan:
    """A plan of cases made elsewhere (:func:`make_case`; the tuner's candidates): run by
    :func:`run_sweep` like a sweep's, with the same logs, hashes and resuming."""
    return SweepPlan(source, experiment, description, "", None, (), tuple(dict.fromkeys(c.controller for c in cases)),
                     mode, bus, out_dir, list(cases))


# ------------------------------------------------------------------------------------ resume
def completed_case(case: Case, mode: str, bus: str) -> dict[str, Any] | None:
    """The figures of ``case``'s existing log if it is a whole run of exactly this case, else None."""

    p = Path(case.path)
    if not p.is_file():
        return None
    try:
        log = read_log(p, frames=False)
        config = log.config
    except LogFileError:
        return None
    if log.truncated or log.damaged or log.fault is not None or log.summary is None \
            or log.ticks.shape[0] != case.ticks:
        return None
    if case_hash(config, log.controller, log.run.get("mode", ""), log.run.get("bus", "")) != case.hash:
        return None
    return {**case_metrics(log), **progress_figures(log)}


# ------------------------------------------------------------------------------------ worker
_STOP = threading.Event()


def _stop_requested() -> bool:
    return _STOP.is_set()


def _worker_init() -> None:
    """Pool workers: SIGINT/SIGTERM finish the case in progress (its log), not kill it mid-write."""
    def handler(signum: int, frame: object) -> None:
        _STOP.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, handler)


def run_case(spec: dict[str, Any], stop_requested: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Run one case (in this process, a pool worker or a Dask worker) and return its figures."""

    started = time.perf_counter()
    stop = stop_requested or _stop_requested
    if stop():  # a pool worker handed this case after the sweep was stopped: leave it for the next run
        return {"name": spec["name"], "not_run": True}
    final = Path(spec["path"])
    partial = final.parent / PARTIAL_DIR / f"{spec['name']}-{os.getpid()}-{threading.get_ident()}"
    shutil.rmtree(partial, ignore_errors=True)
    try:
        partial.mkdir(parents=True)
    except OSError as exc:
        raise UserError(f"--out {final.parent.parent}: cannot create {partial}: {exc.strerror}") from exc
    if final.exists():
        final.unlink()  # out of date (or it would have been resumed); never leave it to look current
    exp = experiment_from_dict(spec["config"], f"{spec['source']} (case {spec['name']})")
    results, notes, fault = run_experiment(
        exp, (spec["controller"],), parse_bus_spec(spec["bus"] if spec["bus"] != "embedded" else None),
        spec["mode"], "spawn", out_dir=str(partial), stop_requested=stop,
        experiment_path=spec["source"], overrides=spec["overrides"])
    written = sorted(partial.glob("*.mcap"))
    if written:
        os.replace(written[-1], final)
    shutil.rmtree(partial, ignore_errors=True)
    out: dict[str, Any] = {"name": spec["name"], "notes": notes}
    problem = fault[1] if fault is not None else (results[0].fault if results and results[0].fault else None)
    if written:
        log = read_log(final, frames=False)
        out.update(case_metrics(log))
        out.update(progress_figures(log))
    if problem is not None:
        out["fault"] = problem
    out["elapsed_s"] = round(time.perf_counter() - started, 3)
    return out


# ---------------------------------------------------------------------------------- executors
def _check_concurrency(plan: SweepPlan, jobs: int, executor: str) -> None:
    if jobs < 1:
        raise UserError(f"--jobs {jobs}: must be at least 1")
    concurrent = executor == "dask" or jobs > 1
    if not concurrent:
        return
    what = "--executor dask" if executor == "dask" else f"--jobs {jobs}"
    if plan.bus != "embedded":
        raise UserError(f"{what}: cases on one bus ({plan.bus}) would share its node ids; "
                        "run them one at a time (--jobs 1) or on the embedded bench")
    if plan.mode != "lockstep":
        raise UserError(f"{what}: realtime cases would compete for the CPUs; use --mode lockstep or --jobs 1")


def _local(specs: list[dict[str, Any]], jobs: int,
           stop: Callable[[], bool]) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    if jobs == 1 or len(specs) <= 1:
        for spec in specs:
            if stop():
                return
            yield spec, run_case(spec, stop)
        return
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=min(jobs, len(specs)), mp_context=ctx, initializer=_worker_init) as pool:
        futures = {pool.submit(run_case, spec): spec for spec in specs}
        pending = set(futures)
        try:
            while pending:
                done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    if fut.cancelled():
                        continue
                    yield futures[fut], fut.result()
                if stop():
                    for fut in pending:
                        fut.cancel()
        finally:
            for fut in pending:
                fut.cancel()


def dask_client(scheduler: str | None) -> Any:
    """A connected ``distributed.Client``; one-line user errors when dask is missing or unreachable."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise UserError("--executor dask needs dask.distributed, which is not installed "
                        "(pip install 'tdc-hil[dask]')") from None
    if not scheduler:
        raise UserError("--executor dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    try:
        return Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UserError(f"--scheduler {scheduler}: cannot connect: {exc}") from None


def _dask(specs: list[dict[str, Any]], scheduler: str | None,
          stop: Callable[[], bool]) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    client = dask_client(scheduler)
    try:
        from dask.distributed import as_completed

        futures = {}
        for spec in specs:
            fut = client.submit(run_case, spec, pure=False)
            futures[fut.key] = (fut, spec)
        stream = as_completed([f for f, _ in futures.values()])
        for fut in stream:
            yield futures[fut.key][1], fut.result()
            if stop():
                client.cancel([f for f, _ in futures.values() if not f.done()])
                return
    finally:
        client.close()


# ---------------------------------------------------------------------------------------- run
def case_entry(case: Case, figures: dict[str, Any], resumed: bool) -> dict[str, Any]:
    """One case of the ``--json`` document."""
    entry: dict[str, Any] = {"name": case.name,
                             "params": {case.parameter: case.value} if case.parameter is not None
                             and not case.reference else {},
                             "controller": case.controller}
    if case.reference:
        entry["reference"] = True
    for key in CASE_KEYS:
        if key in figures or not key.endswith("_m"):
            entry[key] = figures.get(key)
    entry["ticks_planned"] = case.ticks
    for extra in ("contact", "cooperation"):
        if extra in figures:
            entry[extra] = figures[extra]
    entry["mcap"] = case.path if Path(case.path).exists() else None
    entry["resumed"] = resumed
    entry["hash"] = case.hash
    if figures.get("fault"):
        entry["fault"] = figures["fault"]
    if "elapsed_s" in figures:
        entry["elapsed_s"] = figures["elapsed_s"]
    return entry


def run_sweep(plan: SweepPlan, *, jobs: int = 1, executor: str = "local", scheduler: str | None = None,
              force: bool = False, stop_requested: Callable[[], bool] = lambda: False,
              progress: CaseProgress | None = None, report: bool = True) -> dict[str, Any]:
    """Run (or resume) every case of ``plan``, write the report, return the ``--json`` document.

    ``progress``: the bar (default: one on stderr when it is a terminal, else silent)."""

    if executor not in EXECUTORS:
        raise UserError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    _check_concurrency(plan, jobs, executor)
    try:
        plan.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {plan.out_dir.parent}: cannot create directory: {exc.strerror}") from exc
    if not os.access(plan.out_dir, os.W_OK):
        raise UserError(f"--out {plan.out_dir.parent}: directory is not writable")
    started = time.perf_counter()
    prog = progress if progress is not None else CaseProgress(len(plan.cases), plan.experiment)
    entries: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    to_run: list[Case] = []
    for case in plan.cases:
        figures = None if force else completed_case(case, plan.mode, plan.bus)
        if figures is None:
            to_run.append(case)
        else:
            entries[case.name] = case_entry(case, figures, True)
            prog.case_done(case.name, "up to date", _brief(figures), **_progress(figures))
    by_name = {c.name: c for c in plan.cases}
    specs = [c.spec(plan.source, plan.mode, plan.bus) for c in to_run]
    runner = _dask(specs, scheduler, stop_requested) if executor == "dask" else _local(specs, jobs, stop_requested)
    try:
        for spec, figures in runner:
            if figures.get("not_run"):
                continue
            case = by_name[spec["name"]]
            notes.extend(figures.get("notes", []))
            entries[case.name] = case_entry(case, figures, False)
            status = case_status(figures.get("fault"), False)
            detail = str(figures["fault"]) if status == "FAULT" else \
                f"{_brief(figures)}, {figures.get('elapsed_s', 0):.1f} s"
            prog.case_done(case.name, status, detail, **_progress(figures))
    finally:
        prog.close()
        with contextlib.suppress(OSError):
            (plan.out_dir / PARTIAL_DIR).rmdir()  # only when empty: a running Dask case may still use it
    cases = [entries[c.name] for c in plan.cases if c.name in entries]
    doc: dict[str, Any] = {
        "experiment": plan.experiment, "source": plan.source, "figure": plan.figure, "parameter": plan.parameter,
        "values": list(plan.values), "controllers": list(plan.controllers), "mode": plan.mode, "bus": plan.bus,
        "executor": executor, "jobs": jobs if executor == "local" else None, "out": str(plan.out_dir),
        "cases": cases,
        "ran": sum(1 for c in cases if not c["resumed"]), "resumed": sum(1 for c in cases if c["resumed"]),
        "failed": [c["name"] for c in cases if c.get("fault")],
        "not_run": [c.name for c in plan.cases if c.name not in entries],
    }
    if report:
        paths = [c["mcap"] for c in cases if c["mcap"]]
        if paths:
            rep = write_report(collect_records(paths, plan.out_dir), plan.out_dir / REPORT_DIR)
            doc["report"] = rep["report"]
            doc["figures"] = rep["figures"]
            notes.extend(rep["notes"])
    doc["notes"] = list(dict.fromkeys(notes))
    doc["elapsed_s"] = round(time.perf_counter() - started, 3)
    return doc




def progress_figures(log: RunLog) -> dict[str, Any]:
    """What a case adds to the bar (and nothing else reads): its worst lateness (s, realtime only: lockstep
    has no deadlines) and its lost replies (ticks whose reply never came: rtt NaN)."""
    out: dict[str, Any] = {}
    if log.has(RTT):
        out["lost_replies"] = int(np.isnan(log.column(RTT)).sum())
    if log.run.get("mode") == "realtime" and log.has(LATENESS) and log.ticks.shape[0]:
        out["worst_lateness_s"] = float(np.nanmax(log.column(LATENESS)))
    return out


def _progress(figures: dict[str, Any]) -> dict[str, Any]:
    """A case's figures as :meth:`CaseProgress.case_done`'s keywords."""
    return {"ticks": int(figures.get("ticks") or 0), "worst_lateness": figures.get("worst_lateness_s"),
            "lost": int(figures.get("lost_replies") or 0)}


def _brief(figures: dict[str, Any]) -> str:

    e = TrackingError.from_json(figures)
    return f"max|e| {e.max:.6f} {e.unit}" if isinstance(e.max, float) else ""




