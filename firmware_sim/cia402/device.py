"""The simulated drive speaking CiA 301/402: one CANopen node per axis, one for the F/T sensor, the plant.

:class:`Cia402Drive` has the interface of the tdc profile's :class:`firmware_sim.drive.DriveNode`
(``handle_frame(id, data)``, ``poll()``, ``next_event()``, ``clock``, ``send`` passed in, ``shutdown()``),
so :class:`firmware_sim.main.DriveLoop` runs either; ``python -m firmware_sim --profile cia402``
selects it. The axes are nodes ``drive.node_id``, ``+1``, ...; the F/T sensor is node
``drive.ft_sensor.node_id``. Plant, encoder and F/T models and the limits are the tdc drive's.

The drive cycle is the SYNC (CiA 301 7.2.5; the SYNC plays the part the tdc drive's command does):

1. every node checks the SYNC (length and counter, see :mod:`.slave`); the first axis's answer
   decides whether the plant steps, and only in OPERATIONAL (a SYNC in PRE-OPERATIONAL, before a
   master has configured the SYNC counter, say, is consumed and changes nothing);
2. each axis that accepted it applies the synchronous RPDOs received since the previous SYNC
   (controlword, target torque, mode);
3. dt is the lockstep period (the first axis's 0x60C2) or, in realtime, the wall time since the
   previous SYNC (at most the watchdog time) -- the only place the two clocks differ;
4. the plant advances by dt with each axis's torque (zero unless it follows the command), the one
   holding brake of the plant engaged unless every axis is OPERATION ENABLED in CST (with
   ``drive.brake_when_disabled``, as the tdc drive's shared safe torque off);
5. limits: an enabled axis outside ``drive.position_limits`` faults (EMCY 0x8612), faster than
   ``drive.velocity_limit`` faults (EMCY 0x8400);
6. position (encoder counts), velocity (counts/s) and torque actual are updated, the F/T sensor read;
7. each node sends its synchronous TPDOs; in lockstep its heartbeat goes by SYNCs too (every
   0x1017 ms of simulated time, as the tdc drive's goes by commands), so the frames of a lockstep
   run, and its bus load, do not depend on how fast it ran; the wall-clock timer speaks only while
   SYNCs stop.

So in lockstep a master that sends its RPDO and then the SYNC gets, in the TPDOs of that SYNC, the
position after its torque acted for one period: the tdc profile's command -> reply step.

Frames that are not for this device are counted, never applied: frames of other nodes
(``foreign_frames``), ids outside the pre-defined connection set, extended, remote and error frames
(``unknown_frames``), malformed NMT commands (``bad_nmt``), SYNCs of the wrong length or counter
(``bad_syncs``), RPDOs of the wrong length or with refused values (``bad_rpdos``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from tdc_hil.config.experiment import DrivePlantFile
from tdc_hil.errors import CodecError
from tdc_hil.wire.canopen import nmt
from tdc_hil.wire.canopen.cobid import NMT_ID, SYNC_ID, classify
from tdc_hil.wire.canopen.emcy import EmcyCode
from tdc_hil.wire.canopen.od import DriveParameters
from tdc_hil.wire.frames import Codec, FaultCode

from ..links import build_plant
from ..sensors import EncoderModel, FtSensorModel
from .axis import AxisNode
from .dictionary import expect_int
from .ft_node import FtSensorNode
from .slave import SlaveNode

ClockMode = Literal["realtime", "lockstep"]
LOCKSTEP_WATCHDOG = 0.5    # s, as the tdc drive's: a lockstep controller may be slow, not this slow
FLAG_BITS = 0xE0000000     # EFF, RTR, ERR flags the port puts into the id


@dataclass
class Cia402Counters:
    syncs: int = 0
    bad_syncs: int = 0
    ignored_syncs: int = 0      # no node consumes SYNC now (STOPPED or booting)
    idle_syncs: int = 0         # consumed in PRE-OPERATIONAL: no drive cycle
    rpdos: int = 0
    bad_rpdos: int = 0
    sdo_requests: int = 0
    nmt_commands: int = 0
    bad_nmt: int = 0
    foreign_frames: int = 0
    unknown_frames: int = 0
    saturated: int = 0
    muted: int = 0              # frames not sent (drive.faults.mute)
    faults: Counter[str] = field(default_factory=Counter)


def drive_parameters(cfg: DrivePlantFile, lockstep: bool = False) -> DriveParameters:
    """What the axes' dictionaries take from the drive configuration (and the clock, 0x2004)."""
    d = cfg.drive
    period = 1.0 / cfg.rate_hz
    return DriveParameters(counts_per_rev=d.encoder_counts_per_rev, torque_limit=d.torque_limit,
                           position_limits=d.position_limits, velocity_limit=d.velocity_limit,
                           heartbeat_ms=int(round(d.heartbeat_interval * 1000)), period=period,
                           watchdog=d.watchdog_periods * period, lockstep=lockstep)


