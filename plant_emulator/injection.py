"""Every fault the plant injects, in one place: what real buses and real drives do to a run.

The effects are configured by ``InjectionConfig`` (``plant_emulator/config.py``), act only after
the first SYNC in operational (bring-up over SDO is left alone) and are each reported through
``report(kind, can_id, detail)`` (the plant logs it on ``/plant/injection``). Three kinds:

* ``FrameEffects``, on each frame crossing the wire (``plant_emulator/wire.py`` calls it):
  latency + jitter per direction, drop, duplicate, reorder (held back behind the next frame),
  corrupt (one byte flipped); one seeded random generator per direction and COB-ID, so that a
  lockstep run with a seed gives the same frames every time: the heartbeats, which go by the
  wall clock, draw from their own and do not shift the TPDOs' draws (with one generator for all,
  the same seeded lockstep case ended 0.04 m or 0.21 m off track from run to run);
* ``Babbler``, a node flooding one id at a rate (its frames go out through the wire);
* ``TimedEffects``, acting on the drives from a plant time on (the process loop calls it at each
  SYNC): a drive fault, a window of stopped TPDOs, a drive repeating its last TPDO, a stopped
  heartbeat, and the babbler's window.

The wire-time emulation at a bit rate (``InjectionConfig.wire_bitrate``) is not a fault: it is the
wire itself, in ``plant_emulator/wire.py``. The one fault not injected here is the firmware's test
hook ``firmware.nan_test_time_s`` (a NaN inside the control cycle, ``firmware_sim/firmware.py``).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import can

from bus.cia301 import EMCY_DEVICE_FAULT
from plant_emulator.config import InjectionConfig

if TYPE_CHECKING:
    from plant_emulator.drive import EmulatedDrive

Report = Callable[[str, int | None, str], None]  # (kind, can_id, detail)

REORDER_HOLD_NS = 5_000_000  # a held-back frame goes out at the latest after 5 ms
BABBLE_BURST = 64  # frames the babbler sends at most per call; a loop that fell behind does not catch up


class FrameEffects:
    """The per-frame effects of ``cfg``, decided with ``random.Random(seed)``."""

    def __init__(self, cfg: InjectionConfig, seed: int, report: Report) -> None:
        self.cfg = cfg
        self.seed = seed
        self.report = report
        self._rngs: dict[tuple[bool, int], random.Random] = {}
        # a reordered frame: (deadline_ns, can_id, data, when the plant sent it [ns])
        self._held: tuple[int, int, bytes, int] | None = None

    def rng(self, rx: bool, can_id: int) -> random.Random:
        """The generator of the frames of ``can_id`` in one direction (rx: towards the plant),
        seeded from the run's seed, the direction and the id (a string seed: the same in every process)."""
        r = self._rngs.get((rx, can_id))
        if r is None:
            r = self._rngs[(rx, can_id)] = random.Random(f"{self.seed}/{'rx' if rx else 'tx'}/{can_id}")
        return r

    def delay_ns(self, rx: bool, can_id: int) -> int:
        """Latency of one frame of ``can_id`` [ns]: the fixed part plus a jitter draw (rx: towards the plant)."""
        cfg = self.cfg
        fixed_us, scale_us = (cfg.latency_rx_us, cfg.jitter_rx_us) if rx else (cfg.latency_tx_us, cfg.jitter_tx_us)
        return int(fixed_us * 1000) + (self._jitter_ns(scale_us, self.rng(rx, can_id)) if scale_us > 0 else 0)

    def _jitter_ns(self, scale_us: float, rng: random.Random) -> int:
        kind = self.cfg.jitter
        if kind == "uniform":
            j = rng.uniform(0.0, scale_us)
        elif kind == "exponential":
            j = rng.expovariate(1.0 / scale_us)
        else:
            j = abs(rng.gauss(0.0, scale_us))
        return int(j * 1000)

    def _corrupt(self, data: bytes, can_id: int, what: str, rng: random.Random) -> bytes:
        if not data:
            return data
        i = rng.randrange(len(data))
        flipped = bytearray(data)
        flipped[i] ^= rng.randrange(1, 256)
        self.report(f"corrupt_{what}", can_id, f"byte {i} 0x{data[i]:02X} -> 0x{flipped[i]:02X}")
        return bytes(flipped)

    def outgoing(self, can_id: int, data: bytes, now_ns: int) -> list[tuple[int, bytes, int]]:
        """The frames (can_id, data, sent_ns) to queue for one the plant sends at ``now_ns``: none
        (dropped or held back), one, two (duplicated), plus a frame held back before, which goes
        out behind this one; ``sent_ns``: when the plant sent it (a held-back one: earlier)."""
        cfg = self.cfg
        rng = self.rng(False, can_id)
        if cfg.drop_tx and rng.random() < cfg.drop_tx:
            self.report("drop_tx", can_id, "")
            return []
        if cfg.corrupt_tx and rng.random() < cfg.corrupt_tx:
            data = self._corrupt(data, can_id, "tx", rng)
        copies = 2 if cfg.duplicate_tx and rng.random() < cfg.duplicate_tx else 1
        if copies == 2:
            self.report("duplicate_tx", can_id, "")
        if cfg.reorder_tx and self._held is None and rng.random() < cfg.reorder_tx:
            self._held = (now_ns + REORDER_HOLD_NS, can_id, data, now_ns)
            self.report("reorder_tx", can_id, "held back behind the next frame")
            return []
        frames = [(can_id, data, now_ns)] * copies
        if self._held is not None:
            frames.append(self._held[1:])
            self._held = None
        return frames

    def incoming(self, msg: can.Message) -> can.Message | None:
        """A frame the plant receives: None if dropped, else it (with one byte flipped if corrupted)."""
        cfg = self.cfg
        rng = self.rng(True, msg.arbitration_id)
        if cfg.drop_rx and rng.random() < cfg.drop_rx:
            self.report("drop_rx", msg.arbitration_id, "")
            return None
        if cfg.corrupt_rx and rng.random() < cfg.corrupt_rx:
            msg = can.Message(arbitration_id=msg.arbitration_id, timestamp=msg.timestamp,
                              data=self._corrupt(bytes(msg.data), msg.arbitration_id, "rx", rng),
                              is_extended_id=False)
        return msg

    def held_due_ns(self) -> int | None:
        """When the frame held back goes out by itself if no other frame follows it (None: none held)."""
        return self._held[0] if self._held is not None else None

    def release_held(self, now_ns: int) -> list[tuple[int, bytes, int]]:
        """The held-back frame (can_id, data, when the plant sent it) once its deadline has passed."""
        if self._held is None or now_ns < self._held[0]:
            return []
        _, can_id, data, sent_ns = self._held
        self._held = None
        return [(can_id, data, sent_ns)]


