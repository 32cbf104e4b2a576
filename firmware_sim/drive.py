"""The simulated servo drive: a CAN node with a state machine, limits, a watchdog and sensors.

State machine (an Enum and a transition table, nothing implicit)::

    DISABLED --enable--> ENABLED --disable--> DISABLED
    any      --fault---> FAULT   --reset----> DISABLED

Every TORQUE_CMD addressed to this node, in every state, is answered by ENCODER, FT_FORCE and
FT_TORQUE echoing its seq (on a CAN FD bus, ``bus.fd``: ENCODER and one FT_WRENCH). Before answering, the drive applies the command's torque (saturated to
``torque_limit``, flagged SATURATED; zero unless ENABLED) and advances the plant by dt, where dt is
the only thing the two clocks change:

* ``lockstep``: exactly one control period per command -- deterministic, as fast as the bus allows;
* ``realtime``: the wall-clock time since the previous command, so bench jitter acts on the plant
  the way it would on a real machine.

Safety: a command that fails its check (CRC, control bits) is dropped and counted. Which commands
are acted on is decided by seq (:meth:`DriveNode._accept`). Enabled, a command whose seq follows
the last one by 1 to ``SEQ_WINDOW`` is the master's (commands lost in between are counted); an
older one or a copy is stale. Not enabled (at start, after a disable or a fault), only the command
right after the last one heard is acted on, so a new master is taken on with two consecutive
commands, the second acted on: a single frame that happens to pass every check (a rogue node, a
flood of random frames) can neither enable the drive nor set its torque. A second stream of valid
commands while enabled (two masters, or two controllers on one node id) is a fault of its own
(ID_CONFLICT). No command for ``watchdog_periods`` periods
(realtime) or ``max(watchdog_periods * period, LOCKSTEP_WATCHDOG)`` (lockstep; a drive that only runs
when the controller calls it, the embedded lockstep bench's, has none: it cannot outlive its
controller, and a wall-clock watchdog there would trip on the host's stalls) -> FAULT(WATCHDOG),
torque off; leaving the software position limits while enabled -> FAULT(POSITION_LIMIT); a plant
whose state leaves what the encoder can report (non-finite, off its scale) -> FAULT(DIVERGED). FAULT
sends a DRIVE_FAULT frame and stays until a command with FAULT_RESET; the node keeps running.
With ``brake_when_disabled`` the holding brake holds the link whenever the drive is not ENABLED.
"""

from __future__ import annotations

import enum
import heapq
import math
import random
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from math import isfinite
from typing import Any, Literal

import numpy as np
from mypy_extensions import mypyc_attr

from tdc_hil.config.experiment import DrivePlantFile
from tdc_hil.errors import CodecError
from tdc_hil.wire.frames import (
    BRAKE,
    ENABLE,
    FAULT_RESET,
    INT32,
    SATURATED,
    WATCHDOG_FLAG,
    Codec,
    DriveState,
    FaultCode,
    Function,
    NodeKind,
    TorqueCommand,
    classify,
)

from .links import build_plant
from .sensors import EncoderModel, FtSensorModel

ClockMode = Literal["realtime", "lockstep"]
SEQ_WINDOW = 32  # commands a master's seq may jump ahead (the ones lost in between are counted)
LOCKSTEP_WATCHDOG = 2.0  # s: a lockstep controller may be slow (a loaded host stalls it), but not this slow


class Event(enum.Enum):
    ENABLE = "enable"
    DISABLE = "disable"
    FAULT = "fault"
    RESET = "reset"


# The states under plain names for the per-command code: on Python 3.11 an Enum member read off its
# class costs as much as a function call, and a command compares the state several times.
_ENABLED, _FAULTED = DriveState.ENABLED, DriveState.FAULT

TRANSITIONS: dict[tuple[DriveState, Event], DriveState] = {
    (DriveState.DISABLED, Event.ENABLE): DriveState.ENABLED,
    (DriveState.ENABLED, Event.DISABLE): DriveState.DISABLED,
    (DriveState.DISABLED, Event.FAULT): DriveState.FAULT,
    (DriveState.ENABLED, Event.FAULT): DriveState.FAULT,
    (DriveState.FAULT, Event.FAULT): DriveState.FAULT,
    (DriveState.FAULT, Event.RESET): DriveState.DISABLED,
}


