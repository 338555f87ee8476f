"""Drive bring-up over SDO and NMT, as a CANopen master does it, and the drives' scaling.

Bring-up (before any SYNC): NMT reset node → every drive's boot-up message → per drive over SDO:
device type 402, encoder resolution 0x608F and gear ratio 0x6091 read, rated torque 0x6076
written (or read), max torque 0x6072, mode 10 (cyclic synchronous torque, checked on 0x6061),
communication cycle period 0x1006, heartbeat producer 0x1017 and master-heartbeat consumer
0x1016, the manufacturer watchdogs 0x2002/0x2003 where the drive's EDS has them, and the RPDO1 /
TPDO1 mapping of the EDS written with canopen's PDO configuration → NMT start. The CiA 402 power
state machine is then walked in the cyclic phase (``firmware.Firmware``), as real CST drives want
SYNC running before they enable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import canopen

from bus import cob_id
from bus.canopen_link import sdo_phase
from bus.cia301 import NMT_RESET_NODE, NMT_START
from bus.cia402 import MODE_CYCLIC_SYNC_TORQUE
from bus.object_dictionary import (
    CONSUMER_HEARTBEAT,
    CYCLE_PERIOD,
    ENCODER_RESOLUTION,
    GEAR_RATIO,
    MAX_TORQUE,
    MODES_DISPLAY,
    MODES_OF_OPERATION,
    PRODUCER_HEARTBEAT,
    RATED_TORQUE,
    RPDO_WATCHDOG_CYCLES,
    SYNC_WATCHDOG_US,
)
from firmware_sim.config import FirmwareConfig
from wmr_hil_errors import WmrHilError


class BringUpError(WmrHilError, RuntimeError):
    """Bring-up failed; the message names the drive, the object and the reason."""


@dataclass(frozen=True)
class DriveScaling:
    """Units of one drive: wheel torque [N·m] ↔ target torque [‰ of rated], counts ↔ wheel angle."""

    node: int
    rated_nm: float           # 0x6076 / 1000
    gear: float               # motor revolutions per wheel revolution (0x6091)
    counts_per_wheel_rev: int  # 0x608F increments per motor revolution × gear
    max_permille: int         # 0x6072
    polarity: int             # +1 / −1: wheel forward → motor positive?

    def permille(self, wheel_torque_nm: float) -> int:
        """Target torque for a wheel torque, rounded to 1 ‰ and saturated at 0x6072."""
        p = round(self.polarity * wheel_torque_nm / self.gear / self.rated_nm * 1000.0)
        return self.max_permille if p > self.max_permille else -self.max_permille if p < -self.max_permille else p

    def wheel_torque(self, permille: int) -> float:
        """Wheel torque [N·m] a target torque applies (the quantised command)."""
        return self.polarity * permille * self.rated_nm * 1e-3 * self.gear


def _write(node: canopen.RemoteNode, index: int, sub: int | None, value: int, what: str) -> None:
    try:
        var = node.sdo[index] if sub is None else node.sdo[index][sub]
        var.raw = value
    except canopen.SdoAbortedError as exc:
        raise BringUpError(f"drive {node.id}: SDO write {what} (0x{index:04X}) = {value} aborted: {exc}") from None
    except canopen.SdoCommunicationError as exc:
        raise BringUpError(f"drive {node.id}: SDO write {what} (0x{index:04X}): {exc}") from None


def _read(node: canopen.RemoteNode, index: int, sub: int | None, what: str) -> int:
    try:
        var = node.sdo[index] if sub is None else node.sdo[index][sub]
        return var.raw
    except canopen.SdoAbortedError as exc:
        raise BringUpError(f"drive {node.id}: SDO read {what} (0x{index:04X}) aborted: {exc}") from None
    except canopen.SdoCommunicationError as exc:
        raise BringUpError(f"drive {node.id}: SDO read {what} (0x{index:04X}): {exc}") from None


def _has(node: canopen.RemoteNode, index: int) -> bool:
    return index in node.object_dictionary


def bring_up(network: canopen.Network, bus, remotes: dict[int, canopen.RemoteNode], cfg: FirmwareConfig,
             log) -> dict[int, DriveScaling]:
    """Reset, configure and start the drives; returns each drive's scaling. Raises BringUpError."""
    booted: set[int] = set()

    def watch(msg) -> None:
        node = msg.arbitration_id - cob_id.HEARTBEAT_BASE
        if node in remotes and len(msg.data) == 1 and msg.data[0] == 0:
            booted.add(node)

    period_us = round(1e6 / cfg.rate_hz)
    scaling = {}
    with sdo_phase(network, bus, watch) as tap:
        network.nmt.send_command(NMT_RESET_NODE)  # broadcast
        deadline = time.monotonic() + cfg.bringup_timeout_s
        while booted != set(remotes) and time.monotonic() < deadline:
            time.sleep(0.005)
        missing = sorted(set(remotes) - booted)
        if missing:
            raise BringUpError(f"no boot-up message from drive(s) {missing} within {cfg.bringup_timeout_s:g} s "
                               "after NMT reset: check wiring, node ids and bit rate")
        for (node_id, node), polarity in zip(remotes.items(), cfg.polarity):
            node.sdo.RESPONSE_TIMEOUT = min(1.0, cfg.bringup_timeout_s)
            device = _read(node, 0x1000, None, "device type")
            if device & 0xFFFF != 402:
                raise BringUpError(f"drive {node_id}: device type 0x{device:08X} is not a CiA 402 drive")
            increments = _read(node, ENCODER_RESOLUTION, 1, "encoder increments")
            motor_revs = _read(node, ENCODER_RESOLUTION, 2, "encoder motor revolutions")
            gear = 1.0
            if _has(node, GEAR_RATIO):
                gear = _read(node, GEAR_RATIO, 1, "gear motor revolutions") / _read(node, GEAR_RATIO, 2,
                                                                                     "gear shaft revolutions")
            if cfg.rated_torque_mnm:
                _write(node, RATED_TORQUE, None, cfg.rated_torque_mnm, "rated torque")
            rated = _read(node, RATED_TORQUE, None, "rated torque")
            if rated <= 0:
                raise BringUpError(f"drive {node_id}: rated torque 0x6076 = {rated} mN·m")
            max_permille = min(32767, round(cfg.max_torque_nm / gear / (rated * 1e-3) * 1000))
            _write(node, MAX_TORQUE, None, max_permille, "max torque")
            _write(node, MODES_OF_OPERATION, None, MODE_CYCLIC_SYNC_TORQUE,
                   "modes of operation (cyclic synchronous torque)")
            if _read(node, MODES_DISPLAY, None, "modes of operation display") != MODE_CYCLIC_SYNC_TORQUE:
                raise BringUpError(f"drive {node_id}: 0x6061 does not show mode 10 after writing 0x6060")
            _write(node, CYCLE_PERIOD, None, period_us, "communication cycle period")
            _write(node, PRODUCER_HEARTBEAT, None, cfg.drive_heartbeat_ms, "producer heartbeat time")
            if _has(node, CONSUMER_HEARTBEAT):
                entry = (cob_id.MASTER_NODE_ID << 16) | cfg.master_heartbeat_timeout_ms
                _write(node, CONSUMER_HEARTBEAT, 1, entry, "consumer heartbeat time")
            if _has(node, SYNC_WATCHDOG_US):
                window = (cfg.lockstep_sync_watchdog_ms * 1000 if cfg.mode == "lockstep"
                          else cfg.sync_watchdog_ms * 1000)
                _write(node, SYNC_WATCHDOG_US, None, round(window), "SYNC watchdog window")
            if _has(node, RPDO_WATCHDOG_CYCLES):
                _write(node, RPDO_WATCHDOG_CYCLES, None, cfg.rpdo_watchdog_periods, "RPDO watchdog")
            try:
                for pdo in (node.rpdo[1], node.tpdo[1]):
                    pdo.read(from_od=True)
                    pdo.save()
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                raise BringUpError(f"drive {node_id}: PDO mapping not accepted: {exc}") from None
            scaling[node_id] = DriveScaling(node_id, rated * 1e-3, gear,
                                            round(increments / motor_revs * gear), max_permille, polarity)
            log("info", f"drive {node_id}: {increments}/{motor_revs} inc/rev, gear {gear:g}, rated "
                        f"{rated} mN·m, max {max_permille} ‰, mode 10, cycle {period_us} µs")
        network.nmt.send_command(NMT_START)
        if tap.errors:
            log("warning", f"{tap.errors} unreadable frames during bring-up")
    return scaling
