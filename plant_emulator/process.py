"""The plant process: two emulated drives, the world, the wire and the MCAP part.

One thread, one loop: read the bus with a bounded timeout, handle each frame, run the timers
(heartbeats, watchdogs, the wire's queues); at each SYNC the timed injections act
(every injection: ``plant_emulator/injection.py``). SYNC is the heartbeat of the world:

* lockstep: at SYNC k the drives latch the encoders at physics time t_k, apply the torque of
  the RPDO received before SYNC k, send TPDO1; then physics advances exactly one communication
  cycle period (0x1006, written by the master). Nothing waits on the wall clock; identical
  inputs give identical frames.
* realtime: physics follows the monotonic clock from the first SYNC; at each SYNC it is
  integrated up to the SYNC's arrival instant with the torque held since the previous SYNC,
  then the encoders are latched, so transport latency and OS jitter move the sample instants.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import can

from bus import cob_id
from bus.canopen_link import deliver, network_on
from bus.cia301 import HB_OPERATIONAL, HB_STOPPED
from bus.cia402 import State
from bus.codecs import (
    Emergency,
    Heartbeat,
    NmtCommand,
    RxPdo1,
    SdoFrame,
    Sync,
    TxPdo1,
    Undecodable,
    codecs_from_od,
)
from bus.lockstep_notice import NoticeSender
from bus.object_dictionary import (
    EDS_PATH,
    ENCODER_RESOLUTION,
    GEAR_RATIO,
    drive_features,
    load_od,
    od_default,
)
from bus.transport import frame_receiver
from plant_emulator.config import InjectionConfig, PlantConfig
from plant_emulator.disturbances import Disturbance
from plant_emulator.drive import EmulatedDrive
from plant_emulator.drivetrain import MotorParameters
from plant_emulator.injection import TimedEffects
from plant_emulator.robot import InitialState, RobotParameters
from plant_emulator.wire import PlantWire
from plant_emulator.world import World
from runlog.records import stamped_frame_record
from runlog.schemas import CAN_FRAME, INJECTION, PLANT_TRUTH
from runlog.writer import NullLog, RunLog, drain_batch

log = logging.getLogger("wmr_hil.plant")


TIMER_PERIOD_S = 0.002  # watchdogs and heartbeats are checked at least this often
TIMER_PERIOD_NS = int(TIMER_PERIOD_S * 1e9)
# the drives' heartbeats and watchdogs (periods and timeouts of milliseconds) run at every SYNC and
# at least this often in between; the plant's loop passes its timers some three times a cycle
DRIVE_TIMER_NS = 500_000
REPORT_EVERY_NS = 250_000_000  # physics time reported to the launcher this often (wall time)


@dataclass
class PlantSetup:
    """Everything the plant process is built from (validated configuration objects)."""

    plant: PlantConfig
    injection: InjectionConfig
    robot: RobotParameters
    initial: InitialState
    motor: MotorParameters
    disturbance: Disturbance
    integrator_step: float


@dataclass
class _Answer:
    """The plant's answer to one SYNC, in lockstep: the TPDOs it transmitted, and whether an
    injection touched any frame while it lasted (bus/lockstep_notice.py)."""

    counter: int | None
    sent: set[int] = field(default_factory=set)
    touched: bool = False


class PlantProcess:
    """The world behind two CiA 402 drives, on ``bus``."""

    def __init__(self, setup: PlantSetup, bus: can.BusABC, runlog: RunLog | NullLog | None = None,
                 clock: Callable[[], int] = time.monotonic_ns, notices: NoticeSender | None = None,
                 report: Callable[[str, float], None] | None = None) -> None:
        """``notices``: in lockstep, where the answer notices to the firmware go (bus/lockstep_notice.py).
        ``report(kind, t)``: told ``("enabled", t)`` once, at the first SYNC with every drive in
        OPERATION ENABLED (a master's time zero), and ``("time", t)`` about every 0.25 s of wall
        time after it, ``t`` the physics time [s] (the launcher of a device under test ends its run
        by it)."""
        self.setup = setup
        self.cfg = setup.plant
        self.bus = bus
        self._recv = frame_receiver(bus)
        self.clock = clock
        self.runlog = runlog or NullLog()
        self.lockstep = self.cfg.mode == "lockstep"
        # messages encoded per look at the bus in idle time: in real time few (a SYNC must not wait behind
        # them), in lockstep a cycle's log at once while the firmware computes (an idle look at the bus
        # is a failed receive and a pass of the timers)
        self._drain_batch = drain_batch(self.lockstep)
        nodes = self.cfg.nodes
        self.eds = self.cfg.eds or EDS_PATH
        od = load_od(nodes[0], self.eds)  # EdsError (one line) for a file that is not an EDS
        self.features = drive_features(od)
        # the drive decodes its RPDO in its own (current) mapping; this codec classifies the frames
        self.codec = codecs_from_od(od, nodes, strict=False)
        self.network = network_on(bus)
        self.wire = PlantWire(bus, setup.injection, self.cfg.seed, self._on_injection, self._on_sent, self._on_lost)
        self.drives = {n: EmulatedDrive(n, self.codec, self.network, self._send, self._event, self.eds)
                       for n in nodes}
        self.injections = TimedEffects(setup.injection, self.drives, self.wire.babbler, self._on_injection)
        motor, counts_per_rev = setup.motor, self.cfg.counts_per_rev
        if self.cfg.eds:
            # the drive's EDS describes its encoder and gearbox: the counts and the torque at the wheel
            # are the ones the master computes from 0x608F and 0x6091 (what it lacks: the scenario's)
            inc, revs = od_default(od, ENCODER_RESOLUTION, 1), od_default(od, ENCODER_RESOLUTION, 2, 1)
            if inc and revs:
                counts_per_rev = inc / revs
            num, den = od_default(od, GEAR_RATIO, 1), od_default(od, GEAR_RATIO, 2)
            if num and den:
                motor = replace(motor, gear_ratio=num / den)
        self.scaling = {"counts_per_motor_rev": counts_per_rev, "gear_ratio": motor.gear_ratio}
        self.world = World(setup.robot, setup.initial, setup.disturbance, motor, counts_per_rev,
                           setup.integrator_step, self.cfg.encoder_noise_counts, self.cfg.seed)
        self.gear = motor.gear_ratio
        self._rpdo_node = {d.rpdo_cob: n for n, d in self.drives.items() if d.rpdo_cob is not None}
        self._rpdo_node.update({self.codec.rpdo_ids[n]: n for n in nodes})
        self.t0_ns: int | None = None  # monotonic time of physics t = 0 (first SYNC in operational)
        self.syncs = 0
        self.counters = {"frames_rx": 0, "frames_tx": 0, "unknown_id": 0, "malformed": 0, "echo": 0, "spin_rx": 0}
        self.granted: dict[str, str] = {}  # real-time requests (set by the launcher), for the summary
        self._latch_ns: dict[int, int] = {}     # drive → time of the last latch sent in a TPDO
        self._rpdo_basis: dict[int, int] = {}   # drive → latch time the pending RPDO was computed from
        self._ch_frames = self.runlog.channel("/can/frames", CAN_FRAME)
        self._log_frames = self.runlog.logs("/can/frames")
        self._ch_truth = self.runlog.channel("/plant/truth", PLANT_TRUTH)
        self._ch_inj = self.runlog.channel("/plant/injection", INJECTION)
        self._own_ids = {self.codec.tpdo_ids[n] for n in nodes} | {
            t.cob_id for d in self.drives.values() for t in d.tpdos} | {cob_id.heartbeat(n) for n in nodes} | {
            cob_id.emcy(n) for n in nodes} | {cob_id.sdo_tx(n) for n in nodes}
        if setup.injection.babble_id:
            self._own_ids.add(setup.injection.babble_id)
        self.running = True
        self.notices = notices if self.lockstep else None
        self._tpdo_ids = frozenset(self.codec.tpdo_ids[n] for n in nodes)
        self._answer: _Answer | None = None  # the SYNC being answered, until its notice (lockstep)
        self._last_sync_ns: int | None = None
        self.last_master_ns: int | None = None  # a master's last frame (SYNC, NMT, SDO request, RPDO, heartbeat)
        # python-can time stamps are CLOCK_REALTIME seconds (the kernel's, where the transport has
        # them); everything here runs on the monotonic clock
        self._rt_offset_ns = time.time_ns() - time.monotonic_ns()
        self.report = report
        self.enabled_t: float | None = None     # physics time of the first SYNC with every drive enabled
        self._drive_timers_ns, self._drive_timers_sync = 0, -1   # the drives' timers: next pass, SYNC of the last
        self._next_report_ns = 0

    # ----------------------------------------------------------------- logging
    def _frame_record(self, can_id: int, data: bytes, direction: str, now_ns: int, kind: str,
                      rx_stamp: float = 0.0, held_ns: int | None = None) -> None:
        """``rx_stamp``: a received frame's python-can time stamp (0: none), logged as ``kernel_rx_ns``;
        ``held_ns``: how long the plant's wire held it."""
        if self._log_frames:   # a log level without the bus trace: not even queued
            # built when the log is encoded: between a SYNC and its TPDOs the plant only queues
            self.runlog.write_later(self._ch_frames, now_ns, now_ns, stamped_frame_record, can_id, data, direction,
                                    now_ns, kind, "plant", rx_stamp, self._rt_offset_ns, held_ns)

    def _on_sent(self, can_id: int, data: bytes, now_ns: int, held_ns: int | None = None) -> None:
        self.counters["frames_tx"] += 1
        if self._answer is not None and can_id in self._tpdo_ids:
            self._answer.sent.add(can_id)
        self._frame_record(can_id, data, "tx", self.clock(), "sent", held_ns=held_ns)

    def _on_lost(self, msg: can.Message) -> None:
        """A frame the wire dropped on its way in: for a SYNC, in lockstep, the firmware is told at
        once that no answer comes (it would wait ``lockstep_answer_timeout_s`` for one)."""
        if self.notices is not None and msg.arbitration_id == cob_id.SYNC:
            frame = self.codec.decode(msg.arbitration_id, msg.data)
            self.notices.send(frame.counter if isinstance(frame, Sync) else None, [])

    def _notify_if_answered(self) -> None:
        """Lockstep: once nothing of the SYNC's answer is left on the wire (delayed, held back), tell
        the firmware which TPDOs went out (bus/lockstep_notice.py); a dropped one it then stops awaiting.
        An answer of every drive's TPDO that no injection touched needs no word: the TPDOs are it."""
        answer = self._answer
        if answer is not None and self.wire.tx_idle():
            self._answer = None
            if answer.touched or answer.sent != self._tpdo_ids:
                self.notices.send(answer.counter, sorted(answer.sent))

    def _send(self, can_id: int, data: bytes) -> None:
        self.wire.send(can_id, data, self.clock())

    def _event(self, kind: str, text: str) -> None:
        level = "error" if kind == "fault" else "warning" if kind in ("bad_input", "saturation") else "info"
        self.runlog.log(self.clock(), level, text, "/plant/log")
        log.info("%s: %s", kind, text)

    def _on_injection(self, kind: str, can_id: int | None, detail: str) -> None:
        if self._answer is not None:
            self._answer.touched = True  # a frame of the answer dropped, corrupted, repeated or held: say so
        now = self.clock()
        rec = {"kind": kind, "detail": detail, "t": self.plant_time(now)}
        if can_id is not None:   # absent when the injection is of no frame (runlog.schemas._optional)
            rec["can_id"] = can_id
        self.runlog.write(self._ch_inj, now, now, rec)

    def plant_time(self, now_ns: int) -> float:
        return self.world.t if self.lockstep or self.t0_ns is None else (now_ns - self.t0_ns) * 1e-9

    # ----------------------------------------------------------------- frames
    def handle(self, msg: can.Message, now_ns: int, held_ns: int | None = None) -> None:
        """One received frame; never raises for bad input (counted, logged, dropped). ``held_ns``:
        how long the plant's wire held it (injections), logged with it."""
        self.counters["frames_rx"] += 1
        can_id = msg.arbitration_id
        if can_id in self._own_ids:  # udp_multicast hands a sender its own frames (python-can #1349)
            self.counters["echo"] += 1
            return
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self._bad(can_id, bytes(msg.data), now_ns, "error, remote or extended frame")
            return
        data = bytes(msg.data)
        node = self._rpdo_node.get(can_id)
        if node is not None:  # RPDO1 in the drive's own current mapping (as the master wrote it)
            values = self.drives[node].decode_rpdo(data)
            frame = (RxPdo1(node, *values) if values is not None
                     else Undecodable(can_id, f"RPDO1 with {len(data)} bytes"))
        else:
            frame = self.codec.decode(can_id, msg.data)
        kind = type(frame).__name__
        if isinstance(frame, (Sync, RxPdo1, NmtCommand, Heartbeat)) or (isinstance(frame, SdoFrame)
                                                                         and frame.to_server):
            self.last_master_ns = now_ns
        self._frame_record(can_id, data, "rx", now_ns, kind if not isinstance(frame, Undecodable) else frame.reason,
                           msg.timestamp, held_ns)
        if isinstance(frame, Sync):
            arrival = int(msg.timestamp * 1e9) - self._rt_offset_ns if msg.timestamp else now_ns
            if self.notices is not None:
                self._answer = _Answer(frame.counter)
            self.on_sync(frame.counter, now_ns, arrival)
            self._notify_if_answered()
        elif isinstance(frame, RxPdo1):
            drive = self.drives[frame.node]
            if drive.nmt_state == HB_OPERATIONAL and frame.node in self._latch_ns:
                self._rpdo_basis[frame.node] = self._latch_ns[frame.node]
            drive.on_rpdo(frame.controlword, frame.target_torque)
        elif isinstance(frame, NmtCommand):
            for n, drive in self.drives.items():
                if frame.node in (0, n):
                    drive.on_nmt(frame.command, now_ns)
        elif isinstance(frame, Heartbeat):
            for drive in self.drives.values():
                drive.on_master_heartbeat(frame.node, now_ns, self._plant_ns())
        elif isinstance(frame, SdoFrame) and frame.to_server:
            if self.drives[frame.node].nmt_state != HB_STOPPED:  # no SDO in NMT STOPPED (CiA 301)
                deliver(self.network, msg)
        elif isinstance(frame, (TxPdo1, Emergency, SdoFrame)):
            self.counters["echo"] += 1  # frames of other nodes' roles: nothing to do for a drive
        else:
            self._bad(can_id, data, now_ns, frame.reason if isinstance(frame, Undecodable) else kind)

    def _bad(self, can_id: int, data: bytes, now_ns: int, reason: str) -> None:
        key = "unknown_id" if reason == "unknown id" else "malformed"
        self.counters[key] += 1
        node = can_id & 0x7F
        if key == "malformed" and node in self.drives:
            self.drives[node].diagnostics["malformed"] += 1
        if self.counters[key] <= 20 or self.counters[key] % 1000 == 0:  # rate-limit the log, not the count
            self._event("bad_input", f"0x{can_id:03X} [{len(data)}] {data.hex()}: {reason} "
                                     f"({self.counters[key]} {key.replace('_', ' ')} so far)")

    # ----------------------------------------------------------------- SYNC: the world moves
    def on_sync(self, counter: int | None, now_ns: int, arrival_ns: int | None = None) -> None:
        self._last_sync_ns = now_ns
        operational = [d for d in self.drives.values() if d.nmt_state == HB_OPERATIONAL]
        if not operational:
            return
        if not self.wire.active:
            self.wire.active = True
            self._event("plant", "first SYNC in operational: injections active")
        if self.t0_ns is not None and not self.lockstep:
            self.world.advance_to((now_ns - self.t0_ns) * 1e-9)
        self.injections.at(self.world.t, now_ns)
        latency = []
        for n, drive in self.drives.items():
            applied_from = self._rpdo_basis.pop(n, None) if drive.pending is not None else None
            drive.on_sync(now_ns)
            if applied_from is not None:
                latency.append((now_ns - applied_from) / 1000.0)
        if self.t0_ns is None and (not self.cfg.hold_until_enabled or all(
                d.state == State.OPERATION_ENABLED for d in self.drives.values())):
            self.t0_ns = now_ns
            self._event("plant", "physics time 0: brake released")
        if self.report is not None:
            self._report_time(now_ns)
        counts = self.world.counts()
        # the latched state is the world at now_ns (real time: physics was integrated up to it), so that
        # is the sample instant the time stamp carries, however long the integration took
        sample_ns = now_ns
        stamp_us = (round(self.world.t * 1e6) if self.lockstep else sample_ns // 1000) & 0xFFFF
        right, left = (self.drives[n] for n in self.cfg.nodes)
        self.world.command(right.torque_nm() * self.gear, left.torque_nm() * self.gear)
        inj = self.injections
        self.syncs += 1
        for n, count in zip(self.cfg.nodes, counts):
            if inj.tpdo_stopped(n):
                continue
            stale = inj.stale_tpdo(n)
            if stale is not None:
                self.wire.send(self.codec.tpdo_ids[n], stale, self.clock())
                continue
            for number, can_id, data in self.drives[n].due_tpdos(count, stamp_us, self.syncs):
                if number == 1:
                    self._latch_ns[n] = sample_ns
                    inj.tpdo_sent(n, data)
                self.wire.send(can_id, data, self.clock())
        if self.syncs % self.cfg.truth_every == 0:
            self._log_truth(counter, counts, sample_ns, max(latency) if latency else None,
                            arrival_ns if arrival_ns is not None else now_ns)
        if self.lockstep and self.t0_ns is not None:
            self._notify_if_answered()  # before the period's integration, which the firmware need not wait for
            self.world.advance(right.cycle_period_us * 1e-6)

    def _report_time(self, now_ns: int) -> None:
        if self.enabled_t is None:
            if all(d.state == State.OPERATION_ENABLED for d in self.drives.values()):
                self.enabled_t = self.world.t
                self.report("enabled", self.world.t)
                self._next_report_ns = now_ns + REPORT_EVERY_NS
        elif now_ns >= self._next_report_ns:
            self._next_report_ns = now_ns + REPORT_EVERY_NS
            self.report("time", self.world.t)

    def _log_truth(self, counter, counts, sample_ns: int, latency_us: float | None, arrival_ns: int) -> None:
        p = self.world.plant
        dt = self.world.drivetrain
        phi = p.wheel_angles()
        applied = self.world.applied_torques()
        i_r, i_l = dt.currents()
        resistance = self.setup.motor.winding_resistance
        rec = {
            "motor_current_a": [i_r, i_l], "copper_loss_w": (i_r * i_r + i_l * i_l) * resistance,
            "t": p.t, "x": p.x, "y": p.y, "theta": p.theta, "v": p.v,
            "omega": p.omega, "delta": list(self.setup.disturbance.value(p.t)),
            "tau_cmd": [dt.cmd_r, dt.cmd_l], "tau_applied": list(applied), "counts": list(counts),
            "target_permille": [self.drives[n].target_permille for n in self.cfg.nodes],
            "wheel_angle": list(phi), "sample_time_ns": sample_ns, "sync_arrival_ns": arrival_ns,
            "drive_states": [d.state.value for d in self.drives.values()]}
        # unknown values are left out, never null (runlog.schemas._optional)
        if counter is not None:
            rec["sync_counter"] = counter
        if latency_us is not None:
            rec["actuation_latency_us"] = latency_us
        self.runlog.write(self._ch_truth, self.clock(), sample_ns, rec)

    # ----------------------------------------------------------------- the loop
    def boot(self) -> None:
        now = self.clock()
        for drive in self.drives.values():
            drive.boot(now)

    def _plant_ns(self) -> int | None:
        """Lockstep: plant time [ns] (the SYNCs seen × the period), which the drives' check of the
        master's heartbeat also asks to be late (``EmulatedDrive.check_watchdogs``); None in real time."""
        return round(self.world.t * 1e9) if self.lockstep else None

    def timers(self, now_ns: int) -> None:
        """The wire's due frames and the answer notice at every call; the drives' heartbeats and
        watchdogs at a new SYNC or ``DRIVE_TIMER_NS`` after their last pass."""
        if now_ns >= self._drive_timers_ns or self.syncs != self._drive_timers_sync:
            self._drive_timers_ns, self._drive_timers_sync = now_ns + DRIVE_TIMER_NS, self.syncs
            plant_ns = self._plant_ns()
            for drive in self.drives.values():
                drive.heartbeat_due(now_ns)
                drive.check_watchdogs(now_ns, plant_ns)
        for msg in self.wire.pump(now_ns):
            now = self.clock()
            self.handle(msg, now, self.wire.held_ns(msg))
        self._notify_if_answered()

    def _idle(self, now_ns: int) -> bool:
        """Whether there is time to log: in real time, until 400 µs before the next SYNC is due
        (a drain batch may finish a chunk); in lockstep, while the firmware computes."""
        if self.lockstep or self._last_sync_ns is None:
            return True
        period_ns = self.drives[self.cfg.nodes[0]].cycle_period_us * 1000
        return now_ns < self._last_sync_ns + period_ns - 400_000

    def step(self, timeout_s: float) -> None:
        """Log in idle time, wait at most ``timeout_s`` for a frame, handle it, run the timers."""
        if self.runlog.pending and self._idle(self.clock()):
            self.runlog.drain(self._drain_batch)
            timeout_s = 0.0  # more to log: only look at the bus, do not block
        due = self.wire.next_due_ns()
        if due is not None:
            timeout_s = max(0.0, min(timeout_s, (due - self.clock()) * 1e-9))
        try:
            msg = self._recv(timeout_s)
        except can.CanError as exc:  # e.g. a datagram on the group that is not a python-can frame
            self.counters["malformed"] += 1
            self._event("bad_input", f"unreadable frame: {exc}")
            msg = None
        now = self.clock()
        timers_due = now + TIMER_PERIOD_NS
        while msg is not None:
            admitted = self.wire.admit(msg, now)
            if admitted is not None:
                self.handle(admitted, now)
            if now >= timers_due:
                # frames keep coming (a plant behind its master in lockstep on a loaded host, a
                # babbler): heartbeats, watchdogs and delayed frames must not wait for a quiet bus;
                # run before the next frame is taken, so that the log times stay in order
                self.timers(now)
                timers_due = now + TIMER_PERIOD_NS
            try:
                msg = self._recv(0.0)
            except can.CanError as exc:
                self.counters["malformed"] += 1
                self._event("bad_input", f"unreadable frame: {exc}")
                msg = None
            now = self.clock()
        self.timers(now)

    def _sync_due_in(self, now_ns: int) -> int | None:
        """Realtime: ns until the next SYNC is due (negative: overdue), None before the first."""
        if self.lockstep or self._last_sync_ns is None:
            return None
        return self._last_sync_ns + self.drives[self.cfg.nodes[0]].cycle_period_us * 1000 - now_ns

    def _spin_for_sync(self) -> None:
        """Realtime: from ``spin_us`` before the next SYNC is due, poll the bus without sleeping
        until a frame comes (at most half a period past the due time), so that the SYNC is
        answered without a wake-up from a blocking receive."""
        spin_ns = int(self.cfg.spin_us * 1000)
        if not spin_ns:
            return
        due = self._sync_due_in(self.clock())
        if due is None or due > spin_ns:
            return
        period_ns = self.drives[self.cfg.nodes[0]].cycle_period_us * 1000
        give_up = self.clock() + due + period_ns // 2
        recv, clock = self._recv, self.clock
        while clock() < give_up:
            try:
                msg = recv(0.0)
            except can.CanError as exc:
                self.counters["malformed"] += 1
                self._event("bad_input", f"unreadable frame: {exc}")
                continue
            if msg is not None:
                now = clock()
                admitted = self.wire.admit(msg, now)
                if admitted is not None:
                    self.handle(admitted, now)
                self.counters["spin_rx"] += 1
                return

    def _timeout(self) -> float:
        """How long ``step`` may block: the timer period, in real time no longer than until the
        spin window before the next SYNC."""
        due = self._sync_due_in(self.clock())
        if due is None or not self.cfg.spin_us:
            return TIMER_PERIOD_S
        period_ns = self.drives[self.cfg.nodes[0]].cycle_period_us * 1000
        if due < -period_ns // 2:
            return TIMER_PERIOD_S  # SYNC overdue (the master stalled or is gone): block, never spin
        return max(0.0, min(TIMER_PERIOD_S, (due - self.cfg.spin_us * 1000) * 1e-9))

    def run(self, should_stop: Callable[[], bool], max_wall_s: float | None = None,
            no_master_s: float | None = None) -> str:
        """Serve the bus until ``should_stop()``, ``max_wall_s`` of wall time, or ``no_master_s`` [s]
        without a master's frame (counted from the start and from each such frame); returns which."""
        self.boot()
        self.last_master_ns = start = self.clock()
        end = None if max_wall_s is None else start + int(max_wall_s * 1e9)
        quiet_ns = None if not no_master_s else int(no_master_s * 1e9)
        realtime = not self.lockstep
        while self.running and not should_stop():
            if realtime:
                self._spin_for_sync()
                self.step(self._timeout())
            else:
                self.step(TIMER_PERIOD_S)
            now = self.clock()
            if end is not None and now >= end:
                return "wall-time limit reached"
            if quiet_ns is not None and now - self.last_master_ns >= quiet_ns:
                return f"no master on the bus for {no_master_s:g} s"
        return "stopped"

    def summary(self) -> dict:
        notices = {"sent": self.notices.sent, "failed": self.notices.failed} if self.notices else None
        return {"syncs": self.syncs, "physics_time_s": self.world.t, **self.counters, "realtime": self.granted,
                "eds": str(self.eds), "drive_features": self.features, "scaling": self.scaling,
                "lockstep_notices": notices,
                "drives": {n: {"state": d.state.value, "nmt": d.nmt_state, **d.diagnostics}
                           for n, d in self.drives.items()},
                "faulted": [n for n, d in self.drives.items() if d.state == State.FAULT]}