class Babbler:
    """A babbling node: ``cfg.babble_rate_hz`` frames per second on ``cfg.babble_id`` while started;
    the payload is the frame's number (low byte) eight times."""

    def __init__(self, cfg: InjectionConfig, report: Report) -> None:
        self.cfg = cfg
        self.report = report
        self.next_ns: int | None = None  # when its next frame is due (None: silent)
        self.sent = 0

    def start(self, now_ns: int) -> None:
        if self.cfg.babble_id and self.next_ns is None:
            self.next_ns = now_ns
            self.report("babble_start", self.cfg.babble_id, f"{self.cfg.babble_rate_hz:g} frames/s")

    def stop(self) -> None:
        if self.next_ns is not None:
            self.next_ns = None
            self.report("babble_stop", self.cfg.babble_id, f"{self.sent} frames sent")

    def due(self, now_ns: int) -> list[tuple[int, int, bytes]]:
        """The frames (due_ns, can_id, data) due by ``now_ns``, at most ``BABBLE_BURST``."""
        cfg = self.cfg
        if not (cfg.babble_id and cfg.babble_rate_hz > 0) or self.next_ns is None:
            return []
        period = int(1e9 / cfg.babble_rate_hz)
        frames = []
        while self.next_ns <= now_ns and len(frames) < BABBLE_BURST:
            frames.append((self.next_ns, cfg.babble_id, bytes([self.sent & 0xFF]) * 8))
            self.sent += 1
            self.next_ns += period
        if len(frames) == BABBLE_BURST:  # the loop fell behind: do not burst to catch up
            self.next_ns = now_ns + period
        return frames


