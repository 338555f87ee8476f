"""The firmware: bring-up, then the cyclic executive  read → update → write  at a fixed rate.

Each cycle k (realtime: woken at the absolute deadline k·T on the monotonic clock; lockstep: as
soon as cycle k−1 is done):

* **read** — (realtime, or after a cycle that lacked a TPDO) take every frame already received:
  a TPDO among them answers an earlier SYNC, so it is late and never this cycle's sample; send
  SYNC (counter 1…240), the drives latch their encoders; wait a bounded budget for a fresh TPDO1
  of each drive (``intake.SampleIntake``), encoding the MCAP queue meanwhile;
* **update** — supervision (``supervisor.Supervisor``: statusword, EMCY, heartbeats, the time a
  drive's samples have been lost — predicted through, FAULT only after ``tpdo_loss_ms``), then by
  mode: RUNNING the digital control step (``controller.digital_step``: unwrap, estimate or
  predict, control) and quantisation to ‰ of rated torque; READY the CiA 402 enable walk; FAULT
  quick stop; STOPPING disable; all but RUNNING with zero torque;
* **write** — RPDO1 to each drive (applied at SYNC k+1), the master heartbeat, the cycle record.

Overrun policy (realtime): a cycle that finishes after the next deadline is a miss; the next
cycle starts at the next deadline still in the future, the skipped ones are counted, and the
executive never bursts to catch up.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import canopen

from bus import cia402, cob_id
from bus.canopen_link import network_on
from bus.cia301 import HB_BOOTUP, HB_OPERATIONAL, NMT_STOP
from bus.cia402 import State, decode_state
from bus.codecs import (
    Emergency,
    Heartbeat,
    SdoFrame,
    TxPdo1,
    Undecodable,
    codecs_from_od,
    encode_heartbeat,
    encode_sync,
)
from bus.lockstep_notice import NoticeReceiver
from bus.object_dictionary import EDS_PATH, drive_features, load_od
from bus.transport import data_sender, frame_receiver
from controller.config import ControllerConfig
from controller.digital_step import DigitalControlStep
from controller.model import RobotModel
from controller.reference_config import ReferenceConfig, build_reference
from firmware_sim.bring_up import BringUpError, DriveScaling, bring_up
from firmware_sim.config import FirmwareConfig
from firmware_sim.intake import LATE, Sample, SampleIntake
from firmware_sim.mavlink_link import MavlinkLink, VehicleState, load_signing_key
from firmware_sim.params import ParameterBridge
from firmware_sim.records import cycle_msg, gap_msg, ref_msg, state_msg
from firmware_sim.safety import Mode, SafetyMachine
from firmware_sim.supervisor import Gap, Supervisor
from host_realtime import gc_off_hot_path, gc_restore, request_realtime
from runlog.records import can_frame_record, pose_msg, stamped_frame_record, tf_msg
from runlog.schemas import (
    CAN_FRAME,
    CONTROLLER_STATE,
    FIRMWARE_CYCLE,
    FIRMWARE_GAP,
    FOXGLOVE_FRAME_TRANSFORM,
    FOXGLOVE_POSE_IN_FRAME,
    REFERENCE,
)
from runlog.writer import REALTIME_DRAIN_BATCH, NullLog, RunLog, drain_batch

POSE_EVERY = 10        # cycles between Foxglove pose messages
GAPS_IN_SUMMARY = 20   # the first gaps listed in the summary (all are in the MCAP)


@dataclass
class FirmwareSetup:
    """Everything the firmware process is built from (validated configuration objects)."""

    firmware: FirmwareConfig
    controller: ControllerConfig
    model: RobotModel
    reference: ReferenceConfig
    initial_pose: tuple[float, float, float]


class Firmware:
    """The CANopen master and controller on ``bus``."""

    def __init__(self, setup: FirmwareSetup, bus: can.BusABC, runlog: RunLog | NullLog | None = None,
                 clock: Callable[[], int] = time.monotonic_ns,
                 progress: Callable[[float, str], None] | None = None,
                 notices: NoticeReceiver | None = None) -> None:
        """``notices``: in lockstep, the plant's answer notices (bus/lockstep_notice.py): a drive
        whose TPDO the plant did not send is not waited for."""
        self.progress = progress
        self._next_progress_ns = 0
        self.setup = setup
        self.cfg = cfg = setup.firmware
        self.bus = bus
        self._send_data = data_sender(bus)
        self._recv = frame_receiver(bus)
        self.clock = clock
        self.runlog = runlog or NullLog()
        self.realtime = cfg.mode == "realtime"
        # messages encoded per look at the bus while waiting for TPDOs: in real time few, so that a TPDO
        # is taken within microseconds; in lockstep the plant needs some 50 µs to answer a SYNC, time
        # for a cycle's whole log (each look at an empty socket is a failed receive)
        self._drain_batch = drain_batch(lockstep=not self.realtime)
        self.nodes = cfg.nodes
        self.notices = None if self.realtime else notices
        self._answered: frozenset[int] | None = None  # the TPDOs the plant says answer this SYNC
        self._answers_in: set[int] = set()            # those of this SYNC's TPDOs received (not late)
        eds = Path(cfg.eds) if cfg.eds else EDS_PATH
        od = load_od(self.nodes[0], eds)
        self.eds = eds
        # what this drive's EDS lacks, this run does without (docs/real-drives.md), named in the summary
        self.features = drive_features(od)
        self.codec = codecs_from_od(od, self.nodes)
        # the drives' other PDOs (TPDO2…4 of the predefined connection set): sent by drives that map
        # velocity or torque there, not used by this firmware, counted apart from unknown frames
        self._other_pdo_ids = frozenset(base + n for n in self.nodes for base in (0x280, 0x380, 0x480))
        self.network = network_on(bus)
        self.remotes: dict[int, canopen.RemoteNode] = {}
        for n in self.nodes:
            node = canopen.RemoteNode(n, load_od(n, eds))
            self.network.add_node(node)
            self.remotes[n] = node
        self.safety = SafetyMachine(self._on_mode)
        self.intake = SampleIntake(self.nodes, round(1e6 / cfg.rate_hz), self.realtime)
        self.supervisor = Supervisor(self.nodes, self.safety, cfg.tpdo_loss_ms, cfg.drive_heartbeat_timeout_ms,
                                     cfg.missing_tpdo_limit, self._on_gap)
        self.scaling: dict[int, DriveScaling] = {}
        self.exit_reason = ""
        self.counters = {"cycles": 0, "misses": 0, "skipped": 0, "predicted": 0,
                         "emcy": 0, "malformed": 0, "unknown_id": 0, "echo": 0, "other_pdo": 0,
                         # TPDO waits that ended with a drive missing: at the deadline, or (lockstep) on
                         # the plant's word that it sent no more (bus/lockstep_notice.py)
                         "tpdo_wait_timeouts": 0, "tpdo_waits_ended_by_notice": 0}
        self.granted: dict[str, str] = {}
        # python-can receive stamps are CLOCK_REALTIME seconds; the records' clock is the monotonic one
        self._rt_offset_ns = time.time_ns() - time.monotonic_ns()
        self._late: tuple = ()   # this cycle's late TPDOs (SampleIntake.late_taken), for its record
        self.late_only_cycles = {n: 0 for n in self.nodes}   # cycles a drive gave late answers only
        # per RUNNING cycle, kept without logging (for logging on/off comparisons) [ns]
        self._wake_lat = array("q")
        self._compute = array("q")
        self._sync_counter = 0
        self._lacked_tpdo = False
        self._next_hb_ns = 0
        self._bench_ns = 0  # lockstep: this cycle's bench time (cycle × period) [ns]
        self._mode_cycles = 0
        self.t_traj = 0.0
        self._t_us = 0  # trajectory time of the last fresh sample in whole µs (the drives' stamps), exact
        self._cycle, self._sync_ns = 0, 0  # this cycle: its number, when its SYNC went out (master clock) [ns]
        self._measured_at = (0, 0)  # the last fresh sample used: its cycle and its SYNC's send time [ns]
        self.step: DigitalControlStep | None = None
        self.traj = build_reference(setup.reference)
        self.armed = not cfg.require_arm
        self._start_requested = not cfg.require_arm
        self._restart_pose: tuple[float, float, float] | None = None
        self._last_out = None
        self.mav: MavlinkLink | None = None
        self._next_mav_ns = 0
        self.params = ParameterBridge(lambda: self.setup.controller, self._set_controller_cfg,
                                      lambda: self.step.controller if self.step else None,
                                      lambda: self.cfg, self._set_firmware_cfg)
        if cfg.mavlink:
            self.mav = MavlinkLink(cfg.mavlink_address, cfg.mavlink_port, cfg.mavlink_allow_remote,
                                   cfg.mavlink_system_id, cfg.mavlink_component_id, cfg.mavlink_telemetry_hz,
                                   self.params.params(), self._vehicle_state, self._command, self._log,
                                   load_signing_key(cfg.mavlink_signing_key) if cfg.mavlink_signing_key else None)
        self._ch = {name: self.runlog.channel(topic, schema) for name, topic, schema in (
            ("cycle", "/firmware/cycle", FIRMWARE_CYCLE), ("state", "/controller/state", CONTROLLER_STATE),
            ("ref", "/reference", REFERENCE), ("frames", "/can/frames", CAN_FRAME),
            ("pose", "/robot/pose", FOXGLOVE_POSE_IN_FRAME), ("ref_pose", "/reference/pose", FOXGLOVE_POSE_IN_FRAME),
            ("tf", "/tf", FOXGLOVE_FRAME_TRANSFORM), ("gap", "/firmware/gap", FIRMWARE_GAP))}

    # ----------------------------------------------------------------- configuration in force
    def _set_controller_cfg(self, cfg: ControllerConfig) -> None:
        self.setup.controller = cfg

    def _set_firmware_cfg(self, cfg: FirmwareConfig) -> None:
        self.cfg = cfg
        sup = self.supervisor
        sup.tpdo_loss_ns = round(cfg.tpdo_loss_ms * 1e6)
        sup.heartbeat_timeout_ns = round(cfg.drive_heartbeat_timeout_ms * 1e6)
        sup.missing_tpdo_limit = cfg.missing_tpdo_limit

    # ----------------------------------------------------------------- logging helpers
    def _log(self, level: str, text: str) -> None:
        self.runlog.log(self.clock(), level, text, "/firmware/log")

    def _on_gap(self, gap: Gap) -> None:
        self.runlog.write_later(self._ch["gap"], gap.t_ns, gap.t_ns, gap_msg, gap.record())

    def _on_mode(self, old: Mode, new: Mode, why: str) -> None:
        self._mode_cycles = 0
        text = f"{old.value} -> {new.value}" + (f": {why}" if why else "")
        self._log("error" if new == Mode.FAULT else "info", text)
        if self.mav is not None:
            from pymavlink.dialects.v20 import common as mav2

            self.mav.statustext(mav2.MAV_SEVERITY_CRITICAL if new == Mode.FAULT else mav2.MAV_SEVERITY_INFO, text)

    # ----------------------------------------------------------------- MAVLink: state, commands
    def _vehicle_state(self) -> VehicleState:
        x, y, th, v, w = self.step.state if self.step else (*self.setup.initial_pose, 0.0, 0.0)
        out = self._last_out
        return VehicleState(self.safety.mode.value, self.armed, (x, y, th), (v, w),
                            (out.e1, out.e2, out.e3) if out else (0.0, 0.0, 0.0),
                            (out.k1, out.k2, out.k3) if out else tuple(self.setup.controller.k_initial),
                            (out.f1, out.f2) if out else (0.0, 0.0), self.safety.cause)

    def _command(self, command: int, param1: float) -> int:
        from pymavlink.dialects.v20 import common as mav2

        mode = self.safety.mode
        if command == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
            if param1 >= 0.5:
                if mode not in (Mode.READY, Mode.RUNNING):
                    return mav2.MAV_RESULT_DENIED
                self.armed = True
                return mav2.MAV_RESULT_ACCEPTED
            self.armed = False
            if mode in (Mode.RUNNING, Mode.READY):
                self.safety.go(Mode.STOPPING, "disarmed")
                self.exit_reason = self.exit_reason or "disarmed"
            return mav2.MAV_RESULT_ACCEPTED
        if command == mav2.MAV_CMD_MISSION_START:
            if not (self.armed and mode == Mode.READY):
                return mav2.MAV_RESULT_DENIED
            self._start_requested = True
            return mav2.MAV_RESULT_ACCEPTED
        if command == mav2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and param1 == 1:
            if mode != Mode.FAULT:
                return mav2.MAV_RESULT_DENIED
            self._reset()
            return mav2.MAV_RESULT_ACCEPTED
        return mav2.MAV_RESULT_UNSUPPORTED

    def _reset(self) -> None:
        """FAULT → INIT → READY: the drives are walked to OPERATION ENABLED again (fault reset
        first); the estimator restarts from the pose odometry last had."""
        if not self.safety.reset():
            return
        if self.step is not None:
            self._restart_pose = self.step.state[:3]
        self.step = None
        self.intake.reset()
        self.supervisor.close_all()
        self.supervisor.reset()
        self.armed = not self.cfg.require_arm
        self._start_requested = not self.cfg.require_arm
        self.safety.go(Mode.READY, "reset: walking the drives to OPERATION ENABLED")

    # ----------------------------------------------------------------- read
    def _frame(self, can_id: int, data: bytes, direction: str, t_ns: int, kind: str, rx_stamp: float = 0.0) -> None:
        """``rx_stamp``: a received frame's python-can time stamp (0: none), logged as ``kernel_rx_ns``."""
        self.runlog.write_later(self._ch["frames"], t_ns, t_ns, stamped_frame_record, can_id, data, direction, t_ns,
                                kind, "firmware", rx_stamp, self._rt_offset_ns)

    def _send(self, can_id: int, data: bytes, kind: str) -> int:
        self._send_data(can_id, data)
        t = self.clock()
        self.runlog.write_later(self._ch["frames"], t, t, can_frame_record, can_id, data, "tx", t, kind, "firmware")
        return t

    def _collect(self, deadline_ns: int, running: bool, rest_ns: int | None = None) -> dict[int, Sample]:
        """Frames until a fresh TPDO of every drive arrived or ``deadline_ns`` passed; ``rest_ns``:
        once the first drive answered, wait at most this much longer for the others."""
        intake, runlog, notices = self.intake, self.runlog, self.notices
        while not intake.complete:
            if self._answered is not None and self._answered <= self._answers_in:
                self.counters["tpdo_waits_ended_by_notice"] += 1
                break  # every TPDO the plant sent for this SYNC is in: the others were dropped
            now = self.clock()
            if rest_ns is not None and intake.fresh:
                deadline_ns, rest_ns = min(deadline_ns, now + rest_ns), None
            if now >= deadline_ns:
                # what the socket holds now is the cycle's too, as a controller reads its receive FIFO at
                # its deadline: a TPDO that came while the loop encoded a log chunk (or lost its CPU) is
                # in time, only not yet read
                self._take_queued(running)
                if not intake.complete:
                    self.counters["tpdo_wait_timeouts"] += 1
                break
            timeout = (deadline_ns - now) * 1e-9
            if runlog.drain(self._drain_batch):
                timeout = 0.0  # keep encoding while the bus is quiet, never block on the log
            if notices is not None and timeout > 0.0:  # (while the log drains, the notice waits)
                frame_in, notice_in = notices.wait(self.bus.fileno(), timeout)
                if notice_in:
                    self._take_notices()
                if not frame_in:
                    continue
                timeout = 0.0
            try:
                msg = self._recv(timeout)
            except can.CanError:
                self.counters["malformed"] += 1
                continue
            if msg is not None:
                self._on_frame(msg, self.clock(), running)
        return intake.fresh

    def _queued(self, limit: int = 32) -> Iterator[can.Message]:
        """The frames queued on the bus now, without waiting: at most ``limit`` (a babbling node
        cannot hold the cycle); an unreadable one is counted and skipped."""
        for _ in range(limit):
            try:
                msg = self._recv(0.0)
            except can.CanError:
                self.counters["malformed"] += 1
                continue
            if msg is None:
                return
            yield msg

    def _take_queued(self, running: bool) -> None:
        """The frames queued on the bus now, until every drive's sample is in."""
        for msg in self._queued():
            self._on_frame(msg, self.clock(), running)
            if self.intake.complete:
                return

    def _take_notices(self) -> None:
        """The plant's answer notices queued now; the one for this cycle's SYNC is kept."""
        for counter, cob_ids in self.notices.take():
            if counter == self._sync_counter:
                self._answered = cob_ids

    def _on_frame(self, msg: can.Message, now: int, running: bool, early: bool = False) -> None:
        """One received frame (``early``: taken before this cycle's SYNC went out, so no sample of it)."""
        frame = self.codec.decode(msg.arbitration_id, msg.data)
        if isinstance(frame, TxPdo1):
            self._frame(msg.arbitration_id, bytes(msg.data), "rx", now, "TxPdo1", msg.timestamp)
            judged = self.intake.offer(frame.node, frame.statusword, frame.position, frame.sample_time_us, now,
                                       running, early, msg.timestamp)
            if not early and judged != LATE:  # an answer to this SYNC (fresh, stale or repeated)
                self._answers_in.add(msg.arbitration_id)
        elif isinstance(frame, Emergency):
            self._frame(msg.arbitration_id, bytes(msg.data), "rx", now, "Emergency")
            if frame.error_code:
                self.counters["emcy"] += 1
                self.supervisor.report(f"EMCY 0x{frame.error_code:04X} from drive {frame.node} (error register "
                                       f"0x{frame.error_register:02X})")
        elif isinstance(frame, Heartbeat):
            if frame.node in self.supervisor.drives:
                self.supervisor.heartbeat(frame.node, now, self._bench_time())
                if frame.state == HB_BOOTUP and self.safety.mode == Mode.RUNNING:
                    self.supervisor.report(f"drive {frame.node} rebooted (boot-up message)")
            else:
                self.counters["echo"] += 1  # our own heartbeat back from udp_multicast
        elif isinstance(frame, Undecodable) and msg.arbitration_id in self._other_pdo_ids:
            self.counters["other_pdo"] += 1
        elif isinstance(frame, Undecodable):
            self.counters["unknown_id" if frame.reason == "unknown id" else "malformed"] += 1
            if not early:  # a corrupted TPDO still answered this SYNC
                self._answers_in.add(msg.arbitration_id)
        elif isinstance(frame, SdoFrame):
            pass
        else:
            self.counters["echo"] += 1  # SYNC, RPDO, NMT: our own frames handed back (python-can #1349)

    def _take_late_frames(self, limit: int = 32) -> None:
        """Handle the frames received before this cycle's SYNC goes out (at most ``limit``, so that
        a babbling node cannot hold the cycle). A TPDO among them answers an earlier SYNC: were it
        taken as this cycle's sample, the answer to this SYNC would wait in the socket for the next
        cycle, and that drive would stay one sample behind the other for good."""
        self.intake.begin_early()
        for msg in self._queued(limit):
            self._on_frame(msg, self.clock(), running=False, early=True)

    def _read(self, k: int) -> tuple[int, dict[int, Sample]]:
        """SYNC out, this cycle's samples in; returns the SYNC's send time and the samples."""
        if self.realtime or self._lacked_tpdo:
            self._take_late_frames()
        self._bench_ns = k * self.cfg.period_ns
        self._sync_counter = self._sync_counter % 240 + 1
        self._answered, self._answers_in = None, set()
        sync_ns = self._sync_ns = self._send(cob_id.SYNC, encode_sync(self._sync_counter), "Sync")
        self._cycle = k
        self.intake.begin(sync_ns // 1000)
        cfg, mode = self.cfg, self.safety.mode
        if self.realtime:
            budget, rest = int(cfg.period_ns * cfg.tpdo_budget), None
        else:
            # lockstep has no deadline: a plant that the host stalled is waited for (its answer
            # is this cycle's sample, as in an unstalled run); once one drive answered, the plant
            # is running, and a drive that stays silent is missing
            budget, rest = int(cfg.lockstep_answer_timeout_s * 1e9), int(cfg.lockstep_tpdo_timeout_s * 1e9)
        if mode in (Mode.FAULT, Mode.STOPPING):
            budget = min(budget, 20_000_000)  # zero torque is going out anyway; do not wait on a dead drive
        return sync_ns, self._collect(sync_ns + budget, mode == Mode.RUNNING, rest)

    # ----------------------------------------------------------------- update
    def _supervise(self, samples: dict[int, Sample], k: int, sync_ns: int) -> None:
        intake = self.intake
        # supervision time: the master's clock in real time, the bench's own time in lockstep
        t = sync_ns if self.realtime else self._bench_ns
        self.supervisor.check(samples, intake.late_seen, intake.stale_seen, t, sync_ns, k, self.clock(),
                              intake.late_fault, self._bench_time())
        self._late = tuple(intake.late_taken)
        for n in intake.late_seen.difference(samples):
            self.late_only_cycles[n] += 1
        intake.end()

    def _update(self, samples: dict[int, Sample], k: int) -> None:
        """By mode: control, enable walk, quick stop or disable; sets every drive's controlword and torque."""
        mode = self.safety.mode
        self._mode_cycles += 1
        sup = self.supervisor
        if mode == Mode.READY:
            # a cycle without a drive's sample neither starts the run nor counts against the enable
            # walk (a drive that is gone is the loss and heartbeat supervision's to find)
            enabled = sup.walk_to_enabled(samples)
            if enabled and len(samples) == len(self.nodes) and self.armed and self._start_requested:
                self.safety.go(Mode.RUNNING, "both drives in OPERATION ENABLED")
                self._control(samples, k)
            elif not enabled and self._mode_cycles > self.cfg.enable_cycles:
                states = {n: decode_state(d.statusword) for n, d in sup.drives.items()}
                self.safety.fault(f"drives not enabled after {self.cfg.enable_cycles} cycles: {states}", k)
        elif mode == Mode.RUNNING:
            self._control(samples if len(samples) == len(self.nodes) else None, k)
            if self.t_traj >= self.cfg.duration_s and self.safety.mode == Mode.RUNNING:
                self.safety.go(Mode.STOPPING, f"trajectory done at t = {self.t_traj:.3f} s")
                self.exit_reason = self.exit_reason or f"run complete ({self.t_traj:.3f} s)"
        if self.safety.mode == Mode.FAULT:
            sup.zero_torque(cia402.CMD_QUICK_STOP)
            if self._mode_cycles >= self.cfg.fault_hold_cycles and not self.cfg.require_arm:
                self.safety.go(Mode.STOPPING, "fault hold time over")
        elif self.safety.mode == Mode.STOPPING:
            sup.zero_torque(cia402.CMD_DISABLE_VOLTAGE)

    def _start_running(self, samples: dict[int, Sample]) -> None:
        """The first sample with both drives enabled is trajectory time 0."""
        right, left = self.nodes
        c = self.setup.controller
        # synchronous RPDOs: a torque sent in cycle k is applied at SYNC k+1
        self.step = DigitalControlStep(c, self.setup.model, self.traj, self.scaling[right].counts_per_wheel_rev,
                                       1.0 / self.cfg.rate_hz, self._restart_pose or self.setup.initial_pose,
                                       (samples[right].position, samples[left].position),
                                       (self.scaling[right].polarity, self.scaling[left].polarity), delay_samples=1)
        self.t_traj = 0.0
        self._t_us = 0
        self._measured_at = (self._cycle, self._sync_ns)
        self.intake.mark_used(samples)

    def _measure(self, samples: dict[int, Sample]):
        """The state from a fresh sample, with the sample interval measured by the drives' stamps."""
        stamp, last = samples[self.nodes[0]].stamp_us, self.intake.last_stamp[self.nodes[0]]
        dt_us = ((stamp - last) & 0xFFFF) if stamp is not None and last is not None else 0
        # the stamps are 16-bit µs (0x2001): they wrap every 65.536 ms, so after a gap that long the
        # whole wraps are those the master's own clock says passed between the two samples' SYNCs —
        # in real time the time between their sending (a host stall or a skipped period is in it,
        # wherever it fell in the cycle: the drives' clocks ran through it), in lockstep the periods
        # (bench time: one per SYNC)
        cycle0, sync0 = self._measured_at
        elapsed_us = ((self._sync_ns - sync0) // 1000 if self.realtime
                      else (self._cycle - cycle0) * self.cfg.period_ns // 1000)
        if dt_us and elapsed_us > 0x8000:
            dt_us += round((elapsed_us - dt_us) / 0x10000) * 0x10000
        self._measured_at = (self._cycle, self._sync_ns)
        dt = dt_us * 1e-6 if dt_us else 1.0 / self.cfg.rate_hz
        self.intake.mark_used(samples)
        right, left = self.nodes
        counts = self.step.counts(samples[right].position, samples[left].position)
        self._t_us += dt_us or round(dt * 1e6)
        self.t_traj = self._t_us * 1e-6
        return self.step.measure(*counts, self.t_traj, dt)

    def _control(self, samples: dict[int, Sample] | None, cycle: int) -> None:
        """One control step: on a fresh sample of both drives, or predicted when ``samples`` is None."""
        right, left = self.nodes
        if self.step is None:
            self._start_running(samples)
            state = self.step.state
        elif samples is None:
            state = self.step.predict()
            self.counters["predicted"] += 1
        else:
            state = self._measure(samples)
        step = self.step
        x, y, th, v, w = state
        if 0.0 <= self.cfg.nan_test_time_s <= self.t_traj:
            v = math.nan
        out = step.control((x, y, th, v, w))
        if not all(math.isfinite(q) for q in (out.tau_r, out.tau_l, out.e1, out.e2, out.e3, v, w)):
            self.supervisor.zero_torque()
            self.safety.fault(f"non-finite value in the control path at t = {self.t_traj:.4f} s "
                              f"(τ = {out.tau_r}, {out.tau_l}; V = {v}, {w})", cycle)
            return
        self._last_out = out
        sr, sl = self.scaling[right], self.scaling[left]
        pr, pl = sr.permille(out.tau_r), sl.permille(out.tau_l)
        tq = (sr.wheel_torque(pr), sl.wheel_torque(pl))
        step.advance(out, tq[0], tq[1])
        dr, dl = self.supervisor.drives[right], self.supervisor.drives[left]
        dr.controlword = dl.controlword = cia402.CMD_ENABLE_OPERATION
        dr.torque_permille, dl.torque_permille = pr, pl
        if samples is None:
            return  # a predicted step is not a sample: the logs hold measured samples only
        now = self.clock()
        ref = step.reference()
        log = self.runlog
        log.write_later(self._ch["state"], now, now, state_msg, self.t_traj, out, v, w, x, y, th, tq, pr, pl)
        log.write_later(self._ch["ref"], now, now, ref_msg, self.t_traj, ref)
        if cycle % POSE_EVERY == 0:
            log.write_later(self._ch["pose"], now, now, pose_msg, now, x, y, th)
            log.write_later(self._ch["ref_pose"], now, now, pose_msg, now, ref.x, ref.y, ref.theta)
            log.write_later(self._ch["tf"], now, now, tf_msg, now, x, y, th)

    # ----------------------------------------------------------------- write
    def _bench_time(self) -> int | None:
        """Lockstep: this cycle's bench time [ns], on which a drive's heartbeat must be late as well
        as on the clock to count as lost (``Supervisor.heartbeat_lost``); None in real time."""
        return None if self.realtime else self._bench_ns

    def _heartbeat(self, now: int) -> None:
        if now >= self._next_hb_ns:
            self._send(cob_id.heartbeat(cob_id.MASTER_NODE_ID), encode_heartbeat(HB_OPERATIONAL), "Heartbeat")
            self._next_hb_ns = now + self.cfg.heartbeat_ms * 1_000_000

    def _write(self) -> int:
        """RPDO1 to each drive; returns when the last went out."""
        rpdo_ns = 0
        for n, d in self.supervisor.drives.items():
            rpdo_ns = self._send(self.codec.rpdo_ids[n], self.codec.encode_rpdo(d.controlword, d.torque_permille),
                                 "RxPdo1")
        self._heartbeat(rpdo_ns)
        return rpdo_ns

    # ----------------------------------------------------------------- one cycle
    def cycle(self, k: int, deadline_ns: int, wake_ns: int) -> int:
        """One control cycle: read → update → write; returns the time the RPDOs went out."""
        mode = self.safety.mode
        sync_ns, samples = self._read(k)
        t_compute = self.clock()
        self._supervise(samples, k, sync_ns)
        self._update(samples, k)
        compute_ns = self.clock() - t_compute
        rpdo_ns = self._write()
        self._account(k, mode, deadline_ns, wake_ns, sync_ns, samples, rpdo_ns, compute_ns)
        return rpdo_ns

    def _account(self, k, mode, deadline_ns, wake_ns, sync_ns, samples, rpdo_ns, compute_ns) -> None:
        period = self.cfg.period_ns
        tpdo_rx = tuple(samples[n].arrival_ns if n in samples else None for n in self.nodes)
        tpdo_stamps = tuple(samples[n].stamp_us if n in samples else None for n in self.nodes)
        miss = self.realtime and rpdo_ns > deadline_ns + period
        missing = [n for n in self.nodes if n not in samples]
        self._lacked_tpdo = bool(missing)
        stamps = [samples[n].stamp_us for n in self.nodes if n in samples]
        age = None
        if stamps and self.realtime:
            age = ((rpdo_ns // 1000) - max(stamps)) & 0xFFFF
        self.counters["cycles"] += 1
        self.counters["misses"] += miss
        if mode == Mode.RUNNING:
            self._wake_lat.append(wake_ns - deadline_ns)
            self._compute.append(compute_ns)
        self.runlog.write_later(self._ch["cycle"], rpdo_ns, wake_ns, cycle_msg, k, deadline_ns, wake_ns, sync_ns,
                                tpdo_rx, tpdo_stamps, rpdo_ns, compute_ns, miss, tuple(missing), age,
                                self._late, self._rt_offset_ns)

    # ----------------------------------------------------------------- the run
    def _stopped(self) -> bool:
        return all(decode_state(d.statusword) in (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.FAULT,
                                                  None)
                   for d in self.supervisor.drives.values())

    def run(self, should_stop: Callable[[], bool]) -> int:
        """Bring up, run the cycles, shut down; returns the exit status (0 ok, 1 fault)."""
        cfg = self.cfg
        if self.realtime:
            self.granted = request_realtime(cfg.rt_priority, cfg.cpu, cfg.lock_memory)
            self._log("info", f"real-time: {self.granted}")
        try:
            self.scaling = bring_up(self.network, self.bus, self.remotes, cfg, self._log)
        except BringUpError as exc:
            self.safety.fault(f"bring-up: {exc}")
            self.exit_reason = f"FAULT: bring-up: {exc}"
            return 1
        self.supervisor.start_heartbeats(self.clock(), self._bench_time())
        self.safety.go(Mode.READY, "drives configured, NMT operational")
        gc_off_hot_path()
        try:
            self._loop(should_stop)
        finally:
            gc_restore()
            self.supervisor.close_all()
            self.network.nmt.send_command(NMT_STOP)
            if self.mav is not None:
                self.mav.service(self.clock())  # the last STATUSTEXT
                self.mav.close()
        if self.safety.cause:
            self.exit_reason = f"FAULT: {self.safety.cause}"
            return 1
        return 0

    def _loop(self, should_stop: Callable[[], bool]) -> None:
        period = self.cfg.period_ns
        k = 0
        deadline = self.clock() + period
        stop_cycles = 0
        while True:
            if self.realtime:
                self._wait_until(deadline)
                wake = self.clock()
            else:
                wake = deadline = self.clock()
            rpdo_ns = self.cycle(k, deadline, wake)
            k += 1
            if self.mav is not None and (self.realtime or rpdo_ns >= self._next_mav_ns):
                # idle time: in lockstep every 2 ms of wall time, in real time after every cycle
                self._next_mav_ns = rpdo_ns + 2_000_000
                if not self.realtime or self.clock() < deadline + self.cfg.period_ns - 400_000:
                    self.mav.service(self.clock())
            if self.progress is not None and rpdo_ns >= self._next_progress_ns:
                self._next_progress_ns = rpdo_ns + 250_000_000
                self.progress(self.t_traj, self.safety.mode.value)
            if should_stop() and self.safety.mode in (Mode.INIT, Mode.READY, Mode.RUNNING, Mode.FAULT):
                self.safety.go(Mode.STOPPING, "stop requested")
                self.exit_reason = self.exit_reason or "stopped by signal"
            if self.safety.mode == Mode.STOPPING:
                stop_cycles += 1
                if (stop_cycles > 2 and self._stopped()) or stop_cycles > 20:
                    self.safety.go(Mode.STOPPED, "drives disabled" if self._stopped() else "drives did not report")
                    break
            if self.realtime:
                deadline += period
                now = self.clock()
                if now > deadline:  # overrun: skip to the next deadline in the future, no burst
                    skipped = (now - deadline) // period + 1
                    self.counters["skipped"] += skipped
                    deadline += skipped * period
                # the RPDOs' echoes and anything late are taken now, not between the next wake and its SYNC
                self._take_late_frames()
                # log in the idle part of the cycle; a batch may finish a chunk (zstd, a few hundred µs),
                # so none is started closer than 400 µs plus the spin window to the next deadline
                margin = 400_000 + int(self.cfg.spin_us * 1000)
                while self.runlog.pending and self.clock() < deadline - margin:
                    self.runlog.drain(REALTIME_DRAIN_BATCH)

    def _wait_until(self, deadline_ns: int) -> None:
        """Sleep to ``spin_us`` before the deadline, then spin on the monotonic clock."""
        spin = int(self.cfg.spin_us * 1000)
        clock = self.clock
        rest = deadline_ns - spin - clock()
        if rest > 0:
            time.sleep(rest * 1e-9)
        while clock() < deadline_ns:
            pass

    @staticmethod
    def _pct_us(values: array) -> dict | None:
        if not values:
            return None
        v = sorted(values)
        n = len(v)
        return {"p50": v[n // 2] / 1e3, "p99": v[min(n - 1, int(n * 0.99))] / 1e3,
                "p999": v[min(n - 1, int(n * 0.999))] / 1e3, "max": v[-1] / 1e3}

    def _gap_summary(self) -> dict:
        gaps = self.supervisor.gaps()
        return {"count": len(gaps), "cycles_predicted": sum(g.cycles_predicted for g in gaps),
                "max_us": max((g.length_us for g in gaps), default=0),
                "window_ms": self.supervisor.tpdo_loss_ns / 1e6,
                "first": [g.record() for g in gaps[:GAPS_IN_SUMMARY]]}

    def summary(self) -> dict:
        wake = (self._pct_us(self._wake_lat) if self.realtime
                else "does not apply (lockstep: each cycle starts when the last is done)")
        return {"mode": self.safety.mode.value, "cause": self.safety.cause, "fault_cycle": self.safety.fault_cycle,
                "t": self.t_traj, **self.counters, **self.supervisor.counters, **self.intake.counters,
                "late_only_cycles": dict(self.late_only_cycles),
                "gaps": self._gap_summary(), "mavlink": self.mav.counters if self.mav else None,
                "wake_latency_us": wake, "compute_us": self._pct_us(self._compute),
                "lockstep_notices": ({"received": self.notices.received, "malformed": self.notices.malformed}
                                     if self.notices else None),
                "realtime": self.granted,
                "eds": str(self.eds), "drive_features": self.features,
                "drives": {n: (decode_state(d.statusword).value if decode_state(d.statusword) else hex(d.statusword))
                           for n, d in self.supervisor.drives.items()}}
