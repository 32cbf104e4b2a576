"""``tdc-hil run``: the experiment's laws in turn, one drive and one MCAP log each."""

from __future__ import annotations

import json
import os
import platform
import socket
import tempfile
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from tdc_hil.config.experiment import Experiment
from tdc_hil.errors import BenchFault, UserError
from tdc_hil.host import native
from tdc_hil.logs.progress import RunProgress
from tdc_hil.logs.sinks import SinkSet
from tdc_hil.logs.writer import McapSink
from tdc_hil.loop.bench import DriveMode, run_one
from tdc_hil.loop.controller import Mode
from tdc_hil.loop.result import RunResult
from tdc_hil.version import __version__
from tdc_hil.wire.ports import BusSpec

if TYPE_CHECKING:
    from tdc_hil.logs.live.feed import LiveFeed

DEFAULT_LOG_DIR = "logs"


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    def v(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "unknown"

    return {"tdc_hil": __version__, "python_can": v("python-can"), "numpy": v("numpy"), "mcap": v("mcap"),
            "python": platform.python_version()}


def log_name(exp: Experiment, controller: str, started: float) -> str:
    stamp = datetime.fromtimestamp(started, tz=timezone.utc).strftime("%Y%m%dT%H%M%S.%f")[:-3] + "Z"
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in exp.experiment.name)
    return f"{stamp}_{safe}_{controller}.mcap"


def run_metadata(exp: Experiment, controller: str, spec: BusSpec, mode: Mode, drive_pid: int | None,
                 started: float, fields: tuple[str, ...], experiment_path: str,
                 overrides: list[str]) -> dict[str, str]:
    meta = {
        "controller": controller,
        "experiment": exp.experiment.name,
        "experiment_file": experiment_path,
        "overrides": json.dumps(overrides),
        "config": json.dumps(exp.to_dict(), sort_keys=True),
        "bus": str(spec),
        "mode": mode,
        "seed": str(exp.experiment.seed),
        "rate_hz": repr(exp.experiment.rate_hz),
        "ticks_planned": str(exp.ticks),
        "start_time": datetime.fromtimestamp(started, tz=timezone.utc).isoformat(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "drive_pid": str(drive_pid) if drive_pid is not None else "",
        "controller_pid": str(os.getpid()),
        "fields": json.dumps(list(fields)),
        "hot_path": native.status().describe(),   # compiled (mypyc) or pure Python, and why
    }
    meta.update({f"version_{k}": v for k, v in versions().items()})
    return meta


def writable_directory(out: Path) -> None:
    """``out`` exists (made if need be) and a file can be written in it; otherwise a one-line
    :class:`UserError` before anything runs (a read-only mount or a missing permission would only show
    when the log writer starts)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create directory: {exc.strerror}") from exc
    try:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".tdc-hil-write-test-"):
            pass
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write logs there: {exc.strerror}") from exc


def run_experiment(exp: Experiment, controllers: tuple[str, ...], spec: BusSpec, mode: Mode,
                   drive: DriveMode = "spawn", *, out_dir: str | None = None, log: bool = True,
                   stop_requested: Callable[[], bool] = lambda: False, experiment_path: str = "",
                   overrides: list[str] | None = None, live: LiveFeed | None = None,
                   progress: bool = False) -> tuple[list[RunResult], list[str], tuple[str, str] | None]:
    """Run each controller in turn; stops at the first bench fault (returned, with the results so far).

    ``live``: the live view (started by the caller, one for all the runs) hears every run's frames and
    ticks beside its MCAP log, also with ``log`` off. ``progress``: each run shows its bar on stderr."""
    results: list[RunResult] = []
    notes: list[str] = []
    if live is not None:
        live.stop_requested = stop_requested
    out = Path(out_dir or DEFAULT_LOG_DIR)
    if log:
        writable_directory(out)
    for name in controllers:
        sinks: list[McapSink] = []
        bars: list[RunProgress] = []
        started = time.time()

        def make_sink(fields: tuple[str, ...], drive_pid: int | None, name: str = name, started: float = started,
                      sinks: list[McapSink] = sinks, bars: list[RunProgress] = bars) -> McapSink | SinkSet | None:
            meta = run_metadata(exp, name, spec, mode, drive_pid, started, fields, experiment_path, overrides or [])
            sink = None
            if log:
                sink = McapSink(str(out / log_name(exp, name, started)), fields, meta)
                sinks.append(sink)
            if live is None and not progress:
                return sink
            # the log, the live view and the bar side by side (the log first: its cost is the measured one)
            parts: list[McapSink | LiveFeed | RunProgress] = [sink] if sink is not None else []
            if live is not None:
                note = live.begin(fields, meta, mode)
                if note is not None:
                    notes.append(note)
                parts.append(live)
            if progress:
                bars.append(RunProgress(name, exp.ticks, fields, mode == "realtime"))
                parts.append(bars[-1])
            listeners = [p for p in parts if not isinstance(p, RunProgress)]
            return SinkSet(parts, listeners, sink.pid if sink is not None else None)

        def finish(record: str, values: dict[str, str], bars: list[RunProgress] = bars) -> None:
            for bar in bars:
                bar.close()
            bars.clear()
            if live is not None:
                live.metadata(record, values)

        wanted = log or live is not None or progress
        try:
            result, _ = run_one(exp, name, spec, mode, drive, make_sink if wanted else None, stop_requested, notes)
        except (BenchFault, UserError) as exc:
            # a UserError here is the bench refusing the run (a drive on the other clock): no torque was sent
            cause = exc.cause if isinstance(exc, BenchFault) else "refused"
            finish("fault", {"cause": cause, "message": str(exc)})
            for s in sinks:
                s.metadata("fault", {"cause": cause, "message": str(exc)})
                s.close()
            if isinstance(exc, UserError):
                raise
            return results, notes, (cause, str(exc))
        fault = result.fault
        if fault is not None:
            finish("fault", {"cause": "interrupted" if fault == "interrupted" else "bench", "message": fault})
        else:
            finish("summary", {"result": json.dumps(result.as_json())})
        for s in sinks:
            if fault is not None:
                s.metadata("fault", {"cause": "interrupted" if fault == "interrupted" else "bench",
                                     "message": fault, "ticks": str(result.ticks)})
            s.metadata("summary", {"result": json.dumps(result.as_json())})
            err = s.close()
            result.mcap = s.path
            if err is not None and err != fault:
                if fault is None:
                    fault = err
                else:
                    notes.append(err)
        results.append(result)
        if fault is not None:
            if fault == "interrupted":
                return results, notes, None
            return results, notes, ("bench", fault)
        if stop_requested():
            break
    return results, notes, None
