"""The plant's side of the bus, with the injected effects of real buses.

Without injections every frame passes straight through. Once ``active`` (after the first SYNC
in operational), each effect of ``InjectionConfig`` acts with its probability and is reported
through ``on_injection(kind, can_id, detail)``:

* latency: fixed + jitter per direction; received frames are released to the plant only when
  due, sent frames leave when due;
* drop, duplicate, reorder (held back behind the next frame), corrupt (one byte flipped);
* a babbling node flooding one id at a rate;
* wire-time emulation at a bit rate: one wire for both directions, each frame occupies it for
  its length in bits (``bus.bus_time``), frames waiting when the wire frees are arbitrated by id
  (lowest wins), and a frame reaches its receiver when its last bit is sent.
"""

from __future__ import annotations

import heapq
import itertools
import random
from collections.abc import Callable
from typing import NamedTuple

import can

from bus.bus_time import frame_bits
from plant_emulator.config import InjectionConfig

REORDER_HOLD_NS = 5_000_000  # a held-back frame goes out at the latest after 5 ms


class _Frame(NamedTuple):
    ready_ns: int
    can_id: int
    data: bytes
    rx: bool  # True: towards the plant


class PlantWire:
    """Receive from and send to ``bus`` through the configured injections."""

    def __init__(self, bus: can.BusABC, cfg: InjectionConfig, seed: int,
                 on_injection: Callable[[str, int | None, str], None],
                 on_sent: Callable[[int, bytes, int], None]) -> None:
        self.bus = bus
        self.cfg = cfg
        self.rng = random.Random(seed)
        self.on_injection = on_injection
        self.on_sent = on_sent
        self.active = False
        self._effects = cfg.any_frame_effect
        self._tx: list[tuple[int, int, int, bytes]] = []  # heap (due_ns, seq, can_id, data)
        self._rx: list[tuple[int, int, can.Message]] = []  # heap (due_ns, seq, msg)
        self._seq = itertools.count()
        self._held: tuple[int, int, bytes] | None = None  # (deadline_ns, can_id, data)
        self._wire: list[_Frame] = []
        self._wire_free_ns = 0
        self._wire_rx_msgs: dict[int, can.Message] = {}
        self._next_babble_ns: int | None = None
        self.babble_sent = 0

    # ----------------------------------------------------------------- helpers
    def _jitter_ns(self, scale_us: float) -> int:
        if scale_us <= 0:
            return 0
        kind = self.cfg.jitter
        if kind == "uniform":
            j = self.rng.uniform(0.0, scale_us)
        elif kind == "exponential":
            j = self.rng.expovariate(1.0 / scale_us)
        else:
            j = abs(self.rng.gauss(0.0, scale_us))
        return int(j * 1000)

    def _corrupt(self, data: bytes, can_id: int, what: str) -> bytes:
        if not data:
            return data
        i = self.rng.randrange(len(data))
        flipped = bytearray(data)
        flipped[i] ^= self.rng.randrange(1, 256)
        self.on_injection(f"corrupt_{what}", can_id, f"byte {i} 0x{data[i]:02X} -> 0x{flipped[i]:02X}")
        return bytes(flipped)

    def _transmit(self, can_id: int, data: bytes, now_ns: int) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        except can.CanError as exc:
            self.on_injection("send_error", can_id, str(exc))
            return
        self.on_sent(can_id, data, now_ns)

    # ----------------------------------------------------------------- sending
    def send(self, can_id: int, data: bytes, now_ns: int) -> None:
        """Send a frame from the plant (through the injections once active)."""
        if not (self.active and self._effects):
            self._transmit(can_id, data, now_ns)
            return
        cfg = self.cfg
        if cfg.drop_tx and self.rng.random() < cfg.drop_tx:
            self.on_injection("drop_tx", can_id, "")
            return
        if cfg.corrupt_tx and self.rng.random() < cfg.corrupt_tx:
            data = self._corrupt(data, can_id, "tx")
        copies = 2 if cfg.duplicate_tx and self.rng.random() < cfg.duplicate_tx else 1
        if copies == 2:
            self.on_injection("duplicate_tx", can_id, "")
        if cfg.reorder_tx and self._held is None and self.rng.random() < cfg.reorder_tx:
            self._held = (now_ns + REORDER_HOLD_NS, can_id, data)
            self.on_injection("reorder_tx", can_id, "held back behind the next frame")
            return
        for _ in range(copies):
            self._queue_tx(can_id, data, now_ns)
        if self._held is not None:
            _, hid, hdata = self._held
            self._held = None
            self._queue_tx(hid, hdata, now_ns)

    def _queue_tx(self, can_id: int, data: bytes, now_ns: int) -> None:
        delay = int(self.cfg.latency_tx_us * 1000) + self._jitter_ns(self.cfg.jitter_tx_us)
        if self.cfg.wire_bitrate:
            self._wire.append(_Frame(now_ns + delay, can_id, data, False))
        elif delay:
            heapq.heappush(self._tx, (now_ns + delay, next(self._seq), can_id, data))
        else:
            self._transmit(can_id, data, now_ns)

    # ----------------------------------------------------------------- receiving
    def admit(self, msg: can.Message, now_ns: int) -> can.Message | None:
        """A frame just read from the bus: returned if it is to be handled now, else queued."""
        if not (self.active and self._effects):
            return msg
        cfg = self.cfg
        if cfg.drop_rx and self.rng.random() < cfg.drop_rx:
            self.on_injection("drop_rx", msg.arbitration_id, "")
            return None
        if cfg.corrupt_rx and self.rng.random() < cfg.corrupt_rx:
            msg = can.Message(arbitration_id=msg.arbitration_id, timestamp=msg.timestamp,
                              data=self._corrupt(bytes(msg.data), msg.arbitration_id, "rx"),
                              is_extended_id=False)
        delay = int(cfg.latency_rx_us * 1000) + self._jitter_ns(cfg.jitter_rx_us)
        if cfg.wire_bitrate:
            f = _Frame(now_ns + delay, msg.arbitration_id, bytes(msg.data), True)
            self._wire.append(f)
            self._wire_rx_msgs[id(f)] = msg
            return None
        if delay:
            heapq.heappush(self._rx, (now_ns + delay, next(self._seq), msg))
            return None
        return msg

    def pump(self, now_ns: int) -> list[can.Message]:
        """Send what is due, run the wire and the babbler; the received frames now due."""
        due: list[can.Message] = []
        if self._held is not None and now_ns >= self._held[0]:
            _, hid, hdata = self._held
            self._held = None
            self._queue_tx(hid, hdata, now_ns)
        while self._tx and self._tx[0][0] <= now_ns:
            _, _, can_id, data = heapq.heappop(self._tx)
            self._transmit(can_id, data, now_ns)
        while self._rx and self._rx[0][0] <= now_ns:
            due.append(heapq.heappop(self._rx)[2])
        if self._wire:
            self._run_wire(now_ns, due)
        self._babble(now_ns)
        return due

    def _run_wire(self, now_ns: int, due: list[can.Message]) -> None:
        bitrate = self.cfg.wire_bitrate
        while self._wire:
            start = max(self._wire_free_ns, min(f.ready_ns for f in self._wire))
            if start > now_ns:
                return
            ready = [f for f in self._wire if f.ready_ns <= start]
            frame = min(ready, key=lambda f: (f.can_id, f.ready_ns))  # arbitration: lowest id wins
            self._wire.remove(frame)
            end = start + int(frame_bits(len(frame.data)) * 1e9 / bitrate)
            self._wire_free_ns = end
            if frame.rx:
                msg = self._wire_rx_msgs.pop(id(frame))
                heapq.heappush(self._rx, (end, next(self._seq), msg))
            else:
                heapq.heappush(self._tx, (end, next(self._seq), frame.can_id, frame.data))
        # frames that finish in the past are released on the next pump

    def _babble(self, now_ns: int) -> None:
        cfg = self.cfg
        if not (self.active and cfg.babble_id and cfg.babble_rate_hz > 0) or self._next_babble_ns is None:
            return
        period = int(1e9 / cfg.babble_rate_hz)
        burst = 0
        while self._next_babble_ns <= now_ns and burst < 64:
            data = bytes([self.babble_sent & 0xFF]) * 8
            self.babble_sent += 1
            if cfg.wire_bitrate:
                self._wire.append(_Frame(self._next_babble_ns, cfg.babble_id, data, False))
            else:
                self._transmit(cfg.babble_id, data, now_ns)
            self._next_babble_ns += period
            burst += 1
        if burst == 64:  # the loop fell behind: do not burst to catch up
            self._next_babble_ns = now_ns + period

    def start_babble(self, now_ns: int) -> None:
        if self.cfg.babble_id and self._next_babble_ns is None:
            self._next_babble_ns = now_ns
            self.on_injection("babble_start", self.cfg.babble_id, f"{self.cfg.babble_rate_hz:g} frames/s")

    def stop_babble(self) -> None:
        if self._next_babble_ns is not None:
            self._next_babble_ns = None
            self.on_injection("babble_stop", self.cfg.babble_id, f"{self.babble_sent} frames sent")

    def next_due_ns(self) -> int | None:
        """Earliest time something queued needs attention."""
        times = []
        if self._tx:
            times.append(self._tx[0][0])
        if self._rx:
            times.append(self._rx[0][0])
        if self._held:
            times.append(self._held[0])
        if self._wire:
            times.append(max(self._wire_free_ns, min(f.ready_ns for f in self._wire)))
        if self._next_babble_ns is not None:
            times.append(self._next_babble_ns)
        return min(times) if times else None
