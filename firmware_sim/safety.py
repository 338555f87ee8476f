"""The firmware's safety state machine.

    INIT ──bring-up ok──▶ READY ──start──▶ RUNNING ──end / signal──▶ STOPPING ──▶ STOPPED
      └───────────────────┴──────────────────┴── any fault ──▶ FAULT ──reset()──▶ INIT

FAULT is entered on: a drive's TPDO missing for N consecutive cycles, a stale (repeated) TPDO,
a statusword with the fault bit, any EMCY with an error code, a lost drive heartbeat, a NaN or
inf in the control path, a bring-up that fails. In FAULT the firmware sends zero torque with a
quick-stop controlword; it never leaves FAULT by itself. ``reset()`` (the documented way: the
MAVLink reset command, or restarting the process) returns to INIT, from which bring-up runs again.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum


class Mode(Enum):
    INIT = "INIT"
    READY = "READY"
    RUNNING = "RUNNING"
    STOPPING = "STOPPING"
    STOPPED = "STOPPED"
    FAULT = "FAULT"


_ALLOWED = {
    Mode.INIT: {Mode.READY, Mode.STOPPING},
    Mode.READY: {Mode.RUNNING, Mode.STOPPING},
    Mode.RUNNING: {Mode.STOPPING},
    Mode.STOPPING: {Mode.STOPPED},
    Mode.STOPPED: set(),
    Mode.FAULT: {Mode.STOPPING},
}


class SafetyMachine:
    """Current mode, the cause of the fault if any, and a callback on every change."""

    def __init__(self, on_change: Callable[[Mode, Mode, str], None] | None = None) -> None:
        self.mode = Mode.INIT
        self.cause: str | None = None
        self.fault_cycle: int | None = None
        self._on_change = on_change

    def _set(self, new: Mode, why: str) -> None:
        old, self.mode = self.mode, new
        if self._on_change is not None:
            self._on_change(old, new, why)

    def go(self, new: Mode, why: str = "") -> bool:
        """Take an allowed transition; returns False (and stays) otherwise."""
        if new not in _ALLOWED[self.mode]:
            return False
        self._set(new, why)
        return True

    def fault(self, cause: str, cycle: int | None = None) -> bool:
        """Enter FAULT with ``cause``. Not from STOPPED. The first cause is kept until ``reset()``,
        also through FAULT → STOPPING → FAULT (a drive that faults while the firmware stops after
        a fault is a consequence, not the cause the run ends with)."""
        if self.mode in (Mode.FAULT, Mode.STOPPED):
            return False
        if self.cause is None:
            self.cause, self.fault_cycle = cause, cycle
        self._set(Mode.FAULT, cause)
        return True

    def reset(self) -> bool:
        """FAULT → INIT (bring-up must run again); the cause is cleared."""
        if self.mode != Mode.FAULT:
            return False
        self.cause = self.fault_cycle = None
        self._set(Mode.INIT, "reset")
        return True
