"""What every CANopen node of the simulated device shares: NMT slave, heartbeat, SDO server, PDOs,
SYNC consumer and EMCY producer (CiA 301 7.2.8, 7.2.4, 7.2.2, 7.2.5, 7.2.7).

NMT (CiA 301 7.3.2): after power-on and after reset node / reset communication the node sends its
boot-up message and is PRE-OPERATIONAL; START, STOP and ENTER PRE-OPERATIONAL move it as figure 48
says, addressed to its id or to all (node 0). SDO is served in PRE-OPERATIONAL and OPERATIONAL (not
STOPPED); PDOs only in OPERATIONAL, where the engine is (re)configured on entry. The heartbeat
(0x700 + node) goes out every 0x1017 ms (0: off) with the NMT state.

SYNC (CiA 301 7.2.5): consumed at 0x080 in PRE-OPERATIONAL and OPERATIONAL. With 0x1019 = 0 a SYNC
has no data; otherwise one counter byte 1..0x1019. A SYNC of another length, or whose counter does
not follow the last accepted one, is counted and not applied (a second producer on the bus), unless
the last accepted SYNC is older than the watchdog time: a lost stream may restart anywhere.

EMCY (CiA 301 7.2.7): :meth:`emergency` sends the code, the error register 0x1001 and the
manufacturer bytes, and records the code in the error history 0x1003 (newest first);
:meth:`clear_errors` sends the "error reset / no error" EMCY (code 0x0000) once the errors are gone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from tdc_hil.wire.canopen import emcy, nmt
from tdc_hil.wire.canopen.cobid import Service, cob_id
from tdc_hil.wire.canopen.nmt import NmtCommand, NmtState
from tdc_hil.wire.canopen.od import ObjectDictionary

from .dictionary import LiveDictionary, expect_int
from .pdo_engine import Pdo, PdoEngine
from .sdo_server import SdoServer

Send = Callable[[int, bytes], object]


@dataclass
class SyncCounters:
    accepted: int = 0
    wrong_length: int = 0
    discontinuous: int = 0


class SlaveNode:
    """One CANopen node: its dictionary and the CiA 301 services above; the device drives it."""

    def __init__(self, node_id: int, description: ObjectDictionary, send: Send, clock: Callable[[], float],
                 sync_timeout: float) -> None:
        self.node_id = node_id
        self.send = send
        self.clock = clock
        self.sync_timeout = sync_timeout
        self.od = LiveDictionary(description, node_id)
        self.sdo = SdoServer(self.od)
        self.nmt_state = NmtState.BOOT_UP     # initialising until boot()
        self.pdo = PdoEngine(self.od, lambda: self.nmt_state)
        self.sync_counters = SyncCounters()
        self.emcy_sent: list[tuple[int, int]] = []   # (code, register), for tests and the summary
        self.active_errors: set[int] = set()
        self.next_heartbeat = float("inf")
        self.syncs_since_heartbeat = 0
        self.sdo_id = cob_id(Service.SDO_RX, node_id)
        self.last_sync: float | None = None
        self.sync_count: int | None = None
        self.od.on_write(0x1017, 0, lambda _: self._restart_heartbeat())
        self.od.on_write(0x1003, 0, lambda _: self._clear_history())

    # -- NMT --------------------------------------------------------------------------------------
    def boot(self) -> None:
        """Initialisation finished: boot-up message, PRE-OPERATIONAL, heartbeat from now on."""
        self.sdo.reset()
        self.pdo.stop()
        self.last_sync = None
        self.sync_count = None
        self.send(*nmt.encode_heartbeat(self.node_id, NmtState.BOOT_UP))
        self._enter(NmtState.PRE_OPERATIONAL)
        self._restart_heartbeat()

    def _restart_heartbeat(self) -> None:
        """A producer heartbeat time (0x1017) from now on, by the clock and (lockstep) by SYNCs alike:
        after boot-up, and when it is written (0: none)."""
        self.syncs_since_heartbeat = 0
        self._schedule_heartbeat(self.clock())

    def _schedule_heartbeat(self, now: float) -> None:
        ms = expect_int(self.od.get(0x1017))
        self.next_heartbeat = now + ms / 1000.0 if ms > 0 else float("inf")

    def _enter(self, state: NmtState) -> None:
        old, self.nmt_state = self.nmt_state, state
        if state is NmtState.OPERATIONAL and old is not NmtState.OPERATIONAL:
            self.pdo.configure()
        if old is NmtState.OPERATIONAL and state is not NmtState.OPERATIONAL:
            self.pdo.stop()
        if state is NmtState.STOPPED:
            self.sdo.reset()
        if old is not state:
            self.nmt_changed(old, state)

    def handle_nmt(self, command: NmtCommand) -> None:
        """An NMT command addressed to this node (or to all)."""
        if command is NmtCommand.START:
            self._enter(NmtState.OPERATIONAL)
        elif command is NmtCommand.STOP:
            self._enter(NmtState.STOPPED)
        elif command is NmtCommand.ENTER_PRE_OPERATIONAL:
            self._enter(NmtState.PRE_OPERATIONAL)
        elif command is NmtCommand.RESET_COMMUNICATION:
            self.od.reset(0x1000, 0x1FFF)
            self.reset_communication()
            self.boot()
        else:  # RESET_NODE
            self.od.reset(0x0000, 0xFFFF)
            self.active_errors.clear()
            self.reset_application()
            self.boot()

    # hooks for the node kinds
    def nmt_changed(self, old: NmtState, new: NmtState) -> None:
        """The NMT state changed (after the PDO engine followed it)."""

    def reset_communication(self) -> None:
        """NMT reset communication: 0x1000-0x1FFF are back at their defaults."""
        self.nmt_changed(self.nmt_state, NmtState.BOOT_UP)

    def reset_application(self) -> None:
        """NMT reset node: every entry is back at its default; restart the application."""
        self.nmt_changed(self.nmt_state, NmtState.BOOT_UP)

    # -- SDO --------------------------------------------------------------------------------------
    def handle_sdo(self, data: bytes) -> bool:
        """An SDO request; False when the node does not serve SDO now (STOPPED)."""
        if self.nmt_state not in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
            return False
        response = self.sdo.handle(data)
        if response is not None:
            self.send(cob_id(Service.SDO_TX, self.node_id), response)
        return True

    # -- PDOs -------------------------------------------------------------------------------------
    def rpdo(self, can_id: int) -> Pdo | None:
        """The RPDO of this node at ``can_id`` while it is OPERATIONAL."""
        if self.nmt_state is not NmtState.OPERATIONAL:
            return None
        return self.pdo.rpdo_by_id.get(can_id)

    # -- SYNC -------------------------------------------------------------------------------------
    def accept_sync(self, data: bytes, now: float) -> bool:
        """Whether a SYNC frame is this node's SYNC (see the module)."""
        if self.nmt_state not in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
            return False
        overflow = expect_int(self.od.get(0x1019))
        counters = self.sync_counters
        if len(data) != (1 if overflow else 0):
            counters.wrong_length += 1
            return False
        stale = self.last_sync is None or now - self.last_sync > self.sync_timeout
        if overflow:
            counter = data[0]
            if not 1 <= counter <= overflow:
                counters.discontinuous += 1
                return False
            expected = None if self.sync_count is None else self.sync_count % overflow + 1
            if expected is not None and counter != expected and not stale:
                counters.discontinuous += 1
                return False
            self.sync_count = counter
        counters.accepted += 1
        self.last_sync = now
        return True

    def send_sync_tpdos(self, sync_time: float) -> None:
        """The synchronous TPDOs of this SYNC (OPERATIONAL only; inside the synchronous window 0x1007)."""
        if self.nmt_state is not NmtState.OPERATIONAL:
            return
        now = self.clock()
        frames = self.pdo.after_sync(self.sync_count if expect_int(self.od.get(0x1019)) else None, now)
        window = expect_int(self.od.get(0x1007)) * 1e-6
        if window > 0.0 and now - sync_time > window:
            self.pdo.counters.late += len(frames)
            return
        for can_id, data in frames:
            self.send(can_id, data)
            self.pdo.counters.sent += 1

    def lockstep_heartbeat(self, now: float, period: float) -> None:
        """Lockstep: a heartbeat every 0x1017 ms of simulated time (that many SYNC periods), and the
        wall-clock timer pushed back, so that it speaks only while the SYNCs stop."""
        ms = expect_int(self.od.get(0x1017))
        if ms <= 0:
            return
        self.syncs_since_heartbeat += 1
        if self.syncs_since_heartbeat >= max(1, round(ms * 1e-3 / period)):
            self.syncs_since_heartbeat = 0
            self.send(*nmt.encode_heartbeat(self.node_id, self.nmt_state))
        self._schedule_heartbeat(now)

    # -- EMCY -------------------------------------------------------------------------------------
    def emergency(self, code: int, manufacturer: bytes = bytes(5)) -> None:
        """An error occurred: error register, history, the EMCY frame."""
        self.active_errors.add(code)
        register = self.error_register()
        self.od.set(0x1001, 0, register)
        self._record(code)
        self.send(*emcy.encode(self.node_id, code, register, manufacturer))
        self.emcy_sent.append((code, register))

    def clear_errors(self) -> None:
        """Every error is gone: error register 0 and the EMCY "error reset or no error"."""
        if not self.active_errors:
            return
        self.active_errors.clear()
        self.od.set(0x1001, 0, 0)
        self.send(*emcy.encode(self.node_id, int(emcy.EmcyCode.NO_ERROR), 0))
        self.emcy_sent.append((0, 0))

    def clear_error(self, code: int) -> None:
        """One error is gone; when it was the last, the EMCY "error reset"."""
        if code not in self.active_errors:
            return
        if len(self.active_errors) == 1:
            self.clear_errors()
            return
        self.active_errors.discard(code)
        self.od.set(0x1001, 0, self.error_register())

    def error_register(self) -> int:
        register = emcy.ErrorRegister.NONE
        for code in self.active_errors:
            register |= emcy.register_bits(code)
        return int(register)

    def _record(self, code: int) -> None:
        if self.od.description.object(0x1003) is None:
            return
        count = expect_int(self.od.get(0x1003, 0))
        history = [expect_int(self.od.get(0x1003, sub)) for sub in range(1, 9)]
        history = [code] + history[:7]
        for sub, value in enumerate(history, 1):
            self.od.set(0x1003, sub, value)
        self.od.set(0x1003, 0, min(8, count + 1))

    def _clear_history(self) -> None:
        for sub in range(1, 9):
            self.od.set(0x1003, sub, 0)

    # -- time -------------------------------------------------------------------------------------
    def poll(self, now: float) -> None:
        if now >= self.next_heartbeat:
            self.send(*nmt.encode_heartbeat(self.node_id, self.nmt_state))
            self._schedule_heartbeat(now)
        if self.nmt_state is NmtState.OPERATIONAL:
            for can_id, data in self.pdo.due_events(now):
                self.send(can_id, data)
                self.pdo.counters.sent += 1

    def next_event(self) -> float:
        t = self.next_heartbeat
        if self.nmt_state is NmtState.OPERATIONAL:
            t = min(t, self.pdo.next_event())
        return t
