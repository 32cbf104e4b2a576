"""Frame sorting for the ``cia402`` profile: TPDOs matched to the SYNC they answer, the drives' state
from their TPDOs, EMCYs and heartbeats, everything else counted.

A TPDO carries no counter, so TPDOs are matched to SYNCs by when and in which order they come:

1. a frame received before SYNC n was sent does not answer SYNC n (the profile reads the bus empty
   just before each SYNC);
2. a node sends the TPDOs of one SYNC in a fixed order (TPDO1, TPDO2) and the sets of successive
   SYNCs one after the other: a TPDO later in that order than the node's previous one continues the
   previous one's set; any other begins the node's next set;
3. a node answers every SYNC: its next set answers the SYNC after the one its previous set answered
   (never one not yet sent). So a set that comes late, even many periods late after a stall, is
   known for what it is and not applied: the tick's measurement is held and marked stale, as for a
   lost one. Taking the newest set for the newest SYNC instead would hand the law a position one
   period old as if it were new. The price: a node that really skips a SYNC (a frame lost on the
   way) stays one set behind, every tick misses its set, and the run fails safe after
   ``runtime.max_missed_replies`` SYNCs, as for a drive that stopped answering. On CAN a frame
   is not lost silently, and in lockstep a node answers every SYNC it gets before the next is sent.

A TPDO of an older SYNC than the one in flight is late (``late_replies``, once per SYNC) and not
applied; a second copy for the same SYNC is a duplicate. The tick is complete when every TPDO of
every node is in for its SYNC: a tick that went on with only some would leave the rest to be taken
for the next SYNC's. What completes it: each axis's TPDO1 (statusword, position actual) and TPDO2
(velocity actual, torque actual), the F/T sensor's TPDO1 (forces) and TPDO2 (moments).

Faults the tracker notices (:meth:`Cia402Tracker.fault`, once the run has started): an EMCY with an
error code from one of the nodes (except 0x8210/0x8220, a PDO of the wrong length that the drive did
not apply: counted, the drive runs on), a statusword that is not OPERATION ENABLED (its fault bit
first), a heartbeat that says the node left OPERATIONAL, no heartbeat within the consumer timeout,
and a SYNC's TPDOs missing ``max_missed`` SYNCs in a row. Malformed PDOs (a length other than the
mapping's), SYNCs from a second producer (every SYNC the controller hears is another's: it does not
hear its own), frames of other nodes and ids outside the connection set are counted, never applied.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from tdc_hil.errors import CodecError
from tdc_hil.loop.cia402.objects import Obj, TorqueObjects
from tdc_hil.loop.clock import Clock
from tdc_hil.loop.profile import Reply
from tdc_hil.wire.canopen import emcy, nmt
from tdc_hil.wire.canopen.cia402 import StatusBit, state_of
from tdc_hil.wire.canopen.cobid import NMT_ID, SYNC_ID, Service, classify, cob_id, rpdo_id, tpdo_id
from tdc_hil.wire.canopen.emcy import EmcyCode
from tdc_hil.wire.canopen.nmt import NmtState
from tdc_hil.wire.canopen.od import FORCE_LSB, MOMENT_LSB
from tdc_hil.wire.canopen.pdo import PdoLayout
from tdc_hil.wire.frames import FaultCode

COUNTER_KEYS = ("replies", "late_replies", "duplicate_replies", "incomplete_replies", "saturated_replies", "tpdos",
                "bad_pdos", "bad_frames", "foreign_frames", "foreign_syncs", "foreign_commands", "foreign_nmt",
                "unknown_frames", "heartbeats", "emcy_frames", "pdo_length_emcys", "sdo_frames")
OPERATION_ENABLED_MASK, OPERATION_ENABLED = 0x006F, 0x0027
FLAG_BITS = 0xE0000000
WARNINGS = frozenset({int(EmcyCode.PDO_LENGTH), int(EmcyCode.PDO_LENGTH_EXCEEDED)})
"""EMCY codes the master counts and does not fail on: the drive refused a PDO of the wrong length
(a rogue frame, or a master's bug that the drive's RPDO watchdog then catches) and runs on."""

Apply = Callable[[tuple[int, ...]], None]


@dataclass(eq=False)
class NodeTpdos:
    """One node's synchronous TPDOs, in the order it sends them, and where its last one belonged."""

    node: int
    ids: tuple[int, ...]
    names: tuple[str, ...]
    full: int
    got: int = 0                  # bit i: TPDO i is in for the SYNC in flight
    last_index: int = -1
    last_set: int = -1            # the SYNC its last TPDO was matched to


