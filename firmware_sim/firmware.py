"""The firmware: bring-up, then the fixed-rate cycle  SYNC → TPDOs → estimate → control → RPDOs.

Each cycle k (realtime: woken at the absolute deadline k·T on the monotonic clock; lockstep: as
soon as cycle k−1 is done):

1. (realtime, or after a cycle that lacked a TPDO) take every frame already received — in real
   time most of them in the idle time of the cycle before: a TPDO among them answers an earlier
   SYNC, so it is late and never this cycle's sample; then send SYNC (counter 1…240); the drives
   latch their encoders;
2. wait a bounded budget for a *fresh* TPDO1 of each drive (a TPDO whose sample time stamp
   0x2001 repeats the last one is stale and not used); the time spent waiting is used to encode
   the MCAP queue;
3. RUNNING: odometry and wheel-rate estimation from the unwrapped counts with the sample interval
   measured by the drives' stamps, the controller, quantisation to ‰ of rated torque; other modes:
   the CiA 402 walk (READY), quick stop (FAULT), disable (STOPPING), all with zero torque;
4. send RPDO1 to each drive (applied by the drives at SYNC k+1);
5. account the cycle (wake latency, compute time, miss) and log it.

Overrun policy (realtime): a cycle that finishes after the next deadline is a miss; the next
cycle starts at the next deadline still in the future, the skipped ones are counted, and the
executive never bursts to catch up.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import canopen

from bus import cia402, cob_id
from bus.canopen_link import network_on
from bus.cia402 import State, decode_state
from bus.codecs import (
    NMT_STOP,
    DecodeError,
    Emergency,
    Heartbeat,
    SdoFrame,
    TxPdo1,
    codecs_from_od,
    encode_heartbeat,
    encode_sync,
)
from bus.object_dictionary import EDS_PATH, load_od
from controller.config import ControllerConfig
from controller.model import RobotModel
from controller.reference_config import ReferenceConfig, build_reference
from controller.state_estimation import EncoderStateEstimator
from controller.tracking_controller import TrackingController
from firmware_sim.config import FirmwareConfig
from firmware_sim.drives import BringUpError, DriveScaling, bring_up
from firmware_sim.mavlink_link import MavlinkLink, Param, VehicleState, load_signing_key
from firmware_sim.realtime import gc_off_hot_path, gc_restore, request_realtime
from firmware_sim.safety import Mode, SafetyMachine
from runlog.schemas import (
    CAN_FRAME,
    CONTROLLER_STATE,
    FIRMWARE_CYCLE,
    FOXGLOVE_FRAME_TRANSFORM,
    FOXGLOVE_POSE_IN_FRAME,
    REFERENCE,
)
from runlog.writer import NullLog, RunLog, stamp

POSE_EVERY = 10        # cycles between Foxglove pose messages
LATCH_WINDOW = 64      # samples per drive whose latch offsets judge whether a TPDO is late (real time)
LATCH_MARGIN_US = 50   # a fresh sample is latched after its SYNC: at most this below the low recent offsets
LATE_RELEARN_CYCLES = 3  # cycles in a row with a drive's only TPDO judged late → relearn its latch offsets
HB_OPERATIONAL = 0x05
HB_BOOTUP = 0x00


@dataclass
class FirmwareParts:
    firmware: FirmwareConfig
    controller: ControllerConfig
    model: RobotModel
    reference: ReferenceConfig
    initial_pose: tuple[float, float, float]


@dataclass
class Sample:
    """One drive's fresh TPDO of this cycle."""

    statusword: int
    position: int
    stamp_us: int | None
    arrival_ns: int


