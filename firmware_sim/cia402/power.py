"""The CiA 402 power state machine (CiA 402-2 8.1.3, figure 14) as an Event enum and a transition table.

Events are the controlword's commands (:class:`~tdc_hil.wire.canopen.cia402.Command`), the fault reset
edge, and the drive's own: initialisation done, fault, and the ends of the fault reaction and of the
quick stop. The table below is the standard's, transition by transition (number in the comment)::

    0  START                  -> NOT READY TO SWITCH ON   (power on; the node's constructor)
    1  NOT READY              -> SWITCH ON DISABLED       initialised
    2  SWITCH ON DISABLED     -> READY TO SWITCH ON       shutdown
    3  READY TO SWITCH ON     -> SWITCHED ON              switch on (or switch on + enable operation)
    4  SWITCHED ON            -> OPERATION ENABLED        enable operation
    5  OPERATION ENABLED      -> SWITCHED ON              disable operation (the switch-on bits)
    6  SWITCHED ON            -> READY TO SWITCH ON       shutdown
    7  READY TO SWITCH ON     -> SWITCH ON DISABLED       disable voltage, quick stop
    8  OPERATION ENABLED      -> READY TO SWITCH ON       shutdown
    9  OPERATION ENABLED      -> SWITCH ON DISABLED       disable voltage
    10 SWITCHED ON            -> SWITCH ON DISABLED       disable voltage, quick stop
    11 OPERATION ENABLED      -> QUICK STOP ACTIVE        quick stop
    12 QUICK STOP ACTIVE      -> SWITCH ON DISABLED       disable voltage, or the quick stop completed
    13 any                    -> FAULT REACTION ACTIVE    fault
    14 FAULT REACTION ACTIVE  -> FAULT                    the fault reaction completed
    15 FAULT                  -> SWITCH ON DISABLED       fault reset (rising edge of controlword bit 7)
    16 QUICK STOP ACTIVE      -> OPERATION ENABLED        enable operation (quick stop option codes 5-8)

"Switch on + enable operation" (0x000F) in READY TO SWITCH ON is transitions 3 and 4: after a command
fires, the same controlword is evaluated again until nothing more fires.

Choices of this drive. Quick stop option code 0x605A = 0 ("disable drive function"): the torque goes
off and the brake holds at once, so the quick stop is complete in the same step and transition 12
follows 11 immediately (transition 16 stays in the table, unreachable with option code 0). The fault
reaction (0x605E would be 0 too) is the same torque off and brake, so transition 14 follows 13 at once
and the statusword shows FAULT. The power stage drives torque only in OPERATION ENABLED.
"""

from __future__ import annotations

import enum

from tdc_hil.wire.canopen.cia402 import FAULT_RESET_BIT, Command, State, decode_command


class Event(enum.Enum):
    INITIALISED = "initialised"
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"                 # also disable operation
    ENABLE_OPERATION = "enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    FAULT = "fault"
    FAULT_REACTION_DONE = "fault reaction done"
    QUICK_STOP_DONE = "quick stop done"
    FAULT_RESET = "fault reset"


COMMAND_EVENTS: dict[Command, Event] = {
    Command.SHUTDOWN: Event.SHUTDOWN,
    Command.SWITCH_ON: Event.SWITCH_ON,
    Command.ENABLE_OPERATION: Event.ENABLE_OPERATION,
    Command.DISABLE_VOLTAGE: Event.DISABLE_VOLTAGE,
    Command.QUICK_STOP: Event.QUICK_STOP,
}

