"""The controller's loop: read -> update -> write, once per tick, against a drive on a bus.

One run = handshake (the drive's heartbeat seen and its clock checked against ours, fault reset if needed,
enable), ``ticks`` control periods, disable. Each tick k:

1. (realtime) wait for the absolute deadline ``start + k L`` (sleep, then spin); lateness is the
   time the tick actually started after it;
2. the law computes the torque from the newest measurement (the reply to command k-1);
3. TORQUE_CMD k goes out (clamped by the law, refused if not finite);
4. the replies to command k (ENCODER, FT_FORCE, FT_TORQUE) are awaited until the reply timeout
   (realtime) or the lockstep timeout; other frames are sorted and counted on the way.

A reply that never comes leaves the measurement held (stale) for the next tick; too many in a row,
a drive FAULT, or a non-finite torque end the run safely: torque-off command, the log finished with
a fault record, :class:`~tdc_hil.errors.BenchFault` raised.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from tdc_hil.config.experiment import Experiment
from tdc_hil.errors import BenchFault, CodecError, UserError
from tdc_hil.host import rt
from tdc_hil.laws import ControlLaw, Measurement
from tdc_hil.laws.base import all_finite
from tdc_hil.logs.metrics import error_metrics, error_unit, percentiles_us
from tdc_hil.wire.busload import frame_bits
from tdc_hil.wire.frames import (
    ENABLE,
    SATURATED,
    Codec,
    Control,
    DriveFault,
    DriveState,
    Encoder,
    FaultCode,
    FtForce,
    FtTorque,
    Function,
    Heartbeat,
    classify,
)
from tdc_hil.wire.ports import BusPort

Mode = Literal["realtime", "lockstep"]

COMMON_FIELDS = (
    "tick", "t", "theta_d", "thetad_d", "thetadd_d", "theta", "velocity", "acceleration",
    "torque", "interaction_torque", "error", "lateness", "rtt", "stale", "seq",
)
"""The tick fields of a single-joint run, before the law's own terms."""


def common_fields(n: int) -> tuple[str, ...]:
    """Tick fields before the law's terms: ``COMMON_FIELDS`` for one joint; for n joints the measured
    positions and commanded torques per joint, the measured end-effector force (base frame) and the
    tracking error's norm (the law's terms carry its desired values and estimates)."""
    if n == 1:
        return COMMON_FIELDS
    return ("tick", "t", *(f"theta_{i + 1}" for i in range(n)), *(f"torque_{i + 1}" for i in range(n)),
            "force_x", "force_y", "error", "lateness", "rtt", "stale", "seq")


class FrameCounters:
    """What the controller saw on the bus besides the replies it waited for."""

    def __init__(self) -> None:
        self.c: Counter[str] = Counter()

    def __getitem__(self, key: str) -> int:
        return self.c[key]

    def add(self, key: str, n: int = 1) -> None:
        self.c[key] += n

    def as_dict(self) -> dict[str, int]:
        keys = ("replies", "late_replies", "duplicate_replies", "future_replies", "saturated_replies", "bad_frames",
                "unknown_frames", "foreign_frames", "foreign_commands", "heartbeats", "fault_frames")
        return {k: int(self.c[k]) for k in keys}


class BusLoadMeter:
    """A frame listener: counts frames per id and the exact bit length of the first few of each id.

    Stuffing depends on the payload, so the first ``SAMPLES_PER_ID`` frames of each id are measured
    exactly and their mean stands for the rest (the cyclic frames' payloads vary little).
    """

    SAMPLES_PER_ID = 64

    def __init__(self) -> None:
        self.count: dict[int, int] = {}
        self.samples: dict[int, list[int]] = {}

    def __call__(self, ts: float, fid: int, data: bytes, is_tx: bool) -> None:
        n = self.count[fid] = self.count.get(fid, 0) + 1
        if n <= self.SAMPLES_PER_ID and fid < 0x800:
            self.samples.setdefault(fid, []).append(frame_bits(fid, data))

    def load_percent(self, duration: float, bitrate: float = 1e6) -> float:
        if duration <= 0:
            return 0.0
        bits = 0.0
        for fid, n in self.count.items():
            s = self.samples.get(fid)
            per = (sum(s) / len(s)) if s else 130.0  # extended / remote / junk ids: roughly a full frame
            bits += n * per
        return 100.0 * bits / (bitrate * duration)


