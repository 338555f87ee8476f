"""The live view: a Foxglove WebSocket server (``foxglove-sdk``) fed by the processes' live taps.

``wmr-hil bench --live``: the bench process hosts the server and a receiver thread that reads
the taps' datagrams (runlog/live_tap.py) from 127.0.0.1 and republishes each on a channel of the
same topic and JSON Schema as the MCAP, so one Foxglove layout serves a live run and a recorded
``run.mcap``. Both processes' topics meet on one server; a topic both log (``/can/frames``) is one
channel, decimated again here to ``RATE_HZ``. ``wmr-hil firmware --live`` hosts the server in the
firmware process and its tap publishes straight to it, in the firmware's idle time.

The server runs on foxglove-sdk's own native threads; publishing is a copy into each client's
queue (``message_backlog_size`` messages; the oldest is dropped when a client does not read),
so a stalled viewer never blocks the loop. The server binds 127.0.0.1 unless another host is
named explicitly (``--live-host``).

Old viewers: foxglove-sdk's server accepts the WebSocket subprotocol ``foxglove.sdk.v1`` only
(every release from 0.x to 0.30 has one name, no option; it is ``foxglove.websocket.v1`` renamed,
the messages unchanged). Foxglove Studio 1.x and Lichtblick before its 2025 support of the new name
offer ``foxglove.websocket.v1`` alone and get HTTP 400. ``--live-legacy-port`` starts
``LegacyRelay``: a loopback WebSocket server that accepts either name and relays each viewer's
frames, both ways and unchanged, over its own ``foxglove.sdk.v1`` connection to the server. A slow
viewer stalls only its relay, whose upstream queue in the server then drops the oldest.

Bus load, live: each tap counts every CAN frame it sees per 0.1 s window (runlog/live_tap.py);
``BusLoadRelay`` turns the counts into wire bits (bus/bus_time.py) and a load at the bench's
``--bitrate`` on ``/can/bus_load`` (the plant's view in a bench, the firmware's own with
``firmware --live``), 10 messages a second.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import socket
import struct
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from bus.bus_time import frame_bits
from runlog.live_tap import ANNOUNCE, COUNTS_TOPIC, ENV, FRAME_COUNTS, HEADER, RATE_HZ, RateLimiter, burst_of
from tools.live.options import DEFAULT_PORT, live_bind
from wmr_hil_errors import WmrHilError

INSTALL_HINT = "the live view needs foxglove-sdk: pip install -e '.[live]'"
BACKLOG = 256
STOP_TIMEOUT_S = 5.0  # the longest a bench waits for the live server to close its connections [s]
"""Messages queued per client before the oldest is dropped (foxglove-sdk's default is 1024)."""


BUS_LOAD_TOPIC = "/can/bus_load"
BUS_LOAD = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "wmr_hil/BusLoad",
            "description": "CAN bus load in one window of log time, from the frames one process saw",
            "type": "object", "properties": {
                "window_start_ns": {"type": "integer", "description": "window start, log time [ns]"},
                "window_s": {"type": "number", "description": "window length [s]"},
                "source": {"type": "string", "description": "the process whose frames were counted"},
                "frames": {"type": "integer", "description": "frames in the window (error frames included)"},
                "bits": {"type": "integer", "description": "wire bits of its data frames, intermission "
                                                           "included, no stuff bits (bus/bus_time.frame_bits)"},
                "bitrate": {"type": "number", "description": "bit rate [bit/s]"},
                "load_percent": {"type": "number", "description": "bits / (window × bitrate) [%]"}},
            "required": ["window_start_ns", "window_s", "source", "frames", "bits", "bitrate", "load_percent"]}
_BUS_LOAD_JSON = json.dumps(BUS_LOAD).encode()


def bus_load_of(counts: dict, bitrate: float) -> dict:
    """A ``wmr_hil/BusLoad`` message from a tap's ``wmr_hil/FrameCounts`` one."""
    bits = sum(n * frame_bits(dlc, ext) for ext, key in ((False, "standard"), (True, "extended"))
               for dlc, n in enumerate(counts[key]))
    frames = sum(counts["standard"]) + sum(counts["extended"]) + counts["errors"]
    return {"window_start_ns": counts["window_start_ns"], "window_s": counts["window_s"], "source": counts["source"],
            "frames": frames, "bits": bits,
            "bitrate": bitrate, "load_percent": 100.0 * bits / (counts["window_s"] * bitrate)}