S = State
TRANSITIONS: dict[tuple[State, Event], tuple[State, int]] = {
    (S.NOT_READY_TO_SWITCH_ON, Event.INITIALISED): (S.SWITCH_ON_DISABLED, 1),
    (S.SWITCH_ON_DISABLED, Event.SHUTDOWN): (S.READY_TO_SWITCH_ON, 2),
    (S.READY_TO_SWITCH_ON, Event.SWITCH_ON): (S.SWITCHED_ON, 3),
    (S.READY_TO_SWITCH_ON, Event.ENABLE_OPERATION): (S.SWITCHED_ON, 3),
    (S.SWITCHED_ON, Event.ENABLE_OPERATION): (S.OPERATION_ENABLED, 4),
    (S.OPERATION_ENABLED, Event.SWITCH_ON): (S.SWITCHED_ON, 5),
    (S.SWITCHED_ON, Event.SHUTDOWN): (S.READY_TO_SWITCH_ON, 6),
    (S.READY_TO_SWITCH_ON, Event.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 7),
    (S.READY_TO_SWITCH_ON, Event.QUICK_STOP): (S.SWITCH_ON_DISABLED, 7),
    (S.OPERATION_ENABLED, Event.SHUTDOWN): (S.READY_TO_SWITCH_ON, 8),
    (S.OPERATION_ENABLED, Event.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 9),
    (S.SWITCHED_ON, Event.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 10),
    (S.SWITCHED_ON, Event.QUICK_STOP): (S.SWITCH_ON_DISABLED, 10),
    (S.OPERATION_ENABLED, Event.QUICK_STOP): (S.QUICK_STOP_ACTIVE, 11),
    (S.QUICK_STOP_ACTIVE, Event.DISABLE_VOLTAGE): (S.SWITCH_ON_DISABLED, 12),
    (S.QUICK_STOP_ACTIVE, Event.QUICK_STOP_DONE): (S.SWITCH_ON_DISABLED, 12),
    (S.FAULT_REACTION_ACTIVE, Event.FAULT_REACTION_DONE): (S.FAULT, 14),
    (S.FAULT, Event.FAULT_RESET): (S.SWITCH_ON_DISABLED, 15),
    (S.QUICK_STOP_ACTIVE, Event.ENABLE_OPERATION): (S.OPERATION_ENABLED, 16),
}
# transition 13: a fault from every state but the fault states themselves
for _state in State:
    if _state not in (S.FAULT_REACTION_ACTIVE, S.FAULT):
        TRANSITIONS[(_state, Event.FAULT)] = (S.FAULT_REACTION_ACTIVE, 13)


class PowerStateMachine:
    """The state, the controlword's last fault-reset bit, and :meth:`fire`; nothing else."""

    def __init__(self) -> None:
        self.state = State.NOT_READY_TO_SWITCH_ON
        self._reset_bit = False
        self.transitions: list[int] = []   # the numbers of the transitions taken, for tests and logs

    def fire(self, event: Event) -> bool:
        """Take the transition of ``event`` from the present state, if the table has one. The drive's
        own follow-ups (fault reaction and quick stop complete at once, see the module) are taken too."""
        step = TRANSITIONS.get((self.state, event))
        if step is None:
            return False
        self.state, number = step
        self.transitions.append(number)
        if self.state is S.FAULT_REACTION_ACTIVE:
            self.fire(Event.FAULT_REACTION_DONE)
        elif self.state is S.QUICK_STOP_ACTIVE and event is Event.QUICK_STOP:
            self.fire(Event.QUICK_STOP_DONE)
        return True

    def controlword(self, value: int) -> None:
        """A controlword was written: the fault reset on the rising edge of bit 7, then the command of
        bits 0-3 until nothing more fires (3 then 4 for switch on + enable operation)."""
        reset = bool(value & FAULT_RESET_BIT)
        rising = reset and not self._reset_bit
        self._reset_bit = reset
        if rising:
            self.fire(Event.FAULT_RESET)
            return
        command = decode_command(value)
        if command is None:
            return
        event = COMMAND_EVENTS[command]
        for _ in range(4):
            if not self.fire(event):
                break

    def reset(self) -> None:
        """Power on again (NMT reset node): NOT READY TO SWITCH ON."""
        self.state = State.NOT_READY_TO_SWITCH_ON
        self._reset_bit = False
