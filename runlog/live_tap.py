"""The live tap: a decimated copy of a process's MCAP messages for a live viewer.

The writer hands every message it encodes (in idle time, never on the hot path) to ``offer``.
Per topic, a token bucket keeps at most ``rate_hz`` messages per wall-clock second (``burst``
in a row for log topics, so that a burst of state changes is not thinned; 1 for the rest, an
even decimation). A kept message goes to a sink:

- ``UdpSink``: one non-blocking datagram to 127.0.0.1:PORT (the bench hosts the viewer's
  server in its own process and reads them). A full socket buffer or an oversized message is
  dropped and counted, never waited for. Only loopback addresses are accepted.
- any callable ``sink(topic, schema_name, schema_json, log_ns, data)`` — the firmware's own
  server when ``wmr-hil firmware --live`` hosts it in-process.

Datagrams (``struct`` big-endian): ``A`` announce = kind ``c``, pid ``I``, channel id ``H``,
then JSON ``{"topic", "schema_name", "schema"}``; ``D`` data = kind, pid, channel id, log time
``q`` [ns], then the message's JSON bytes. Every channel is announced when first used and again
every ``announce_s`` seconds (0.5), so a server that starts late, or an announcement lost to a full
socket buffer, costs a viewer at most half a second of that topic.

Bus load: the tap also counts *every* CAN frame it is offered (before decimation) per
``COUNT_WINDOW_NS`` of log time, by data length and id format, and sends each closed window as one
``wmr_hil/FrameCounts`` message on ``COUNTS_TOPIC`` (10 per second). The live server turns the
counts into wire bits and a load (tools/live/server.py: bus/bus_time.py is not the run log's to import).
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import socket
import struct
import time
from collections.abc import Callable

from wmr_hil_errors import WmrHilError

ENV = "WMR_HIL_LIVE"
"""Environment variable naming the tap's target, ``udp:127.0.0.1:PORT`` (read by ``RunLog``)."""

HEADER = struct.Struct("!cIHq")
ANNOUNCE = struct.Struct("!cIH")
MAX_DATAGRAM = 65000
RATE_HZ = 50.0
LOG_SCHEMAS = ("foxglove.Log", "wmr_hil/Injection")
"""Event topics: a burst of up to ``LOG_BURST`` passes at once (then ``RATE_HZ`` on average)."""
LOG_BURST = 20


COUNT_WINDOW_NS = 100_000_000
"""Window of the frame counts [ns of log time] (the 0.1 s of the analyser's bus-load maximum)."""
COUNTS_TOPIC = "/can/frame_counts"
COUNTS_CHANNEL = 0xFFFF
"""The tap's own channel id for the counts (the writer's ids count up from 0 or 1)."""
FRAME_COUNTS = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "wmr_hil/FrameCounts",
                "description": "CAN frames a process saw in one window of log time", "type": "object",
                "properties": {"window_start_ns": {"type": "integer", "description": "window start, log time [ns]"},
                               "window_s": {"type": "number", "description": "window length [s]"},
                               "source": {"type": "string", "description": "the logging process"},
                               "standard": {"type": "array", "items": {"type": "integer"}, "minItems": 9,
                                            "description": "11-bit data frames by data length 0..8 (RTR as 0)"},
                               "extended": {"type": "array", "items": {"type": "integer"}, "minItems": 9,
                                            "description": "29-bit frames by data length 0..8 (RTR as 0)"},
                               "errors": {"type": "integer", "description": "error frames"}},
                "required": ["window_start_ns", "window_s", "source", "standard", "extended", "errors"]}
_FLAGS = re.compile(rb'"is_rtr":\s*(t|f)[a-z]*,\s*"is_extended":\s*(t|f)[a-z]*,\s*"is_error":\s*(t|f)[a-z]*,'
                    rb'\s*"dlc":\s*(\d+)')
"""The frame's flags and data length in runlog.records' key order: one search per frame."""
_SOURCE = re.compile(rb'"source":\s*"([a-z_]+)"')


class FrameCounter:
    """Counts of the CAN frames (``runlog.schemas.CAN_FRAME`` JSON) per window of log time."""

    def __init__(self, window_ns: int = COUNT_WINDOW_NS) -> None:
        self.window_ns = window_ns
        self.source = "unknown"
        self._win: int | None = None
        self._reset()

    def _reset(self) -> None:
        self._counts = [[0] * 9, [0] * 9]
        self._errors = 0

    def add(self, log_ns: int, data: bytes) -> tuple[int, bytes] | None:
        """Count one frame; when it opens a new window, the closed one as (its start [ns], counts JSON)."""
        win = log_ns // self.window_ns
        closed = None
        if win != self._win:
            if self._win is None:
                m = _SOURCE.search(data)
                self.source = m[1].decode() if m else self.source
            else:
                start = self._win * self.window_ns
                closed = (start, json.dumps({
                    "window_start_ns": start, "window_s": self.window_ns / 1e9, "source": self.source,
                    "standard": self._counts[0], "extended": self._counts[1], "errors": self._errors}).encode())
            self._win = win
            self._reset()
        m = _FLAGS.search(data)
        if m is None or m[3] == b"t":   # an error frame (or one this reader cannot parse: counted as such)
            self._errors += 1
        else:
            self._counts[m[2] == b"t"][0 if m[1] == b"t" else min(int(m[4]), 8)] += 1
        return closed


class LiveTapError(WmrHilError, ValueError):
    """A tap target that is malformed or not on this host."""