@dataclass
class DriveCounters:
    commands: int = 0
    bad_frames: int = 0            # our command id, but failed decoding (crc, control bits, dlc)
    stale_commands: int = 0        # duplicated / out-of-order / older seq
    unconfirmed_commands: int = 0  # heard but not acted on: no master yet, or not the master's seq
    skipped_commands: int = 0      # seq gaps (commands that never arrived)
    foreign_frames: int = 0        # valid frames for other nodes or other functions
    unknown_frames: int = 0        # ids outside the map, extended, remote, error frames
    saturated: int = 0
    incomplete_sets: int = 0       # several axes: a tick's command for some axis never came
    dropped_replies: int = 0       # fault injection
    delayed_replies: int = 0       # fault injection
    faults: Counter[str] = field(default_factory=Counter)


class _Cycle:
    """Where :meth:`DriveNode.cycle` is in its period: the plant has run ``done`` seconds of it; the
    frame being handled arrived ``offset`` seconds into it; ``seq`` is the newest command taken."""

    __slots__ = ("done", "offset", "seq")

    def __init__(self) -> None:
        self.done = 0.0
        self.offset = 0.0
        self.seq: int | None = None

    def catch_up(self, node: DriveNode) -> None:
        """Run the held torque up to the frame's arrival."""
        if self.offset > self.done:
            node._run_plant(self.offset - self.done)
            self.done = self.offset