class Firmware:
    """The CANopen master and controller on ``bus``."""

    def __init__(self, parts: FirmwareParts, bus: can.BusABC, runlog: RunLog | NullLog | None = None,
                 clock: Callable[[], int] = time.monotonic_ns,
                 progress: Callable[[float, str], None] | None = None) -> None:
        self.progress = progress
        self._next_progress_ns = 0
        self.parts = parts
        self.cfg = cfg = parts.firmware
        self.bus = bus
        self.clock = clock
        self.runlog = runlog or NullLog()
        self.realtime = cfg.mode == "realtime"
        self.nodes = cfg.nodes
        eds = Path(cfg.eds) if cfg.eds else EDS_PATH
        self.codec = codecs_from_od(load_od(self.nodes[0], eds), self.nodes)
        self.network = network_on(bus)
        self.remotes: dict[int, canopen.RemoteNode] = {}
        for n in self.nodes:
            node = canopen.RemoteNode(n, load_od(n, eds))
            self.network.add_node(node)
            self.remotes[n] = node
        self.safety = SafetyMachine(self._on_mode)
        self.scaling: dict[int, DriveScaling] = {}
        self.exit_reason = ""
        self.counters = {"cycles": 0, "misses": 0, "skipped": 0, "missing_tpdo": 0, "stale_tpdo": 0, "predicted": 0,
                         "late_tpdo": 0, "latch_relearn": 0,
                         "emcy": 0, "malformed": 0, "unknown_id": 0, "echo": 0}
        self.granted: dict[str, str] = {}
        # per RUNNING cycle, kept without logging (for logging on/off comparisons) [ns]
        self._wake_lat = array("q")
        self._compute = array("q")
        self._sync_counter = 0
        self._missing_run = {n: 0 for n in self.nodes}
        self._stale_seen = {n: False for n in self.nodes}
        self._last_stamp: dict[int, int | None] = {n: None for n in self.nodes}
        # when this cycle's SYNC went out [µs, master clock]; per drive, the latch offsets (sample stamp − SYNC
        # sent) of the last samples used, relative to the first one's (see _is_late)
        self._sync_us = 0
        self._latch_offsets: dict[int, deque[int]] = {n: deque(maxlen=LATCH_WINDOW) for n in self.nodes}
        self._offset_ref: dict[int, int] = {}
        self._late_seen: set[int] = set()
        self._judged_late: set[int] = set()  # this cycle, by the latch-offset gate
        self._judged_late_run = {n: 0 for n in self.nodes}
        self._lacked_tpdo = False
        self._period_us = round(1e6 / cfg.rate_hz)
        self._last_pos: dict[int, int] = {}
        self._unwrapped: dict[int, int] = {}
        self._last_hb = {n: 0 for n in self.nodes}
        self._statusword = {n: 0 for n in self.nodes}
        self._cw = {n: 0 for n in self.nodes}
        self._torque = {n: 0 for n in self.nodes}
        self._pending_fault: str | None = None
        self._next_hb_ns = 0
        self._mode_cycles = 0
        self.t_traj = 0.0
        self._t_us = 0  # trajectory time in whole µs (the drives' stamps), exact
        self.ctrl: TrackingController | None = None
        self.est: EncoderStateEstimator | None = None
        self.traj = build_reference(parts.reference)
        self.armed = not cfg.require_arm
        self._start_requested = not cfg.require_arm
        self._restart_pose: tuple[float, float, float] | None = None
        self._state: tuple[float, float, float, float, float] | None = None
        self._last_out = None
        self.mav: MavlinkLink | None = None
        self._next_mav_ns = 0
        if cfg.mavlink:
            self.mav = MavlinkLink(cfg.mavlink_address, cfg.mavlink_port, cfg.mavlink_allow_remote,
                                   cfg.mavlink_system_id, cfg.mavlink_component_id, cfg.mavlink_telemetry_hz,
                                   self._params(), self._vehicle_state, self._command, self._log,
                                   load_signing_key(cfg.mavlink_signing_key) if cfg.mavlink_signing_key else None)
        self._ch = {name: self.runlog.channel(topic, schema) for name, topic, schema in (
            ("cycle", "/firmware/cycle", FIRMWARE_CYCLE), ("state", "/controller/state", CONTROLLER_STATE),
            ("ref", "/reference", REFERENCE), ("frames", "/can/frames", CAN_FRAME),
            ("pose", "/robot/pose", FOXGLOVE_POSE_IN_FRAME), ("ref_pose", "/reference/pose", FOXGLOVE_POSE_IN_FRAME),
            ("tf", "/tf", FOXGLOVE_FRAME_TRANSFORM))}

    # ----------------------------------------------------------------- logging helpers
    def _log(self, level: str, text: str) -> None:
        self.runlog.log(self.clock(), level, text, "/firmware/log")

    def _on_mode(self, old: Mode, new: Mode, why: str) -> None:
        self._mode_cycles = 0
        text = f"{old.value} -> {new.value}" + (f": {why}" if why else "")
        self._log("error" if new == Mode.FAULT else "info", text)
        if self.mav is not None:
            from pymavlink.dialects.v20 import common as mav2

            self.mav.statustext(mav2.MAV_SEVERITY_CRITICAL if new == Mode.FAULT else mav2.MAV_SEVERITY_INFO, text)

    # ----------------------------------------------------------------- MAVLink: state, commands, parameters
    def _vehicle_state(self) -> VehicleState:
        x, y, th, v, w = self._state or (*self.parts.initial_pose, 0.0, 0.0)
        out = self._last_out
        return VehicleState(self.safety.mode.value, self.armed, (x, y, th), (v, w),
                            (out.e1, out.e2, out.e3) if out else (0.0, 0.0, 0.0),
                            (out.k1, out.k2, out.k3) if out else tuple(self.parts.controller.k_initial),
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
        if self._state is not None:
            self._restart_pose = self._state[:3]
        self.est = self.ctrl = None
        self._last_pos, self._unwrapped = {}, {}
        self._last_stamp = {n: None for n in self.nodes}
        self._latch_offsets = {n: deque(maxlen=LATCH_WINDOW) for n in self.nodes}
        self._offset_ref = {}
        self._missing_run = {n: 0 for n in self.nodes}
        self._pending_fault = None
        self.armed = not self.cfg.require_arm
        self._start_requested = not self.cfg.require_arm
        self.safety.go(Mode.READY, "reset: walking the drives to OPERATION ENABLED")

    def _params(self) -> list[Param]:
        """The tunables, applied between cycles to the configuration and the live controller."""
        from dataclasses import replace

        def ctl(name, field, lo, hi, index=None, locked=False):
            def get():
                value = getattr(self.parts.controller, field)
                return value if index is None else value[index]

            def set_(v):
                cur = getattr(self.parts.controller, field)
                new = v if index is None else tuple(v if i == index else c for i, c in enumerate(cur))
                cfg = replace(self.parts.controller, **{field: new})
                try:
                    cfg.check()  # cross-field rules (k_min <= k_max): a ValueError refuses the set
                except ValueError:
                    raise ValueError("k_min would exceed k_max") from None
                self.parts.controller = cfg
                if self.ctrl is not None:
                    c = self.ctrl
                    c.config = cfg
                    c._eps = cfg.epsilon
                    c.gains.lambdas, c.gains.a = cfg.learning_rates, cfg.activation_a
                    c.gains.bounds = tuple(zip(cfg.k_min, cfg.k_max))
            return Param(name, get, set_, lo, hi, locked_while_running=locked)

        def fw(name, field, lo, hi, integer=False):
            def set_(v):
                self.cfg = replace(self.cfg, **{field: v})
            return Param(name, lambda: getattr(self.cfg, field), set_, lo, hi, integer=integer)

        params = [ctl("CTL_K4", "k4", 0, 1e4), ctl("CTL_K5", "k5", 0, 1e4), ctl("CTL_A", "activation_a", 1e-6, 1e3),
                  ctl("CTL_EPS", "boundary_layer", 1e-9, 1e3)]
        params += [ctl(f"CTL_LAMBDA{i + 1}", "learning_rates", 0, 1e4, i) for i in range(3)]
        params += [ctl(f"CTL_KMIN{i + 1}", "k_min", 1e-6, 1e4, i) for i in range(3)]
        params += [ctl(f"CTL_KMAX{i + 1}", "k_max", 1e-6, 1e6, i) for i in range(3)]
        params += [ctl(f"CTL_KINIT{i + 1}", "k_initial", 0, 1e4, i, locked=True) for i in range(3)]
        params += [ctl(f"CTL_L{i + 1}", "observer_gain", 1e-6, 1e6, i, locked=True) for i in range(2)]
        params += [ctl("CTL_EST_BW", "estimator_bandwidth_hz", 0.1, 1e4, locked=True)]
        params += [fw("FW_MISS_LIMIT", "missing_tpdo_limit", 1, 1000, True),
                   fw("FW_HB_TMO_MS", "drive_heartbeat_timeout_ms", 1, 65535, True),
                   fw("FW_FAULT_HOLD", "fault_hold_cycles", 1, 100000, True),
                   fw("FW_TPDO_BUDGET", "tpdo_budget", 0.05, 0.95)]
        return params

    def _frame(self, can_id: int, data: bytes, direction: str, t_ns: int, kind: str) -> None:
        self.runlog.write_later(self._ch["frames"], t_ns, t_ns, _frame_msg, can_id, data, direction, t_ns, kind)

    def _send(self, can_id: int, data: bytes, kind: str) -> int:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        t = self.clock()
        self.runlog.write_later(self._ch["frames"], t, t, _frame_msg, can_id, data, "tx", t, kind)
        return t

    # ----------------------------------------------------------------- receiving
    def _collect(self, deadline_ns: int, running: bool) -> dict[int, Sample]:
        """Frames until a fresh TPDO of every drive arrived or ``deadline_ns`` passed."""
        fresh: dict[int, Sample] = {}
        runlog = self.runlog
        while len(fresh) < len(self.nodes):
            now = self.clock()
            if now >= deadline_ns:
                break
            timeout = (deadline_ns - now) * 1e-9
            if runlog.drain(2):
                timeout = 0.0  # keep encoding while the bus is quiet, never block on the log
            try:
                msg = self.bus.recv(timeout)
            except can.CanError:
                self.counters["malformed"] += 1
                continue
            if msg is not None:
                self._on_frame(msg, self.clock(), fresh, running)
        return fresh

    def _latch_offset(self, node: int, stamp: int) -> int:
        """Sample stamp − this SYNC's send time [µs], relative to the drive's first such offset
        (signed; the drive's clock need not agree with the master's, only run at its rate)."""
        raw = (stamp - self._sync_us) & 0xFFFF
        ref = self._offset_ref.setdefault(node, raw)
        return ((raw - ref + 0x8000) & 0xFFFF) - 0x8000

    def _is_late(self, node: int, offset: int) -> bool:
        """Whether a TPDO whose latch offset is ``offset`` [µs] (``_latch_offset``) answers an
        earlier SYNC than this cycle's (real time only).

        An answer to this SYNC is latched a latency after the SYNC went out; an answer to the SYNC
        before lies about a period lower. Judged against the recent samples used: late if more than
        a quarter period below their median (which the few late answers taken by mistake cannot
        move), or more than ``LATCH_MARGIN_US`` below their lowest tenth (a few such mistakes cannot
        move that either) — a drive cannot latch before it received the SYNC, which also catches an
        answer whose own latch came ¾ period late. Until 4
        samples are in nothing is judged late; a drive judged late ``LATE_RELEARN_CYCLES`` cycles
        in a row has its offsets learnt again (its latency changed, e.g. a load burst ended). In
        lockstep the stamps count the SYNCs the plant saw and nothing is late short of the timeout,
        after which the frames already in are taken as late before the next SYNC goes out.
        """
        recent = self._latch_offsets[node]
        if len(recent) < 4:
            return False
        ordered = sorted(recent)
        median, low = ordered[len(ordered) // 2], ordered[len(ordered) // 10]
        return offset < median - self._period_us // 4 or offset < low - LATCH_MARGIN_US

    def _on_frame(self, msg: can.Message, now: int, fresh: dict[int, Sample], running: bool,
                  early: bool = False) -> None:
        """One received frame. ``fresh`` collects this cycle's TPDO samples (``early``: frames
        taken before this cycle's SYNC went out, none of which can be a sample of it)."""
        frame = self.codec.decode(msg.arbitration_id, msg.data)
        if isinstance(frame, TxPdo1):
            self._frame(msg.arbitration_id, bytes(msg.data), "rx", now, "TxPdo1")
            node = frame.node
            if node in fresh:
                return  # a duplicate of the one already taken
            stamp, last = frame.sample_time_us, self._last_stamp[node]
            if running and not early and stamp is not None and stamp == last:
                self.counters["stale_tpdo"] += 1
                self._stale_seen[node] = True
                return
            if self.realtime and not early and stamp is not None:
                offset = self._latch_offset(node, stamp)
                if running and self._is_late(node, offset):
                    self.counters["late_tpdo"] += 1
                    self._late_seen.add(node)  # not a sample of this cycle, but the drive is alive
                    self._judged_late.add(node)
                    return
                self._latch_offsets[node].append(offset)  # also while walking to enabled: judged from the start
            fresh[node] = Sample(frame.statusword, frame.position, frame.sample_time_us, now)
        elif isinstance(frame, Emergency):
            self._frame(msg.arbitration_id, bytes(msg.data), "rx", now, "Emergency")
            if frame.error_code:
                self.counters["emcy"] += 1
                self._pending_fault = self._pending_fault or (
                    f"EMCY 0x{frame.error_code:04X} from drive {frame.node} (error register "
                    f"0x{frame.error_register:02X})")
        elif isinstance(frame, Heartbeat):
            if frame.node in self._last_hb:
                self._last_hb[frame.node] = now
                if frame.state == HB_BOOTUP and self.safety.mode == Mode.RUNNING:
                    self._pending_fault = self._pending_fault or f"drive {frame.node} rebooted (boot-up message)"
            else:
                self.counters["echo"] += 1  # our own heartbeat back from udp_multicast
        elif isinstance(frame, DecodeError):
            self.counters["unknown_id" if frame.reason == "unknown id" else "malformed"] += 1
        elif isinstance(frame, SdoFrame):
            pass
        else:
            self.counters["echo"] += 1  # SYNC, RPDO, NMT: our own frames handed back (python-can #1349)

    # ----------------------------------------------------------------- one cycle
    def _unwrap(self, node: int, position: int) -> int:
        last = self._last_pos.get(node)
        if last is None:
            self._unwrapped[node] = position
        else:
            self._unwrapped[node] += ((position - last + 2**31) % 2**32) - 2**31
        self._last_pos[node] = position
        return self._unwrapped[node] * self.scaling[node].polarity

    def _start_running(self, samples: dict[int, Sample]) -> None:
        """The first sample with both drives enabled is trajectory time 0."""
        right, left = self.nodes
        counts = (self._unwrap(right, samples[right].position), self._unwrap(left, samples[left].position))
        cpr = self.scaling[right].counts_per_wheel_rev
        c = self.parts.controller
        self.est = EncoderStateEstimator(self.parts.model, cpr, c.velocity_estimator, c.estimator_bandwidth_hz,
                                         self._restart_pose or self.parts.initial_pose, counts, (0.0, 0.0),
                                         c.estimator_feedforward)
        # synchronous RPDOs: a torque sent in cycle k is applied at SYNC k+1
        self.ctrl = TrackingController(c, self.parts.model, actuation_delay_samples=1)
        self.ctrl.start(0.0, 0.0)
        self.t_traj = 0.0
        self._pose = (*(self._restart_pose or self.parts.initial_pose), 0.0, 0.0)
        self._t_us = 0
        self._t_ctrl = 0.0
        for n in self.nodes:
            self._last_stamp[n] = samples[n].stamp_us

    def _measure(self, samples: dict[int, Sample]) -> tuple[float, tuple[float, float, float, float, float]]:
        """Time since the last control step and the state (x, y, θ, v, ω) from a fresh sample."""
        right, left = self.nodes
        stamps = [samples[n].stamp_us for n in self.nodes]
        last = self._last_stamp[right]
        dt_us = ((stamps[0] - last) & 0xFFFF) if stamps[0] is not None and last is not None else 0
        dt = dt_us * 1e-6 if dt_us else 1.0 / self.cfg.rate_hz
        for n in self.nodes:
            self._last_stamp[n] = samples[n].stamp_us
        counts_r = self._unwrap(right, samples[right].position)
        counts_l = self._unwrap(left, samples[left].position)
        self._t_us += dt_us or round(dt * 1e6)
        self.t_traj = self._t_us * 1e-6
        state = self.est.update(counts_r, counts_l, dt, self.ctrl.predicted_acceleration())
        return self.t_traj - self._t_ctrl, state

    def _predict(self) -> tuple[float, tuple[float, float, float, float, float]]:
        """A sample is missing: the state one period on from the last one, by the model
        (pose by the velocity, velocity by the predicted acceleration), so that the controller,
        its actuation pipeline and the observer stay in step with the drives, which apply
        a command at every SYNC regardless."""
        dt = 1.0 / self.cfg.rate_hz
        x, y, th, v, w = self._state
        a, b = self.ctrl.predicted_acceleration()
        mid = th + 0.5 * w * dt
        self.counters["predicted"] += 1
        return dt, (x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), th + w * dt, v + a * dt, w + b * dt)

    def _control(self, samples: dict[int, Sample] | None, cycle: int) -> None:
        """One control step: on a fresh sample of both drives, or predicted when ``samples`` is None."""
        right, left = self.nodes
        first = self.est is None
        if first:
            self._start_running(samples)
            dt = 1.0 / self.cfg.rate_hz
            state = self._pose
        elif samples is None:
            dt, state = self._predict()
        else:
            dt, state = self._measure(samples)
        self._t_ctrl += 0.0 if first else dt
        self._state = state
        x, y, th, v, w = state
        if 0.0 <= self.cfg.nan_test_time_s <= self.t_traj:
            v = math.nan
        ref = self.traj.sample(self._t_ctrl)
        out = self.ctrl.compute(ref, x, y, th, v, w, None if first else dt)
        if not all(math.isfinite(q) for q in (out.tau_r, out.tau_l, out.e1, out.e2, out.e3, v, w)):
            self._zero_torque()
            self.safety.fault(f"non-finite value in the control path at t = {self.t_traj:.4f} s "
                              f"(τ = {out.tau_r}, {out.tau_l}; V = {v}, {w})", cycle)
            return
        self._last_out = out
        sr, sl = self.scaling[right], self.scaling[left]
        pr, pl = sr.permille(out.tau_r), sl.permille(out.tau_l)
        tq = (sr.wheel_torque(pr), sl.wheel_torque(pl))
        self.ctrl.advance(out, tq[0], tq[1], 1.0 / self.cfg.rate_hz)
        self._cw[right] = self._cw[left] = cia402.CMD_ENABLE_OPERATION
        self._torque[right], self._torque[left] = pr, pl
        now = self.clock()
        if samples is None:
            return  # a predicted step is not a sample: the logs hold measured samples only
        log = self.runlog
        log.write_later(self._ch["state"], now, now, _state_msg, self.t_traj, out, v, w, x, y, th, tq, pr, pl)
        log.write_later(self._ch["ref"], now, now, _ref_msg, self.t_traj, ref)
        if cycle % POSE_EVERY == 0:
            log.write_later(self._ch["pose"], now, now, _pose_msg, now, x, y, th)
            log.write_later(self._ch["ref_pose"], now, now, _pose_msg, now, ref.x, ref.y, ref.theta)
            log.write_later(self._ch["tf"], now, now, _tf_msg, now, x, y, th)

    def _zero_torque(self, cw: int | None = None) -> None:
        for n in self.nodes:
            self._torque[n] = 0
            if cw is not None:
                self._cw[n] = cw

    def _walk_to_enabled(self, samples: dict[int, Sample]) -> bool:
        """READY: the controlword that moves each drive on towards OPERATION ENABLED."""
        enabled = True
        for n in self.nodes:
            sample = samples.get(n)
            state = decode_state(sample.statusword) if sample else None
            if state != State.OPERATION_ENABLED:
                enabled = False
            if state == State.FAULT and self._cw[n] & cia402.CW_FAULT_RESET:
                self._cw[n] = 0x0000  # fault reset acts on a rising edge: drop the bit first
            elif state is not None:
                self._cw[n] = cia402.NEXT_COMMAND_TO_ENABLE.get(state, cia402.CMD_SHUTDOWN)
            self._torque[n] = 0
        return enabled

    def _check_samples(self, samples: dict[int, Sample], cycle: int) -> None:
        for n in self.nodes:
            judged_late = n in self._judged_late and n not in samples
            self._judged_late_run[n] = self._judged_late_run[n] + 1 if judged_late else 0
            if self._judged_late_run[n] >= LATE_RELEARN_CYCLES:
                # the drive's latency itself changed (a load burst ended, say): learn it again rather
                # than judge every fresh sample late for good
                self._latch_offsets[n].clear()
                self._judged_late_run[n] = 0
                self.counters["latch_relearn"] += 1
            if n in samples:
                self._missing_run[n] = 0
                self._stale_seen[n] = False
                self._statusword[n] = samples[n].statusword
                if self.safety.mode == Mode.RUNNING and samples[n].statusword & cia402.SW_FAULT:
                    self.safety.fault(f"drive {n} statusword 0x{samples[n].statusword:04X}: fault bit set", cycle)
            elif n in self._late_seen:
                self._missing_run[n] = 0  # it answered, late: predicted through, not a lost drive
            else:
                self.counters["missing_tpdo"] += 1
                self._missing_run[n] += 1
                if self._missing_run[n] >= self.cfg.missing_tpdo_limit and self.safety.mode == Mode.RUNNING:
                    what = "stale TPDO (sample time stamp repeated)" if self._stale_seen[n] else "no TPDO"
                    self.safety.fault(f"drive {n}: {what} for {self._missing_run[n]} consecutive cycles", cycle)
        self._late_seen.clear()
        self._judged_late.clear()
        if self._pending_fault:
            self.safety.fault(self._pending_fault, cycle)
            self._pending_fault = None
        now = self.clock()
        for n, last in self._last_hb.items():
            if last and now - last > self.cfg.drive_heartbeat_timeout_ms * 1_000_000:
                if self.safety.mode in (Mode.READY, Mode.RUNNING):
                    self.safety.fault(f"drive {n} heartbeat lost ({(now - last) / 1e6:.0f} ms)", cycle)

    def _heartbeat(self, now: int) -> None:
        if now >= self._next_hb_ns:
            self._send(cob_id.heartbeat(cob_id.MASTER_NODE_ID), encode_heartbeat(HB_OPERATIONAL), "Heartbeat")
            self._next_hb_ns = now + self.cfg.heartbeat_ms * 1_000_000

    def _take_late_frames(self, limit: int = 32) -> None:
        """Handle the frames received before this cycle's SYNC goes out (at most ``limit``, so that
        a babbling node cannot hold the cycle). A TPDO among them answers an earlier SYNC: were it
        taken as this cycle's sample, the answer to this SYNC would wait in the socket for the next
        cycle, and that drive would stay one sample behind the other for good."""
        taken: dict[int, Sample] = {}
        for _ in range(limit):
            try:
                msg = self.bus.recv(0.0)
            except can.CanError:
                self.counters["malformed"] += 1
                continue
            if msg is None:
                break
            self._on_frame(msg, self.clock(), taken, running=False, early=True)
        for node in taken:
            self.counters["late_tpdo"] += 1
            self._late_seen.add(node)

    def cycle(self, k: int, deadline_ns: int, wake_ns: int) -> int:
        """One control cycle; returns the time the RPDOs went out."""
        period = self.cfg.period_ns
        if self.realtime or self._lacked_tpdo:
            self._take_late_frames()
        self._sync_counter = self._sync_counter % 240 + 1
        sync_ns = self._send(cob_id.SYNC, encode_sync(self._sync_counter), "Sync")
        self._sync_us = sync_ns // 1000
        budget = int(period * self.cfg.tpdo_budget) if self.realtime else int(self.cfg.lockstep_tpdo_timeout_s * 1e9)
        mode = self.safety.mode
        if mode in (Mode.FAULT, Mode.STOPPING):
            budget = min(budget, 20_000_000)  # zero torque is going out anyway; do not wait on a dead drive
        samples = self._collect(sync_ns + budget, mode == Mode.RUNNING)
        t_compute = self.clock()
        self._check_samples(samples, k)
        mode = self.safety.mode
        self._mode_cycles += 1
        if mode == Mode.READY:
            enabled = self._walk_to_enabled(samples) and len(samples) == len(self.nodes)
            if enabled and self.armed and self._start_requested:
                self.safety.go(Mode.RUNNING, "both drives in OPERATION ENABLED")
                self._control(samples, k)
            elif not enabled and self._mode_cycles > self.cfg.enable_cycles:
                states = {n: decode_state(s) for n, s in self._statusword.items()}
                self.safety.fault(f"drives not enabled after {self.cfg.enable_cycles} cycles: {states}", k)
        elif mode == Mode.RUNNING:
            self._control(samples if len(samples) == len(self.nodes) else None, k)
            if self.t_traj >= self.cfg.duration_s and self.safety.mode == Mode.RUNNING:
                self.safety.go(Mode.STOPPING, f"trajectory done at t = {self.t_traj:.3f} s")
                self.exit_reason = self.exit_reason or f"run complete ({self.t_traj:.3f} s)"
        if self.safety.mode == Mode.FAULT:
            self._zero_torque(cia402.CMD_QUICK_STOP)
            if self._mode_cycles >= self.cfg.fault_hold_cycles and not self.cfg.require_arm:
                self.safety.go(Mode.STOPPING, "fault hold time over")
        elif self.safety.mode == Mode.STOPPING:
            self._zero_torque(cia402.CMD_DISABLE_VOLTAGE)
        compute_ns = self.clock() - t_compute
        rpdo_ns = 0
        for n in self.nodes:
            rpdo_ns = self._send(self.codec.rpdo_ids[n], self.codec.encode_rpdo(self._cw[n], self._torque[n]),
                                 "RxPdo1")
        tpdo_rx = tuple(samples[n].arrival_ns if n in samples else None for n in self.nodes)
        tpdo_stamps = tuple(samples[n].stamp_us if n in samples else None for n in self.nodes)
        self._heartbeat(rpdo_ns)
        miss = self.realtime and rpdo_ns > deadline_ns + period
        missing = [n for n in self.nodes if n not in samples]
        self._lacked_tpdo = bool(missing)
        stamps = [samples[n].stamp_us for n in self.nodes if n in samples]
        age = None
        if stamps and self.realtime:
            latch_us = max(stamps)
            age = ((rpdo_ns // 1000) - latch_us) & 0xFFFF
        self.counters["cycles"] += 1
        self.counters["misses"] += miss
        if mode == Mode.RUNNING:
            self._wake_lat.append(wake_ns - deadline_ns)
            self._compute.append(compute_ns)
        self.runlog.write_later(self._ch["cycle"], rpdo_ns, wake_ns, _cycle_msg, k, deadline_ns, wake_ns, sync_ns,
                                tpdo_rx, tpdo_stamps, rpdo_ns, compute_ns, miss, tuple(missing), age)
        return rpdo_ns

    # ----------------------------------------------------------------- the run
    def _stopped(self) -> bool:
        return all(decode_state(sw) in (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.FAULT, None)
                   for sw in self._statusword.values())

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
        now = self.clock()
        self._last_hb = {n: now for n in self.nodes}
        self.safety.go(Mode.READY, "drives configured, NMT operational")
        gc_off_hot_path()
        try:
            self._loop(should_stop)
        finally:
            gc_restore()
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
                    self.runlog.drain(2)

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

    def summary(self) -> dict:
        return {"mode": self.safety.mode.value, "cause": self.safety.cause, "fault_cycle": self.safety.fault_cycle,
                "t": self.t_traj, **self.counters, "mavlink": self.mav.counters if self.mav else None,
                "wake_latency_us": self._pct_us(self._wake_lat), "compute_us": self._pct_us(self._compute),
                "realtime": self.granted,
                "drives": {n: (decode_state(sw).value if decode_state(sw) else hex(sw))
                           for n, sw in self._statusword.items()}}


# ----------------------------------------------------------------- message formatters (drain time)
def _frame_msg(can_id: int, data: bytes, direction: str, t_ns: int, kind: str) -> dict:
    return {"header": {"stamp": stamp(t_ns), "frame_id": "can"}, "id": can_id, "is_rtr": False,
            "is_extended": False, "is_error": False, "dlc": len(data), "data": list(data),
            "direction": direction, "source": "firmware", "kind": kind}


def _state_msg(t, out, v, w, x, y, th, tq, pr, pl) -> dict:
    return {"t": t, "e": [out.e1, out.e2, out.e3], "k": [out.k1, out.k2, out.k3], "v_c": [out.v_c, out.omega_c],
            "eta": [out.eta1, out.eta2], "f_hat": [out.f1, out.f2], "velocity": [v, w], "pose": [x, y, th],
            "tau": [out.tau_r, out.tau_l], "tau_q": list(tq), "torque_permille": [pr, pl]}


def _ref_msg(t, ref) -> dict:
    return {"t": t, "x": ref.x, "y": ref.y, "theta": ref.theta, "v": ref.v, "omega": ref.omega}


def _quat(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _pose_msg(now: int, px: float, py: float, yaw: float) -> dict:
    return {"timestamp": stamp(now), "frame_id": "world",
            "pose": {"position": {"x": px, "y": py, "z": 0.0}, "orientation": _quat(yaw)}}


def _tf_msg(now: int, px: float, py: float, yaw: float) -> dict:
    return {"timestamp": stamp(now), "parent_frame_id": "world", "child_frame_id": "robot_estimate",
            "translation": {"x": px, "y": py, "z": 0.0}, "rotation": _quat(yaw)}


def _cycle_msg(k, deadline_ns, wake_ns, sync_ns, tpdo_rx, tpdo_stamps, rpdo_ns, compute_ns, miss, missing,
               age) -> dict:
    return {"cycle": k, "deadline_ns": deadline_ns, "wake_ns": wake_ns, "sync_sent_ns": sync_ns,
            "tpdo_rx_ns": list(tpdo_rx), "tpdo_stamp_us": list(tpdo_stamps), "rpdo_sent_ns": rpdo_ns,
            "compute_ns": compute_ns,
            "wake_latency_ns": wake_ns - deadline_ns, "miss": miss, "missing_tpdo": list(missing),
            "sample_age_us": age}
