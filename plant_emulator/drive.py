"""An emulated CiA 402 servo drive in cyclic synchronous torque mode, as seen on the bus.

Behaves like a real drive: boot-up message, NMT states, heartbeat producer, SDO server for its
object dictionary (canopen's), the CiA 402 power state machine driven by the controlword,
synchronous RPDO1 (everything received before SYNC k takes effect at SYNC k), TPDO1 on every SYNC
with the position latched at that SYNC, EMCY on every fault, and the watchdogs of real drives:
no SYNC within 0x2003 µs, no RPDO for 0x2002 SYNC periods, or the master's heartbeat (0x1016)
lost → fault reaction: torque to zero, EMCY, statusword fault bit. A target torque beyond 0x6072
saturates and sets statusword bit 11 (internal limit active).

The drive does no physics: the plant process gives it the encoder count at each SYNC and takes
the torque it applies.

Its object dictionary is an EDS (``bus/wmr_drive.eds`` by default, any CiA 402 drive's with
``plant.eds``): the PDOs it sends and receives are the EDS's (every TPDO whose COB-ID is valid,
with the mapping and transmission type the master last wrote over SDO, taken at NMT start), the
scaling objects' defaults are the EDS's, and what the EDS lacks the drive lacks — an SDO access
to an absent object is aborted with 0x06020000 (canopen's server), no 0x2001 means no stamp in
any TPDO, no 0x2002/0x2003 no vendor watchdog, no 0x1016 no master-heartbeat consumer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import canopen
from canopen.sdo import SdoAbortedError

from bus import cia301, cia402, cob_id
from bus.canopen_link import local_drive
from bus.cia301 import (
    HB_BOOTUP,
    HB_OPERATIONAL,
    HB_PRE_OPERATIONAL,
    HB_STOPPED,
    NMT_PRE_OPERATIONAL,
    NMT_RESET_COMMUNICATION,
    NMT_RESET_NODE,
    NMT_START,
    NMT_STOP,
)
from bus.cia402 import State
from bus.codecs import (
    RPDO1_FIELDS,
    FrameCodec,
    PdoCodec,
    encode_emcy,
    encode_heartbeat,
)
from bus.object_dictionary import (
    ABORT_NO_OBJECT,
    ABORT_NOT_MAPPABLE,
    ABORT_PDO_LENGTH,
    ABORT_VALUE_RANGE,
    CONSUMER_HEARTBEAT,
    CONTROLWORD,
    CYCLE_PERIOD,
    EDS_PATH,
    ENCODER_RESOLUTION,
    ERROR_REGISTER,
    GEAR_RATIO,
    MAX_TORQUE,
    MODES_DISPLAY,
    MODES_OF_OPERATION,
    PDO_COB_INVALID,
    PDO_COUNT,
    PDO_SYNC_TYPES,
    POSITION_ACTUAL,
    PRODUCER_HEARTBEAT,
    QUICK_STOP_OPTION,
    RATED_TORQUE,
    RECEIVE_DIAGNOSTICS,
    RPDO1_MAP,
    RPDO_COMM_BASE,
    RPDO_MAP_BASE,
    RPDO_WATCHDOG_CYCLES,
    SAMPLE_TIME_STAMP,
    STATUSWORD,
    SYNC_WATCHDOG_US,
    TORQUE_ACTUAL,
    TPDO_COMM_BASE,
    TPDO_MAP_BASE,
    VELOCITY_ACTUAL,
    mapped_objects,
    mapping_entry,
    od_default,
    pdo_records,
)

SUPPORTED_MODES = (0, 4, cia402.MODE_CYCLIC_SYNC_TORQUE)  # none, profile torque, CST (0x6502)
QUICK_STOP_DEFAULT = 2  # CiA 402: slow down on quick-stop ramp, then SWITCH ON DISABLED (0x605A absent)
Send = Callable[[int, bytes], None]
Event = Callable[[str, str], None]


@dataclass(frozen=True)
class Tpdo:
    """One TPDO as the drive sends it: COB-ID, every ``every``-th SYNC, the mapped objects' codec."""

    number: int
    cob_id: int
    every: int
    codec: PdoCodec