class BusLoadRelay:
    """A publish sink in front of another: ``FrameCounts`` messages become ``BusLoad`` ones on
    ``BUS_LOAD_TOPIC`` (only ``source``'s when one is named); everything else passes unchanged."""

    def __init__(self, publish: Callable[[str, str, bytes, int, bytes], None], bitrate: float = 1e6,
                 source: str | None = None) -> None:
        if not bitrate > 0:
            raise LiveError(f"live view: bit rate {bitrate} must be > 0")
        self._publish, self.bitrate, self.source = publish, bitrate, source

    def __call__(self, topic: str, schema_name: str, schema_json: bytes, log_ns: int, data: bytes) -> None:
        if topic != COUNTS_TOPIC:
            self._publish(topic, schema_name, schema_json, log_ns, data)
            return
        counts = json.loads(data)
        if self.source is None or counts.get("source") == self.source:
            self._publish(BUS_LOAD_TOPIC, BUS_LOAD["title"], _BUS_LOAD_JSON, log_ns,
                          json.dumps(bus_load_of(counts, self.bitrate)).encode())


class LiveError(WmrHilError, ValueError):
    """The live view cannot start (missing package, refused address, port in use): a one-line error."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(host: str, allow_remote: bool) -> None:
    """Refuse a non-loopback bind unless the caller named the host explicitly (``allow_remote``)."""
    if not is_loopback(host) and not allow_remote:
        raise LiveError(f"live view: refusing to bind {host} (not loopback) without an explicit --live-host")


def _foxglove():
    try:
        import foxglove
    except ImportError:
        raise LiveError(INSTALL_HINT) from None
    return foxglove


class LiveServer:
    """A Foxglove WebSocket server with channels made on first use, one per topic."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, allow_remote: bool = False,
                 name: str = "wmr-hil", backlog: int = BACKLOG, listener=None) -> None:
        check_bind(host, allow_remote)
        fg = _foxglove()
        self._fg = fg
        self._ctx = fg.Context()
        try:
            self._server = fg.start_server(name=name, host=host, port=port, context=self._ctx,
                                           message_backlog_size=backlog, server_listener=listener)
        except Exception as exc:  # the SDK raises its own error type for a bind that fails
            raise LiveError(f"live view: cannot serve on {host}:{port}: {exc}") from None
        self.host = host
        self.port = self._server.port
        self._channels: dict[str, object] = {}
        self.published = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def channel(self, topic: str, schema_name: str, schema_json: bytes):
        ch = self._channels.get(topic)
        if ch is None:
            schema = self._fg.Schema(name=schema_name, encoding="jsonschema", data=schema_json)
            ch = self._channels[topic] = self._fg.Channel(topic, schema=schema, message_encoding="json",
                                                          context=self._ctx)
        return ch

    def publish(self, topic: str, schema_name: str, schema_json: bytes, log_ns: int, data: bytes) -> None:
        """One JSON message on ``topic`` (the channel is advertised on first use). A sink for LiveTap."""
        self.channel(topic, schema_name, schema_json).log(data, log_time=log_ns)
        self.published += 1

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> bool:
        """Stop serving; False when the SDK's close did not finish within ``timeout_s`` [s]. Its close
        is graceful: a viewer that stopped reading (its socket buffers full) holds it for ever, and a
        bench must end all the same, so the close goes on in a daemon thread and the bench does not
        wait for it longer than this."""
        closing = threading.Thread(target=self._server.stop, name="live-server-stop", daemon=True)
        closing.start()
        closing.join(timeout_s)
        return not closing.is_alive()


SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"


class LegacyRelay:
    """``foxglove.websocket.v1`` (and ``foxglove.sdk.v1``) on ``host:port``, relayed to ``upstream``
    (a ``foxglove.sdk.v1`` server's ws:// URL) one connection per viewer, in an asyncio thread."""

    def __init__(self, upstream: str, host: str = "127.0.0.1", port: int = 0, allow_remote: bool = False) -> None:
        check_bind(host, allow_remote)
        try:
            from websockets.asyncio.server import serve
        except ImportError:
            raise LiveError(INSTALL_HINT) from None
        self.upstream, self.host = upstream, host
        self.relayed = self.viewers = 0
        self._loop = asyncio.new_event_loop()
        started = threading.Event()
        failed: list[BaseException] = []

        async def start():
            try:
                self._server = await serve(self._viewer, host, port, subprotocols=[LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL],
                                           max_size=None, compression=None)
                self.port = self._server.sockets[0].getsockname()[1]
            except OSError as exc:
                failed.append(exc)
            started.set()

        def run():
            self._loop.run_until_complete(start())
            if not failed:
                self._loop.run_forever()

        self._thread = threading.Thread(target=run, name="live-legacy-relay", daemon=True)
        self._thread.start()
        started.wait(10)
        if failed or not started.is_set():
            raise LiveError(f"live view: cannot serve the legacy relay on {host}:{port}: "
                            f"{failed[0] if failed else 'timed out'}")

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    async def _viewer(self, down) -> None:
        from websockets.asyncio.client import connect

        self.viewers += 1
        async with connect(self.upstream, subprotocols=[SDK_SUBPROTOCOL], max_size=None, compression=None) as up:
            async def pump(src, dst):
                async for frame in src:
                    await dst.send(frame)
                    self.relayed += 1

            tasks = [asyncio.ensure_future(pump(up, down)), asyncio.ensure_future(pump(down, up))]
            _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in pending:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)  # a viewer gone: its relay ends, nothing else

    def stop(self) -> None:
        async def close():
            self._server.close()
            await self._server.wait_closed()

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(close(), self._loop).result(5)
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)


