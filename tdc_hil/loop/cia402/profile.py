"""The ``cia402`` profile: the controller as the CANopen master of CiA 402 drives in cyclic synchronous
torque, and the SYNC producer (the clock master: one SYNC per tick, at the tick's deadline in realtime).

Each tick, for SYNC number n: the bus is read empty (what is there cannot answer SYNC n), every
axis gets its RPDO1 (controlword "enable operation" 0x000F and the target torque), then the SYNC goes
out (with its counter, when every node has 0x1019); the drives apply the RPDOs at that SYNC, advance
one period and send their TPDOs; the tick is complete when every TPDO of every node is in
(:mod:`.replies`). The seq logged with each tick is n, the number of the tick's SYNC since bring-up
(16 bits), the bring-up's first SYNC being 1: the same numbers as the tdc profile's command seq
(its enable command is seq 1), so the logs of the two profiles line up tick for tick; the SYNC's
counter byte on the wire is ``(n - 1) % 240 + 1``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tdc_hil.config.experiment import Experiment
from tdc_hil.laws.base import as_list
from tdc_hil.loop.cia402 import bringup
from tdc_hil.loop.cia402.objects import CONTROLWORD as CONTROLWORD_OBJ
from tdc_hil.loop.cia402.objects import HIGH_RESOLUTION, TorqueObjects
from tdc_hil.loop.cia402.replies import Cia402Tracker
from tdc_hil.loop.link import Link
from tdc_hil.loop.profile import Reply
from tdc_hil.wire.canopen import sync as sync_frame
from tdc_hil.wire.canopen.cia402 import CONTROLWORD, Command
from tdc_hil.wire.canopen.cobid import rpdo_id
from tdc_hil.wire.canopen.datatypes import value_range
from tdc_hil.wire.canopen.pdo import PdoLayout

ENABLE_OPERATION = CONTROLWORD[Command.ENABLE_OPERATION]


class Cia402Profile:
    """The axes of ``exp`` (nodes ``drive.node_id``, +1, ...) and its F/T sensor node, over ``link``."""

    name = "cia402"

    def __init__(self, exp: Experiment, link: Link, mode: str) -> None:
        d = exp.drive
        self.exp = exp
        self.link = link
        self.mode = mode
        self.axes = [d.node_id + i for i in range(exp.plant.joints)]
        self.sensor: int | None = d.ft_sensor.node_id if d.ft_sensor.enabled else None
        self.nodes = [*self.axes, *([self.sensor] if self.sensor is not None else [])]
        rt = exp.runtime
        timeout = rt.heartbeat_timeout if rt.heartbeat_timeout is not None else 3.0 * d.heartbeat_interval
        self.tracker = Cia402Tracker(self.axes, self.sensor, link.clock, mode == "lockstep", exp.period, timeout,
                                     exp.max_missed_replies)
        self.notes: list[str] = []
        self.seq = 0
        self.syncs = 0
        self.sync_overflow = 0
        self._rpdo_ids = [rpdo_id(1, n) for n in self.axes]
        self.use_torque(HIGH_RESOLUTION)

    def use_torque(self, torque: TorqueObjects) -> None:
        """The torque objects the drives were configured with (bring-up): RPDO1 is controlword + target."""
        self._rpdo = PdoLayout([(o.index, o.subindex, o.data_type) for o in (CONTROLWORD_OBJ, torque.target)])
        self._lsb = torque.lsb
        self._raw_range = value_range(torque.target.data_type) or (0, 0)

    @property
    def reply(self) -> Reply:
        return self.tracker.reply

    def bring_up(self, stop_requested: Callable[[], bool]) -> None:
        bringup.bring_up(self, stop_requested)

    def _raw(self, torque: float) -> int:
        lo, hi = self._raw_range
        return max(lo, min(hi, round(torque / self._lsb)))

    def send_cycle(self, controlword: int, torques: list[float]) -> float:
        """One cycle: read the bus empty, RPDO1 to every axis, then the SYNC; returns when it went out."""
        tracker, port = self.tracker, self.link.port
        tracker.close()
        frame = port.recv(0.0)
        while frame is not None:
            tracker.take(frame[0], frame[1])
            frame = port.recv(0.0)
        pack, send, raw = self._rpdo.pack_values, self.link.send, self._raw
        for can_id, tau in zip(self._rpdo_ids, torques):
            send(can_id, pack(controlword, raw(tau)))
        self.syncs += 1
        self.seq = self.syncs & 0xFFFF
        send(*sync_frame.encode(sync_frame.counter(self.syncs, self.sync_overflow)))
        tracker.expect(self.syncs)
        return self.link.clock.now()

    def command(self, torques: Any) -> float:
        """The tick's torques (a float for one joint, one per axis) and its SYNC."""
        return self.send_cycle(ENABLE_OPERATION, as_list(torques))

    def await_reply(self, until: float) -> float | None:
        """Until every TPDO of the SYNC is in (the clock time then) or ``until`` (None); the tick is then
        over for the frame sorter: what comes for its SYNC later is late."""
        got = self.link.receive_until(until, self.tracker.take)
        self.tracker.close()
        return got

    def fault(self) -> str | None:
        return self.tracker.fault()

    def disable(self) -> None:
        bringup.disable(self)

    def frames(self) -> dict[str, int]:
        return self.tracker.frames()
