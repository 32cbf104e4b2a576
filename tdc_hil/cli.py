"""``tdc-hil``: the command line.

Errors a user can cause print one line and exit 2; a bench fault (the run failed safe) prints one
line naming the cause and exits 1; a run stopped by SIGINT/SIGTERM finishes its log and exits
130/143. No traceback reaches the user for any of these.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

from tdc_hil.config.experiment import CONTROLLER_NAMES
from tdc_hil.errors import BenchFault, Interrupted, TdcHilError, UserError
from tdc_hil.host import native
from tdc_hil.version import __version__

EXIT_FAULT = 1
EXIT_USAGE = 2


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


class VersionAction(argparse.Action):
    """``--version``: the version, then the hot path (compiled, or pure Python and why), unwrapped."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest=dest, default=argparse.SUPPRESS, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"tdc-hil {__version__}\nhot path: {native.status().describe()}")
        parser.exit()


class StopFlag:
    """SIGINT/SIGTERM set a flag the loop checks each tick, so the log is always finished."""

    def __init__(self) -> None:
        self.signame: str | None = None
        self._old: dict[int, Any] = {}

    def __call__(self) -> bool:
        return self.signame is not None

    def _handler(self, signum: int, frame: object) -> None:
        self.signame = signal.Signals(signum).name

    def __enter__(self) -> StopFlag:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def cmd_run(args: argparse.Namespace) -> int:
    from tdc_hil import api
    from tdc_hil.logs.live.feed import start_live
    from tdc_hil.logs.progress import wanted

    overrides = list(args.set or [])
    if args.profile:
        overrides.append(f"drive.profile={args.profile}")
    if args.live is not None:  # a bad file is one line before the server starts (and waits for a client)
        api.load_experiment(args.experiment, overrides, args.controller or ())
    live = start_live(args.live, args.live_wait)  # before any run: a bad address is one line, exit 2
    live_report = None
    try:
        with StopFlag() as stop:
            runs = api.run(args.experiment, args.controller or (), bus=args.bus, mode=args.mode, drive=args.drive,
                           log=not args.no_log, out=args.out, overrides=overrides, stop_requested=stop, live=live,
                           progress=wanted(args.json, args.progress))
    finally:
        if live is not None:
            live_report = live.close()
    for note in runs.notes:
        print(f"tdc-hil: note: {note}", file=sys.stderr)
    if live_report is not None:
        from tdc_hil.logs.live.feed import describe

        print(f"tdc-hil: {describe(live_report)}", file=sys.stderr)
    if args.json:
        doc = runs.as_json()
        if live_report is not None:
            doc["live"] = live_report
        print(json.dumps(doc, indent=2))
    else:
        from tdc_hil.study.tables import run_table

        print(run_table(runs.results))
    if stop.signame is not None:
        raise Interrupted(stop.signame)
    runs.raise_for_fault()
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from tdc_hil import api
    from tdc_hil.study.tables import render_info

    info = api.info(args.log)
    print(json.dumps(info, indent=2) if args.json else render_info(info))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from tdc_hil.logs.replay import replay_offline, replay_to_bus

    if args.live is not None:
        if args.bus or args.offline:
            raise UserError("replay: --live excludes --bus and --offline")
        from tdc_hil.logs.live.address import parse_address
        from tdc_hil.logs.live.replay import replay_live

        host, port = parse_address(args.live)
        with StopFlag() as stop:
            result = replay_live(args.log, host, port, speed=args.speed, loop=args.loop, wait=args.live_wait,
                                 stop_requested=stop, say=lambda text: print(f"tdc-hil: {text}", file=sys.stderr,
                                                                             flush=True))
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            from tdc_hil.logs.live.feed import describe

            print(f"replayed {result['ticks']} ticks and {result['frames']} frames in {result['loops']} pass(es) "
                  f"at {result['speed']:g}x; {describe(result['live'])}")
        return 0
    if args.offline:
        if args.bus:
            raise UserError("replay: --offline and --bus exclude each other")
        result = replay_offline(args.log, args.controller, args.set)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            verdict = ("bit for bit the logged torques" if result["bit_identical"] else
                       f"max |torque difference| {result['max_torque_diff']:.6g} Nm")
            print(f"replayed {result['ticks']} ticks recorded with {result['recorded_controller']} through "
                  f"{result['controller']}{' with ' + ' '.join(result['overrides']) if result['overrides'] else ''}: "
                  f"{verdict}; rms torque {result['rms_torque_nm']:.4f} Nm "
                  f"(recorded {result['recorded_rms_torque_nm']:.4f} Nm)")
        return 0
    if not args.bus:
        raise UserError("replay: give --bus SPEC (or --offline)")
    if args.controller or args.set:
        raise UserError("replay: --controller and --set only apply with --offline")
    with StopFlag() as stop:
        result = replay_to_bus(args.log, args.bus, speed=args.speed, loop=args.loop, direction=args.direction,
                               allow_hardware=args.allow_hardware, stop_requested=stop,
                               realtime_priority=args.realtime_priority,
                               say=lambda text: print(f"tdc-hil: {text}", file=sys.stderr))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        late = result["lateness_us"]
        print(f"replayed {result['frames_sent']} frames ({result['direction']}) in {result['loops']} pass(es) onto "
              f"{result['bus']} at {result['speed']}x: lateness p50 {late['p50']} us, p99 {late['p99']} us, "
              f"max {late['max']} us" + (f"; {result['rests']} rest(s) of the CPU (a real-time replayer that had not "
                                         "slept for 2 ms)" if result["rests"] else ""))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from tdc_hil import api
    from tdc_hil.study.figures import plot_compare
    from tdc_hil.study.tables import render_compare

    result: dict[str, Any] = {"runs": api.compare(args.logs)}
    if args.plot:
        plot_compare(args.logs, args.plot)
        result["plot"] = args.plot
    print(json.dumps(result, indent=2) if args.json else render_compare(result))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from tdc_hil.logs.canfile import export_frames

    n = export_frames(args.log, args.format, args.output, args.direction, args.channel,
                      say=lambda text: print(f"tdc-hil: note: {text}", file=sys.stderr))
    print(f"wrote {n} frames to {args.output}", file=sys.stderr)
    return 0


