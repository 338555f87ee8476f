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
every ``announce_s`` seconds, so a server that starts late still learns the schemas.
"""

from __future__ import annotations

import ipaddress
import json
import os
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
                 announce_s: float = 2.0, clock: Callable[[], int] = time.monotonic_ns) -> None:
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

    def offer(self, channel_id: int, log_ns: int, data: bytes) -> bool:
        """Keep ``data`` (an encoded JSON message) if its topic's bucket allows; True if kept."""
        self.offered += 1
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
        topic, name, schema = self._channels[channel_id]
        if not self._udp:
            self._sink(topic, name, schema, log_ns, data)
            return True
        if now - self._announced.get(channel_id, -self._announce_ns) >= self._announce_ns:
            self._announced[channel_id] = now
            self._sink.send(ANNOUNCE.pack(b"A", self._pid, channel_id)
                            + json.dumps({"topic": topic, "schema_name": name, "schema": schema.decode()}).encode())
        self._sink.send(HEADER.pack(b"D", self._pid, channel_id, log_ns) + data)
        return True

    @property
    def dropped(self) -> int:
        """Kept messages the socket refused (buffer full, too big)."""
        return self._sink.dropped if self._udp else 0

    def close(self) -> None:
        if self._udp:
            self._sink.close()
