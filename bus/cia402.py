"""CiA 402 drive profile (IEC 61800-7-201): power states, controlword commands, both sides' transition
tables with the standard's transition numbers, quick-stop option codes, modes.

Both sides use these definitions: the emulated drive (``plant_emulator.drive``) takes its transitions
from ``DRIVE_TRANSITIONS``, the firmware walks the power state machine with ``MASTER_PATH``.
Written as the standard reads (CiA 402-2 Figure "State machine", Table "Device control commands").

    Start ─0─▶ NOT READY TO SWITCH ON ─1─▶ SWITCH ON DISABLED ◀──────────────────┐ 7, 9, 10, 12
                                             │ 2 ▲ 7                             │
                                             ▼   │                               │
                                      READY TO SWITCH ON ◀─ 8 ─┐                 │
                                             │ 3 ▲ 6           │                 │
                                             ▼   │             │                 │
                                        SWITCHED ON ◀─ 5 ─ OPERATION ENABLED ─11─▶ QUICK STOP ACTIVE
                                             └──────── 4 ────────▶ ▲ ──────── 16 ───────┘
    any state ─13─▶ FAULT REACTION ACTIVE ─14─▶ FAULT ─15 (fault reset, rising edge of bit 7)─▶ SWITCH ON DISABLED
"""

from __future__ import annotations

from enum import Enum, IntEnum

MODE_CYCLIC_SYNC_TORQUE = 10  # 0x6060 / 0x6061

# Statusword 0x6041 bits
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # 0 = quick stop active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11  # set while the target torque is saturated at 0x6072

# Controlword 0x6040 bits
CW_SWITCH_ON = 1 << 0
CW_ENABLE_VOLTAGE = 1 << 1
CW_QUICK_STOP = 1 << 2  # 0 = quick stop
CW_ENABLE_OPERATION = 1 << 3
CW_FAULT_RESET = 1 << 7  # acts on the rising edge


class Command(IntEnum):
    """The device-control commands; each value is the controlword a master sends for it.

    Two pairs share a bit pattern and are told apart by the state they are given in: "switch on"
    and "disable operation" (0b0111), "switch on + enable operation" and "enable operation" (0b1111).
    """

    SHUTDOWN = 0x0006                   # 0bxxxx x110: transitions 2, 6, 8
    SWITCH_ON = 0x0007                  # 0bxxxx 0111: transition 3
    DISABLE_OPERATION = 0x0007          # 0bxxxx 0111: transition 5 (alias of SWITCH_ON)
    ENABLE_OPERATION = 0x000F           # 0bxxxx 1111: transitions 4, 16
    SWITCH_ON_ENABLE_OPERATION = 0x000F  # 0bxxxx 1111: transitions 3 + 4 (alias of ENABLE_OPERATION)
    DISABLE_VOLTAGE = 0x0000            # 0bxxxx xx0x: transitions 7, 9, 10, 12
    QUICK_STOP = 0x0002                 # 0bxxxx x01x: transitions 7, 10, 11
    FAULT_RESET = 0x0080                # 0b0xxx xxxx → 0b1xxx xxxx: transition 15


# Controlword commands as plain integers (what goes into an RPDO)
CMD_SHUTDOWN = int(Command.SHUTDOWN)
CMD_SWITCH_ON = int(Command.SWITCH_ON)
CMD_DISABLE_VOLTAGE = int(Command.DISABLE_VOLTAGE)
CMD_QUICK_STOP = int(Command.QUICK_STOP)
CMD_DISABLE_OPERATION = int(Command.DISABLE_OPERATION)
CMD_ENABLE_OPERATION = int(Command.ENABLE_OPERATION)
CMD_FAULT_RESET = int(Command.FAULT_RESET)