class Cia402Drive:
    """The drive process's node set for the ``cia402`` profile; the bus and the clock are passed in."""

    def __init__(self, cfg: DrivePlantFile, send: Callable[[int, bytes], object], clock: Callable[[], float],
                 mode: ClockMode = "lockstep") -> None:
        self.cfg = cfg
        self.send = send
        self.clock = clock
        self.mode = mode
        d = cfg.drive
        self.node = d.node_id
        self.plant: Any
        self.plant, lever = build_plant(cfg.plant)
        self.joints = cfg.plant.joints
        self._tip_sensor = cfg.plant.sensor_lever is not None   # a torque at a tip (else a Cartesian force)
        self.period = 1.0 / cfg.rate_hz
        self.watchdog = d.watchdog_periods * self.period
        if mode == "lockstep":
            self.watchdog = max(self.watchdog, LOCKSTEP_WATCHDOG)
        params = drive_parameters(cfg, mode == "lockstep")
        self.codec = Codec(d.encoder_counts_per_rev)
        self.encoder = EncoderModel(self.codec)
        self.ft_model = FtSensorModel(d.ft_sensor, lever, cfg.seed)
        floor = LOCKSTEP_WATCHDOG if mode == "lockstep" else 0.0
        faults = d.faults
        self._muted = self._muted_ids(faults.mute, d.ft_sensor.node_id)
        node_send = self._send_unless_muted if self._muted else send
        self.axes = [AxisNode(self.node + i, params, node_send, clock, floor) for i in range(self.joints)]
        self.ft = FtSensorNode(d.ft_sensor.node_id, node_send, clock, self.watchdog, params.heartbeat_ms, self.period)
        self.nodes: list[SlaveNode] = [*self.axes, self.ft]
        self.by_id = {n.node_id: n for n in self.nodes}
        self.by_sdo = {n.sdo_id: n for n in self.nodes}
        self.counters = Cia402Counters()
        self.last_sync: float | None = None
        self.started = clock()

    # -- fault injection (drive.faults: tests of the master's fault reactions) ---------------------
    def _muted_ids(self, mute: tuple[str, ...], sensor: int) -> frozenset[int]:
        axes = [self.node + i for i in range(self.joints)]
        ids: dict[str, list[int]] = {
            "heartbeat": [0x700 + n for n in (*axes, sensor)], "emcy": [0x080 + n for n in (*axes, sensor)],
            "tpdo1": [0x180 + n for n in axes], "tpdo2": [0x280 + n for n in axes],
            "ft_tpdo1": [0x180 + sensor], "ft_tpdo2": [0x280 + sensor]}
        return frozenset(i for name in mute for i in ids[name])

    def _send_unless_muted(self, can_id: int, data: bytes) -> object:
        if can_id in self._muted and self.counters.syncs >= self.cfg.drive.faults.mute_after:
            self.counters.muted += 1
            return None
        return self.send(can_id, data)

    def _inject(self, syncs: int) -> None:
        faults = self.cfg.drive.faults
        if faults.emcy_at == syncs:
            self.axes[0].emergency(int(EmcyCode.DRIVE_TEMPERATURE))
        if faults.fault_at == syncs:
            self._fault(self.axes[0], FaultCode.INTERNAL, int(EmcyCode.INTERNAL_SOFTWARE))

    def start(self) -> None:
        """Power on: every node sends its boot-up message and is PRE-OPERATIONAL."""
        for node in self.nodes:
            node.boot()

    # -- frames in ---------------------------------------------------------------------------------
    def handle_frame(self, arbitration_id: int, data: bytes) -> None:
        """One frame from the bus. Nothing a frame carries can raise out of here."""
        c = self.counters
        if arbitration_id & FLAG_BITS or arbitration_id > 0x7FF:
            c.unknown_frames += 1
            return
        if arbitration_id == SYNC_ID:
            self._sync(data)
            return
        if arbitration_id == NMT_ID:
            self._nmt(data)
            return
        node = self.by_sdo.get(arbitration_id)
        if node is not None:
            c.sdo_requests += 1
            node.handle_sdo(data)
            return
        now = self.clock()
        for axis in self.axes:
            pdo = axis.rpdo(arbitration_id)
            if pdo is not None:
                c.rpdos += 1
                accepted = axis.pdo.receive(pdo, data)
                if not accepted:
                    c.bad_rpdos += 1
                axis.rpdo_received(accepted, now)
                return
        if classify(arbitration_id) is None:
            c.unknown_frames += 1
        else:
            c.foreign_frames += 1

    def _nmt(self, data: bytes) -> None:
        try:
            request = nmt.decode_command(data)
        except CodecError:
            self.counters.bad_nmt += 1
            return
        targets = self.nodes if request.node == 0 else [n for n in self.nodes if n.node_id == request.node]
        if not targets:
            self.counters.foreign_frames += 1
            return
        self.counters.nmt_commands += 1
        was = self.axes[0].nmt_state
        for node in targets:
            node.handle_nmt(request.command)
        if self.axes[0].nmt_state is nmt.NmtState.OPERATIONAL and was is not nmt.NmtState.OPERATIONAL:
            self.last_sync = None    # a new master's first SYNC advances one period, not the pause before it

    # -- the drive cycle ------------------------------------------------------------------------
    def _sync(self, data: bytes) -> None:
        now = self.clock()
        accepted = [node.accept_sync(data, now) for node in self.nodes]
        c = self.counters
        if not any(accepted):
            if any(n.nmt_state in (nmt.NmtState.PRE_OPERATIONAL, nmt.NmtState.OPERATIONAL) for n in self.nodes):
                c.bad_syncs += 1
            else:
                c.ignored_syncs += 1
            return
        if not accepted[0]:
            c.bad_syncs += 1
            return
        if self.axes[0].nmt_state is not nmt.NmtState.OPERATIONAL:
            c.idle_syncs += 1        # PRE-OPERATIONAL: no PDOs, so no drive cycle (and no plant step)
            return
        c.syncs += 1
        for axis, ok in zip(self.axes, accepted):
            if ok:
                axis.pdo.apply_pending()
        self._inject(c.syncs)
        if self.mode == "lockstep" or self.last_sync is None:
            dt = self._lockstep_period()
        else:
            dt = min(max(now - self.last_sync, 0.0), self.axes[0].watchdog)
        self.last_sync = now
        self._step(dt)
        for node, ok in zip(self.nodes, accepted):
            if ok:
                node.send_sync_tpdos(now)
                if self.mode == "lockstep":
                    node.lockstep_heartbeat(now, dt)

    def _lockstep_period(self) -> float:
        od = self.axes[0].od
        return expect_int(od.get(0x60C2, 1)) * 10.0 ** expect_int(od.get(0x60C2, 2))

    def _advance(self, torques: list[float], dt: float) -> None:
        brake = self.cfg.drive.brake_when_disabled and not all(a.follows_command for a in self.axes)
        if self.joints == 1:
            self.plant.advance(torques[0], dt, brake=brake)
        else:
            self.plant.advance(np.asarray(torques), dt, brake=brake)

    def _step(self, dt: float) -> None:
        torques = [axis.torque_command() for axis in self.axes]
        self.counters.saturated += sum(1 for axis in self.axes if axis.saturated)
        enabled = [axis.follows_command for axis in self.axes]
        self._advance(torques, dt)
        if self.joints == 1:
            positions = [float(self.plant.position)]
            velocities = [float(self.plant.velocity)]
        else:
            positions = self.plant.position.tolist()
            velocities = self.plant.velocity.tolist()
        lo, hi = self.cfg.drive.position_limits
        vmax = self.cfg.drive.velocity_limit
        for axis, on, pos, vel in zip(self.axes, enabled, positions, velocities):
            if not on:
                continue
            if not lo <= pos <= hi:
                self._fault(axis, FaultCode.POSITION_LIMIT, int(EmcyCode.REFERENCE_LIMIT), int(round(pos * 1000)))
            elif not -vmax <= vel <= vmax:
                self._fault(axis, FaultCode.OVERSPEED, int(EmcyCode.VELOCITY_CONTROLLER), int(round(vel * 100)))
        rad_per_count = self.codec.rad_per_count
        for axis, on, torque, pos, vel in zip(self.axes, enabled, torques, positions, velocities):
            axis.update_actuals(self.encoder.read(pos), vel / rad_per_count, torque if on else 0.0)
        if self._tip_sensor:
            force, moment = self.ft_model.read(self.plant.tip_torque)
        else:
            force, moment = self.ft_model.read_tool(self.plant.end_effector_force, self.plant.tool_angle)
        self.ft.update(force, moment)

    def _fault(self, axis: AxisNode, code: FaultCode, emcy_code: int, detail: int = 0) -> None:
        self.counters.faults[code.name] += 1
        axis.fault(code, emcy_code, detail)

    # -- time passing -----------------------------------------------------------------------------
    def next_event(self) -> float:
        """The clock time by which :meth:`poll` must run next."""
        t = min(node.next_event() for node in self.nodes)
        return min(t, min(axis.watchdog_deadline() for axis in self.axes))

    def poll(self) -> None:
        """Timers: the watchdogs, heartbeats, event-driven TPDOs."""
        now = self.clock()
        expired = [axis for axis in self.axes if now > axis.watchdog_deadline()]
        if expired:
            if self.mode == "realtime" and self.last_sync is not None:
                # the last torques were applied until now; then the watchdog takes them off
                self._advance([axis.applied for axis in self.axes], now - self.last_sync)
                self.last_sync = now
            for axis in expired:
                self._fault(axis, FaultCode.WATCHDOG, axis.watchdog_cause())
        for node in self.nodes:
            node.poll(now)

    def shutdown(self) -> None:
        """Torque off (the process is going away): every axis to SWITCH ON DISABLED."""
        for axis in self.axes:
            axis.disable_voltage()

    def summary(self) -> str:
        c = self.counters
        return (f"{c.syncs} SYNCs, {c.rpdos} RPDOs ({c.bad_rpdos} refused), {c.bad_syncs} bad SYNCs, "
                f"{c.idle_syncs} SYNCs in PRE-OPERATIONAL, "
                f"{c.sdo_requests} SDO requests, {c.nmt_commands} NMT, {c.unknown_frames} unknown, "
                f"{c.foreign_frames} foreign, faults {dict(c.faults) or 'none'}")