class TapReceiver:
    """Reads the live taps' datagrams on 127.0.0.1 in a thread and republishes them, ≤ ``rate_hz`` per topic."""

    def __init__(self, publish: Callable[[str, str, bytes, int, bytes], None], rate_hz: float = RATE_HZ) -> None:
        self._publish = publish
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.2)
        self.port = self._sock.getsockname()[1]
        self._limit = RateLimiter(rate_hz)
        self._announced: dict[tuple[int, int], tuple[str, str, bytes]] = {}
        self.received = self.unknown = self.malformed = self.decimated = self.publish_errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-tap-receiver", daemon=True)
        self._thread.start()

    @property
    def env(self) -> dict[str, str]:
        """The environment entry that points a process's tap here."""
        return {ENV: f"udp:127.0.0.1:{self.port}"}

    def handle(self, datagram: bytes) -> None:
        """One datagram: an announcement records a channel, a data message is published if kept."""
        self.received += 1
        kind = datagram[:1]
        try:
            if kind == b"A":
                _, pid, cid = ANNOUNCE.unpack_from(datagram)
                info = json.loads(datagram[ANNOUNCE.size:])
                self._announced[(pid, cid)] = (info["topic"], info["schema_name"], info["schema"].encode())
                return
            if kind != b"D":
                self.malformed += 1
                return
            _, pid, cid, log_ns = HEADER.unpack_from(datagram)
        except (struct.error, ValueError, KeyError, TypeError, AttributeError):
            self.malformed += 1
            return
        ch = self._announced.get((pid, cid))
        if ch is None:
            self.unknown += 1
            return
        # frame counts are 10 a second per process by construction; both processes' share a topic
        if ch[1] != FRAME_COUNTS["title"] and not self._limit.keep(ch[0], burst_of(ch[1])):
            self.decimated += 1
            return
        try:
            self._publish(ch[0], ch[1], ch[2], log_ns, datagram[HEADER.size:])
        except Exception:  # the server refused it (a closed channel, …): counted, the receiver goes on
            self.publish_errors += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.handle(data)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self._sock.close()


class ViewerGate:
    """A foxglove-sdk server listener that opens on a viewer's first subscription (``wait``).

    The server calls the listener methods of the capabilities it offers: with none offered (the
    bench's server), those are ``on_subscribe`` and ``on_unsubscribe``."""

    def __init__(self) -> None:
        self._subscribed = threading.Event()

    def on_subscribe(self, client, channel) -> None:
        self._subscribed.set()

    def on_unsubscribe(self, client, channel) -> None:
        pass

    def wait(self, timeout_s: float) -> bool:
        """True once some viewer has subscribed to a channel, False after ``timeout_s`` [s] without one."""
        return self._subscribed.wait(timeout_s)


