"""One run of the bench: open the bus, bring up the drive, run one law, log, tidy up.

Drive placement:

* embedded (no bus spec): the drive lives in this process on python-can's virtual bus. In lockstep
  it is serviced cooperatively between the controller's sends and receives (deterministic, no
  threads); in realtime it runs in a thread.
* ``spawn``: ``python -m firmware_sim`` as a child process with the experiment's plant, started
  after our bus is open (so its first heartbeat is heard) and stopped afterwards.
* ``external``: a drive that is already on the bus (a real one, or one started by hand).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import yaml

from tdc_hil.config.experiment import DrivePlantFile, Experiment
from tdc_hil.errors import BenchFault, UserError
from tdc_hil.host import procfs, rt
from tdc_hil.laws import make_law
from tdc_hil.loop.controller import ControllerNode, Mode, RunResult, TickSink
from tdc_hil.wire.ports import BusPort, BusSpec, embedded_channel, open_bus, open_embedded

DriveMode = Literal["spawn", "external"]


def drive_file_for(exp: Experiment) -> DrivePlantFile:
    return DrivePlantFile(exp.plant, exp.drive, exp.experiment.seed, exp.experiment.rate_hz)


def write_drive_file(exp: Experiment, directory: str) -> str:
    from tdc_hil.config.schema import to_plain

    path = os.path.join(directory, "drive.yaml")
    with open(path, "w", encoding="utf-8") as f:
        yaml.safe_dump(to_plain(drive_file_for(exp)), f, sort_keys=False)
    return path


def drive_said(text: str) -> str:
    """``"; drive said: LAST LINE"`` of a stopped drive's output, or "" when it said nothing."""
    lines = text.strip().splitlines()
    return f"; drive said: {lines[-1]}" if lines else ""


@dataclass
class DriveHandle:
    pid: int | None
    stop: Callable[[], str]
    # a spawned drive: wait_ready(timeout, stop_requested) returns once its bus is open
    wait_ready: Callable[[float, Callable[[], bool]], None] = lambda timeout, stop_requested: None


@contextlib.contextmanager
def embedded_drive(exp: Experiment, mode: Mode) -> Iterator[tuple[BusPort, Callable[[], None] | None, DriveHandle]]:
    """The drive in this process; yields (controller port, pump or None, handle)."""
    from firmware_sim.drive import DriveNode
    from firmware_sim.main import DRIVE_PRIORITY, DriveLoop

    channel = embedded_channel()
    ctl = open_embedded(channel)
    drv = open_embedded(channel)
    node = DriveNode(drive_file_for(exp), drv.send, time.perf_counter, mode)
    loop = DriveLoop(drv, node)
    pump: Callable[[], None] | None = None
    thread = None
    if mode == "lockstep":
        def pump() -> None:
            loop.service(0.0)
        node.heartbeat()
    else:
        priority = DRIVE_PRIORITY if exp.runtime.realtime_priority > 0 else 0

        def drive_thread() -> None:  # the spawned drive's scheduling, for this thread only (Linux: per thread)
            rt.setup_realtime(priority, None)
            loop.run()

        thread = threading.Thread(target=drive_thread, name="embedded-drive", daemon=True)
        thread.start()

    def stop() -> str:
        loop.running = False
        if thread is not None:
            thread.join(timeout=2.0)
        node.shutdown()
        return ""

    try:
        yield ctl, pump, DriveHandle(os.getpid(), stop)
    finally:
        stop()
        ctl.close()
        drv.close()


