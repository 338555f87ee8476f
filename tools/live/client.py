"""A Foxglove WebSocket client that subscribes to every channel: the tests' and the benchmark's viewer.

It speaks the protocol's JSON ``serverInfo``/``advertise``/``subscribe`` and binary message data
(``0x01 | u32 subscription | u64 log time | payload``) with the ``websockets`` package, under
the subprotocol it is given: ``foxglove.sdk.v1`` (foxglove-sdk's server) or ``foxglove.websocket.v1``
(the same protocol under its old name, which Foxglove Studio 1.x and Lichtblick offer; served by
``tools.live.server.LegacyRelay``).
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
import time

SDK = "foxglove.sdk.v1"
LEGACY = "foxglove.websocket.v1"
SUBSCRIBE_RETRIES = 20   # per channel, for a subscription the server refused as to an unknown channel
_UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")


async def watch(url: str, stop: threading.Event, out: dict, subprotocol: str = SDK, keep: bool = True,
                connect_s: float = 5.0) -> None:
    """Subscribe to each channel as it is advertised until ``stop``. Fills ``out``: ``subprotocol``
    (the server's answer), ``channels`` (id → advertised channel), ``count`` (messages received),
    ``status`` (the server's status messages, when it sent any), ``resubscribed`` (subscriptions
    asked for again after the server refused them as to an unknown channel it had advertised) and,
    with ``keep``, ``messages`` [(topic, receive time [s, monotonic], payload)]. Retries the connection
    for ``connect_s`` (a server still starting)."""
    import websockets

    deadline = time.monotonic() + connect_s
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=[subprotocol], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    async with ws:
        out["subprotocol"] = ws.subprotocol
        chans, subs = out.setdefault("channels", {}), {}
        sub_of: dict[int, int] = {}      # channel id -> our subscription id
        retries: dict[int, int] = {}
        msgs = out.setdefault("messages", [])
        out.setdefault("count", 0)
        while not stop.is_set():
            try:
                m = await asyncio.wait_for(ws.recv(), 0.2)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                return
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "status":  # the server's warnings and errors (a refused subscription, …)
                    out.setdefault("status", []).append(d)
                    refused = _UNKNOWN_CHANNEL.match(d.get("message", ""))
                    cid = int(refused.group(1)) if refused else None
                    if cid in sub_of and retries.get(cid, 0) < SUBSCRIBE_RETRIES:
                        # refused although advertised to us: foxglove-sdk's server can take a subscription
                        # before it has recorded the channel it advertised a moment before (seen in
                        # tests: the channel of the run's first topic, advertised as the run starts,
                        # never subscribed). Asking again is what a viewer must do; counted.
                        retries[cid] = retries.get(cid, 0) + 1
                        out["resubscribed"] = out.get("resubscribed", 0) + 1
                        await asyncio.sleep(0.01)
                        await ws.send(json.dumps({"op": "subscribe",
                                                  "subscriptions": [{"id": sub_of[cid], "channelId": cid}]}))
                elif d["op"] == "advertise":
                    new = []
                    for c in d["channels"]:
                        chans[c["id"]] = c
                        subs[len(subs) + 1] = c["topic"]
                        sub_of[c["id"]] = len(subs)
                        new.append({"id": len(subs), "channelId": c["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif m[0] == 0x01:
                out["count"] += 1
                if keep:
                    sub, _log_ns = struct.unpack_from("<IQ", m, 1)
                    msgs.append((subs[sub], time.monotonic(), m[13:]))


class Watcher:
    """``watch`` in a daemon thread: ``Watcher(url).start()`` … ``.stop()`` returns ``out``."""

    def __init__(self, url: str, subprotocol: str = SDK, keep: bool = True) -> None:
        self.out: dict = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(url, subprotocol, keep), daemon=True)

    def _run(self, url: str, subprotocol: str, keep: bool) -> None:
        try:
            asyncio.run(watch(url, self._stop, self.out, subprotocol, keep))
        except Exception as exc:  # reported to the caller through out, not lost in a thread
            self.out["error"] = repr(exc)

    def start(self) -> Watcher:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> dict:
        self._stop.set()
        self._thread.join(timeout)
        return self.out