class BenchLive:
    """Server + receiver for ``wmr-hil bench --live``: start before the processes, stop after.

    The bench's own ``/can/bus_load`` channel is advertised from the start, so a viewer that
    connects before the processes run has a channel to subscribe to, and ``wait_for_viewer`` can
    hold the run until one has (``--live-wait``: a lockstep run is over in a second or two)."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, allow_remote: bool = False,
                 bitrate: float = 1e6) -> None:
        self.gate = ViewerGate()
        self.server = LiveServer(host, port, allow_remote, listener=self.gate)
        self.server.channel(BUS_LOAD_TOPIC, BUS_LOAD["title"], _BUS_LOAD_JSON)
        self._relay = BusLoadRelay(self.server.publish, bitrate, source="plant")
        self._listeners: list[Callable[[str, int, bytes], None]] = []
        self.receiver = TapReceiver(self._pass_on)
        self.legacy: LegacyRelay | None = None
        self.waited_s: float | None = None
        self.viewer_before_start: bool | None = None

    def _pass_on(self, topic: str, schema_name: str, schema_json: bytes, log_ns: int, data: bytes) -> None:
        self._relay(topic, schema_name, schema_json, log_ns, data)
        for listen in self._listeners:
            listen(topic, log_ns, data)

    def listen(self, listener: Callable[[str, int, bytes], None]) -> None:
        """Also hand ``listener(topic, log_ns, data)`` each message the taps send (in the receiver's
        thread); it may publish on the server (``publish``)."""
        self._listeners.append(listener)

    def publish(self, topic: str, schema_name: str, schema_json: bytes, log_ns: int, data: bytes) -> None:
        self.server.publish(topic, schema_name, schema_json, log_ns, data)

    def wait_for_viewer(self, timeout_s: float) -> bool:
        """Block until a viewer subscribes (True) or ``timeout_s`` [s] pass (False); both recorded."""
        t0 = time.monotonic()
        self.viewer_before_start = self.gate.wait(timeout_s)
        self.waited_s = round(time.monotonic() - t0, 3)
        return self.viewer_before_start

    def stop(self) -> dict:
        """Stop both; returns counts for the summary."""
        import os

        if os.environ.get(ENV) == self.receiver.env[ENV]:
            del os.environ[ENV]
        self.receiver.stop()
        if self.legacy is not None:
            self.legacy.stop()
        closed = self.server.stop()
        r = self.receiver
        return {"url": self.server.url, "received": r.received, "published": self.server.published,
                "closed_cleanly": closed,
                "decimated": r.decimated, "unknown_channel": r.unknown, "malformed": r.malformed,
                "publish_errors": r.publish_errors,
                **({"waited_s": self.waited_s, "viewer_before_start": self.viewer_before_start}
                   if self.waited_s is not None else {}),
                **({"legacy_url": self.legacy.url, "legacy_viewers": self.legacy.viewers} if self.legacy else {})}


def start_legacy(args, server: LiveServer) -> LegacyRelay | None:
    """The relay ``--live-legacy-port`` asks for (bound as the server is), or None."""
    port = getattr(args, "live_legacy_port", None)
    if port is None:
        return None
    host, _, allow = live_bind(args)
    relay = LegacyRelay(server.url.replace("0.0.0.0", "127.0.0.1"), host, port, allow)
    print(f"live: foxglove.websocket.v1 (Foxglove Studio 1.x, Lichtblick) on {relay.url}", flush=True)
    return relay


class FirmwareLive:
    """``wmr-hil firmware --live``: the server in the firmware process, fed by its tap in idle time."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, allow_remote: bool = False,
                 bitrate: float = 1e6) -> None:
        from runlog.live_tap import LiveTap

        self.server = LiveServer(host, port, allow_remote, name="wmr-hil firmware")
        self.tap = LiveTap(BusLoadRelay(self.server.publish, bitrate))
        self.legacy: LegacyRelay | None = None
        # the tap sees what the MCAP writer encodes: without --out the writer logs to a scratch file
        self.scratch = Path(tempfile.mkstemp(prefix="wmr-hil-live-", suffix=".mcap")[1])

    def stop(self, keep: bool = False) -> dict:
        if self.legacy is not None:
            self.legacy.stop()
        self.server.stop()
        if not keep:
            self.scratch.unlink(missing_ok=True)
        return {"url": self.server.url, "offered": self.tap.offered, "published": self.server.published}


def start_bench_live(args):
    """``BenchLive`` for ``bench --live`` with ``WMR_HIL_LIVE`` set for the child processes; None without --live.
    A missing foxglove-sdk or a refused bind raises ``LiveError`` (one line: how to install, or why)."""
    import os

    if not getattr(args, "live", False):
        return None
    wait = getattr(args, "live_wait", 0.0) or 0.0
    if not 0 <= wait <= 3600:
        raise LiveError(f"live view: --live-wait {wait:g} s out of 0..3600")
    host, port, allow = live_bind(args)
    live = BenchLive(host, port, allow, getattr(args, "bitrate", 1e6))
    os.environ.update(live.receiver.env)
    print(f"live: Foxglove WebSocket on {live.server.url} (open connection → Foxglove WebSocket)", flush=True)
    live.legacy = start_legacy(args, live.server)
    if wait > 0:
        print(f"live: waiting up to {wait:g} s for a viewer to subscribe", flush=True)
        if not live.wait_for_viewer(wait):
            print(f"live: no viewer after {wait:g} s; starting", flush=True)
    return live


def start_firmware_live(args):
    """``FirmwareLive`` for ``firmware --live``; None without --live (``LiveError`` as for the bench)."""
    if not getattr(args, "live", False):
        return None
    host, port, allow = live_bind(args)
    live = FirmwareLive(host, port, allow, getattr(args, "bitrate", None) or 1e6)
    print(f"live: Foxglove WebSocket on {live.server.url} (the firmware's own topics)", flush=True)
    live.legacy = start_legacy(args, live.server)
    return live