class EmulatedDrive:
    """One drive. ``send(can_id, data)`` puts a frame on the bus; ``event(kind, text)`` logs;
    ``eds``: the object dictionary it serves."""

    def __init__(self, node_id: int, codec: FrameCodec, network: canopen.Network, send: Send,
                 event: Event, eds: str | Path = EDS_PATH) -> None:
        self.id = node_id
        self.codec = codec
        self.send = send
        self.event = event
        self.node = local_drive(network, node_id, eds)  # NMT and heartbeat are ours (canopen_link.LoopNetwork)
        self.od = self.node.object_dictionary
        self.node.add_read_callback(self._on_sdo_read)
        self.node.add_write_callback(self._on_sdo_write)
        self.diagnostics = {"malformed": 0, "rejected": 0, "watchdog_trips": 0, "saturated": 0}
        self._reset_application()
        self.nmt_state = HB_BOOTUP

    # ----------------------------------------------------------------- configuration (OD)
    def _reset_application(self) -> None:
        self.node.data_store.clear()
        od = self.od
        # what the EDS lacks the drive lacks: no 0x2002/0x2003/0x1016 → that watchdog off
        self.rated_torque_mnm = od_default(od, RATED_TORQUE, None, 1000)
        self.max_torque_permille = od_default(od, MAX_TORQUE, None, 0x7FFF)
        self.rpdo_watchdog_cycles = od_default(od, RPDO_WATCHDOG_CYCLES, None, 0)
        self.sync_window_ns = od_default(od, SYNC_WATCHDOG_US, None, 0) * 1000
        self.heartbeat_ms = od_default(od, PRODUCER_HEARTBEAT, None, 0)
        self._set_consumer(od_default(od, CONSUMER_HEARTBEAT, 1, 0))
        self.cycle_period_us = od_default(od, CYCLE_PERIOD, None, 0) or 2000
        self.quick_stop_option = od_default(od, QUICK_STOP_OPTION, None, QUICK_STOP_DEFAULT)
        self.increments = od_default(od, ENCODER_RESOLUTION, 1, 0)
        self.gear = (od_default(od, GEAR_RATIO, 1, 1), od_default(od, GEAR_RATIO, 2, 1))
        self.has_stamp = SAMPLE_TIME_STAMP in od
        self._configure_pdos()
        self.mode = 0
        self.state = State.SWITCH_ON_DISABLED  # NOT READY TO SWITCH ON passes at power-up (transition 1)
        self.controlword = 0
        self.pending: tuple[int, int] | None = None  # (controlword, target torque ‰) for the next SYNC
        self.target_permille = 0
        self.applied_permille = 0
        self.saturated = False
        self.fault_code = 0
        self.error_register = 0
        self.position = 0
        self.velocity = 0
        self.rpdo_seen = False
        self.cycles_without_rpdo = 0
        self.last_sync_ns: int | None = None
        self.last_master_hb_ns: int | None = None
        self.last_master_hb_plant_ns: int | None = None  # lockstep: plant time of that heartbeat
        self.next_heartbeat_ns: int | None = None

    # ----------------------------------------------------------------- PDOs (as the OD says now)
    def _value(self, index: int, subindex: int) -> int | None:
        """An entry's current value: as last written over SDO, else the EDS's."""
        raw = self.node.data_store.get(index, {}).get(subindex)
        if raw is not None:
            var = self.od[index] if not hasattr(self.od[index], "subindices") else self.od[index][subindex]
            return var.decode_raw(raw)
        return od_default(self.od, index, subindex)

    def _configure_pdos(self) -> None:
        """RPDO1 and every valid TPDO from the OD's current communication and mapping records
        (at reset and at NMT start: a master maps its PDOs in PRE-OPERATIONAL)."""
        self.tpdos: list[Tpdo] = []
        self.pdo_problems: list[str] = []
        for number in pdo_records(self.od, TPDO_COMM_BASE):
            comm, mapping = TPDO_COMM_BASE + number - 1, TPDO_MAP_BASE + number - 1
            cob = self._value(comm, 1)
            if cob is None or cob & PDO_COB_INVALID:
                continue
            kind = self._value(comm, 2)
            kind = 1 if kind is None else kind
            try:
                objects = mapped_objects(self.od, mapping, self._value)
            except ValueError as exc:
                self.pdo_problems.append(f"TPDO{number}: {exc}")
                continue
            if not objects:
                continue
            # 1..240: every n-th SYNC; 0 (acyclic synchronous) and 254/255 (event-driven): every
            # SYNC, as a drive whose values change every cycle sends them
            every = kind if kind in PDO_SYNC_TYPES and kind else 1
            fields = tuple(m.index for m in objects)
            self.tpdos.append(Tpdo(number, cob & 0x7FF, every, PdoCodec(objects, fields)))
        self.rpdo_cob = None
        self.rpdo_codec = None
        rpdo1 = self._value(RPDO_COMM_BASE, 1) if RPDO1_MAP in self.od else None
        if rpdo1 is not None and not rpdo1 & PDO_COB_INVALID:
            try:
                self.rpdo_codec = PdoCodec(mapped_objects(self.od, RPDO1_MAP, self._value), RPDO1_FIELDS)
                self.rpdo_cob = rpdo1 & 0x7FF
            except ValueError as exc:
                self.pdo_problems.append(f"RPDO1: {exc}")
        for problem in self.pdo_problems:
            self.event("bad_input", f"drive {self.id}: {problem}")

    def decode_rpdo(self, data: bytes) -> tuple[int, int] | None:
        """(controlword, target torque ‰) of an RPDO1 in the drive's current mapping, or None
        (no RPDO1, wrong length). An object it does not map reads as 0."""
        if self.rpdo_codec is None:
            return None
        values = self.rpdo_codec.decode(data)
        if values is None:
            return None
        cw, torque = values
        return cw or 0, torque or 0

    def _check_mapping_write(self, index: int, subindex: int, value: int) -> None:
        """A write to a PDO mapping record: the object must exist and be mappable, the PDO ≤ 8 bytes."""
        if subindex:
            if value:
                var, problem = mapping_entry(self.od, value)
                if var is None:
                    raise SdoAbortedError(ABORT_NO_OBJECT)
                if problem or not var.pdo_mappable:
                    raise SdoAbortedError(ABORT_NOT_MAPPABLE)
            return
        bits = 0
        for sub in range(1, value + 1):
            entry = self._value(index, sub)
            if entry is None:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            bits += entry & 0xFF
        if bits > 64:
            raise SdoAbortedError(ABORT_PDO_LENGTH)

    def _set_consumer(self, entry: int) -> None:
        self.consumer_node = (entry >> 16) & 0x7F
        self.consumer_ms = entry & 0xFFFF

    def _on_sdo_read(self, index: int, subindex: int, od) -> int | None:
        live = {STATUSWORD: self.statusword, MODES_DISPLAY: self.mode, POSITION_ACTUAL: self.position,
                VELOCITY_ACTUAL: self.velocity, TORQUE_ACTUAL: self.applied_permille,
                CONTROLWORD: self.controlword, MODES_OF_OPERATION: self.mode, ERROR_REGISTER: self.error_register}
        if index in live:
            value = live[index]
            return value() if callable(value) else value
        if index == RECEIVE_DIAGNOSTICS and subindex:
            keys = ("malformed", "rejected", "watchdog_trips", "saturated")
            return self.diagnostics[keys[subindex - 1]] & 0xFFFFFFFF
        return None

    def _on_sdo_write(self, index: int, subindex: int, od, data: bytes) -> None:
        value = od.decode_raw(data)
        if (RPDO_MAP_BASE <= index < RPDO_MAP_BASE + PDO_COUNT) or (TPDO_MAP_BASE <= index < TPDO_MAP_BASE + PDO_COUNT):
            self._check_mapping_write(index, subindex, value)
        elif index == MODES_OF_OPERATION:
            if value not in SUPPORTED_MODES:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.mode = value
        elif index == CONTROLWORD:
            self._apply_controlword(value)
        elif index == RATED_TORQUE:
            if value <= 0:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.rated_torque_mnm = value
        elif index == MAX_TORQUE:
            self.max_torque_permille = value
        elif index == RPDO_WATCHDOG_CYCLES:
            self.rpdo_watchdog_cycles = value
        elif index == SYNC_WATCHDOG_US:
            self.sync_window_ns = value * 1000
        elif index == PRODUCER_HEARTBEAT:
            self.heartbeat_ms = value
            self.next_heartbeat_ns = None
        elif index == CONSUMER_HEARTBEAT and subindex == 1:
            self._set_consumer(value)
        elif index == CYCLE_PERIOD:
            if value <= 0:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.cycle_period_us = value
        elif index == QUICK_STOP_OPTION:
            if value not in tuple(cia402.QuickStopOption):
                raise SdoAbortedError(ABORT_VALUE_RANGE)  # manufacturer-specific codes: none here
            self.quick_stop_option = value
        elif index == ENCODER_RESOLUTION and subindex == 1:
            if value <= 0:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.increments = value
        elif index == GEAR_RATIO and subindex in (1, 2):
            if value <= 0:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.gear = (value, self.gear[1]) if subindex == 1 else (self.gear[0], value)

    # ----------------------------------------------------------------- NMT and heartbeat
    def boot(self, now_ns: int) -> None:
        """Power-up / reset: boot-up message, then PRE-OPERATIONAL with heartbeat."""
        self.nmt_state = HB_PRE_OPERATIONAL
        self.send(cob_id.heartbeat(self.id), encode_heartbeat(HB_BOOTUP))
        self.next_heartbeat_ns = None
        self.event("nmt", f"drive {self.id} boot-up")

    def on_nmt(self, command: int, now_ns: int) -> None:
        if command == NMT_START:
            if self.nmt_state != HB_OPERATIONAL:
                self._configure_pdos()  # the mapping the master wrote in PRE-OPERATIONAL
            self.nmt_state = HB_OPERATIONAL
        elif command == NMT_STOP:
            self.nmt_state = HB_STOPPED
            if self.state == State.OPERATION_ENABLED:
                self.state = State.SWITCH_ON_DISABLED
                self.event("cia402", f"drive {self.id} NMT stopped: operation disabled")
        elif command == NMT_PRE_OPERATIONAL:
            self.nmt_state = HB_PRE_OPERATIONAL
        elif command in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
            self._reset_application()
            self.boot(now_ns)
            return
        else:
            self.diagnostics["malformed"] += 1
            self.event("bad_input", f"drive {self.id}: unknown NMT command 0x{command:02X}")
            return
        self.event("nmt", f"drive {self.id} NMT state {self.nmt_state}")

    def heartbeat_due(self, now_ns: int) -> bool:
        """Send the heartbeat if its period (0x1017) has passed; returns whether it was sent."""
        if self.heartbeat_ms <= 0 or self.nmt_state == HB_BOOTUP:
            return False
        if self.next_heartbeat_ns is not None and now_ns < self.next_heartbeat_ns:
            return False
        self.send(cob_id.heartbeat(self.id), encode_heartbeat(self.nmt_state))
        self.next_heartbeat_ns = now_ns + self.heartbeat_ms * 1_000_000
        return True

    def on_master_heartbeat(self, node: int, now_ns: int, plant_ns: int | None = None) -> None:
        """A heartbeat of ``node`` at monotonic ``now_ns`` (lockstep: and at plant time ``plant_ns``)."""
        if self.consumer_ms and node == self.consumer_node:
            self.last_master_hb_ns, self.last_master_hb_plant_ns = now_ns, plant_ns

    # ----------------------------------------------------------------- CiA 402 state machine
    def statusword(self) -> int:
        sw = cia402.STATE_BITS[self.state] | cia402.SW_REMOTE
        if self.state in cia402.VOLTAGE_STATES:
            sw |= cia402.SW_VOLTAGE_ENABLED
        if self.saturated:
            sw |= cia402.SW_INTERNAL_LIMIT
        return sw

    def _apply_controlword(self, cw: int) -> None:
        """One controlword: the standard's transition for it (``cia402.DRIVE_TRANSITIONS``); in
        FAULT only the rising edge of bit 7 acts (15). Quick stop is done at once (zero torque), so
        with option codes 0–4 the drive goes on to SWITCH ON DISABLED in the same step (12)."""
        previous, self.controlword = self.controlword, cw
        old = self.state
        if self.state == State.FAULT:
            if cia402.fault_reset_edge(previous, cw):
                _, self.state = cia402.TRANSITION_FAULT_RESET
                self.fault_code = 0
                self.error_register = 0
                self.send(cob_id.emcy(self.id), encode_emcy(cia301.EMCY_NO_ERROR, 0))
        else:
            _, self.state = cia402.DRIVE_TRANSITIONS.get((self.state, cia402.command_of(cw)), (None, self.state))
            if self.state == State.QUICK_STOP_ACTIVE and not cia402.quick_stop_stays(self.quick_stop_option):
                _, self.state = cia402.TRANSITION_QUICK_STOP_DONE
        if self.state != old:
            self.event("cia402", f"drive {self.id}: {old.value} -> {self.state.value}")

    def fault(self, code: int, reason: str, watchdog: bool = False) -> None:
        """Fault reaction (transitions 13, 14): torque to zero, FAULT, EMCY."""
        if watchdog:
            self.diagnostics["watchdog_trips"] += 1
        if self.state == State.FAULT:
            return
        old = self.state
        self.state = State.FAULT
        self.fault_code = code
        self.error_register |= cia301.ERR_REG_GENERIC | (
            cia301.ERR_REG_COMMUNICATION if code & 0xF000 == cia301.EMCY_COMMUNICATION_CLASS else 0)
        self.applied_permille = 0
        self.send(cob_id.emcy(self.id), encode_emcy(code, self.error_register, self.id.to_bytes(1, "little")))
        self.event("fault", f"drive {self.id}: {reason} (EMCY 0x{code:04X}) in {old.value}")

    # ----------------------------------------------------------------- cyclic frames
    def on_rpdo(self, controlword: int, target_permille: int) -> None:
        """RPDO1: held until the next SYNC (synchronous transmission type)."""
        if self.nmt_state != HB_OPERATIONAL:
            self.diagnostics["rejected"] += 1
            return
        self.pending = (controlword, target_permille)
        self.rpdo_seen = True

    def on_sync(self, now_ns: int) -> None:
        """SYNC: watchdog bookkeeping, then the pending RPDO takes effect."""
        self.last_sync_ns = now_ns
        if self.pending is not None:
            self.cycles_without_rpdo = 0
            cw, target = self.pending
            self.pending = None
            self._apply_controlword(cw)
            self.target_permille = target
        elif self.rpdo_seen:
            self.cycles_without_rpdo += 1
            if (self.rpdo_watchdog_cycles and self.cycles_without_rpdo > self.rpdo_watchdog_cycles
                    and self.state == State.OPERATION_ENABLED):
                self.fault(cia301.EMCY_RPDO_TIMEOUT,
                           f"no RPDO for {self.cycles_without_rpdo} SYNC periods", watchdog=True)
        self._update_torque()

    def _update_torque(self) -> None:
        target = self.target_permille
        if self.state != State.OPERATION_ENABLED or self.mode != cia402.MODE_CYCLIC_SYNC_TORQUE:
            if target:
                self.diagnostics["rejected"] += 1
            self.applied_permille = 0
            self.saturated = False
            return
        limit = self.max_torque_permille
        was = self.saturated
        self.saturated = abs(target) > limit
        if self.saturated:
            self.diagnostics["saturated"] += 1
            if not was:
                self.send(cob_id.emcy(self.id), encode_emcy(cia301.EMCY_EXCESS_TORQUE, self.error_register))
                self.event("saturation", f"drive {self.id}: target {target} ‰ beyond max torque {limit} ‰")
            target = limit if target > 0 else -limit
        self.applied_permille = target

    def torque_nm(self) -> float:
        """Motor torque the drive applies now [N·m]."""
        return self.applied_permille * self.rated_torque_mnm * 1e-6

    def due_tpdos(self, count: int, sample_time_us: int, sync_number: int) -> list[tuple[int, int, bytes]]:
        """The TPDOs due at the ``sync_number``-th SYNC (from 1), as (number, COB-ID, data), with
        the count latched at it; none outside NMT operational. The 0x2001 stamp goes only into a
        TPDO that maps it (a drive without 0x2001 has none)."""
        if self.nmt_state != HB_OPERATIONAL:
            return []
        self.velocity = round((count - self.position) * 1e6 / self.cycle_period_us)  # increments/s
        self.position = count
        live = {STATUSWORD: self.statusword(), POSITION_ACTUAL: count, VELOCITY_ACTUAL: self.velocity,
                TORQUE_ACTUAL: self.applied_permille, MODES_DISPLAY: self.mode, ERROR_REGISTER: self.error_register,
                SAMPLE_TIME_STAMP: sample_time_us, CONTROLWORD: self.controlword}
        out = []
        for pdo in self.tpdos:
            if (sync_number - 1) % pdo.every:
                continue
            values = [live[f] if f in live else (self._value(f, 0) or 0) for f in pdo.codec.fields]
            out.append((pdo.number, pdo.cob_id, pdo.codec.encode(*values)))
        return out

    def tpdo(self, count: int, sample_time_us: int) -> bytes | None:
        """TPDO1 for the count latched at this SYNC, or None (outside NMT operational, no TPDO1)."""
        for number, _, data in self.due_tpdos(count, sample_time_us, 1):
            if number == 1:
                return data
        return None

    def check_watchdogs(self, now_ns: int, plant_ns: int | None = None) -> None:
        """Time-based watchdogs: SYNC window (0x2003) and master heartbeat (0x1016), at monotonic
        ``now_ns``. In lockstep (``plant_ns``: plant time) the master's heartbeat must be late in
        plant time too: a stalled plant ages the clock alone, a bench faster than real time ages
        plant time alone, a master that stopped its heartbeat ages both."""
        if self.nmt_state != HB_OPERATIONAL or self.state != State.OPERATION_ENABLED:
            return
        if self.sync_window_ns and self.last_sync_ns is not None and now_ns - self.last_sync_ns > self.sync_window_ns:
            self.fault(cia301.EMCY_SYNC_TIMEOUT,
                       f"no SYNC for {(now_ns - self.last_sync_ns) / 1e6:.1f} ms", watchdog=True)
        elif self._master_heartbeat_lost(now_ns, plant_ns):
            self.fault(cia301.EMCY_HEARTBEAT_LOST,
                       f"master heartbeat lost for {(now_ns - self.last_master_hb_ns) / 1e6:.1f} ms",
                       watchdog=True)

    def _master_heartbeat_lost(self, now_ns: int, plant_ns: int | None) -> bool:
        return bool(self.consumer_ms) and self.last_master_hb_ns is not None and cia301.heartbeat_expired(
            now_ns, self.last_master_hb_ns, self.consumer_ms * 1_000_000, plant_ns, self.last_master_hb_plant_ns)