class TimedEffects:
    """The injections acting on the drives from a plant time on (``at`` is called at each SYNC in
    operational with the physics time t [s])."""

    def __init__(self, cfg: InjectionConfig, drives: Mapping[int, EmulatedDrive], babbler: Babbler,
                 report: Report) -> None:
        self.cfg = cfg
        self.drives = drives
        self.babbler = babbler
        self.report = report
        self._faulted = False
        self._tpdo_stopped = False
        self._tpdo_resume_t = cfg.stop_tpdo_time_s + cfg.stop_tpdo_duration_s  # plant time they resume [s]
        self._tpdo_repeating = False
        self._heartbeat_stopped = False
        self._last_tpdo: dict[int, bytes] = {}

    def at(self, t: float, now_ns: int) -> None:
        """Start or end each timed injection whose plant time ``t`` [s] has come."""
        cfg = self.cfg
        if cfg.drive_fault_node in self.drives and not self._faulted and t >= cfg.drive_fault_time_s:
            self._faulted = True
            self.report("drive_fault", None, f"drive {cfg.drive_fault_node} at t = {t:.4f} s")
            self.drives[cfg.drive_fault_node].fault(EMCY_DEVICE_FAULT, "injected device fault")
        if cfg.stop_tpdo_node and not self._tpdo_stopped and cfg.stop_tpdo_time_s <= t < self._tpdo_resume_t:
            self._tpdo_stopped = True
            self.report("stop_tpdo", None, f"drive {cfg.stop_tpdo_node} stops its TPDOs")
        elif self._tpdo_stopped and t >= self._tpdo_resume_t:
            self._tpdo_stopped = False
            self.report("stop_tpdo", None, f"drive {cfg.stop_tpdo_node} resumes its TPDOs")
        if cfg.repeat_tpdo_node and not self._tpdo_repeating and t >= cfg.repeat_tpdo_time_s:
            self._tpdo_repeating = True
            self.report("repeat_tpdo", None, f"drive {cfg.repeat_tpdo_node} repeats its last TPDO")
        if cfg.stop_heartbeat_node in self.drives and not self._heartbeat_stopped and t >= cfg.stop_heartbeat_time_s:
            self._heartbeat_stopped = True
            self.drives[cfg.stop_heartbeat_node].heartbeat_ms = 0
            self.report("stop_heartbeat", None, f"drive {cfg.stop_heartbeat_node} stops its heartbeat")
        if cfg.babble_id:
            if cfg.babble_start_s <= t < cfg.babble_start_s + cfg.babble_duration_s:
                self.babbler.start(now_ns)
            else:
                self.babbler.stop()

    def tpdo_stopped(self, node: int) -> bool:
        """Whether ``node`` sends no TPDO at this SYNC."""
        return self._tpdo_stopped and node == self.cfg.stop_tpdo_node

    def stale_tpdo(self, node: int) -> bytes | None:
        """The TPDO ``node`` repeats instead of a fresh one (None: it sends a fresh one)."""
        if self._tpdo_repeating and node == self.cfg.repeat_tpdo_node:
            return self._last_tpdo.get(node)
        return None

    def tpdo_sent(self, node: int, data: bytes) -> None:
        """A fresh TPDO of ``node``: the one a repeating drive keeps sending."""
        self._last_tpdo[node] = data