@mypyc_attr(allow_interpreted_subclasses=True)   # a drive of your own (tdc_hil.host.native)
class DriveNode:
    """The drive's protocol and safety logic; the bus and the clock are passed in."""

    def __init__(self, cfg: DrivePlantFile, send: Callable[[int, bytes], object],
                 clock: Callable[[], float], mode: ClockMode = "lockstep") -> None:
        self.cfg = cfg
        self.send = send
        self.clock = clock
        self.mode = mode
        self._lockstep = mode == "lockstep"   # (a bool: on_command asks twice a tick)
        d = cfg.drive
        self.node = d.node_id
        self.sensor_node = d.ft_sensor.node_id
        self.codec = Codec(d.encoder_counts_per_rev)
        self.plant: Any
        self.plant, lever = build_plant(cfg.plant)
        self.axes = cfg.plant.joints
        self._tip_sensor = cfg.plant.sensor_lever is not None   # a torque at a tip (else a Cartesian force)
        self.nodes = [self.node + i for i in range(self.axes)]
        self.encoder = EncoderModel(self.codec)
        self.ft = FtSensorModel(d.ft_sensor, lever, cfg.seed)
        self.period = 1.0 / cfg.rate_hz
        self.cmd_axis = {int(Function.TORQUE_CMD) + n: i for i, n in enumerate(self.nodes)}
        self._set: list[TorqueCommand | None] = [None] * self.axes
        self._set_seq: int | None = None         # the seq of the set being collected (None: empty)
        self._set_missing = self.axes            # its commands still to come
        self.watchdog_timeout = d.watchdog_periods * self.period
        if mode == "lockstep":
            self.watchdog_timeout = max(self.watchdog_timeout, LOCKSTEP_WATCHDOG)
        self.faults_rng = random.Random(d.faults.seed)
        self._inject = d.faults.drop_pct > 0.0 or d.faults.delay_pct > 0.0
        self.fd = cfg.bus.fd   # CAN FD: the F/T reading in one FT_WRENCH frame (the port sends every frame FD)
        self.sensor = cfg.sensor   # the F/T sensor is on this drive's bus (a split's other buses: encoders only)
        # the reply's plain path (every tick of the chapter's runs): no fault injection, classic CAN, the sensor here
        self._plain_reply = not self._inject and not self.fd and self.sensor
        # ... and the whole tick's after the command (one axis, lockstep, a sensor at the tip): physics,
        # limits, reply and heartbeat in on_command's own frame (four calls fewer every tick)
        self._plain_tick = self._plain_reply and self.axes == 1 and mode == "lockstep" and self._tip_sensor
        self.counters = DriveCounters()
        self.started = clock()
        self.state = DriveState.DISABLED
        self.fault_code = FaultCode.NONE
        self.last_seq: int | None = None
        self._heard: int | None = None           # the last command heard (acted on or not)
        self._commanded = False                  # a command acted on since the last poll
        self._candidate: int | None = None       # enabled: the last command of another stream
        self.diverged = False
        self._last_counts = [0] * self.axes
        self.encoder_range = (INT32[1] - 1) * self.codec.rad_per_count
        # the settings the hot path reads every command
        self._torque_limit = d.torque_limit
        self._brake_when_disabled = d.brake_when_disabled
        self._position_limits = d.position_limits
        self._velocity_limit = d.velocity_limit
        self._heartbeat_interval = d.heartbeat_interval
        self.last_command_time: float | None = None
        self.applied_torque: Any = 0.0 if self.axes == 1 else [0.0] * self.axes
        self.flags = 0
        self.next_heartbeat = self.started
        self.commands_per_heartbeat = max(1, round(d.heartbeat_interval * cfg.rate_hz))
        self.heartbeat_counter = 0
        self._pending: list[tuple[float, int, int, bytes]] = []  # (send_at, order, id, data)
        self._poll_at = self.started
        self._order = 0
        self.periods = 0               # lockstep: simulated periods run (the lockstep clock)
        self.idle_heartbeats = True    # heartbeats on the wall clock while no command comes
        self._cycle: _Cycle | None = None
        self._silent_periods = 0

    # -- state machine -----------------------------------------------------------------------
    def _fire(self, event: Event) -> bool:
        nxt = TRANSITIONS.get((self.state, event))
        if nxt is None:
            return False
        self.state = nxt
        if nxt is not _ENABLED:
            self.applied_torque = 0.0 if self.axes == 1 else [0.0] * self.axes
        return True

    def fault(self, code: FaultCode, detail: int = 0) -> None:
        """Torque off, enter FAULT, tell the bus."""
        self._fire(Event.FAULT)
        self.fault_code = code
        self.counters.faults[code.name] += 1
        if code is FaultCode.WATCHDOG:
            self.flags |= WATCHDOG_FLAG
        self._send_fault(detail)

    def _send_fault(self, detail: int = 0) -> None:
        seq = self.last_seq if self.last_seq is not None else 0
        for node in self.nodes:
            self.send(*self.codec.fault(node, int(self.fault_code), int(self.state), self.flags, seq, detail))

    # -- frames in ---------------------------------------------------------------------------
    def handle_frame(self, arbitration_id: int, data: bytes) -> None:
        """One frame from the bus. Nothing a frame carries can raise out of here."""
        axis = self.cmd_axis.get(arbitration_id)
        if axis is None:
            if classify(arbitration_id) is None:
                self.counters.unknown_frames += 1
            else:
                self.counters.foreign_frames += 1
            return
        try:
            cmd = self.codec.decode_command(arbitration_id, data)
        except CodecError:
            self.counters.bad_frames += 1
            return
        if self.axes == 1:
            self.on_command((cmd,))
        else:
            self._collect(axis, cmd)

    def _collect(self, axis: int, cmd: TorqueCommand) -> None:
        """Several axes: one tick is the set of commands with one seq, one per axis (a seq and a count
        of what is missing, not a scan of the set: this runs for every axis every tick)."""
        if self._set_seq is not None and cmd.seq != self._set_seq:
            # a newer tick began before the old set was complete: run the old one with the held torques
            self.counters.incomplete_sets += 1
            self.on_command(tuple(self._set))
            self._new_set()
        collected = self._set
        if collected[axis] is not None:
            self.counters.stale_commands += 1
            return
        collected[axis] = cmd
        self._set_seq = cmd.seq
        self._set_missing -= 1
        if self._set_missing == 0:
            cmds = tuple(collected)
            self._new_set()
            self.on_command(cmds)

    def _new_set(self) -> None:
        self._set = [None] * self.axes
        self._set_seq = None
        self._set_missing = self.axes

    def _accept(self, seq: int) -> bool:
        """Whether the command with ``seq`` is acted on (see the module's doc: the master's stream, or
        the second of two consecutive commands of a master being taken on)."""
        c = self.counters
        if self.state is _ENABLED and self.last_seq is not None:
            delta = (seq - self.last_seq) & 0xFFFF
            if 0 < delta <= SEQ_WINDOW:
                if delta > 1:
                    c.skipped_commands += delta - 1
                self._heard = seq
                return True
            if delta == 0 or delta >= 0x8000:      # a copy, or an older command: never a new stream
                c.stale_commands += 1
                return False
            # ahead by more than the window: another stream of commands; two in a row are a master
            heard, self._candidate = self._candidate, seq
            if heard is not None and (seq - heard) & 0xFFFF == 1:
                self._candidate = None
                self.fault(FaultCode.ID_CONFLICT, seq)
            c.unconfirmed_commands += 1
            return False
        # not enabled: only the command right after the last one heard is acted on
        heard, self._heard = self._heard, seq
        if heard is not None and (seq - heard) & 0xFFFF == 1:
            return True
        if heard is not None and seq == heard:
            c.stale_commands += 1
            return False
        c.unconfirmed_commands += 1
        return False

    def on_command(self, cmds: tuple[TorqueCommand | None, ...]) -> None:
        """One tick: the command of every axis (None for an axis whose command never came: it keeps its
        previous torque)."""
        now = self.clock()
        lockstep = self._lockstep
        if not lockstep:
            self._watchdog(now)   # a command after the watchdog expired finds the drive faulted
        cmd = cmds[0]
        if cmd is None:
            cmd = next(c for c in cmds if c is not None)
        seq = cmd.seq   # (read once: a NamedTuple's field is a descriptor call)
        last = self.last_seq
        if self.state is _ENABLED and last is not None and (seq - last) & 0xFFFF == 1:
            self._heard = seq      # the master's next command: _accept's common case, inline
        elif not self._accept(seq):
            return
        cycle = self._cycle
        if cycle is not None:  # a lockstep period with the link impaired: the held torque acts until now
            cycle.catch_up(self)
        self.counters.commands += 1
        self._commanded = True
        # 1. how long the previous torque was applied (the only place the clocks differ)
        if lockstep or self.last_command_time is None:
            dt = self.period
        else:
            dt = min(max(now - self.last_command_time, 0.0), self.watchdog_timeout)
        self.last_seq = seq
        self.last_command_time = now
        if now + self.watchdog_timeout < self._poll_at:
            self._poll_at = now + self.watchdog_timeout  # an enabled drive's watchdog may be due first
        # 2. state transitions requested by the control words (one state machine for all axes: they
        #    share one safe torque off; every axis must ask for ENABLE)
        if self.axes == 1:            # one axis: its own control word (no loop: this runs every tick)
            control = cmd.control
            reset, enable = control & FAULT_RESET != 0, control & ENABLE != 0
        else:
            reset, enable = False, True   # (loops, not any()/all() over generators)
            for c in cmds:
                if c is not None:
                    reset = reset or bool(c.control & FAULT_RESET)
                    enable = enable and bool(c.control & ENABLE)
        if self.state is _FAULTED and reset and not self.diverged:
            self._fire(Event.RESET)
            self.fault_code = FaultCode.NONE
            self.flags &= ~WATCHDOG_FLAG
        if enable is not (self.state is _ENABLED):   # ENABLED and asked to stay so: no transition
            self._fire(Event.ENABLE if enable else Event.DISABLE)
        # 3. the torque to apply, saturated per axis
        self.flags &= ~SATURATED
        enabled = self.state is _ENABLED
        if self.axes == 1:            # one axis: the loop below for its one command, without the lists
            torque = 0.0
            if enabled:
                torque = cmd.torque
                limit = self._torque_limit
                if torque > limit or torque < -limit:
                    torque = self._saturate(torque)
            self.applied_torque = torque
        else:
            held = self.applied_torque
            torques = []
            for axis, c in enumerate(cmds):
                torque = 0.0
                if enabled:
                    torque = c.torque if c is not None else held[axis]
                    if torque > self._torque_limit or torque < -self._torque_limit:
                        torque = self._saturate(torque)
                torques.append(torque)
            self.applied_torque = torques
        if cycle is not None:  # the rest of the period is cycle()'s
            cycle.seq = seq
            return
        if self._plain_tick and not self.diverged:
            # one axis, lockstep, the plain reply (every tick of the chapter's runs): steps 4-7 below as
            # _run_plant, _check_plant, _reply and _lockstep_period take them, written out (a call each)
            plant = self.plant
            plant.advance(self.applied_torque, dt, not enabled and self._brake_when_disabled)
            position = plant.position
            lo, hi = self._position_limits
            vmax, reach = self._velocity_limit, self.encoder_range
            if not (enabled and lo <= position <= hi and -vmax <= plant.velocity <= vmax
                    and -reach <= position <= reach):   # (NaN fails every comparison)
                self._check_plant((position,), enabled)   # a trip, the divergence, or not enabled
            if self.diverged:   # it diverged just now: the general path reports the last counts
                self._reply(seq, now, (position,))
            else:
                force, moment = self.ft.read(plant.tip_torque)
                counts = self.encoder.read(position)
                self._last_counts = [counts]
                codec = self.codec
                brake = self.state is not _ENABLED and self._brake_when_disabled
                fid, data = codec.encoder(self.node, seq, counts, self.state | self.flags | (BRAKE if brake else 0))
                try:
                    (ffid, fdata), (mfid, mdata) = codec.ft_frames(self.sensor_node, seq, force, moment)
                except CodecError:   # a non-finite force: _send_reply's general path says what happens then
                    self._send_reply(seq, now, [counts], force, moment)
                else:
                    send = self.send
                    send(fid, data)
                    send(ffid, fdata)
                    send(mfid, mdata)
            self.periods += 1
            if self.periods % self.commands_per_heartbeat == 0:
                self.heartbeat()
            self.next_heartbeat = now + self._heartbeat_interval if self.idle_heartbeats else math.inf
            return
        # 4. physics; 5. limits; 6. reply
        positions = self._run_plant(dt)
        self._check_plant(positions, enabled)
        self._reply(seq, now, positions)
        # 7. lockstep: heartbeats on the simulated clock (every heartbeat_interval of simulated time)
        #    while commands come, so the frames of a lockstep run do not depend on how fast it ran
        #    (its bus load is exact and repeatable); the wall-clock timer only speaks while idle
        if lockstep:
            self._lockstep_period(now)

    def _saturate(self, torque: float) -> float:
        """A torque beyond the limit: the limit, flagged SATURATED and counted."""
        self.flags |= SATURATED
        self.counters.saturated += 1
        return math.copysign(self._torque_limit, torque)

    def _run_plant(self, dt: float) -> Any:
        """The applied torque for ``dt`` (the holding brake on unless ENABLED); the positions after it.
        A plant that diverged is not stepped again: it has no state left to step."""
        brake = self.state is not _ENABLED and self._brake_when_disabled
        if self.axes == 1:
            if not self.diverged:
                self.plant.advance(self.applied_torque, dt, brake)
            return (self.plant.position,)
        if not self.diverged:
            self.plant.advance(np.asarray(self.applied_torque), dt, brake=brake)
        return self.plant.position.tolist()

    def _check_plant(self, positions: Any, enabled: bool) -> None:
        """After the physics: a plant whose state the encoder cannot report has diverged (FAULT, for
        good); else, enabled, the limits: position, then speed (a drive trips on overspeed long before
        a runaway arm reaches its position limits: the trip that matters after a controller stall)."""
        if self.diverged:
            return
        reach = self.encoder_range
        for p in positions:
            if not (isfinite(p) and -reach <= p <= reach):
                self.diverged = True
                self.fault(FaultCode.DIVERGED)
                return
        if not enabled:
            return
        lo, hi = self._position_limits
        for pos in positions:
            if not lo <= pos <= hi:
                self.fault(FaultCode.POSITION_LIMIT, int(round(pos * 1000)))
                return
        vmax = self._velocity_limit
        velocities = (self.plant.velocity,) if self.axes == 1 else self.plant.velocity.tolist()
        for vel in velocities:
            if not -vmax <= vel <= vmax:
                self.fault(FaultCode.OVERSPEED, int(round(vel * 100)))
                return

    def _lockstep_period(self, now: float) -> None:
        """One simulated period has passed: a heartbeat every heartbeat_interval of simulated time."""
        self.periods += 1
        if self.periods % self.commands_per_heartbeat == 0:
            self.heartbeat()
        self.next_heartbeat = now + self._heartbeat_interval if self.idle_heartbeats else math.inf

    def simulated_time_only(self) -> None:
        """Lockstep, serviced by the controller in its own process: no timer on the wall clock. The
        controller cannot go away while such a drive runs, so its watchdog and its idle heartbeat
        could only fire on a host stall (a stall of 0.1 s added a heartbeat to the run's frames, one
        of 0.5 s faulted the drive), and a lockstep run must not depend on wall time; it sends one
        heartbeat now and then one every heartbeat_interval of simulated time. (The impaired link's
        periods keep a watchdog in simulated time: :meth:`cycle`.)"""
        self.watchdog_timeout = math.inf
        self.idle_heartbeats = False
        self.next_heartbeat = math.inf
        self._poll_at = math.inf
        self.heartbeat()

    def cycle(self, arrivals: Sequence[tuple[float, int, bytes]]) -> None:
        """One control period in lockstep with the link impaired (:mod:`tdc_hil.wire.impairment`).

        ``arrivals`` are the frames that reach the drive during the period, ``(offset, id, data)``
        with ``offset`` seconds into it, in order. A command acts from its arrival on: the plant runs
        the torque the drive holds up to the arrival and the command's torque for the rest of the
        period (zero-order hold: a drive that applies a command when it comes). At the end the drive
        checks its limits and answers the newest command it took in the period; a period without one
        is answered by nothing (the tdc drive answers commands) and, ``watchdog_periods`` of them in a
        row while enabled, trips the watchdog: simulated time, never the wall clock. With every frame
        at offset 0 a period is exactly :meth:`on_command`'s."""
        cycle = self._cycle = _Cycle()
        try:
            for offset, fid, data in arrivals:
                cycle.offset = offset
                self.handle_frame(fid, data)
        finally:
            self._cycle = None
        positions = self._run_plant(self.period - cycle.done)
        enabled = self.state is _ENABLED
        self._check_plant(positions, enabled)
        if cycle.seq is not None:
            self._silent_periods = 0
            self._reply(cycle.seq, self.clock(), positions)
        else:
            self._silent_periods += 1
            if enabled and self._silent_periods >= self.cfg.drive.watchdog_periods:
                self.fault(FaultCode.WATCHDOG)
        self._lockstep_period(self.clock())

    def _reply(self, seq: int, now: float, positions: Any) -> None:
        """The reply to the command with ``seq``: the sensors read at ``positions``, the frames sent."""
        one = self.axes == 1   # one axis: no comprehensions (each is a function call: this runs every tick)
        if self.diverged:   # the last state the models could report, marked FAULT
            counts, force, moment = self._last_counts, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            if self._tip_sensor:
                force, moment = self.ft.read(self.plant.tip_torque)
            else:
                force, moment = self.ft.read_tool(self.plant.end_effector_force, self.plant.tool_angle)
            counts = self._last_counts = ([self.encoder.read(positions[0])] if one else
                                          [self.encoder.read(pos) for pos in positions])
        self._send_reply(seq, now, counts, force, moment)

    def _send_reply(self, seq: int, now: float, counts: list[int], force: tuple[float, float, float],
                    moment: tuple[float, float, float]) -> None:
        """The reply's frames of the readings (encoder counts by axis, the F/T force and moments): sent,
        dropped or delayed (fault injection); a force the codec cannot encode is the plant diverged."""
        brake = self.state is not _ENABLED and self._brake_when_disabled
        status = self.state | self.flags | (BRAKE if brake else 0)   # (an IntEnum | int is an int)
        codec = self.codec
        one = self.axes == 1
        if one and self._plain_reply:
            # one axis, no fault injection, classic CAN (every tick of the chapter's runs): the path below
            # without the list of frames
            fid, data = codec.encoder(self.node, seq, counts[0], status)
            try:
                (ffid, fdata), (mfid, mdata) = codec.ft_frames(self.sensor_node, seq, force, moment)
            except CodecError:
                pass              # the path below says what happens then
            else:
                send = self.send
                send(fid, data)
                send(ffid, fdata)
                send(mfid, mdata)
                return
        frames = ([codec.encoder(self.node, seq, counts[0], status)] if one else
                  [codec.encoder(node, seq, n, status) for node, n in zip(self.nodes, counts)])
        try:
            if not self.sensor:
                pass
            elif self.fd:
                frames.append(codec.ft_wrench(self.sensor_node, seq, force, moment))
            else:
                frames.extend(codec.ft_frames(self.sensor_node, seq, force, moment))
        except CodecError:   # a non-finite force: the plant has diverged after all
            self.diverged = True
            self.fault(FaultCode.DIVERGED)
            del frames[len(self.nodes):]
            if not self.sensor:
                pass
            elif self.fd:
                frames.append(codec.ft_wrench(self.sensor_node, seq, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
            else:
                frames.append(codec.ft_force(self.sensor_node, seq, 0.0, 0.0, 0.0))
                frames.append(codec.ft_torque(self.sensor_node, seq, 0.0, 0.0, 0.0))
        if not self._inject:
            send = self.send
            for fid, data in frames:
                send(fid, data)
            return
        faults = self.cfg.drive.faults
        if faults.drop_pct > 0.0 and self.faults_rng.random() * 100.0 < faults.drop_pct:
            self.counters.dropped_replies += 1
            return
        if faults.delay_pct > 0.0 and self.faults_rng.random() * 100.0 < faults.delay_pct:
            self.counters.delayed_replies += 1
            for fid, data in frames:
                self._order += 1
                heapq.heappush(self._pending, (now + faults.delay, self._order, fid, data))
                self._poll_at = min(self._poll_at, now + faults.delay)
            return
        for fid, data in frames:
            self.send(fid, data)

    # -- time passing ------------------------------------------------------------------------
    def next_event(self) -> float:
        """The clock time by which :meth:`poll` must run next."""
        t = self.next_heartbeat
        if self.state is _ENABLED and self.last_command_time is not None:
            t = min(t, self.last_command_time + self.watchdog_timeout)
        if self._pending:
            t = min(t, self._pending[0][0])
        return t

    def poll(self) -> None:
        """Timers: delayed replies, the watchdog, heartbeats (nothing to do before ``next_event()``,
        which only moves later between polls: a command pushes the watchdog's deadline back)."""
        now = self.clock()
        if now < self._poll_at:
            return
        self._poll()
        self._poll_at = self.next_event()

    def _poll(self) -> None:
        now = self.clock()
        while self._pending and self._pending[0][0] <= now:
            _, _, fid, data = heapq.heappop(self._pending)
            self.send(fid, data)
        # lockstep: a command handled since the last poll proves the master there and keeps the
        # heartbeats on the simulated clock, however long this process itself took to get here
        commanded, self._commanded = self._commanded, False
        if self.mode == "lockstep" and commanded:
            return
        self._watchdog(now)
        if now >= self.next_heartbeat:
            self.heartbeat()
            self.next_heartbeat = now + self.cfg.drive.heartbeat_interval

    def _watchdog(self, now: float) -> None:
        """Trip the watchdog if the master has been silent for longer than ``watchdog_timeout``.

        Realtime: the last torque was applied until the watchdog expired, however late this runs (a
        cooperatively serviced drive polls when it is next called; a drive that was itself stopped
        finds, when it runs again, commands that waited in its queue); from then on, torque off, so
        a command that comes after the expiry never resumes the old torque."""
        if (self.state is _ENABLED and self.last_command_time is not None
                and now - self.last_command_time > self.watchdog_timeout):
            if self.mode == "realtime":
                held = self.applied_torque if self.axes == 1 else np.asarray(self.applied_torque)
                self.plant.advance(held, self.watchdog_timeout)
                self.last_command_time += self.watchdog_timeout
            self.fault(FaultCode.WATCHDOG)

    def heartbeat(self) -> None:
        """Life signs of the drive and its sensor; a faulted drive repeats its fault frame first."""
        if self.state is _FAULTED:
            self._send_fault()
        # the node's clock: wall time, or in lockstep the simulated time (one period per command)
        elapsed = self.periods * self.period if self.mode == "lockstep" else self.clock() - self.started
        uptime = int(elapsed * 1000)
        lockstep = self.mode == "lockstep"
        for node in self.nodes:
            self.send(*self.codec.heartbeat(node, int(self.state), NodeKind.DRIVE, self.heartbeat_counter, uptime,
                                            lockstep))
        if self.sensor:
            self.send(*self.codec.heartbeat(self.sensor_node, 1, NodeKind.FT_SENSOR, self.heartbeat_counter, uptime,
                                            lockstep))
        self.heartbeat_counter = (self.heartbeat_counter + 1) & 0xFF

    def shutdown(self) -> None:
        """Torque off (the process is going away)."""
        self._fire(Event.DISABLE)
        self.applied_torque = 0.0 if self.axes == 1 else [0.0] * self.axes
