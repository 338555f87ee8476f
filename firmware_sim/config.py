"""Firmware configuration (scenario section ``[firmware]``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from controller.settings import setting

MODES = ("realtime", "lockstep")
TPDO_LOSS_MS = 20.0  # derived in docs/supervision.md


@dataclass(frozen=True)
class FirmwareConfig:
    """The cyclic executive, the drives it brings up, its safety limits."""

    mode: str = setting("lockstep", "realtime: absolute deadlines on the monotonic clock; lockstep: the "
                        "next SYNC as soon as a cycle is done", choices=MODES)
    rate_hz: float = setting(500.0, "control rate = SYNC rate [Hz] (500 and 1000 are the tested ones)",
                             1.0, 5000.0)
    duration_s: float = setting(20.0, "trajectory time to run [s]", 0.0, 1e6)
    nodes: tuple[int, int] = setting((1, 2), "node ids of the (right, left) wheel drives", 1, 127, length=2)
    polarity: tuple[int, int] = setting((1, 1), "+1 or −1 per drive: sign from wheel (forward) to motor",
                                        -1, 1, length=2)
    rated_torque_mnm: int = setting(1000, "motor rated torque 0x6076 to write [mN·m] (0: use the drive's)",
                                    0, 2**31 - 1)
    max_torque_nm: float = setting(10.0, "wheel torque limit [N·m], written as 0x6072 (‰ of rated)",
                                   1e-6, 1e4)
    tpdo_budget: float = setting(0.6, "realtime: part of the period to wait for both TPDOs", 0.05, 0.95)
    lockstep_tpdo_timeout_s: float = setting(0.1, "lockstep: after one drive's TPDO, how long to wait for the "
                                             "other's (keep tpdo_loss_ms below the drives' watchdogs)", 0.001, 60.0)
    lockstep_answer_timeout_s: float = setting(0.5, "lockstep: how long to wait for the first TPDO after a SYNC "
                                               "(a plant stalled by the host is waited for, not predicted "
                                               "through; the heartbeat check ends a longer silence)", 0.001, 60.0)
    tpdo_loss_ms: float = setting(TPDO_LOSS_MS, "a drive's samples lost for longer than this → FAULT [ms]; "
                                  "shorter gaps are predicted through and logged (docs/supervision.md: "
                                  "the default bounds the tracking error the prediction adds under the "
                                  "paper's disturbance; in lockstep measured in bench time; the drives' "
                                  "16-bit µs sample stamps wrap at 65.5 ms: after a longer gap the wraps are "
                                  "counted from the master's periods)", 0.1, 60000.0)
    missing_tpdo_limit: int = setting(0, "also FAULT after this many consecutive cycles without a fresh TPDO "
                                      "(0: off, supervision in time only)", 0, 1000)
    heartbeat_ms: int = setting(100, "master heartbeat period (0x77F) [ms]", 1, 65535)
    drive_heartbeat_ms: int = setting(100, "heartbeat period written to the drives (0x1017) [ms]", 1, 65535)
    # the timeouts are 4½ and 5½ heartbeat periods, never a whole number of them: whether three (four)
    # heartbeats lost in a row fault must not depend on the host's microseconds (at 400 ms, exactly four
    # periods, one seeded real-time case with 30 % of its frames dropped faulted in one run, not the next)
    drive_heartbeat_timeout_ms: int = setting(450, "a drive's heartbeat older than this → FAULT [ms]", 1, 65535)
    master_heartbeat_timeout_ms: int = setting(550, "drives fault when the master's heartbeat is older "
                                               "(0x1016) [ms]; 0 disables", 0, 65535)
    sync_watchdog_ms: float = setting(TPDO_LOSS_MS, "realtime: drive SYNC watchdog window (0x2003, if the drive "
                                      "has it) [ms]: the drive faults when SYNC stops for longer", 0.1, 6e4)
    lockstep_sync_watchdog_ms: float = setting(1000.0, "lockstep: drive SYNC watchdog window [ms]", 1.0, 6e4)
    rpdo_watchdog_ms: float = setting(TPDO_LOSS_MS, "drive RPDO watchdog (0x2002, if the drive has it): SYNCs "
                                      "without an RPDO for longer than this [ms], written as whole periods "
                                      "(at most 255; 0: off)", 0.0, 6e4)
    bringup_timeout_s: float = setting(5.0, "boot-up, SDO and enable must finish within this [s]", 0.1, 600.0)
    enable_cycles: int = setting(100, "cycles allowed to walk the CiA 402 state machine to OPERATION ENABLED",
                                 3, 100000)
    fault_hold_cycles: int = setting(20, "cycles of zero torque + quick stop sent after a FAULT before "
                                     "shutting down", 1, 100000)
    spin_us: float = setting(150.0, "realtime: sleep until this long before each deadline, then spin on "
                             "the clock (0: sleep only); trades that much CPU per cycle for wake-up jitter",
                             0.0, 1e5)
    rt_priority: int = setting(80, "SCHED_FIFO priority asked for in realtime mode (0: do not ask)", 0, 99)
    cpu: int = setting(-2, "CPU to pin the firmware to in realtime mode (-2: the last CPU it may run on where "
                       "there are two or more and SCHED_FIFO was granted, the plant takes another; -1: do not "
                       "pin)", -2, 1023)
    lock_memory: bool = setting(True, "mlockall(MCL_CURRENT | MCL_FUTURE) in realtime mode")
    eds: str = setting("", "EDS of the drives ('': on the bench plant.eds, else the emulated drive's "
                       "bus/wmr_drive.eds)")
    require_arm: bool = setting(False, "operator mode: wait in READY for MAVLink arm + mission start, and stay "
                                "in FAULT until a reset command (false: start at once, shut down after a fault)")
    mavlink: bool = setting(False, "run the MAVLink 2 link (telemetry, parameters, commands)")
    mavlink_address: str = setting("127.0.0.1", "where telemetry goes first (a ground station listening)")
    mavlink_port: int = setting(14550, "that UDP port", 1, 65535)
    mavlink_allow_remote: bool = setting(False, "allow a non-loopback MAVLink address")
    mavlink_system_id: int = setting(1, "MAVLink system id", 1, 255)
    mavlink_component_id: int = setting(1, "MAVLink component id", 1, 255)
    mavlink_signing_key: str = setting("", "MAVLink 2 signing key file (32 raw bytes or 64 hex digits; '': no "
                                       "signing); with a key, unsigned or wrongly signed PARAM_SET and "
                                       "COMMAND_LONG are dropped and counted")
    mavlink_telemetry_hz: float = setting(10.0, "rate of position, attitude and named values [Hz]", 0.1, 100.0)
    nan_test_time_s: float = setting(-1.0, "test hook: make the measured velocity NaN from this trajectory "
                                     "time on (-1: never)", -1.0, 1e6)

    def check(self) -> None:
        if self.eds and not Path(self.eds).is_file():
            raise ValueError(f"firmware.eds = {self.eds!r}: no such file")
        if 0 in self.polarity:
            raise ValueError("firmware.polarity entries must be +1 or -1")
        if self.nodes[0] == self.nodes[1]:
            raise ValueError("firmware.nodes must be two different node ids")
        if self.rpdo_watchdog_periods > 255:
            raise ValueError(f"firmware.rpdo_watchdog_ms = {self.rpdo_watchdog_ms:g} is {self.rpdo_watchdog_periods} "
                             f"periods at {self.rate_hz:g} Hz: the drive's 0x2002 holds at most 255")

    @property
    def rpdo_watchdog_periods(self) -> int:
        """The RPDO watchdog in whole SYNC periods, rounded up (0: off)."""
        return math.ceil(self.rpdo_watchdog_ms * 1e6 / self.period_ns - 1e-9) if self.rpdo_watchdog_ms else 0

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)
