"""CiA 402 (IEC 61800-7-201) device control: states, controlword commands, statusword patterns, modes.

These are tables a reader can check against the standard's (CiA 402-2 clause 8.1, tables 26-30,
figure 14 "state machine"); the power state machine itself is the drive's
(:mod:`firmware_sim.cia402.power`), and a master uses the same tables to command it.

Controlword 0x6040, bits 0-3 and 7 (x: any)::

    command            bit 7  3  2  1  0   transitions
    shutdown               0  x  1  1  0   2, 6, 8
    switch on              0  0  1  1  1   3          (the same bits as "disable operation": 5)
    enable operation       0  1  1  1  1   4, 16      (in READY TO SWITCH ON: switch on + enable: 3 then 4)
    disable voltage        0  x  x  0  x   7, 9, 10, 12
    quick stop             0  x  0  1  x   7, 10, 11
    fault reset           0->1 x  x  x  x  15 (on the rising edge of bit 7 only)

Statusword 0x6041 patterns (bits 0-3, 5, 6)::

    not ready to switch on    xxxx xxxx x0xx 0000
    switch on disabled        xxxx xxxx x1xx 0000
    ready to switch on        xxxx xxxx x01x 0001
    switched on               xxxx xxxx x01x 0011
    operation enabled         xxxx xxxx x01x 0111
    quick stop active         xxxx xxxx x00x 0111
    fault reaction active     xxxx xxxx x0xx 1111
    fault                     xxxx xxxx x0xx 1000
"""

from __future__ import annotations

import enum
from typing import NamedTuple


class State(enum.Enum):
    """The power states of CiA 402 figure 14."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


class Command(enum.Enum):
    """Device control commands the controlword's bits 0-3 and 7 encode."""

    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"                 # also "disable operation" (the same bits)
    ENABLE_OPERATION = "enable operation"   # also "switch on + enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"


class Pattern(NamedTuple):
    mask: int
    value: int


# Controlword: command -> (mask, value), bit 7 (fault reset) must be 0 for every one of them
COMMANDS: dict[Command, Pattern] = {
    Command.SHUTDOWN: Pattern(0x0087, 0x0006),
    Command.SWITCH_ON: Pattern(0x008F, 0x0007),
    Command.ENABLE_OPERATION: Pattern(0x008F, 0x000F),
    Command.DISABLE_VOLTAGE: Pattern(0x0082, 0x0000),
    Command.QUICK_STOP: Pattern(0x0086, 0x0002),
}

# The controlword a master writes for each command (the x bits 0)
CONTROLWORD: dict[Command, int] = {
    Command.SHUTDOWN: 0x0006,
    Command.SWITCH_ON: 0x0007,
    Command.ENABLE_OPERATION: 0x000F,
    Command.DISABLE_VOLTAGE: 0x0000,
    Command.QUICK_STOP: 0x0002,
}
FAULT_RESET_BIT = 0x0080
HALT_BIT = 0x0100

# Statusword: state -> (mask, value)
STATUSWORD: dict[State, Pattern] = {
    State.NOT_READY_TO_SWITCH_ON: Pattern(0x004F, 0x0000),
    State.SWITCH_ON_DISABLED: Pattern(0x004F, 0x0040),
    State.READY_TO_SWITCH_ON: Pattern(0x006F, 0x0021),
    State.SWITCHED_ON: Pattern(0x006F, 0x0023),
    State.OPERATION_ENABLED: Pattern(0x006F, 0x0027),
    State.QUICK_STOP_ACTIVE: Pattern(0x006F, 0x0007),
    State.FAULT_REACTION_ACTIVE: Pattern(0x004F, 0x000F),
    State.FAULT: Pattern(0x004F, 0x0008),
}


class StatusBit(enum.IntFlag):
    """Statusword 0x6041 bits (CiA 402-2 table 30; bits 12-13 as in the cyclic synchronous modes)."""

    READY_TO_SWITCH_ON = 0x0001
    SWITCHED_ON = 0x0002
    OPERATION_ENABLED = 0x0004
    FAULT = 0x0008
    VOLTAGE_ENABLED = 0x0010
    QUICK_STOP = 0x0020          # 0: a quick stop is active
    SWITCH_ON_DISABLED = 0x0040
    WARNING = 0x0080
    REMOTE = 0x0200              # the controlword is processed
    INTERNAL_LIMIT_ACTIVE = 0x0800   # here: the target torque was saturated to the max torque
    DRIVE_FOLLOWS_COMMAND = 0x1000   # CST: target torque is used as the input of the torque loop


class OperationMode(enum.IntEnum):
    """Modes of operation 0x6060/0x6061 (CiA 402-2 table 35)."""

    NO_MODE = 0
    PROFILE_POSITION = 1
    VELOCITY = 2
    PROFILE_VELOCITY = 3
    PROFILE_TORQUE = 4
    HOMING = 6
    INTERPOLATED_POSITION = 7
    CYCLIC_SYNCHRONOUS_POSITION = 8
    CYCLIC_SYNCHRONOUS_VELOCITY = 9
    CYCLIC_SYNCHRONOUS_TORQUE = 10


# 0x6502 supported drive modes: bit per mode (CiA 402-2 6.3.4)
SUPPORTED_MODE_BIT: dict[OperationMode, int] = {
    OperationMode.PROFILE_POSITION: 1 << 0,
    OperationMode.VELOCITY: 1 << 1,
    OperationMode.PROFILE_VELOCITY: 1 << 2,
    OperationMode.PROFILE_TORQUE: 1 << 3,
    OperationMode.HOMING: 1 << 5,
    OperationMode.INTERPOLATED_POSITION: 1 << 6,
    OperationMode.CYCLIC_SYNCHRONOUS_POSITION: 1 << 7,
    OperationMode.CYCLIC_SYNCHRONOUS_VELOCITY: 1 << 8,
    OperationMode.CYCLIC_SYNCHRONOUS_TORQUE: 1 << 9,
}


def decode_command(controlword: int) -> Command | None:
    """The command bits 0-3 and 7 of ``controlword`` encode (None with bit 7 set: the fault reset bit
    is not a command by its level, only by its rising edge)."""
    for command, (mask, value) in COMMANDS.items():
        if controlword & mask == value:
            return command
    return None


def state_of(statusword: int) -> State | None:
    """The state a statusword shows, by the patterns above (None: no pattern matches)."""
    for state, (mask, value) in STATUSWORD.items():
        if statusword & mask == value:
            return state
    return None


# The statusword bits each state shows (pattern value plus the quick stop / voltage bits that the
# patterns leave free: quick stop bit 5 = 1 except in QUICK STOP ACTIVE; voltage enabled bit 4 = 1
# where the power stage is on)
STATE_BITS: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040 | 0x0020,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0023 | 0x0010,
    State.OPERATION_ENABLED: 0x0027 | 0x0010,
    State.QUICK_STOP_ACTIVE: 0x0007 | 0x0010,
    State.FAULT_REACTION_ACTIVE: 0x000F | 0x0010 | 0x0020,
    State.FAULT: 0x0008 | 0x0020,
}