def loopback_target(spec: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` → (host, port); refuses any host that is not a loopback address."""
    kind, _, rest = spec.partition(":")
    host, _, port = rest.rpartition(":")
    if kind != "udp" or not host or not port.isdigit():
        raise LiveTapError(f"{ENV}={spec!r}: expected udp:127.0.0.1:PORT")
    try:
        loop = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loop = False
    if not loop:
        raise LiveTapError(f"{ENV}={spec!r}: the live tap sends to a loopback address only")
    if not 0 < int(port) < 65536:
        raise LiveTapError(f"{ENV}={spec!r}: port out of 1..65535")
    return host, int(port)


class UdpSink:
    """Kept messages as non-blocking datagrams to a loopback address; drops counted, never waited for."""

    def __init__(self, host: str, port: int) -> None:
        self.target = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0
        self.dropped = 0

    def send(self, datagram: bytes) -> None:
        if len(datagram) > MAX_DATAGRAM:
            self.dropped += 1
            return
        try:
            self._sock.sendto(datagram, self.target)
            self.sent += 1
        except OSError:  # EAGAIN (buffer full), ECONNREFUSED from an earlier datagram, EMSGSIZE
            self.dropped += 1

    def close(self) -> None:
        self._sock.close()


class RateLimiter:
    """Per-key token buckets: at most ``rate_hz`` per second on average, ``burst`` in a row."""

    def __init__(self, rate_hz: float = RATE_HZ, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self._period_ns = 1e9 / rate_hz
        self._clock = clock
        self._buckets: dict = {}

    def keep(self, key, burst: int = 1) -> bool:
        now = self._clock()
        b = self._buckets.get(key)
        if b is None:
            b = self._buckets[key] = [float(burst), now]
        b[0] = min(burst, b[0] + (now - b[1]) / self._period_ns)
        b[1] = now
        if b[0] < 1.0:
            return False
        b[0] -= 1.0
        return True


def burst_of(schema_name: str) -> int:
    """Event topics (logs, injections) pass bursts; periodic ones are thinned evenly."""
    return LOG_BURST if schema_name in LOG_SCHEMAS else 1


class LiveTap:
    """Decimates a producer's messages per topic to ``rate_hz`` and hands the kept ones to a sink."""

    def __init__(self, sink: UdpSink | Callable[[str, str, bytes, int, bytes], None], rate_hz: float = RATE_HZ,
                 announce_s: float = 0.5, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self._sink = sink
        self._udp = isinstance(sink, UdpSink)
        self._limit = RateLimiter(rate_hz, clock)
        self._announce_ns = int(announce_s * 1e9)
        self._clock = clock
        self._pid = os.getpid() & 0xFFFFFFFF
        self._channels: dict[int, tuple[str, str, bytes]] = {}
        self._bursts: dict[int, int] = {}
        self._next_ns: dict[int, int] = {}
        self._period_ns = round(1e9 / rate_hz)
        self._announced: dict[int, int] = {}
        self._frames_cid: int | None = None
        self._counter = FrameCounter()
        self.offered = 0
        self.kept = 0

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> LiveTap | None:
        """The tap ``WMR_HIL_LIVE`` asks for, or None when it is unset or empty."""
        spec = (os.environ if environ is None else environ).get(ENV, "")
        if not spec:
            return None
        return cls(UdpSink(*loopback_target(spec)))

    def channel(self, channel_id: int, topic: str, schema: dict) -> None:
        """Register a channel as the writer does (``schema`` is the JSON Schema dict)."""
        name = schema["title"]
        self._channels[channel_id] = (topic, name, json.dumps(schema).encode())
        self._bursts[channel_id] = burst_of(name)
        self._next_ns[channel_id] = -(1 << 62)
        if name == "can_msgs/Frame":
            self._frames_cid = channel_id
            self._channels[COUNTS_CHANNEL] = (COUNTS_TOPIC, FRAME_COUNTS["title"], json.dumps(FRAME_COUNTS).encode())

    def offer(self, channel_id: int, log_ns: int, data: bytes) -> bool:
        """Keep ``data`` (an encoded JSON message) if its topic's bucket allows; True if kept."""
        self.offered += 1
        if channel_id == self._frames_cid and (closed := self._counter.add(log_ns, data)) is not None:
            self._deliver(COUNTS_CHANNEL, self._clock(), *closed)
        now = self._clock()
        nxt = self._next_ns.get(channel_id)
        if nxt is None or now < nxt:  # the common case at 1 kHz: one compare, nothing else
            return False
        burst = self._bursts[channel_id]
        if burst == 1:  # a bucket of one token is a minimum interval
            self._next_ns[channel_id] = now + self._period_ns
        elif not self._limit.keep(channel_id, burst):
            return False
        self.kept += 1
        self._deliver(channel_id, now, log_ns, data)
        return True

    def _deliver(self, channel_id: int, now: int, log_ns: int, data: bytes) -> None:
        topic, name, schema = self._channels[channel_id]
        if not self._udp:
            self._sink(topic, name, schema, log_ns, data)
            return
        if now - self._announced.get(channel_id, -self._announce_ns) >= self._announce_ns:
            self._announced[channel_id] = now
            self._sink.send(ANNOUNCE.pack(b"A", self._pid, channel_id)
                            + json.dumps({"topic": topic, "schema_name": name, "schema": schema.decode()}).encode())
        self._sink.send(HEADER.pack(b"D", self._pid, channel_id, log_ns) + data)

    @property
    def dropped(self) -> int:
        """Kept messages the socket refused (buffer full, too big)."""
        return self._sink.dropped if self._udp else 0

    def close(self) -> None:
        if self._udp:
            self._sink.close()
