"""``wmr-hil replay RUN.mcap [--speed X]``: serve a recorded run over the live view's server.

The channels are the file's (same topics, same JSON Schemas), so the layout that watches a live
bench (docs/foxglove/) shows a run from CI as if it were running. Messages are played in log-time
order at ``speed`` times their recorded pace, each topic thinned to ``RATE_HZ`` of *playback*
time as the live taps do; the first subscription starts the clock (or ``--wait`` seconds pass).
The bus load is published as the live bench does (``/can/bus_load``, from the plant's frames per
0.1 s of log time), counted here from every frame of the file.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

from runlog.live_tap import _SOURCE, COUNTS_TOPIC, FRAME_COUNTS, RATE_HZ, FrameCounter, RateLimiter, burst_of
from runlog.reader import read_part
from tools.live.options import DEFAULT_PORT
from tools.live.server import (
    _BUS_LOAD_JSON,
    BUS_LOAD,
    BUS_LOAD_TOPIC,
    BusLoadRelay,
    LegacyRelay,
    LiveServer,
)


class _FirstSubscriber:
    """A foxglove-sdk ServerListener that sets an event on the first subscription."""

    def __init__(self) -> None:
        self.event = threading.Event()

    def on_subscribe(self, client, channel) -> None:
        self.event.set()

    def on_unsubscribe(self, client, channel) -> None:
        pass

    def on_client_advertise(self, client, channel) -> None:
        pass

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        pass


def replay(path: str | Path, speed: float = 1.0, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
           allow_remote: bool = False, wait_s: float = 30.0, rate_hz: float = RATE_HZ, announce=print,
           bitrate: float = 1e6, legacy_port: int | None = None) -> dict:
    """Play ``path`` once; returns counts. ``speed`` > 0 (2 = twice as fast as recorded)."""
    if not speed > 0:
        raise ValueError(f"--speed {speed}: must be > 0")
    part = read_part(path)
    if not part.messages:
        raise ValueError(f"{path}: no messages to replay")
    first = _FirstSubscriber()
    server = LiveServer(host, port, allow_remote, name=f"wmr-hil replay {Path(path).name}", listener=first)
    legacy = None
    try:
        if legacy_port is not None:
            legacy = LegacyRelay(server.url.replace("0.0.0.0", "127.0.0.1"), host, legacy_port, allow_remote)
        channels = {}
        for cid, ch in part.channels.items():
            schema = part.schemas.get(ch.schema_id)
            if schema is None or ch.message_encoding != "json":
                continue
            channels[cid] = (ch.topic, schema.name, schema.data)
            server.channel(ch.topic, schema.name, schema.data)  # advertised before the clock starts
        server.channel(BUS_LOAD_TOPIC, BUS_LOAD["title"], _BUS_LOAD_JSON)
        relay = BusLoadRelay(server.publish, bitrate, source="plant")
        counters: dict[bytes, FrameCounter] = {}
        counts_schema = json.dumps(FRAME_COUNTS).encode()
        announce(f"replay: {path} on {server.url}, {len(part.messages)} messages at {speed:g}x"
                 + (f" (foxglove.websocket.v1 on {legacy.url})" if legacy else ""), flush=True)
        first.event.wait(wait_s)
        msgs = sorted(part.messages, key=lambda m: m.log_time)
        log0 = msgs[0].log_time
        play_ns = [0]
        limit = RateLimiter(rate_hz, clock=lambda: play_ns[0])
        t0 = time.monotonic_ns()
        served = 0
        for m in msgs:
            ch = channels.get(m.channel_id)
            if ch is None:
                continue
            play_ns[0] = int((m.log_time - log0) / speed)
            closed = None
            if ch[1] == "can_msgs/Frame":
                src = _SOURCE.search(m.data)
                closed = counters.setdefault(src[1] if src else b"", FrameCounter()).add(m.log_time, m.data)
            keep = limit.keep(ch[0], burst_of(ch[1]))
            if not keep and closed is None:
                continue
            ahead = t0 + play_ns[0] - time.monotonic_ns()
            if ahead > 0:
                time.sleep(ahead / 1e9)
            if closed is not None:
                relay(COUNTS_TOPIC, FRAME_COUNTS["title"], counts_schema, *closed)
            if keep:
                server.publish(*ch, m.log_time, m.data)
                served += 1
        return {"messages": len(msgs), "served": served, "subscribed": first.event.is_set(),
                "wall_s": (time.monotonic_ns() - t0) / 1e9, "url": server.url}
    finally:
        if legacy is not None:
            legacy.stop()
        server.stop()


def cmd_replay(args) -> int:
    from tools.live.options import live_bind

    host, port, allow = live_bind(args)
    out = replay(args.run, args.speed, host, port, allow, args.wait, bitrate=getattr(args, "bitrate", 1e6),
                 legacy_port=getattr(args, "live_legacy_port", None))
    print(f"replay: served {out['served']} of {out['messages']} messages in {out['wall_s']:.1f} s"
          + ("" if out["subscribed"] else " (no viewer subscribed)"))
    return 0
