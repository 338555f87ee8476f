"""The plant's side of the bus: every frame the plant receives or sends passes here.

Without injections every frame passes straight through. Once ``active`` (after the first SYNC
in operational), the wire applies the injections of ``plant_emulator/injection.py`` (latency and
jitter, drop, duplicate, reorder, corrupt, the babbling node) and holds the frames they delay:
received frames are released to the plant only when due, sent frames leave when due.

With ``InjectionConfig.wire_bitrate`` it also emulates the physical wire: one wire for both
directions, each frame occupies it for its length in bits (``bus.bus_time``), frames waiting
when the wire frees are arbitrated by id (lowest wins), and a frame reaches its receiver when
its last bit is sent.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from typing import NamedTuple

import can

from bus.bus_time import frame_bits
from bus.transport import data_sender
from plant_emulator.config import InjectionConfig
from plant_emulator.injection import Babbler, FrameEffects, Report


class _Frame(NamedTuple):
    ready_ns: int
    can_id: int
    data: bytes
    rx: bool  # True: towards the plant
    from_ns: int  # when it was handed to the wire (a sent frame: by the plant, or the babbler) [ns]


class PlantWire:
    """Receive from and send to ``bus`` through the configured injections; ``on_injection``
    (kind, can_id, detail) reports each injection and each frame the bus refused."""

    def __init__(self, bus: can.BusABC, cfg: InjectionConfig, seed: int, on_injection: Report,
                 on_sent: Callable[[int, bytes, int, int | None], None],
                 on_lost: Callable[[can.Message], None] | None = None) -> None:
        """``on_sent(can_id, data, now_ns, held_ns)``: each frame that went out, with how long the wire
        was to hold it (its injected delay and wire time; None: not held); ``on_lost``: each received
        frame the wire dropped."""
        self.bus = bus
        self._send_data = data_sender(bus)
        self.on_lost = on_lost
        self.cfg = cfg
        self.effects = FrameEffects(cfg, seed, on_injection)
        self.babbler = Babbler(cfg, on_injection)
        self.on_injection = on_injection
        self.on_sent = on_sent
        self.active = False
        self._effects = cfg.any_frame_effect
        self._tx: list[tuple[int, int, int, bytes, int]] = []  # heap (due_ns, seq, can_id, data, queued_ns)
        self._rx: list[tuple[int, int, can.Message]] = []  # heap (due_ns, seq, msg)
        self._seq = itertools.count()
        self._wire: list[_Frame] = []
        self._wire_free_ns = 0
        self._wire_rx_msgs: dict[int, can.Message] = {}
        self._held_from: dict[int, int] = {}  # id of a received frame the wire holds → when it was read [ns]
        self._held: dict[int, int] = {}       # id of a frame just released → how long it was meant to be held [ns]

    def _transmit(self, can_id: int, data: bytes, now_ns: int, held_ns: int | None = None) -> None:
        try:
            self._send_data(can_id, data)
        except can.CanError as exc:
            self.on_injection("send_error", can_id, str(exc))
            return
        self.on_sent(can_id, data, now_ns, held_ns)

    # ----------------------------------------------------------------- sending
    def send(self, can_id: int, data: bytes, now_ns: int) -> None:
        """Send a frame from the plant (through the injections once active)."""
        if not (self.active and self._effects):
            self._transmit(can_id, data, now_ns)
            return
        for out_id, out_data, sent_ns in self.effects.outgoing(can_id, data, now_ns):
            self._queue_tx(out_id, out_data, now_ns, sent_ns)

    def _queue_tx(self, can_id: int, data: bytes, now_ns: int, sent_ns: int) -> None:
        """Queue a frame the plant sent at ``sent_ns`` (before ``now_ns`` if held back to reorder it):
        its hold, when it goes out, counts from then."""
        delay = self.effects.delay_ns(False, can_id)
        if self.cfg.wire_bitrate:
            self._wire.append(_Frame(now_ns + delay, can_id, data, False, sent_ns))
        elif delay:
            heapq.heappush(self._tx, (now_ns + delay, next(self._seq), can_id, data, sent_ns))
        else:
            self._transmit(can_id, data, now_ns, now_ns - sent_ns if now_ns > sent_ns else None)

    def tx_idle(self) -> bool:
        """Whether nothing the plant sent is still on its way out (delayed, held back, on the wire model)."""
        return not self._tx and self.effects.held_due_ns() is None and not any(not f.rx for f in self._wire)

    # ----------------------------------------------------------------- receiving
    def admit(self, msg: can.Message, now_ns: int) -> can.Message | None:
        """A frame just read from the bus: returned if it is to be handled now, else queued."""
        if not (self.active and self._effects):
            return msg
        kept = self.effects.incoming(msg)
        if kept is None:
            if self.on_lost is not None:
                self.on_lost(msg)
            return None
        msg = kept
        delay = self.effects.delay_ns(True, msg.arbitration_id)
        if self.cfg.wire_bitrate:
            f = _Frame(now_ns + delay, msg.arbitration_id, bytes(msg.data), True, now_ns)
            self._wire.append(f)
            self._wire_rx_msgs[id(f)] = msg
            self._held_from[id(msg)] = now_ns
            return None
        if delay:
            heapq.heappush(self._rx, (now_ns + delay, next(self._seq), msg))
            self._held_from[id(msg)] = now_ns
            return None
        return msg

    def held_ns(self, msg: can.Message) -> int | None:
        """How long the wire was to hold ``msg`` (one ``pump`` returned) [ns]: its injected delay and
        wire time, not the pump's own lateness (the host's); None for a frame it did not hold."""
        return self._held.pop(id(msg), None)

    def pump(self, now_ns: int) -> list[can.Message]:
        """Send what is due, run the wire and the babbler; the received frames now due."""
        due: list[can.Message] = []
        for can_id, data, sent_ns in self.effects.release_held(now_ns):
            self._queue_tx(can_id, data, now_ns, sent_ns)
        while self._tx and self._tx[0][0] <= now_ns:
            due_ns, _, can_id, data, queued_ns = heapq.heappop(self._tx)
            self._transmit(can_id, data, now_ns, due_ns - queued_ns)
        while self._rx and self._rx[0][0] <= now_ns:
            due_ns, _, msg = heapq.heappop(self._rx)
            due.append(msg)
            self._held[id(msg)] = due_ns - self._held_from.pop(id(msg), due_ns)
        if self._wire:
            self._run_wire(now_ns, due)
        if self.active:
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
                heapq.heappush(self._tx, (end, next(self._seq), frame.can_id, frame.data, frame.from_ns))
        # frames that finish in the past are released on the next pump

    def _babble(self, now_ns: int) -> None:
        for due_ns, can_id, data in self.babbler.due(now_ns):
            if self.cfg.wire_bitrate:
                self._wire.append(_Frame(due_ns, can_id, data, False, due_ns))
            else:
                self._transmit(can_id, data, now_ns)

    def next_due_ns(self) -> int | None:
        """Earliest time something queued needs attention."""
        times = []
        if self._tx:
            times.append(self._tx[0][0])
        if self._rx:
            times.append(self._rx[0][0])
        held = self.effects.held_due_ns()
        if held is not None:
            times.append(held)
        if self._wire:
            times.append(max(self._wire_free_ns, min(f.ready_ns for f in self._wire)))
        if self.babbler.next_ns is not None:
            times.append(self.babbler.next_ns)
        return min(times) if times else None