def cmd_drive(args: argparse.Namespace) -> int:
    from firmware_sim.main import main as drive_main

    return drive_main(args.rest)


def cmd_dbc(args: argparse.Namespace) -> int:
    from tdc_hil.wire.dbc import write_dbc

    nodes = [int(x, 0) for x in args.nodes.split(",")] if args.nodes else [1]
    sensors = [int(x, 0) for x in args.sensors.split(",")] if args.sensors else [0x10]
    text = write_dbc(nodes, sensors, args.counts_per_rev, fd=args.fd)
    if args.output == "-":
        sys.stdout.write(text)
    else:
        with open(args.output, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    return 0


def cmd_netns(args: argparse.Namespace) -> int:
    from tdc_hil.host.netns import run_isolated

    argv = list(args.argv)
    if argv[:1] == ["--"]:
        argv = argv[1:]
    if not argv:
        raise UserError("netns: give a command after --")
    return run_isolated(argv)


def cmd_sweep(args: argparse.Namespace) -> int:
    from tdc_hil import api
    from tdc_hil.logs.progress import wanted
    from tdc_hil.study.tables import render_sweep

    with StopFlag() as stop:
        doc = api.sweep(args.experiment, args.set or (), out=args.out, jobs=args.jobs, mode=args.mode, bus=args.bus,
                        executor=args.executor, scheduler=args.scheduler, force=args.force, stop_requested=stop,
                        progress=wanted(args.json))
    for note in doc["notes"]:
        print(f"tdc-hil: note: {note}", file=sys.stderr)
    print(json.dumps(doc, indent=2) if args.json else render_sweep(doc))
    if stop.signame is not None:
        raise Interrupted(stop.signame)
    if doc["failed"]:
        raise BenchFault("sweep", f"{len(doc['failed'])} of {len(doc['cases'])} cases failed: "
                         + ", ".join(doc["failed"]))
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from tdc_hil.logs.progress import wanted
    from tdc_hil.study.tables import render_tune
    from tdc_hil.study.tune import TuneSettings, tune

    settings = TuneSettings(**{k: getattr(args, k) for k in TuneSettings.__dataclass_fields__
                               if getattr(args, k, None) is not None})
    with StopFlag() as stop:
        doc = tune(args.experiment, args.controller, settings, method=args.method or (
                   "procedure" if args.controller == "tdcivf" else "search"), overrides=args.set or [], out=args.out,
                   mode=args.mode,
                   bus=args.bus, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler, force=args.force,
                   stop_requested=stop, progress=wanted(args.json))
    for note in doc.get("notes", []):
        print(f"tdc-hil: note: {note}", file=sys.stderr)
    print(json.dumps(doc, indent=2) if args.json else render_tune(doc))
    if stop.signame is not None:
        raise Interrupted(stop.signame)
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tdc_hil.logs.progress import wanted
    from tdc_hil.study.studies import Context, run_study

    with StopFlag() as stop:
        doc = run_study(args.name, Context(Path(args.out or "logs/studies").absolute(), args.jobs, args.executor,
                                           args.scheduler, args.force, stop, list(args.set or []),
                                           progress=wanted(args.json)))
    for note in doc.get("notes", []):
        print(f"tdc-hil: note: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(doc, indent=2, default=str))
    elif doc.get("interrupted"):
        print(f"study {args.name}: interrupted; run the same command again to resume ({doc['out']})")
    else:
        c = doc["cost"]
        print(f"study {args.name}: {c['runs']} runs ({c['ran']} ran now, {c['run_seconds']:.1f} s of runs); "
              f"report: {doc['report']}")
    if stop.signame is not None:
        raise Interrupted(stop.signame)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from tdc_hil.study.report import report_command

    result = report_command(args.log_dir, args.out)
    for note in result["notes"]:
        print(f"tdc-hil: note: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"wrote {result['report']} and {len(result['figures'])} figure(s) from {len(result['logs'])} log(s)")
    return 0


def _live_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    from tdc_hil.logs.live.address import DEFAULT

    parser.add_argument("--live", nargs="?", const=DEFAULT, metavar="HOST:PORT",
                        help=f"{what}: a Foxglove WebSocket server (default {DEFAULT})")
    parser.add_argument("--live-wait", type=float, default=0.0, metavar="SECONDS",
                        help="--live: wait up to this long for a client to subscribe before starting")


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="tdc-hil", description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--version", action=VersionAction, help="the version, and whether the hot path is compiled")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)

    r = sub.add_parser("run", help="run an experiment closed-loop against a drive")
    r.add_argument("--experiment", "-e", help="experiment YAML (default: configs/experiments/paper_s4.yaml)")
    r.add_argument("--controller", "-c", help=f"one or more of {','.join(CONTROLLER_NAMES)}, comma-separated")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key by dotted path")
    r.add_argument("--bus", help="vcan0 | INTERFACE:CHANNEL (default: the embedded in-process bench)")
    r.add_argument("--mode", choices=("realtime", "lockstep"),
                   help="default: lockstep embedded, realtime on a bus")
    r.add_argument("--drive", choices=("spawn", "external"), default="spawn")
    r.add_argument("--profile", choices=("tdc", "cia402"),
                   help="the drive profile: tdc (the bench's frames) or cia402 (CANopen CiA 402, cyclic synchronous "
                        "torque); overrides drive.profile of the experiment (default tdc)")
    r.add_argument("--out", help="directory for the MCAP logs (default: logs/)")
    r.add_argument("--no-log", action="store_true", help="do not write MCAP")
    r.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    _live_arguments(r, "serve the run to Foxglove")
    r.add_argument("--progress", action="store_true", help="show progress on stderr even with --json "
                                                           "(default: on a terminal, without --json)")
    r.set_defaults(func=cmd_run)

    i = sub.add_parser("info", help="what a run's MCAP log holds")
    i.add_argument("log")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    p = sub.add_parser("replay", help="replay a log onto a bus, or offline through a control law")
    p.add_argument("log")
    p.add_argument("--bus", help="bus to put the recorded frames on")
    p.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument("--loop", action="store_true", help="repeat until interrupted")
    p.add_argument("--direction", choices=("tx", "rx", "both"), default="tx",
                   help="tx (default): the controller's commands; rx: what the drive and sensor sent; both")
    p.add_argument("--allow-hardware", action="store_true", help="allow a non-virtual interface")
    p.add_argument("--realtime-priority", type=int, choices=range(0, 100), default=50, metavar="0-99",
                   help="onto a bus: SCHED_FIFO priority where permitted, for the pace (0: off; default 50); "
                        "it sleeps 0.4 ms after 2 ms without sleeping, so the kernel's threads keep running")
    p.add_argument("--offline", action="store_true", help="feed the recorded measurements through a law")
    p.add_argument("--controller", "-c", help="offline: another law than the recorded one")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="offline: override recorded settings")
    p.add_argument("--json", action="store_true")
    _live_arguments(p, "stream the log to Foxglove at its pace (--speed, --loop)")
    p.set_defaults(func=cmd_replay)

    c = sub.add_parser("compare", help="compare runs: error, torque and timing figures")
    c.add_argument("logs", nargs="+")
    c.add_argument("--json", action="store_true")
    c.add_argument("--plot", metavar="FILE.png", help="overlay desired vs actual and the tracking errors")
    c.set_defaults(func=cmd_compare)

    x = sub.add_parser("export", help="export the frames of a log through python-can's writers")
    x.add_argument("log")
    x.add_argument("--format", "-f", required=True, choices=("asc", "blf", "log", "csv"))
    x.add_argument("-o", "--output", required=True)
    x.add_argument("--direction", choices=("tx", "rx", "both"), default="both")
    x.add_argument("--channel", help="interface name of every frame (default: the bus the run used; can0 "
                                     "for a bus with no SocketCAN name)")
    x.set_defaults(func=cmd_export)

    d = sub.add_parser("drive", help="run the simulated drive (same as python -m firmware_sim)", add_help=False)
    d.add_argument("rest", nargs=argparse.REMAINDER)
    d.set_defaults(func=cmd_drive)

    b = sub.add_parser("dbc", help="write the DBC file of the frame map")
    b.add_argument("-o", "--output", default="-", help="file to write (default: stdout)")
    b.add_argument("--nodes", help="drive node ids (default: 1)")
    b.add_argument("--sensors", help="F/T sensor node ids (default: 16)")
    b.add_argument("--counts-per-rev", type=int, default=1 << 20)
    b.add_argument("--fd", action="store_true", help="the CAN FD frame set (bus.fd): FT_WRENCH, every message "
                                                     "marked FD (VFrameFormat); configs/tdc_hil_fd.dbc")
    b.set_defaults(func=cmd_dbc)

    n = sub.add_parser("netns", help="run a command in a private network namespace (loopback + multicast route)")
    n.add_argument("argv", nargs=argparse.REMAINDER)
    n.set_defaults(func=cmd_netns)
    w = sub.add_parser("sweep", help="run every case of an experiment's sweep: section, then its report")
    w.add_argument("experiment", metavar="EXP.yaml", help="experiment file with a sweep: section")
    w.add_argument("--jobs", "-j", type=int, default=1, help="cases run at once (local executor; default 1)")
    w.add_argument("--out", help="directory for OUT/<experiment>/<case>.mcap and the report (default: logs/sweeps)")
    w.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep", help="default: lockstep")
    w.add_argument("--bus", help="vcan0 | INTERFACE:CHANNEL (default: the embedded in-process bench)")
    w.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key of every case")
    w.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local processes, or a Dask distributed cluster (pip install 'tdc-hil[dask]')")
    w.add_argument("--scheduler", metavar="ADDRESS", help="--executor dask: the scheduler, e.g. tcp://host:8786")
    w.add_argument("--force", action="store_true", help="re-run every case, even those whose log is up to date")
    w.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    w.set_defaults(func=cmd_sweep)

    t = sub.add_parser("tune", help="tune a law's gains: section 2.6 for TDCIVF, a generic search for AFC")
    t.add_argument("experiment", metavar="EXP.yaml", help="experiment file (its trajectory, target impedance, plant)")
    t.add_argument("--controller", "-c", required=True, choices=("tdcivf", "afc"))
    t.add_argument("--method", choices=("procedure", "search"),
                   help="procedure: section 2.6 (TDCIVF, the default); search: a generic compass search (AFC's)")
    t.add_argument("--jobs", "-j", type=int, default=1, help="candidates run at once (the next steps of a rise)")
    t.add_argument("--out", help="directory for OUT/<experiment>_tune_<law>/ (default: logs/tune)")
    t.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    t.add_argument("--bus", help="vcan0 | INTERFACE:CHANNEL (default: the embedded in-process bench)")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key of every candidate")
    t.add_argument("--executor", choices=("local", "dask"), default="local")
    t.add_argument("--scheduler", metavar="ADDRESS", help="--executor dask: the scheduler, e.g. tcp://host:8786")
    t.add_argument("--force", action="store_true", help="re-run every candidate, even those whose log is up to date")
    t.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    t.add_argument("--noise-threshold", type=float, help="step 4: 'noisy' above this torque noise ratio (0.1)")
    t.add_argument("--noise-cutoff-hz", type=float, help="the noise ratio's cut-off frequency (100 Hz)")
    t.add_argument("--mbar-start", type=float, help="step 4: the first Mbar (0.01)")
    t.add_argument("--mbar-factor", type=float, help="step 4: Mbar's geometric step (2)")
    t.add_argument("--mbar-steps", type=int, help="step 4: at most this many values (14)")
    t.add_argument("--gamma-start", type=float, help="step 5: the first Gamma after 0 (5 1/s)")
    t.add_argument("--gamma-factor", type=float, help="step 5: Gamma's geometric step (2)")
    t.add_argument("--gamma-steps", type=int, help="step 5: at most this many values (12)")
    t.add_argument("--min-improvement", type=float, help="step 5: stop when a step improves the error by less "
                                                         "than this fraction (0.05)")
    t.add_argument("--torque-limit", type=float, help="step 5: peak torque limit (Nm; default the command clamp)")
    t.add_argument("--error", choices=("max", "mean", "rms"), help="the error judged: max (default), mean or rms |e|")
    t.add_argument("--budget", type=int, help="afc: the search's budget of runs (30)")
    t.set_defaults(func=cmd_tune)

    y = sub.add_parser("study", help="a study of the chapter's open claims, with its report: tuning, inertia, "
                                     "tde-boundary, bus, machine")
    y.add_argument("name", choices=("tuning", "inertia", "tde-boundary", "bus", "machine"))
    y.add_argument("--jobs", "-j", type=int, default=1, help="cases run at once (lockstep cases)")
    y.add_argument("--out", help="directory for the logs and OUT/study_<name>/report.md (default: logs/studies)")
    y.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key of every case")
    y.add_argument("--executor", choices=("local", "dask"), default="local")
    y.add_argument("--scheduler", metavar="ADDRESS", help="--executor dask: the scheduler, e.g. tcp://host:8786")
    y.add_argument("--force", action="store_true", help="re-run every case, even those whose log is up to date")
    y.add_argument("--json", action="store_true", help="print the study's document as JSON")
    y.set_defaults(func=cmd_study)

    rp = sub.add_parser("report", help="the sweep report (report.md, PNG figures) from existing MCAP logs")
    rp.add_argument("log_dir", metavar="LOG_DIR", help="directory with the logs (searched recursively)")
    rp.add_argument("--out", help="directory for report.md and the figures (default: LOG_DIR/report)")
    rp.add_argument("--json", action="store_true", help="print the cases' figures as JSON")
    rp.set_defaults(func=cmd_report)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return EXIT_USAGE
        func: Callable[[argparse.Namespace], int] = args.func
        return func(args)
    except Interrupted as exc:
        print(f"tdc-hil: {exc}; the log was finished", file=sys.stderr)
        return 128 + int(getattr(signal, exc.signame))
    except UserError as exc:
        print(f"tdc-hil: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BenchFault as exc:
        print(f"tdc-hil: fault: {exc}", file=sys.stderr)
        return EXIT_FAULT
    except TdcHilError as exc:
        print(f"tdc-hil: error: {exc}", file=sys.stderr)
        return EXIT_FAULT
    except BrokenPipeError:
        return 0
