"""CiA 402 drive profile: statusword states, controlword commands, modes (IEC 61800-7-201).

Both sides use these definitions: the emulated drive to report its state, the firmware to walk
the power state machine. Written as the standard's state table reads.
"""

from __future__ import annotations

from enum import Enum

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

# Controlword commands (bits 7, 3..0)
CMD_SHUTDOWN = 0x0006
CMD_SWITCH_ON = 0x0007
CMD_DISABLE_VOLTAGE = 0x0000
CMD_QUICK_STOP = 0x0002
CMD_DISABLE_OPERATION = 0x0007
CMD_ENABLE_OPERATION = 0x000F
CMD_FAULT_RESET = 0x0080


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


def decode_state(statusword: int) -> State | None:
    """The power state a statusword shows, or None for a pattern the table does not define."""
    for mask, value, state in _STATUS_TABLE:
        if statusword & mask == value:
            return state
    return None


# Controlword command needed to leave each state towards OPERATION ENABLED (the master's path)
NEXT_COMMAND_TO_ENABLE = {
    State.SWITCH_ON_DISABLED: CMD_SHUTDOWN,
    State.READY_TO_SWITCH_ON: CMD_SWITCH_ON,
    State.SWITCHED_ON: CMD_ENABLE_OPERATION,
    State.OPERATION_ENABLED: CMD_ENABLE_OPERATION,
    State.QUICK_STOP_ACTIVE: CMD_DISABLE_VOLTAGE,
    State.FAULT: CMD_FAULT_RESET,
}


def command_of(controlword: int) -> str | None:
    """Name of the device-control command a controlword carries (CiA 402 table), if any.

    Fault reset (bit 7) is edge-triggered and is reported separately by the drive.
    """
    cw = controlword & 0x0F
    if cw & 0b0010 == 0:
        return "disable_voltage"
    if cw & 0b0110 == 0b0010:
        return "quick_stop"
    if cw & 0b0111 == 0b0110:
        return "shutdown"
    if cw == 0b0111:
        return "switch_on"  # also "disable operation" from OPERATION ENABLED
    if cw == 0b1111:
        return "enable_operation"
    return None
