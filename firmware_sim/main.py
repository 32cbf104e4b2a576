"""``python -m firmware_sim --bus SPEC --plant FILE``: the simulated drive as its own process."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from collections.abc import Callable

from tdc_hil import rt
from tdc_hil.bus import BusPort, open_bus, parse_bus_spec
from tdc_hil.config import load_drive_file, replace
from tdc_hil.errors import UserError

from .drive import ClockMode, DriveNode

DRIVE_PRIORITY = 40  # SCHED_FIFO in realtime mode: below the controller (50), above everything else


class DriveLoop:
    """Receive frames, hand them to the node, run its timers; until stopped."""

    def __init__(self, port: BusPort, node: DriveNode) -> None:
        self.port = port
        self.node = node
        self.running = True

    def service(self, timeout: float) -> None:
        """Handle what arrives within ``timeout`` seconds (at least one frame or one timer run)."""
        node = self.node
        wait = 0.0 if timeout == 0.0 else min(timeout, max(0.0, node.next_event() - node.clock()))
        frame = self.port.recv(wait)
        while frame is not None:
            node.handle_frame(frame[0], frame[1])
            frame = self.port.recv(0.0)
        node.poll()

    def run(self, keep_going: Callable[[], bool] = lambda: True) -> None:
        while self.running and keep_going():
            self.service(0.05)


def parent_alive(pid: int) -> bool:
    return os.getppid() == pid


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware_sim",
                                 description="The simulated servo drive: a CAN node with a friction-arm plant.")
    ap.add_argument("--bus", required=True, help="bus spec: vcan0, udp_multicast:239.74.163.2, virtual:NAME ...")
    ap.add_argument("--plant", required=True, help="plant/drive YAML (or an experiment file)")
    ap.add_argument("--mode", choices=("realtime", "lockstep"), default="lockstep")
    ap.add_argument("--node", type=int, default=None, help="override the drive's node id")
    ap.add_argument("--rate", type=float, default=None, help="the controller's rate (Hz), for the watchdog")
    ap.add_argument("--exit-with-parent", action="store_true", help="exit when the parent process goes away")
    ap.add_argument("--ready-file", default=None, help="write the pid here once the bus is open")
    ap.add_argument("--realtime-priority", type=int, default=DRIVE_PRIORITY,
                    help="SCHED_FIFO priority in realtime mode (below the controller's 50; 0: off)")
    args = ap.parse_args(argv)
    try:
        cfg = load_drive_file(args.plant)
        if args.node is not None:
            cfg = replace(cfg, drive=replace(cfg.drive, node_id=args.node))
        if args.rate is not None:
            cfg = replace(cfg, rate_hz=args.rate)
        port = open_bus(parse_bus_spec(args.bus))
    except UserError as exc:
        print(f"firmware_sim: error: {exc}", file=sys.stderr)
        return 2
    mode: ClockMode = args.mode
    notes = rt.setup_realtime(args.realtime_priority if mode == "realtime" else 0, None)
    for note in notes:
        print(f"firmware_sim: {note}", file=sys.stderr)
    node = DriveNode(cfg, port.send, time.perf_counter, mode)
    loop = DriveLoop(port, node)
    parent = os.getppid()

    def stop(signum: int, frame: object) -> None:
        loop.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if args.ready_file:  # atomically: whoever sees the file sees the pid
        with open(args.ready_file + ".tmp", "w") as f:
            f.write(str(os.getpid()))
        os.replace(args.ready_file + ".tmp", args.ready_file)
    node.heartbeat()
    keep: Callable[[], bool] = (lambda: parent_alive(parent)) if args.exit_with_parent else (lambda: True)
    try:
        loop.run(keep)
    finally:
        node.shutdown()
        c = node.counters
        print(f"firmware_sim: node {node.node} stopped: {c.commands} commands, {c.bad_frames} bad, "
              f"{c.stale_commands} stale, {c.unknown_frames} unknown, {c.foreign_frames} foreign, "
              f"faults {dict(c.faults) or 'none'}", file=sys.stderr)
        port.close()
    return 0