@dataclass
class Heard:
    """When a node's heartbeat was last heard (clock time and the SYNC in flight then) and its state."""

    at: float = 0.0
    sync: int = 0
    state: NmtState | None = None
    seen: bool = False


@dataclass
class AxisState:
    statusword: int | None = None
    velocity: float = 0.0         # rad/s, velocity actual
    torque: float = 0.0           # Nm, torque actual
    emcy: emcy.Emcy | None = None


@dataclass
class SensorState:
    moment: tuple[float, float, float] | None = None
    emcy: emcy.Emcy | None = None


@dataclass
class Layout:
    """What the TPDOs carry and how they scale, known once the drives are configured."""

    torque: TorqueObjects
    rad_per_count: list[float]
    mapped: dict[int, tuple[Obj, ...]] = field(default_factory=dict)    # COB-ID -> mapped objects


class Cia402Tracker:
    """The controller's view of its axes (``axes``, one node each) and the F/T sensor node."""

    def __init__(self, axes: list[int], sensor: int | None, clock: Clock, lockstep: bool, period: float,
                 heartbeat_timeout: float, max_missed: int) -> None:
        self.axes = axes
        self.sensor = sensor
        self.nodes = [*axes, *([sensor] if sensor is not None else [])]
        self.clock = clock
        self.lockstep = lockstep
        self.period = period
        self.heartbeat_timeout = heartbeat_timeout
        self.max_missed = max_missed
        self.counters: Counter[str] = Counter()
        self.reply = Reply()
        self.axis = [AxisState() for _ in axes]
        self.ft = SensorState()
        self.heard = {n: Heard() for n in self.nodes}
        self.sync = 0                 # the SYNC in flight (its number since bring-up)
        self.closed = True
        self.running = False          # faults count from the first tick on
        self.problem: str | None = None
        self.incomplete_in_row = 0
        self.missing: list[str] = []  # the TPDOs the last incomplete SYNC lacked
        self._late_sync = -1
        self._positions = [0.0] * len(axes)
        self._positions_missing = len(axes)
        self._missing = 0
        self._sets: list[NodeTpdos] = []
        self._routes: dict[int, tuple[NodeTpdos, int, PdoLayout, Apply]] = {}
        self._others: dict[int, Callable[[int, bytes], None]] = {}
        for node in axes:
            self._others[cob_id(Service.EMCY, node)] = self._emcy
            self._others[cob_id(Service.HEARTBEAT, node)] = self._heartbeat
            self._others[cob_id(Service.SDO_TX, node)] = self._sdo
            for number in (1, 2, 3, 4):
                self._others[rpdo_id(number, node)] = self._foreign_command
        if sensor is not None:
            self._others[cob_id(Service.EMCY, sensor)] = self._emcy
            self._others[cob_id(Service.HEARTBEAT, sensor)] = self._heartbeat
            self._others[cob_id(Service.SDO_TX, sensor)] = self._sdo
        self.layout: Layout | None = None

    # -- the TPDOs, once the drives are configured -----------------------------------------------
    def configure(self, layout: Layout) -> None:
        """Route the TPDOs the drives were configured to send (:mod:`.objects`)."""
        self.layout = layout
        self._sets = []
        self._routes = {}
        applies: dict[int, Apply] = {}
        for i, node in enumerate(self.axes):
            applies[tpdo_id(1, node)] = self._status_position(i)
            applies[tpdo_id(2, node)] = self._velocity_torque(i)
        if self.sensor is not None:
            applies[tpdo_id(1, self.sensor)] = self._forces
            applies[tpdo_id(2, self.sensor)] = self._moments
        for node in self.nodes:
            ids = (tpdo_id(1, node), tpdo_id(2, node))
            tpdos = NodeTpdos(node, ids, ("TPDO1", "TPDO2"), (1 << len(ids)) - 1)
            self._sets.append(tpdos)
            for index, can_id in enumerate(ids):
                mapped = layout.mapped[can_id]
                layout_ = PdoLayout([(o.index, o.subindex, o.data_type) for o in mapped])
                self._routes[can_id] = (tpdos, index, layout_, applies[can_id])
                self._others.pop(can_id, None)

    def _status_position(self, axis: int) -> Apply:
        state = self.axis[axis]
        assert self.layout is not None
        rad = self.layout.rad_per_count[axis]

        def apply(values: tuple[int, ...]) -> None:
            word, counts = values
            state.statusword = word
            if word & OPERATION_ENABLED_MASK != OPERATION_ENABLED and self.running and self.problem is None:
                self.problem = self._state_problem(self.axes[axis], word)
            if word & StatusBit.INTERNAL_LIMIT_ACTIVE:
                self.counters["saturated_replies"] += 1
            self._positions[axis] = counts * rad
            self._positions_missing -= 1
            if self._positions_missing == 0:
                self.reply.positions = list(self._positions)
        return apply

    def _velocity_torque(self, axis: int) -> Apply:
        state = self.axis[axis]
        assert self.layout is not None
        rad, lsb = self.layout.rad_per_count[axis], self.layout.torque.lsb

        def apply(values: tuple[int, ...]) -> None:
            state.velocity = values[0] * rad
            state.torque = values[1] * lsb
        return apply

    def _forces(self, values: tuple[int, ...]) -> None:
        fx, fy, fz = values
        self.reply.force = (fx * FORCE_LSB, fy * FORCE_LSB, fz * FORCE_LSB)

    def _moments(self, values: tuple[int, ...]) -> None:
        mx, my, mz = values
        self.ft.moment = (mx * MOMENT_LSB, my * MOMENT_LSB, mz * MOMENT_LSB)

    # -- one SYNC ----------------------------------------------------------------------------------
    def close(self) -> None:
        """The tick of the SYNC in flight is over: what comes for it from now on is late."""
        if self.closed:
            return
        self.closed = True
        if self._missing == 0:
            self.incomplete_in_row = 0
            return
        self.counters["incomplete_replies"] += 1
        self.incomplete_in_row += 1
        self.missing = [f"node {s.node} {name} (0x{can_id:03X})" for s in self._sets
                        for i, (name, can_id) in enumerate(zip(s.names, s.ids)) if not s.got >> i & 1]

    def expect(self, sync: int) -> None:
        """SYNC number ``sync`` went out: its TPDOs are the awaited ones from now on."""
        self.sync = sync
        self.closed = False
        self.reply = Reply()
        self._positions_missing = len(self.axes)
        total = 0
        for s in self._sets:
            s.got = 0
            total += len(s.ids)
        self._missing = total

    def take(self, fid: int, data: bytes) -> bool:
        """Sort one received frame; True once the SYNC in flight has every TPDO it awaits."""
        route = self._routes.get(fid)
        if route is not None:
            return self._tpdo(route, data)
        other = self._others.get(fid)
        if other is not None:
            other(fid, data)
        elif fid == SYNC_ID:
            self.counters["foreign_syncs"] += 1
        elif fid == NMT_ID:
            self.counters["foreign_nmt"] += 1
        elif fid & FLAG_BITS or fid > 0x7FF or classify(fid) is None:
            self.counters["unknown_frames"] += 1
        else:
            self.counters["foreign_frames"] += 1
        return False

    def _tpdo(self, route: tuple[NodeTpdos, int, PdoLayout, Apply], data: bytes) -> bool:
        tpdos, index, pdo, apply = route
        if len(data) != pdo.length:
            self.counters["bad_pdos"] += 1
            return False
        self.counters["tpdos"] += 1
        if tpdos.last_set < 0:
            belongs = self.sync
        elif index > tpdos.last_index:
            belongs = tpdos.last_set
        else:
            belongs = min(tpdos.last_set + 1, self.sync)
        tpdos.last_index, tpdos.last_set = index, belongs
        bit = 1 << index
        if belongs == self.sync and tpdos.got & bit:
            self.counters["duplicate_replies"] += 1
            return False
        if belongs != self.sync or self.closed:
            if belongs != self._late_sync:
                self._late_sync = belongs
                self.counters["late_replies"] += 1
            return False
        tpdos.got |= bit
        apply(pdo.unpack_values(data))  # type: ignore[arg-type]
        self._missing -= 1
        if self._missing == 0:
            self.counters["replies"] += 1
            return True
        return False

    # -- the rest ----------------------------------------------------------------------------------
    def _emcy(self, fid: int, data: bytes) -> None:
        node = fid - int(Service.SYNC)
        try:
            message = emcy.decode(node, data)
        except CodecError:
            self.counters["bad_frames"] += 1
            return
        self.counters["emcy_frames"] += 1
        if node == self.sensor:
            self.ft.emcy = message
        else:
            self.axis[self.axes.index(node)].emcy = message
        if message.code == EmcyCode.NO_ERROR:
            return
        if message.code in WARNINGS:
            self.counters["pdo_length_emcys"] += 1
            return
        if self.running and self.problem is None:
            self.problem = emcy_line(message)

    def _heartbeat(self, fid: int, data: bytes) -> None:
        node = fid - int(Service.HEARTBEAT)
        try:
            state = nmt.decode_heartbeat(data)
        except CodecError:
            self.counters["bad_frames"] += 1
            return
        self.counters["heartbeats"] += 1
        heard = self.heard[node]
        heard.at, heard.sync, heard.state, heard.seen = self.clock.now(), self.sync, state, True
        if state is not NmtState.OPERATIONAL and self.running and self.problem is None:
            said = "a boot-up message (it restarted)" if state is NmtState.BOOT_UP else f"{state.name}"
            self.problem = f"drive node {node} left OPERATIONAL: its heartbeat says {said}"

    def _sdo(self, fid: int, data: bytes) -> None:
        self.counters["sdo_frames"] += 1      # an answer nobody waits for (a late one, another client's)

    def _foreign_command(self, fid: int, data: bytes) -> None:
        self.counters["foreign_commands"] += 1    # another master's RPDO to our drive

    # -- faults ----------------------------------------------------------------------------------
    def start(self) -> None:
        """The run begins: from now on faults count, and every heartbeat's age from now."""
        now = self.clock.now()
        for heard in self.heard.values():
            heard.at, heard.sync = now, self.sync
        self.running = True
        self.problem = None

    def _state_problem(self, node: int, word: int) -> str:
        state = state_of(word)
        name = state.value if state is not None else "no state"
        if word & StatusBit.FAULT:
            return f"drive node {node} faulted: statusword 0x{word:04X} ({name})"
        return f"drive node {node} left OPERATION ENABLED: statusword 0x{word:04X} ({name})"

    def fault(self) -> str | None:
        """Why the drives stopped running the experiment after this tick (one line), or None."""
        if self.problem is not None:
            return self.problem
        timeout = self.heartbeat_timeout
        if self.lockstep:
            limit = timeout / self.period
            for node, heard in self.heard.items():
                if self.sync - heard.sync > limit:
                    return self._lost(node, (self.sync - heard.sync) * self.period, "of simulated time")
        else:
            now = self.clock.now()
            for node, heard in self.heard.items():
                if now - heard.at > timeout:
                    return self._lost(node, now - heard.at, "")
        if self.incomplete_in_row >= self.max_missed:
            return (f"drive node {self.axes[0]} lost: {', '.join(self.missing)} missing (late or not sent) "
                    f"{self.incomplete_in_row} SYNCs in a row (at SYNC {self.sync})")
        return None

    def _lost(self, node: int, silent: float, basis: str) -> str:
        return (f"drive node {node} lost: no heartbeat for {silent:.3f} s{' ' + basis if basis else ''} "
                f"(consumer timeout {self.heartbeat_timeout:g} s, at SYNC {self.sync})")

    def frames(self) -> dict[str, int]:
        return {k: int(self.counters[k]) for k in COUNTER_KEYS}

    def statuswords(self) -> Sequence[int | None]:
        return [a.statusword for a in self.axis]


def emcy_line(message: emcy.Emcy) -> str:
    """One line for an EMCY: code and meaning, error register, and (a tdc-hil drive's manufacturer
    bytes) the fault in the words of the tdc profile."""
    text = (f"drive node {message.node} EMCY 0x{message.code:04X} ({emcy.describe(message.code)}), "
            f"error register 0x{message.register:02X}")
    fault, detail = emcy.parse_manufacturer_field(message.manufacturer)
    try:
        name = FaultCode(fault).name if fault else ""
    except ValueError:
        name = ""
    if name:
        extra = (f" (position {detail / 1000:.3f} rad)" if fault == FaultCode.POSITION_LIMIT
                 else f" (velocity {detail / 100:.2f} rad/s)" if fault == FaultCode.OVERSPEED else "")
        text += f": {name}{extra}"
    return text