@contextlib.contextmanager
def spawned_drive(exp: Experiment, spec: BusSpec, mode: Mode) -> Iterator[DriveHandle]:
    """``python -m firmware_sim`` as a child with the experiment's plant and drive settings."""
    with tempfile.TemporaryDirectory(prefix="tdc-hil-drive-") as tmp:
        plant_file = write_drive_file(exp, tmp)
        log_path = os.path.join(tmp, "drive.log")
        log = open(log_path, "w+b")  # noqa: SIM115 - closed in stop()
        ready = os.path.join(tmp, "ready")
        cmd = [sys.executable, "-m", "firmware_sim", "--bus", spec.text, "--plant", plant_file,
               "--mode", mode, "--rate", repr(exp.experiment.rate_hz), "--exit-with-parent", "--ready-file", ready]
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

        def stop() -> str:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            log.seek(0)
            text = log.read().decode(errors="replace")
            log.close()
            return text

        def wait_ready(timeout: float, stop_requested: Callable[[], bool]) -> None:
            """Until the drive has opened the bus: Python's start-up is not the bus's silence, and on a
            slow machine (a TCG VM: 15-20x) it takes longer than any sane handshake timeout."""
            deadline = time.monotonic() + timeout
            while not os.path.exists(ready):
                if stop_requested():
                    raise BenchFault("interrupted", "interrupted while the drive was starting")
                if proc.poll() is not None:
                    raise BenchFault("no_drive", f"the drive process exited with status {proc.returncode} "
                                     f"before it opened bus {spec.text}{drive_said(stop())}")
                if time.monotonic() > deadline:
                    raise BenchFault("no_drive", f"the drive process did not open bus {spec.text} within "
                                     f"{timeout:g} s (runtime.drive_start_timeout)")
                time.sleep(0.01)

        handle = DriveHandle(proc.pid, stop, wait_ready)
        try:
            yield handle
        finally:
            if not log.closed:
                stop()


def run_one(exp: Experiment, controller: str, spec: BusSpec, mode: Mode, drive: DriveMode = "spawn",
            sink_factory: Callable[[ControllerNode, int | None], TickSink] | None = None,
            stop_requested: Callable[[], bool] = lambda: False,
            notes: list[str] | None = None) -> tuple[RunResult, ControllerNode]:
    """Run ``controller`` once; returns its result (with ``fault`` set if the bench failed safe)."""
    law = make_law(controller, exp)
    notes = notes if notes is not None else []
    if spec.embedded:
        if drive == "external":
            raise UserError("--drive external needs a --bus (the embedded bench has its own drive)")
        ctx = embedded_drive(exp, mode)
        with ctx as (port, pump, handle):
            return _run(exp, law, port, mode, pump, handle, "embedded", sink_factory, stop_requested, notes)
    port = open_bus(spec)
    try:
        if drive == "spawn":
            with spawned_drive(exp, spec, mode) as handle:
                handle.wait_ready(exp.runtime.drive_start_timeout, stop_requested)
                try:
                    return _run(exp, law, port, mode, None, handle, spec.text, sink_factory, stop_requested, notes)
                except BenchFault as exc:
                    if exc.cause == "no_drive":
                        raise BenchFault("no_drive", f"{exc}{drive_said(handle.stop())}") from exc
                    raise
        return _run(exp, law, port, mode, None, DriveHandle(None, lambda: ""), spec.text, sink_factory,
                    stop_requested, notes)
    finally:
        port.close()


def _run(exp: Experiment, law, port: BusPort, mode: Mode, pump, handle: DriveHandle, bus: str,  # type: ignore[no-untyped-def]
         sink_factory, stop_requested, notes: list[str]) -> tuple[RunResult, ControllerNode]:
    node = ControllerNode(exp, law, port, mode, None, pump, stop_requested)
    sink = sink_factory(node, handle.pid) if sink_factory is not None else None
    if sink is not None:
        node.sink = sink
    if mode == "realtime":
        notes.extend(rt.setup_realtime(exp.runtime.realtime_priority, exp.runtime.cpu))
    other = handle.pid if handle.pid not in (None, os.getpid()) else None
    logger = getattr(sink, "proc", None)
    pids = (other, logger.pid if logger else None)
    before: list[float | None] = [None, None]
    cpu0 = 0.0

    def started() -> None:  # from the first tick: the drive's start-up and the handshake are not ticks
        nonlocal before, cpu0
        before = [procfs.cpu_seconds(p) if p else None for p in pids]
        cpu0 = time.process_time()

    rows, fault = node.run(started)
    cpu = time.process_time() - cpu0 if cpu0 else 0.0
    after = [procfs.cpu_seconds(p) if p else None for p in pids]
    notes.extend(node.notes)
    result = node.summarise(rows, fault, handle.pid, bus)
    ticks = max(result.ticks, 1)
    per_tick = [None if a is None or b is None else round((a - b) / ticks * 1e6, 2) for a, b in zip(after, before)]
    result.timing["cpu_us_per_tick"] = {
        "controller": round(cpu / ticks * 1e6, 2),
        "drive": per_tick[0] if other else None,  # embedded: inside the controller's figure
        "logger": per_tick[1],
    }
    return result, node


def default_experiment() -> Path:
    return Path(__file__).resolve().parents[2] / "configs" / "experiments" / "paper_s4.yaml"