@dataclass
class RunResult:
    controller: str
    experiment: str
    mode: str
    bus: str
    ticks: int
    metrics: dict[str, Any]
    timing: dict[str, Any]
    bus_load_pct: float
    frames: dict[str, int]
    drive_pid: int | None
    fault: str | None = None
    mcap: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"controller": self.controller, "experiment": self.experiment, **self.metrics,
                               "ticks": self.ticks, "mode": self.mode, "bus": self.bus, "timing": self.timing,
                               "bus_load_pct": self.bus_load_pct, "frames": self.frames,
                               "drive_pid": self.drive_pid}
        if self.fault:
            out["fault"] = self.fault
        if self.mcap is not None:
            out["mcap"] = self.mcap
        out.update(self.extra)
        return out


class TickSink:
    """Where finished ticks go (the MCAP logger implements it; NullSink drops them)."""

    def tick(self, row: tuple[float, ...]) -> None:
        """One finished tick: the values of ``ControllerNode.fields``, in order."""


class NullSink(TickSink):
    def tick(self, row: tuple[float, ...]) -> None:
        pass


class ControllerNode:
    """Runs one law against one drive over one bus port."""

    def __init__(self, exp: Experiment, law: ControlLaw, port: BusPort, mode: Mode,
                 sink: TickSink | None = None, pump: Callable[[], None] | None = None,
                 stop_requested: Callable[[], bool] = lambda: False) -> None:
        self.exp = exp
        self.law = law
        self.port = port
        self.mode = mode
        self.sink = sink or NullSink()
        self.pump = pump
        self.stop_requested = stop_requested
        d = exp.drive
        self.codec = Codec(d.encoder_counts_per_rev)
        self.node = d.node_id
        self.n = exp.plant.joints
        self.nodes = [self.node + i for i in range(self.n)]
        self.sensor_node = d.ft_sensor.node_id
        self.lever_arm = getattr(exp.plant, "length", 1.0)
        self.impedance = exp.experiment.task == "impedance"
        self.period = exp.period
        self.counters = FrameCounters()
        self.busload = BusLoadMeter()
        port.listeners.append(self.busload)
        self.seq = 0
        self.drive_state: int | None = None
        self.drive_fault: DriveFault | None = None
        self.last_heartbeat: float | None = None
        self.drive_lockstep: bool | None = None  # the drive's clock, from its heartbeat
        self.notes: list[str] = []
        # reply bookkeeping for the command in flight
        self._want_seq = -1
        self._got_encoder: Encoder | None = None      # set once every axis's encoder is in
        self._encoders: list[Encoder | None] = [None] * self.n
        self._missing = self.n
        self._got_force: FtForce | None = None
        self._got_moment: FtTorque | None = None
        self._replied_seqs: set[int] = set()
        self._encoder_axis = {int(Function.ENCODER) + node: i for i, node in enumerate(self.nodes)}
        self._force_id = int(Function.FT_FORCE) + self.sensor_node
        self._reply_ids = {*self._encoder_axis, self._force_id, int(Function.FT_TORQUE) + self.sensor_node}
        self._cmd_ids = [int(Function.TORQUE_CMD) + node for node in self.nodes]
        self.terms = law.term_names
        self.fields = common_fields(self.n) + tuple(self.terms)

    # -- receiving -----------------------------------------------------------------------------
    def _recv(self, timeout: float) -> tuple[int, bytes, float] | None:
        """The next frame; with an embedded drive, let it run first when nothing is waiting."""
        if self.pump is not None:
            frame = self.port.recv(0.0)
            if frame is None:
                self.pump()
                frame = self.port.recv(0.0)
            return frame
        return self.port.recv(timeout)

    def _sort(self, fid: int, data: bytes) -> None:
        """File one received frame: a reply, a heartbeat, a fault, or something to count."""
        entry = classify(fid)
        if entry is None:
            self.counters.add("unknown_frames")
            return
        function, node = entry
        if fid not in self._reply_ids:
            mine = node in self.nodes or (node == self.sensor_node and function in (Function.FT_FORCE, Function.FT_TORQUE))
            if not mine:
                self.counters.add("foreign_frames")
                return
        try:
            value = self.codec.decode(fid, data)
        except CodecError:
            self.counters.add("bad_frames")
            return
        if fid in self._reply_ids:
            self._sort_reply(fid, function, value)
            return
        if function is Function.TORQUE_CMD:
            self.counters.add("foreign_commands")
            return
        if function is Function.HEARTBEAT:
            assert isinstance(value, Heartbeat)
            if value.node == self.nodes[-1]:
                self.last_heartbeat = time.monotonic()
                self.drive_state = value.state
                self.drive_lockstep = value.lockstep
            self.counters.add("heartbeats")
            return
        if function is Function.FAULT:
            assert isinstance(value, DriveFault)
            self.counters.add("fault_frames")
            self.drive_fault = value
            self.drive_state = value.state
            return

    def _sort_reply(self, fid: int, function: Function, value: Any) -> None:
        """A reply frame: the one awaited, or late, duplicated or from the future."""
        seq = value.seq
        if seq == self._want_seq:
            axis = self._encoder_axis.get(fid)
            if axis is not None:
                if self._encoders[axis] is None:
                    self._take_encoder(value, axis)
                else:
                    self.counters.add("duplicate_replies")
            elif fid == self._force_id:
                if self._got_force is None:
                    self._got_force = value
            elif self._got_moment is None:
                self._got_moment = value
            return
        delta = (self._want_seq - seq) & 0xFFFF
        if 0 < delta < 0x8000:
            if function is Function.ENCODER:
                self.counters.add("late_replies" if seq not in self._replied_seqs else "duplicate_replies")
                self._replied_seqs.add(seq)
        else:
            self.counters.add("future_replies")

    def _take_encoder(self, value: Encoder, axis: int) -> None:
        self._encoders[axis] = value
        self.drive_state = value.status & 0x03
        if value.status & SATURATED:
            self.counters.add("saturated_replies")
        self._missing -= 1
        if self._missing == 0:
            self._got_encoder = value
            self._replied_seqs.add(value.seq)
            self.counters.add("replies")

    def _reply_complete(self) -> bool:
        """The reply a tick needs: the encoder and the F/T force (the moments frame is logged, not awaited:
        the single-joint laws do not use it)."""
        return self._got_encoder is not None and self._got_force is not None

    def _await_reply(self, until: float) -> float | None:
        """Receive until the reply to the command in flight is complete or ``until`` (perf_counter)."""
        while True:
            now = time.perf_counter()
            remaining = until - now
            frame = self._recv(max(0.0, remaining))
            if frame is None:
                if self.pump is not None or time.perf_counter() >= until:
                    return None
                continue
            self._sort(frame[0], frame[1])
            if self._reply_complete():
                return time.perf_counter()
            if self.drive_fault is not None and self._got_encoder is None and self.pump is None:
                # a fault frame came; the encoder reply (with FAULT status) normally follows at once
                continue

    def _send_command(self, torque: Any, control: int) -> float:
        """TORQUE_CMD to every axis with one seq (``torque`` a float, or one per axis)."""
        self.seq = (self.seq + 1) & 0xFFFF
        self._want_seq = self.seq
        self._got_encoder = self._got_force = self._got_moment = None
        self._missing = self.n
        if self.n == 1:
            self._encoders[0] = None
            fid, data = self.codec.torque_command(self.node, self.seq, torque, control)
            self.port.send(fid, data)
        else:
            self._encoders = [None] * self.n
            torques = [torque] * self.n if isinstance(torque, float) else list(torque)
            for node, tau in zip(self.nodes, torques):
                fid, data = self.codec.torque_command(node, self.seq, float(tau), control)
                self.port.send(fid, data)
        return time.perf_counter()

    # -- phases --------------------------------------------------------------------------------
    def handshake(self) -> Encoder:
        """Wait for the drive's heartbeat, reset a fault if there is one, enable; the first sample."""
        timeout = self.exp.runtime.handshake_timeout
        deadline = time.perf_counter() + timeout
        while self.last_heartbeat is None:
            if self.stop_requested():
                raise BenchFault("interrupted", "interrupted during the handshake")
            if time.perf_counter() > deadline:
                raise BenchFault("no_drive", f"no heartbeat from drive node {self.node} within {timeout:g} s "
                                 f"on bus {self.port.spec}")
            frame = self._recv(0.05)
            if frame is not None:
                self._sort(frame[0], frame[1])
        drive_mode = "lockstep" if self.drive_lockstep else "realtime"
        if drive_mode != self.mode:
            # a realtime drive under a lockstep controller integrates wall time between commands the
            # law takes for one period apart (an unstable loop); a lockstep drive under a realtime
            # controller freezes time whenever a command is late. Refused before any torque.
            raise UserError(f"drive node {self.node} on {self.port.spec} runs the {drive_mode} clock but this "
                            f"run is {self.mode}: start the drive with --mode {self.mode} (or run with "
                            f"--mode {drive_mode})")
        control = Control.ENABLE
        if self.drive_state == DriveState.FAULT or self.drive_fault is not None:
            code = FaultCode(self.drive_fault.code).name if self.drive_fault else "unknown"
            self.notes.append(f"drive node {self.node} was in FAULT ({code}); sent a fault reset")
            control |= Control.FAULT_RESET
            self.drive_fault = None
        for _ in range(3):
            self._send_command(0.0, control)
            limit = self.exp.runtime.lockstep_timeout if self.mode == "lockstep" else 0.5
            if self._await_reply(time.perf_counter() + limit) is not None or self._got_encoder is not None:
                enc = self._got_encoder
                assert enc is not None
                if enc.status & 0x03 == DriveState.ENABLED:
                    self.drive_fault = None
                    return enc
                control = Control.ENABLE | Control.FAULT_RESET
        state = "no reply" if self._got_encoder is None else DriveState(self._got_encoder.status & 0x03).name
        raise BenchFault("enable_failed", f"drive node {self.node} did not enable ({state})")

    def disable(self) -> None:
        """Torque off. Best effort: the drive's watchdog covers the case where this is not heard.

        Then the last frames are read in (the moments frame of the final ticks is not awaited by
        them) so that the log holds every frame that crossed the bus."""
        try:
            self._send_command(0.0, Control.NONE)
            until = time.perf_counter() + (0.2 if self.mode == "realtime" else 1.0)
            self._await_reply(until)
            while self._got_moment is None and time.perf_counter() < until:
                frame = self._recv(max(0.0, until - time.perf_counter()))
                if frame is None:
                    if self.pump is not None:
                        break
                    continue
                self._sort(frame[0], frame[1])
        except Exception as exc:  # noqa: BLE001 - the run is ending; say it and go on
            self.notes.append(f"disable command not confirmed: {exc}")

    def run(self, on_started: Callable[[], None] | None = None) -> tuple[dict[str, np.ndarray], str | None]:
        """Handshake, the ticks, disable. Returns ({error, lateness, rtt} per tick, fault cause or None);
        every tick's full row went to the sink. ``on_started`` runs once the drive is enabled, just
        before the first tick (where per-tick CPU figures start counting)."""
        exp, law = self.exp, self.law
        n = exp.ticks
        # what the summary needs, compactly (8 bytes a value); the full tick rows go to the sink (MCAP)
        errors, late_s, rtt_s = array("d"), array("d"), array("d")
        error_at = self.fields.index("error")
        realtime = self.mode == "realtime"
        single = self.n == 1
        period = self.period
        reply_timeout = exp.runtime.reply_timeout if realtime else exp.runtime.lockstep_timeout
        max_missed = exp.max_missed_replies
        missed_in_row = 0
        fault: str | None = None
        clock = rt.DeadlineClock(period, exp.runtime.spin)
        k = 0
        sink = self.sink
        with rt.gc_held():
            self.handshake()
            if on_started is not None:
                on_started()
            law.reset()
            position = self._positions()
            tau_s = self._interaction()
            force = self._tool_force(position)
            stale = False
            # the first deadline follows the enable command by about one period (well inside the watchdog)
            clock.start = time.perf_counter() + (0.5 * period if realtime else 0.0)
            self.loop_started = clock.start
            for k in range(n):
                if realtime:
                    deadline = clock.deadline(k)
                    started = clock.wait_until(deadline)
                    lateness = started - deadline
                else:
                    lateness = 0.0
                t = k * period
                m = Measurement(t, position, tau_s, stale) if single else Measurement(t, position, tau_s, stale, force)
                torque = law.step(m)
                if not all_finite(torque):
                    fault = f"controller computed a non-finite torque ({torque}) at t={t:.3f} s"
                    break
                sent = self._send_command(torque, ENABLE)
                got = self._await_reply(sent + reply_timeout)
                if self._got_encoder is not None:
                    rtt = (got if got is not None else time.perf_counter()) - sent
                    position = self._positions()
                    stale = False
                    missed_in_row = 0
                else:
                    rtt = math.nan
                    stale = True
                    missed_in_row += 1
                if self._got_force is not None:
                    tau_s = self._interaction()
                    force = self._tool_force(position)
                if single:
                    d = law.desired
                    row = (k, t, d[0], d[1], d[2], m.position, law.velocity, law.acceleration, torque,
                           m.interaction_torque, law.error, lateness, rtt, float(m.stale), self.seq, *law.terms())
                else:
                    row = (k, t, *m.position.tolist(), *np.asarray(torque).tolist(), *m.force.tolist(),
                           law.error_norm, lateness, rtt, float(m.stale), self.seq, *law.terms())
                errors.append(row[error_at])
                late_s.append(lateness)
                rtt_s.append(rtt)
                sink.tick(row)
                if self.drive_fault is not None or (self._got_encoder is not None
                                                    and self._got_encoder.status & 0x03 != DriveState.ENABLED):
                    fault = self._drive_fault_text()
                    break
                if missed_in_row >= max_missed:
                    fault = (f"drive node {self.node} lost: {missed_in_row} replies missed in a row "
                             f"({missed_in_row * period * 1e3:.0f} ms) at t={t:.3f} s")
                    break
                if self.stop_requested():
                    fault = "interrupted"
                    break
        self.loop_ended = time.perf_counter()
        self.disable()
        table = {"error": np.frombuffer(errors), "lateness": np.frombuffer(late_s), "rtt": np.frombuffer(rtt_s)}
        return table, fault

    def _positions(self) -> Any:
        """The encoder positions: a float for one joint, an array for several."""
        if self.n == 1:
            return self.codec.position(self._encoders[0].counts)  # type: ignore[union-attr]
        return np.array([self.codec.position(e.counts) for e in self._encoders])  # type: ignore[union-attr]

    def _interaction(self) -> float:
        """tau_s about the joint from the F/T tangential force (zero in motion tasks is the law's job)."""
        f = self._got_force
        return 0.0 if f is None or self.n != 1 else f.fy * self.lever_arm

    def _tool_force(self, position: Any) -> Any:
        """Several joints: the F/T force rotated from the tool frame into the base frame (angle th1 + th2)."""
        if self.n == 1:
            return None
        f = self._got_force
        if f is None:
            return np.zeros(2)
        angle = float(np.sum(position))
        c, s = math.cos(angle), math.sin(angle)
        return np.array([c * f.fx - s * f.fy, s * f.fx + c * f.fy])

    def _drive_fault_text(self) -> str:
        f = self.drive_fault
        if f is not None:
            code = FaultCode(f.code).name if f.code in FaultCode._value2member_map_ else str(f.code)
            detail = (f" (position {f.detail / 1000:.3f} rad)" if f.code == FaultCode.POSITION_LIMIT
                      else f" (velocity {f.detail / 100:.2f} rad/s)" if f.code == FaultCode.OVERSPEED else "")
            return f"drive node {self.node} faulted: {code}{detail}"
        state = self._got_encoder.status & 0x03 if self._got_encoder is not None else -1
        return f"drive node {self.node} left ENABLED (state {DriveState(state).name if state >= 0 else '?'})"

    # -- summary -------------------------------------------------------------------------------
    def summarise(self, rows: dict[str, np.ndarray], fault: str | None, drive_pid: int | None, bus: str) -> RunResult:
        n = rows["error"].shape[0]
        realtime = self.mode == "realtime"
        lateness = rows["lateness"]
        rtt = rows["rtt"]
        missed = int(np.isnan(rtt).sum())
        late = self.counters["late_replies"]
        wall = max(getattr(self, "loop_ended", 0.0) - getattr(self, "loop_started", 0.0), 1e-9)
        if realtime and n > 1:
            # tick k started at start + k L + lateness_k
            span = (n - 1) * self.period + lateness[-1] - lateness[0]
            rate = (n - 1) / span
        else:
            rate = n / wall
        timing: dict[str, Any] = {
            "rate_hz": round(rate, 3),
            "lateness_us": percentiles_us(lateness) if realtime else {"p50": None, "p99": None, "max": None},
            "rtt_us": percentiles_us(rtt),
            "missed_deadlines": int((lateness >= self.period).sum()) if realtime else 0,
            "late_replies": late,
            "lost_replies": max(0, missed - late),
            "wall_s": round(wall, 4),
            "realtime_factor": round(n * self.period / wall, 3),
        }
        return RunResult(
            controller=self.law.name, experiment=self.exp.experiment.name, mode=self.mode, bus=bus,
            ticks=n, metrics=error_metrics(rows["error"], error_unit(self.law.name)), timing=timing,
            bus_load_pct=round(self.busload.load_percent(max(n, 1) * self.period), 3),
            frames=self.counters.as_dict(), drive_pid=drive_pid, fault=fault)
