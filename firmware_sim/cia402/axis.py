"""One axis of the drive as a CiA 402 node: power state machine, torque demand, statusword, faults.

The CiA 301 services are :class:`~firmware_sim.cia402.slave.SlaveNode`'s; this adds CiA 402-2:

* controlword 0x6040 drives the :class:`~firmware_sim.cia402.power.PowerStateMachine` when it is
  written (by SDO, an event-driven RPDO at once, a synchronous RPDO at the SYNC);
* modes of operation 0x6060 accepts 0 (no mode) and 10 (cyclic synchronous torque) and the display
  0x6061 follows it; other modes abort 0x06090030 (0x6502 says only CST is supported);
* the torque demand is 0x2000 (1e-5 Nm) or 0x6071 (per mille of 0x6076), one demand with two views;
  it is applied only in OPERATION ENABLED with mode 10 ("the drive follows the command value",
  statusword bit 12), limited to the max torque 0x6072 and the drive's torque limit (saturation sets
  statusword bit 11, internal limit active);
* a fault (:meth:`fault`) takes the state machine to FAULT and sends EMCY; the rising edge of
  controlword bit 7 (transition 15) clears it and sends the "error reset" EMCY;
* the watchdog: in OPERATION ENABLED, no SYNC (EMCY 0x8100) or, when an RPDO is valid, no RPDO
  (EMCY 0x8250) for the watchdog time 0x2003 (the master may write it; a lockstep drive waits at
  least 0.5 s) is a fault;
* NMT leaving OPERATIONAL in OPERATION ENABLED acts as 0x6007 says (default 2: disable voltage);
* 0x60C2 (the lockstep period) may not change in OPERATION ENABLED (0x08000022).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from tdc_hil.wire.canopen import emcy
from tdc_hil.wire.canopen.cia402 import STATE_BITS, OperationMode, State, StatusBit
from tdc_hil.wire.canopen.datatypes import Value
from tdc_hil.wire.canopen.emcy import EmcyCode
from tdc_hil.wire.canopen.nmt import NmtState
from tdc_hil.wire.canopen.od import RATED_TORQUE_MNM, TORQUE_HIRES_LSB, DriveParameters, drive_dictionary
from tdc_hil.wire.canopen.sdo import AbortCode, SdoAbort
from tdc_hil.wire.frames import FaultCode

from .dictionary import expect_int
from .power import Event, PowerStateMachine
from .slave import Send, SlaveNode

CST = int(OperationMode.CYCLIC_SYNCHRONOUS_TORQUE)
SUPPORTED_MODES = (int(OperationMode.NO_MODE), CST)
PERMILLE_NM = RATED_TORQUE_MNM / 1e6     # Nm per per-mille count of 0x6071/0x6077
INT16 = (-(1 << 15), (1 << 15) - 1)
INT32 = (-(1 << 31), (1 << 31) - 1)


def _clamp(value: float, bounds: tuple[int, int]) -> int:
    return max(bounds[0], min(bounds[1], int(round(value))))


class AxisNode(SlaveNode):
    """One drive axis on the bus; the device (:mod:`firmware_sim.cia402.device`) steps its plant."""

    def __init__(self, node_id: int, params: DriveParameters, send: Send, clock: Callable[[], float],
                 watchdog_floor: float = 0.0) -> None:
        watchdog = max(params.watchdog, watchdog_floor)
        super().__init__(node_id, drive_dictionary(params), send, clock, watchdog)
        self.params = params
        self.watchdog_floor = watchdog_floor
        self.watchdog = watchdog
        self.power = PowerStateMachine()
        self.power.fire(Event.INITIALISED)
        self.fault_code = FaultCode.NONE
        self.applied = 0.0               # Nm, the torque of the last step
        self.saturated = False
        self.saturations = 0
        self.enabled_at: float | None = None
        self.last_rpdo: float | None = None
        self.last_step_sync: float | None = None
        od = self.od
        od.on_write(0x6040, 0, self._controlword)
        od.on_write(0x6060, 0, lambda mode: od.set(0x6061, 0, mode))
        od.on_write(0x2000, 0, self._hires_demand)
        od.on_write(0x6071, 0, self._permille_demand)
        od.on_write(0x2003, 0, self._watchdog_time)
        od.add_validator(0x6060, 0, self._mode_supported)
        for sub in (1, 2):
            od.add_validator(0x60C2, sub, self._not_enabled)
        self.update_status()

    # -- writes -----------------------------------------------------------------------------------
    @staticmethod
    def _mode_supported(mode: Value) -> None:
        if mode not in SUPPORTED_MODES:
            raise SdoAbort(AbortCode.VALUE_RANGE_EXCEEDED, f"mode {mode} is not supported (0x6502: CST only)")

    def _watchdog_time(self, value: Value) -> None:
        """0x2003 written (the master's setting): the watchdog, never below the lockstep floor."""
        self.watchdog = max(expect_int(value) * 1e-6, self.watchdog_floor)
        self.sync_timeout = self.watchdog

    def _not_enabled(self, _: Value) -> None:
        if self.power.state is State.OPERATION_ENABLED:
            raise SdoAbort(AbortCode.CANNOT_STORE_DEVICE_STATE, "0x60C2 cannot change in OPERATION ENABLED")

    def _hires_demand(self, value: Value) -> None:
        self.od.set(0x6071, 0, _clamp(expect_int(value) * TORQUE_HIRES_LSB / PERMILLE_NM, INT16))

    def _permille_demand(self, value: Value) -> None:
        self.od.set(0x2000, 0, _clamp(expect_int(value) * PERMILLE_NM / TORQUE_HIRES_LSB, INT32))

    def _controlword(self, value: Value) -> None:
        before = self.power.state
        self.power.controlword(expect_int(value))
        self._state_changed(before)

    def _state_changed(self, before: State) -> None:
        state = self.power.state
        if state is State.OPERATION_ENABLED and before is not State.OPERATION_ENABLED:
            self.enabled_at = self.clock()
        if before is State.FAULT and state is not State.FAULT:
            self.fault_code = FaultCode.NONE
            self.od.set(0x603F, 0, 0)
            self.clear_errors()
        if state is not State.OPERATION_ENABLED:
            self.applied = 0.0
        self.update_status()

    # -- the drive's view -----------------------------------------------------------------------
    @property
    def follows_command(self) -> bool:
        """OPERATION ENABLED in cyclic synchronous torque: the target torque drives the motor."""
        return self.power.state is State.OPERATION_ENABLED and self.od.get(0x6061) == CST

    @property
    def torque_limit(self) -> float:
        return min(self.params.torque_limit, expect_int(self.od.get(0x6072)) * PERMILLE_NM)

    def torque_command(self) -> float:
        """The torque (Nm) the power stage applies in the coming step; saturation is flagged."""
        self.saturated = False
        if not self.follows_command:
            return 0.0
        torque = expect_int(self.od.get(0x2000)) * TORQUE_HIRES_LSB
        limit = self.torque_limit
        if torque > limit or torque < -limit:
            torque = math.copysign(limit, torque)
            self.saturated = True
            self.saturations += 1
        return torque

    def update_actuals(self, counts: int, velocity_counts: float, applied: float) -> None:
        """After a step: the position, velocity and torque the TPDOs report."""
        self.applied = applied
        od = self.od
        od.set(0x6064, 0, _clamp(counts, INT32))
        od.set(0x606C, 0, _clamp(velocity_counts, INT32))
        od.set(0x2001, 0, _clamp(applied / TORQUE_HIRES_LSB, INT32))
        permille = _clamp(applied / PERMILLE_NM, INT16)
        od.set(0x6077, 0, permille)
        od.set(0x6074, 0, permille)
        self.update_status()

    def update_status(self) -> None:
        word = STATE_BITS[self.power.state] | int(StatusBit.REMOTE)
        if self.saturated:
            word |= int(StatusBit.INTERNAL_LIMIT_ACTIVE)
        if self.follows_command:
            word |= int(StatusBit.DRIVE_FOLLOWS_COMMAND)
        self.od.set(0x6041, 0, word)

    # -- faults -----------------------------------------------------------------------------------
    def fault(self, code: FaultCode, emcy_code: int, detail: int = 0) -> None:
        """Torque off, FAULT (transitions 13, 14), EMCY with the tdc fault code and detail."""
        before = self.power.state
        self.power.fire(Event.FAULT)
        self.fault_code = code
        self.applied = 0.0
        self.saturated = False
        self.od.set(0x603F, 0, emcy_code)
        self.emergency(emcy_code, emcy.manufacturer_field(int(code), detail))
        self._state_changed(before)

    def rpdo_received(self, accepted: bool, now: float) -> None:
        """An RPDO of this node arrived: its watchdog, and EMCY 0x8210 for a burst of bad ones."""
        if accepted:
            self.last_rpdo = now
            self.clear_error(int(EmcyCode.PDO_LENGTH))
        elif int(EmcyCode.PDO_LENGTH) not in self.active_errors:
            self.emergency(int(EmcyCode.PDO_LENGTH),
                           emcy.manufacturer_field(int(FaultCode.BAD_COMMAND), 0))

    def watchdog_deadline(self) -> float:
        """When the watchdog fires if nothing arrives (inf: not armed)."""
        if self.power.state is not State.OPERATION_ENABLED or self.enabled_at is None:
            return float("inf")
        since = max(self.last_sync or self.enabled_at, self.enabled_at)
        deadline = since + self.watchdog
        if self.nmt_state is NmtState.OPERATIONAL and self.pdo.rpdos:
            deadline = min(deadline, max(self.last_rpdo or self.enabled_at, self.enabled_at) + self.watchdog)
        return deadline

    def watchdog_cause(self) -> int:
        """The EMCY code of an expired watchdog: SYNC missing, else RPDO missing."""
        since = max(self.last_sync or self.enabled_at or 0.0, self.enabled_at or 0.0)
        if self.clock() - since > self.watchdog:
            return int(EmcyCode.COMMUNICATION)
        return int(EmcyCode.RPDO_TIMEOUT)

    def disable_voltage(self) -> None:
        """The drive's own disable voltage (the process is going away): torque off, SWITCH ON DISABLED."""
        before = self.power.state
        self.power.fire(Event.DISABLE_VOLTAGE)
        self._state_changed(before)

    # -- NMT --------------------------------------------------------------------------------------
    def nmt_changed(self, old: NmtState, new: NmtState) -> None:
        if old is not NmtState.OPERATIONAL or new is NmtState.OPERATIONAL:
            return
        if self.power.state is not State.OPERATION_ENABLED:
            return
        option = expect_int(self.od.get(0x6007))
        before = self.power.state
        if option == 1:
            self.fault(FaultCode.WATCHDOG, int(EmcyCode.COMMUNICATION))
            return
        if option == 2:
            self.power.fire(Event.DISABLE_VOLTAGE)
        elif option == 3:
            self.power.fire(Event.QUICK_STOP)
        self._state_changed(before)

    def reset_application(self) -> None:
        super().reset_application()
        self.power.reset()
        self.power.fire(Event.INITIALISED)
        self.fault_code = FaultCode.NONE
        self.applied = 0.0
        self.saturated = False
        self.enabled_at = None
        self.last_rpdo = None
        self.update_status()