class State(Enum):
    """The power states of the CiA 402 state machine."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


# (mask, value, state), checked in order: the standard's statusword decoding table
_STATUS_TABLE = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)

# statusword bits 0..6 that each state shows (bit 5 set except in quick stop / fault reaction)
STATE_BITS = {
    State.NOT_READY_TO_SWITCH_ON: 0x00,
    State.SWITCH_ON_DISABLED: 0x40,
    State.READY_TO_SWITCH_ON: 0x21,
    State.SWITCHED_ON: 0x23,
    State.OPERATION_ENABLED: 0x27,
    State.QUICK_STOP_ACTIVE: 0x07,
    State.FAULT_REACTION_ACTIVE: 0x0F,
    State.FAULT: 0x08,
}

# states in which the power stage has high voltage applied (statusword bit 4)
VOLTAGE_STATES = frozenset({State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE})


def decode_state(statusword: int) -> State | None:
    """The power state a statusword shows, or None for a pattern the table does not define."""
    for mask, value, state in _STATUS_TABLE:
        if statusword & mask == value:
            return state
    return None


def command_of(controlword: int) -> Command:
    """The device-control command the low bits of a controlword carry (CiA 402 table).

    Every pattern of bits 3..0 is one command; of a shared pattern the first name is returned
    (SWITCH_ON for 0b0111, ENABLE_OPERATION for 0b1111). Fault reset (bit 7) acts on its rising
    edge, so it is no property of one controlword: see ``fault_reset_edge``.
    """
    cw = controlword & 0x0F
    if cw & 0b0010 == 0:
        return Command.DISABLE_VOLTAGE
    if cw & 0b0100 == 0:
        return Command.QUICK_STOP
    if cw & 0b0001 == 0:
        return Command.SHUTDOWN
    return Command.ENABLE_OPERATION if cw & 0b1000 else Command.SWITCH_ON


def fault_reset_edge(previous: int, controlword: int) -> bool:
    """Fault reset: bit 7 went from 0 (``previous``) to 1 (``controlword``) — transition 15."""
    return bool(controlword & CW_FAULT_RESET and not previous & CW_FAULT_RESET)


# The drive's side: (state, command) → (transition number, next state), transitions 2–12 and 16
# commanded by the controlword. A pair not listed leaves the state as it is.
DRIVE_TRANSITIONS: dict[tuple[State, Command], tuple[int, State]] = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): (2, State.READY_TO_SWITCH_ON),
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): (3, State.SWITCHED_ON),
    # switch on + enable operation: 3 now, 4 when the same command is applied again (next SYNC)
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON_ENABLE_OPERATION): (3, State.SWITCHED_ON),
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): (4, State.OPERATION_ENABLED),
    (State.OPERATION_ENABLED, Command.DISABLE_OPERATION): (5, State.SWITCHED_ON),
    (State.SWITCHED_ON, Command.SHUTDOWN): (6, State.READY_TO_SWITCH_ON),
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (7, State.SWITCH_ON_DISABLED),
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): (7, State.SWITCH_ON_DISABLED),
    (State.OPERATION_ENABLED, Command.SHUTDOWN): (8, State.READY_TO_SWITCH_ON),
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (9, State.SWITCH_ON_DISABLED),
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): (10, State.SWITCH_ON_DISABLED),
    (State.SWITCHED_ON, Command.QUICK_STOP): (10, State.SWITCH_ON_DISABLED),
    (State.OPERATION_ENABLED, Command.QUICK_STOP): (11, State.QUICK_STOP_ACTIVE),
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (12, State.SWITCH_ON_DISABLED),
    (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): (16, State.OPERATION_ENABLED),
}
# Transitions the drive takes by itself: 0 (power on), 1 (initialised), 12 (quick stop done with an
# option code 0–4), 13 (fault), 14 (fault reaction done); 15 is the fault-reset edge in FAULT.
TRANSITION_FAULT_RESET = (15, State.SWITCH_ON_DISABLED)
TRANSITION_QUICK_STOP_DONE = (12, State.SWITCH_ON_DISABLED)


class QuickStopOption(IntEnum):
    """Quick stop option code 0x605A: how the drive stops, and whether it then leaves QUICK STOP
    ACTIVE by itself (0–4: transition 12 to SWITCH ON DISABLED) or stays (5–8, left by 12 or 16)."""

    DISABLE_DRIVE = 0
    SLOW_DOWN_RAMP = 1
    QUICK_STOP_RAMP = 2
    CURRENT_LIMIT = 3
    VOLTAGE_LIMIT = 4
    SLOW_DOWN_RAMP_STAY = 5
    QUICK_STOP_RAMP_STAY = 6
    CURRENT_LIMIT_STAY = 7
    VOLTAGE_LIMIT_STAY = 8


def quick_stop_stays(option: int) -> bool:
    """Whether a drive with quick stop option code ``option`` stays in QUICK STOP ACTIVE."""
    return option >= QuickStopOption.SLOW_DOWN_RAMP_STAY


# The master's side: in each state, the command that moves a drive on towards OPERATION ENABLED and
# the transition it causes. NOT READY TO SWITCH ON (1) and FAULT REACTION ACTIVE (14) pass by
# themselves; from QUICK STOP ACTIVE the master takes 12, the way that works with every option code.
MASTER_PATH: dict[State, tuple[Command, int | None]] = {
    State.SWITCH_ON_DISABLED: (Command.SHUTDOWN, 2),
    State.READY_TO_SWITCH_ON: (Command.SWITCH_ON, 3),
    State.SWITCHED_ON: (Command.ENABLE_OPERATION, 4),
    State.OPERATION_ENABLED: (Command.ENABLE_OPERATION, None),  # hold
    State.QUICK_STOP_ACTIVE: (Command.DISABLE_VOLTAGE, 12),
    State.FAULT: (Command.FAULT_RESET, 15),
}

# Controlword needed to leave each state towards OPERATION ENABLED (the master's path, as integers)
NEXT_COMMAND_TO_ENABLE = {state: int(command) for state, (command, _) in MASTER_PATH.items()}


def master_controlword(state: State | None, previous: int) -> int:
    """The controlword a master sends next on its way to OPERATION ENABLED, given the state the
    drive shows and the controlword sent before: in FAULT, bit 7 is dropped first when it is still
    set, since fault reset acts on its rising edge; in a state without a command (unknown, NOT
    READY TO SWITCH ON, FAULT REACTION ACTIVE) shutdown is sent and the drive passes on by itself;
    for a statusword that shows no state, the previous controlword is kept."""
    if state is None:
        return previous  # a statusword the table does not define: change nothing
    if state == State.FAULT and previous & CW_FAULT_RESET:
        return int(Command.DISABLE_VOLTAGE)
    return NEXT_COMMAND_TO_ENABLE.get(state, CMD_SHUTDOWN)
