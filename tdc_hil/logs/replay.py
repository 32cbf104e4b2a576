"""Replay a recorded run: its frames back onto a bus, or its measurements through a control law.

* onto a bus: the frames of one direction (the controller's, ``tx``, by default; or both) at their
  original spacing (divided by ``speed``), against absolute deadlines; the report gives the replay
  lateness percentiles. A node that answers on the bus is never impersonated (replay listens
  first), and a non-virtual interface is refused unless ``allow_hardware``: putting recorded torque
  commands on a real machine must be a deliberate act. Virtual means what the kernel says (a
  SocketCAN interface under ``/sys/devices/virtual/net``), not what the name suggests. A log of a
  CAN FD run (FD frames in it) is replayed on a port opened for CAN FD, each frame in the format it
  was recorded in (FD with or without BRS, or classic); a classic log exactly as before. A split run's log
  (its frames on several buses: ``bus.split``, ``--bus a,b``) goes onto as many buses (``--bus a,b``,
  one line and exit 2 when the count differs), each frame on its bus, each bus listened to first.
* offline: each tick's recorded measurement (encoder position, F/T interaction torque, stale flag)
  goes through a law built from the log's own resolved config (optionally another law or other
  gains); with the recorded law and gains the torques come out bit for bit the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tdc_hil.config.experiment import CONTROLLER_NAMES
from tdc_hil.config.files import experiment_from_dict
from tdc_hil.config.paths import apply_overrides, parse_override
from tdc_hil.errors import LogFileError, UserError
from tdc_hil.host import rt
from tdc_hil.laws import Measurement, make_law
from tdc_hil.logs import ticks
from tdc_hil.logs.metrics import error_metrics, percentiles_us
from tdc_hil.logs.names import frame_names, log_profile
from tdc_hil.logs.reader import RunLog, read_log
from tdc_hil.logs.writer import BUS_SHIFT, wire_id
from tdc_hil.wire.frames import Function, classify
from tdc_hil.wire.ports import (
    FORMAT_FLAGS,
    OTHER_FORMAT,
    BusSpec,
    CanPort,
    Port,
    is_virtual,
    open_bus,
    parse_bus_spec,
)

__all__ = ["frame_names", "log_profile", "nodes_answering", "replay_offline", "replay_to_bus"]


def replay_offline(path: str, controller: str | None = None, overrides: list[str] | None = None) -> dict[str, Any]:
    """Each tick's recorded measurement through a law (the recorded one, or ``controller`` with
    ``overrides``): the torques it commands against those recorded."""
    log = read_log(path, frames=False)
    name = controller or log.controller
    if name not in CONTROLLER_NAMES:
        raise UserError(f"--controller: unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    raw = log.config
    parsed = [parse_override(o) for o in (overrides or [])]
    exp = experiment_from_dict(apply_overrides(raw, parsed, (name,)), f"{path} (recorded config"
                               f"{' with --set' if parsed else ''})")
    missing = log.missing_ticks()
    if missing:
        raise LogFileError(f"{path}: {missing} ticks are missing (damaged chunks were left out: tdc-hil info "
                           "says which); an offline replay needs every tick up to the last one")
    law = make_law(name, exp)
    t, stale = log.column(ticks.TIME), log.column(ticks.STALE)
    theta, recorded = log.positions(), log.torques()
    out = np.empty_like(recorded)
    if log.layout.joints == 1:  # what the loop's MeasurementSource gave the law: floats, tau_s about the joint
        tau_s = log.column(ticks.INTERACTION)
        for k in range(len(t)):
            out[k] = law.step(Measurement(float(t[k]), float(theta[k]), float(tau_s[k]), bool(stale[k])))
    else:                       # arrays, and the end-effector force in the base frame
        force = np.column_stack([log.column(name) for name in ticks.FORCE])
        for k in range(len(t)):
            out[k] = law.step(Measurement(float(t[k]), theta[k].copy(), 0.0, bool(stale[k]), force[k].copy()))
    n = len(t)
    diff = np.abs(out - recorded)
    same_law = name == log.controller and not parsed
    result: dict[str, Any] = {
        "mcap": path,
        "recorded_controller": log.controller,
        "controller": name,
        "overrides": list(overrides or []),
        "ticks": n,
        "max_torque_diff": float(diff.max()) if n else 0.0,
        "rms_torque_diff": float(np.sqrt(np.mean(diff**2))) if n else 0.0,
        "rms_torque_nm": float(np.sqrt(np.mean(out**2))) if n else 0.0,
        "recorded_rms_torque_nm": float(np.sqrt(np.mean(recorded**2))) if n else 0.0,
        "bit_identical": bool(n and np.array_equal(out, recorded)),
        "same_law_and_gains": same_law,
        "truncated": log.truncated,
        "damaged": log.damaged,
    }
    # what the law's reference would have been tracked with the same (recorded) positions
    result["recorded_error"] = error_metrics(log.column(ticks.ERROR))
    return result


LISTEN_S = 0.3
REPLAY_PRIORITY = 50
"""SCHED_FIFO priority of a replay onto a bus (the controller's loop runs at 50 too)."""
"""How long replay listens before it sends: three heartbeat intervals of a tdc-hil node."""


def nodes_answering(port: Port, ids: set[int], seconds: float, profile: str = "tdc") -> dict[int, str]:
    """Nodes already on the bus that the frames ``ids`` would impersonate: a frame with one of those
    ids (another master commanding, or the node itself answering), or a heartbeat from a node whose
    own frames they are (a command is the master's frame *to* a node, not the node's). ``ids`` may carry
    the CAN FD marks of a log's frames (the port hands its own format's frames with bare ids); a node
    heard in the other format (a classic drive under an FD replay, or the reverse) counts too: on a real
    bus its ids are the same ids.
    {node or id: what was heard}."""
    named = {fid & ~FORMAT_FLAGS: fid for fid in ids}
    ids = set(named)
    nodes = {entry[1] for entry in map(classify, ids) if entry is not None and entry[0] is not Function.TORQUE_CMD}
    found: dict[int, str] = {}
    deadline = time.monotonic() + seconds
    while (remaining := deadline - time.monotonic()) > 0:
        frame = port.recv(remaining)
        if frame is None:
            break
        fid = frame[0] & ~OTHER_FORMAT   # a node in the other format is on these ids all the same
        entry = classify(fid)
        if entry is not None and entry[0] is Function.HEARTBEAT and entry[1] in nodes:
            found[entry[1]] = f"node {entry[1]} is alive on the bus (its HEARTBEAT 0x{fid:03X})"
        elif fid in ids:
            found[fid] = f"{frame_names({named[fid]}, profile)[0]} is already being sent by another node"
    return found


def replay_to_bus(path: str, bus_text: str, *, speed: float = 1.0, loop: bool = False, direction: str = "tx",
                  allow_hardware: bool = False, stop_requested: Callable[[], bool] = lambda: False,
                  max_loops: int | None = None, listen: float = LISTEN_S, realtime_priority: int = REPLAY_PRIORITY,
                  say: Callable[[str], None] = lambda text: None) -> dict[str, Any]:
    """The frames of one direction of a log back onto a bus at their recorded pace.

    ``tx`` (the default) sends what the controller sent, ``rx`` what the drive and the sensor sent,
    ``both`` everything. Before sending it listens for ``listen`` seconds and refuses to impersonate
    a node that is answering on the bus (one line naming it); ``say`` is told what is sent.

    Pace: each frame is sent at its recorded offset from the first, by a sleep to 0.3 ms before it
    and a spin the rest of the way, at SCHED_FIFO ``realtime_priority`` where permitted (0: not), with
    memory locked and the garbage collector held, as the controller's loop runs: a process at normal
    priority on a busy host wakes late by whatever the scheduler gives the others. The process's
    scheduling is restored afterwards. ``lateness_us`` is how late each frame was handed to the bus."""
    if speed <= 0 or not math.isfinite(speed):
        raise UserError(f"--speed must be a positive number, got {speed}")
    if direction not in ("tx", "rx", "both"):
        raise UserError(f"--direction must be tx, rx or both, got {direction!r}")
    spec = parse_bus_spec(bus_text)
    if spec.embedded:
        raise UserError("replay needs --bus (or --offline)")
    parts = spec.parts or (spec,)
    for part in parts:
        if not is_virtual(part) and not allow_hardware:
            raise UserError(f"bus {part} is a hardware interface: replaying recorded torque commands onto a real "
                            "machine must be deliberate; add --allow-hardware")
    log: RunLog = read_log(path, frames=True)
    if len(parts) != log.buses:
        n = log.buses
        raise UserError(f"replay onto {spec}: {path} has its frames on {n} bus{'es' if n > 1 else ''} and --bus names "
                        f"{len(parts)}; name {n}" + (", one per bus in the recorded order (--bus A,B)" if n > 1 else ""))
    if len(parts) > 1:
        return _replay_split(path, log, parts, speed=speed, loop=loop, direction=direction,
                             stop_requested=stop_requested, max_loops=max_loops, listen=listen,
                             realtime_priority=realtime_priority, say=say)
    frames, offsets = _frames_to_send(path, log, direction, speed)
    fd = log.is_fd
    # a CAN FD log: each frame with its id's flags, sent as recorded (port.send_wire); a classic log: bare ids
    items = [(wire_id(f) if fd else f["id"], bytes(f["data"])) for f in frames]
    ids = {fid for fid, _ in items}
    profile = log_profile(log)          # names the frames as the run's drive profile did
    names = frame_names(ids, profile)
    port = open_bus(spec, fd=True) if fd else open_bus(spec)
    lateness: list[float] = []
    scheduling = rt.current_scheduling()
    try:
        if listen > 0:
            answering = nodes_answering(port, ids, listen, profile)
            if answering:
                raise UserError(f"replay onto {spec}: refusing to impersonate a live node: "
                                f"{'; '.join(answering.values())} (replay the other --direction, or stop it)")
        say(f"replaying {len(items)} {direction} frames of {path} onto {spec} at {speed:g}x: "
            f"{', '.join(names)}")
        for note in rt.setup_realtime(realtime_priority, None):
            say(f"note: {note}")
        send = port.send_wire if fd else port.send
        sent, loops, rests = _send_paced(send, items, offsets, loop, stop_requested, max_loops, lateness,
                                         rests=rt.is_realtime())
    finally:
        rt.restore_scheduling(scheduling)
        port.close()
    return {"mcap": path, "bus": str(spec), "direction": direction, "speed": speed, "fd": fd, "frames_sent": sent,
            "ids": names, "loops": loops, "rests": rests, "lateness_us": percentiles_us(lateness),
            "duration_s": round(offsets[-1] if offsets else 0.0, 6)}


def _frames_to_send(path: str, log: RunLog, direction: str, speed: float) -> tuple[list[dict[str, Any]], list[float]]:
    """The log's frames of ``direction`` in time order, the bench's own kind only (11-bit data frames,
    classic or CAN FD), and each one's offset (s) from the first at ``speed``; none is a UserError."""
    frames = sorted((f for f in log.frames if (direction == "both" or f["direction"] == direction)
                     and not (f["is_extended"] or f["is_rtr"] or f["is_error"])), key=lambda f: f["ts_ns"])
    if not frames:
        raise UserError(f"{path}: no {'' if direction == 'both' else direction + ' '}frames to replay")
    t0 = frames[0]["ts_ns"]
    return frames, [(f["ts_ns"] - t0) / 1e9 / speed for f in frames]


def _replay_split(path: str, log: RunLog, parts: tuple[BusSpec, ...], *, speed: float, loop: bool, direction: str,
                  stop_requested: Callable[[], bool], max_loops: int | None, listen: float, realtime_priority: int,
                  say: Callable[[str], None]) -> dict[str, Any]:
    """:func:`replay_to_bus` of a log whose frames are on ``len(parts)`` buses: each frame onto its bus
    (``parts[frame["bus"]]``), at the same pace as one bus; each bus is listened to first for a node of
    its own frames. The bus rides in bits 40-47 of each item's id to the send that picks its port."""
    frames, offsets = _frames_to_send(path, log, direction, speed)
    fd = log.is_fd
    items = [((wire_id(f) if fd else f["id"]) | f["bus"] << BUS_SHIFT, bytes(f["data"])) for f in frames]
    per_bus: list[set[int]] = [set() for _ in parts]
    for fid, _ in items:
        per_bus[fid >> BUS_SHIFT].add(fid & _ID_BITS)
    profile = log_profile(log)
    names = frame_names(set().union(*per_bus), profile)
    ports: list[CanPort] = []
    lateness: list[float] = []
    scheduling = rt.current_scheduling()
    try:
        for part in parts:
            ports.append(open_bus(part, fd=True) if fd else open_bus(part))
        if listen > 0:   # every bus at once, each for the whole of ``listen``
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(len(ports)) as pool:
                heard = list(pool.map(lambda port, ids: nodes_answering(port, ids, listen, profile), ports, per_bus))
            answering = [f"bus {part}: {text}" for part, found in zip(parts, heard, strict=True)
                         for text in found.values()]
            if answering:
                raise UserError(f"replay onto {','.join(map(str, parts))}: refusing to impersonate a live node: "
                                f"{'; '.join(answering)} (replay the other --direction, or stop it)")
        counts = [sum(1 for fid, _ in items if fid >> BUS_SHIFT == b) for b in range(len(parts))]
        say(f"replaying {len(items)} {direction} frames of {path} onto {len(parts)} buses at {speed:g}x: "
            + "; ".join(f"{part}: {n} frames" for part, n in zip(parts, counts, strict=True))
            + f"; {', '.join(names)}")
        for note in rt.setup_realtime(realtime_priority, None):
            say(f"note: {note}")
        sends = [port.send_wire if fd else port.send for port in ports]

        def send(fid: int, data: bytes) -> float:
            """The frame onto the bus its id's bits 40-47 name."""
            return sends[fid >> BUS_SHIFT](fid & _ID_BITS, data)

        sent, loops, rests = _send_paced(send, items, offsets, loop, stop_requested, max_loops, lateness,
                                         rests=rt.is_realtime())
    finally:
        rt.restore_scheduling(scheduling)
        for port in ports:
            port.close()
    return {"mcap": path, "bus": ",".join(str(p) for p in parts), "direction": direction, "speed": speed, "fd": fd,
            "frames_sent": sent, "ids": names, "loops": loops, "rests": rests, "lateness_us": percentiles_us(lateness),
            "duration_s": round(offsets[-1] if offsets else 0.0, 6), "buses": len(parts), "frames_per_bus": counts}


_ID_BITS = (1 << BUS_SHIFT) - 1


# A replayer under a real-time policy that falls behind its log (or whose frames come closer than the
# sleep threshold for long) never sleeps, and then nothing of the normal class runs on its CPU: on Linux
# 6.1 (Debian 12) that includes ksoftirqd, and once it is woken every softirq of that CPU waits for it,
# the receive of the replayer's own frames on that host among them: the backlog holds
# net.core.netdev_max_backlog (1000) frames and drops the rest (seen in CI: 211 of a log's last
# 1217 frames never reached a listener on vcan0, rx_dropped +211). So it never holds the CPU for more
# than HOLD without sleeping REST, a fifth of it (in the VM, with a hundred other sockets slowing the
# kernel's receive: 131-211 frames dropped in 4 of 9 replays before, none in 13 with these values).
HOLD = 0.002
REST = 0.0004


def _send_paced(send: Callable[[int, bytes], float], items: list[tuple[int, bytes]], offsets: list[float], loop: bool,
                stop_requested: Callable[[], bool], max_loops: int | None, lateness: list[float],
                rests: bool = False) -> tuple[int, int, int]:
    """The send loop of :func:`replay_to_bus` (``send``: the port's ``send``, or ``send_wire`` for a CAN
    FD log): (frames sent, passes, rests). Each frame at its absolute deadline: a sleep to 0.3 ms before
    it when it is more than 0.5 ms away, then a spin. With ``rests`` (the replayer runs under a real-time
    policy) the loop also sleeps ``REST`` before a frame whenever it has not slept for ``HOLD``, late or
    not (counted: a log whose frames leave gaps over 0.5 ms at least every 2 ms, as a run's 1 kHz
    ticks do, takes none at speed 1)."""
    sent = loops = rested = 0
    sleep, clock = time.sleep, time.perf_counter
    with rt.gc_held():
        awake = clock()
        while True:
            start = clock() + 0.005
            for (fid, data), off in zip(items, offsets, strict=True):
                deadline = start + off
                now = clock()
                if deadline - now > 0.0005:
                    sleep(deadline - now - 0.0003)
                    awake = clock()
                elif rests and now - awake > HOLD:
                    sleep(REST)
                    awake = clock()
                    rested += 1
                while clock() < deadline:
                    pass
                lateness.append(clock() - deadline)
                send(fid, data)
                sent += 1
                if stop_requested():
                    break
            loops += 1
            if not loop or stop_requested() or (max_loops is not None and loops >= max_loops):
                return sent, loops, rested
