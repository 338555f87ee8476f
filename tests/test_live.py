"""The live view: a Foxglove WebSocket client watching a lockstep bench, the loopback-only bind,
a viewer that never reads, the tap's decimation and its refusals.

The reading client (tools/live/client.py) speaks Foxglove's WebSocket protocol — JSON
``serverInfo``/``advertise``/``subscribe``, binary message data ``0x01 | u32 subscription | u64 log
time | payload`` — under ``foxglove.websocket.v1`` (what Foxglove Studio 1.x and Lichtblick offer)
through the bench's ``--live-legacy-port`` relay; the stalled one under ``foxglove.sdk.v1`` (the
name foxglove-sdk's server accepts) straight to the server.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from runlog import schemas
from runlog.live_tap import LOG_BURST, LiveTap, LiveTapError, loopback_target
from runlog.reader import read_part
from tools.live.client import LEGACY, SDK, Watcher

fg = pytest.importorskip("foxglove", reason="the live extra: pip install -e '.[live]'")
websockets = pytest.importorskip("websockets")

ROOT = Path(__file__).resolve().parent.parent
SUBPROTOCOL = SDK
SCHEMAS = {s["title"]: s for s in vars(schemas).values() if isinstance(s, dict) and "title" in s}
from tools.live.server import BUS_LOAD, BUS_LOAD_TOPIC  # noqa: E402 — after the skip when foxglove-sdk is absent

SCHEMAS[BUS_LOAD["title"]] = BUS_LOAD
EXPECTED = {"/firmware/cycle": "wmr_hil/FirmwareCycle", "/controller/state": "wmr_hil/ControllerState",
            "/reference": "wmr_hil/Reference", "/plant/truth": "wmr_hil/PlantTruth", "/can/frames": "can_msgs/Frame",
            "/robot/pose": "foxglove.PoseInFrame", "/reference/pose": "foxglove.PoseInFrame",
            "/tf": "foxglove.FrameTransform", "/firmware/log": "foxglove.Log", "/plant/log": "foxglove.Log"}
RATE = 50.0


def assert_every_topic_received(seen: dict, server_counts: dict | None) -> None:
    """The viewer ended without an error and got a message of every periodic topic (the logs may
    have had nothing to say). Seen twice in CI with a 10 s bench: a topic advertised but never
    received (its tap's first announcement lost, the channel made only at the run's end, we think);
    the message says why next time."""
    per_topic: dict[str, int] = {}
    for t, _, _ in seen["messages"]:
        per_topic[t] = per_topic.get(t, 0) + 1
    assert "error" not in seen and set(EXPECTED) - {"/plant/log", "/firmware/log"} <= set(per_topic), {
        "viewer_error": seen.get("error"), "received_per_topic": per_topic, "status": seen.get("status"),
        "server": server_counts}


class StalledClient:
    """A raw-socket client that handshakes, reads the advertisement, subscribes to all and never reads again."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self.sock.connect((host, port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
        self._buf = b""
        while b"\r\n\r\n" not in self._buf:
            self._buf += self.sock.recv(4096)
        head, self._buf = self._buf.split(b"\r\n\r\n", 1)
        assert b" 101 " in head.split(b"\r\n")[0], head
        self.subscribed = 0
        chans: dict[int, str] = {}
        wanted = set(EXPECTED) - {"/plant/log", "/firmware/log"}
        deadline = time.monotonic() + 20
        while not wanted <= set(chans.values()) and time.monotonic() < deadline:  # no data comes before subscribing
            d = json.loads(self._text_frame())
            if d["op"] == "advertise":
                chans.update({c["id"]: c["topic"] for c in d["channels"]})
        subs = [{"id": i + 1, "channelId": cid} for i, cid in enumerate(chans)]
        self._send_text(json.dumps({"op": "subscribe", "subscriptions": subs}).encode())
        self.subscribed = len(subs)

    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            self._buf += self.sock.recv(65536)
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _text_frame(self) -> bytes:
        b0, b1 = self._read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack("!H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack("!Q", self._read(8))[0]
        payload = self._read(n)
        return payload if b0 & 0x0F == 1 else b'{"op": "other"}'

    def _send_text(self, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack("!H", n))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A lockstep bench with --live on a free port, one reading client and one stalled client."""
    out = tmp_path_factory.mktemp("live")
    # 30 s of lockstep is 6-8 s of wall time: long enough that a viewer slowed by a loaded host, or a
    # tap announcement lost to a full socket buffer (re-sent every 0.5 s), still sees every topic
    duration, rate = 30.0, 500
    bench = subprocess.Popen([sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport",
                              "udp_multicast", "--rate", str(rate), "--duration", str(duration), "--quiet",
                              "--live", "--live-port", "0", "--live-legacy-port", "0", "--live-wait", "120",
                              "--out", str(out), "--json", str(out / "s.json")],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = bench.stdout.readline()
    assert line.startswith("live: "), line + bench.stderr.read()
    url = line.split()[4]
    host, port = url[len("ws://"):].rsplit(":", 1)
    legacy_line = bench.stdout.readline()
    assert legacy_line.startswith("live: foxglove.websocket.v1"), legacy_line + bench.stderr.read()
    # the run starts once this viewer has subscribed (--live-wait): a lockstep run is over in ~1.5 s,
    # and a viewer that a loaded host connects late once saw no /reference/pose message at all (CI).
    # Read by line: communicate() reads the pipe itself and never sees what readline() buffered.
    wait_line = bench.stdout.readline()
    assert wait_line == "live: waiting up to 120 s for a viewer to subscribe\n", wait_line + bench.stderr.read()
    watcher = Watcher(legacy_line.split()[-1], subprotocol=LEGACY).start()
    stalled = StalledClient(host, int(port))
    try:
        # a safety net: 6-8 s quiet; with a CPU hog on both CPUs and the other worker's runs a lockstep
        # run is 5-20 times slower, and 180 s ran out once in a stress run
        rest, err = bench.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        bench.kill()
        rest, err = bench.communicate()
        raise AssertionError(f"the bench was still running after 600 s: {rest[-1000:]} {err[-2000:]}") from None
    finally:
        seen = watcher.stop()
        stalled.close()
    assert bench.returncode == 0, err
    assert "no viewer" not in rest, rest
    return {"seen": seen, "summary": json.loads((out / "s.json").read_text()), "out": out, "stalled": stalled,
            "duration": duration, "rate": rate, "stdout": line + legacy_line + wait_line + rest}


def test_client_sees_the_mcap_topics_with_their_schemas(live_run):
    seen = live_run["seen"]
    assert seen["subprotocol"] == LEGACY, seen.get("error")
    chans = {c["topic"]: c for c in seen["channels"].values()}
    assert set(EXPECTED) <= set(chans)
    part = read_part(live_run["out"] / "run.mcap")
    recorded = {part.channels[m.channel_id].topic for m in part.messages}
    for topic, c in chans.items():
        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
        assert json.loads(c["schema"]) == SCHEMAS[c["schemaName"]], topic
        # the bus load is the live view's own (the recorded run has every frame: wmr-hil analyze)
        assert topic in recorded or topic == BUS_LOAD_TOPIC, f"{topic} served live but absent from run.mcap"
    for topic, name in EXPECTED.items():
        assert chans[topic]["schemaName"] == name
    assert_every_topic_received(seen, live_run["summary"].get("live"))
    for topic, _, payload in seen["messages"]:  # each payload carries its schema's required fields
        msg = json.loads(payload)
        assert set(SCHEMAS[EXPECTED.get(topic, chans[topic]["schemaName"])]["required"]) <= set(msg), topic


def test_bus_load_is_live_and_counts_every_frame_the_plant_logged(live_run):
    """Each live /can/bus_load window holds the wire bits of exactly the plant's frames that run.mcap
    has in that window of log time (bus_time.frame_bits of each recorded frame)."""
    from bus.bus_time import frame_bits

    seen = live_run["seen"]
    loads = [json.loads(p) for t, _, p in seen["messages"] if t == BUS_LOAD_TOPIC]
    per_topic: dict[str, int] = {}
    for t, _, _ in seen["messages"]:
        per_topic[t] = per_topic.get(t, 0) + 1
    # seen once in CI: no bus-load message at all; this says where they went the next time
    assert len(loads) >= 5, {"advertised": sorted(c["topic"] for c in seen["channels"].values()),
                             "received_per_topic": per_topic, "bench_live": live_run["summary"].get("live")}
    part = read_part(live_run["out"] / "run.mcap")
    frames = [(m.log_time, json.loads(m.data)) for m in part.messages
              if part.channels[m.channel_id].topic == "/can/frames"]
    frames = [(t, f) for t, f in frames if f["source"] == "plant"]
    for load in loads:
        assert load["source"] == "plant" and load["bitrate"] == 1e6
        lo, hi = load["window_start_ns"], load["window_start_ns"] + round(load["window_s"] * 1e9)
        inside = [f for t, f in frames if lo <= t < hi]
        bits = sum(frame_bits(0 if f["is_rtr"] else f["dlc"], f["is_extended"]) for f in inside if not f["is_error"])
        assert (load["frames"], load["bits"]) == (len(inside), bits)
        assert load["load_percent"] == pytest.approx(100 * bits / (load["window_s"] * 1e6))


def test_the_bench_holds_its_start_for_a_viewer_and_records_the_wait(live_run):
    live = live_run["summary"]["live"]
    assert live["viewer_before_start"] is True and 0 <= live["waited_s"] < 120


def test_the_viewer_gate_opens_on_a_subscription_only():
    """No viewer: the wait times out (False); a viewer that subscribes to the bench's own
    /can/bus_load channel, advertised before any process runs, opens it."""
    from tools.live.server import BenchLive

    live = BenchLive("127.0.0.1", 0)
    try:
        assert live.wait_for_viewer(0.2) is False and live.waited_s >= 0.2
        watcher = Watcher(live.server.url).start()
        try:
            assert live.wait_for_viewer(30) is True
        finally:
            seen = watcher.stop()
        assert [c["topic"] for c in seen["channels"].values()] == [BUS_LOAD_TOPIC]
    finally:
        counts = live.stop()
    assert counts["viewer_before_start"] is True


def test_a_negative_live_wait_is_refused_before_anything_starts():
    r = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--live", "--live-port", "0", "--live-wait", "-1",
                        "--duration", "1", "--quiet", "--out", "/nonexistent/never"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--live-wait -1 s out of 0..3600" in r.stderr, (r.returncode, r.stderr)


def test_the_sdk_server_refuses_the_old_subprotocol_and_the_relay_serves_it():
    """foxglove-sdk answers ``foxglove.websocket.v1`` with HTTP 400; the relay accepts it and passes
    the server's own messages through (its serverInfo, its advertisement)."""
    from tools.live.server import LegacyRelay, LiveServer

    srv = LiveServer("127.0.0.1", 0)
    relay = LegacyRelay(srv.url, "127.0.0.1", 0)
    try:
        srv.channel("/x", "wmr_hil/Reference", json.dumps(schemas.REFERENCE).encode())

        async def first_messages(url, proto):
            async with websockets.connect(url, subprotocols=[proto]) as ws:
                return ws.subprotocol, [json.loads(await ws.recv()) for _ in range(2)]

        import asyncio

        with pytest.raises(websockets.InvalidStatus, match="400"):
            asyncio.run(first_messages(srv.url, LEGACY))
        proto, msgs = asyncio.run(first_messages(relay.url, LEGACY))
        assert proto == LEGACY
        assert [m["op"] for m in msgs] == ["serverInfo", "advertise"] and msgs[1]["channels"][0]["topic"] == "/x"
        assert relay.viewers == 1
    finally:
        relay.stop()
        srv.stop()
    with pytest.raises(Exception, match="not loopback"):
        LegacyRelay(srv.url, "0.0.0.0", 0)


def test_tap_counts_every_frame_per_window_before_decimating():
    """2.5 windows of frames at 4 kHz: each closed window's counts, by data length and id format."""
    from runlog.live_tap import COUNT_WINDOW_NS, COUNTS_TOPIC
    from runlog.records import can_frame_record

    now = [0]
    got = []
    tap = LiveTap(lambda topic, name, schema, log_ns, data: got.append((topic, log_ns, data)), clock=lambda: now[0])
    tap.channel(3, "/can/frames", schemas.CAN_FRAME)
    sent = {}
    for i in range(1000):   # 0.25 s: windows 0 and 1 close, window 2 stays open
        now[0] = t = i * 250_000
        dlc = i % 9
        rec = can_frame_record(0x181 + i % 2, bytes(dlc), "rx", t, "TPDO1", "plant")
        tap.offer(3, t, json.dumps(rec).encode())
        sent.setdefault(t // COUNT_WINDOW_NS, [0] * 9)[dlc] += 1
    counts = [(log_ns, json.loads(d)) for topic, log_ns, d in got if topic == COUNTS_TOPIC]
    assert [c["window_start_ns"] for _, c in counts] == [0, COUNT_WINDOW_NS]
    for log_ns, c in counts:
        assert c["standard"] == sent[log_ns // COUNT_WINDOW_NS] and c["extended"] == [0] * 9 and c["errors"] == 0
        assert c["source"] == "plant"
    # the frames themselves were still thinned to 50 Hz
    assert len([g for g in got if g[0] == "/can/frames"]) <= 0.25 * RATE + 1


def test_every_topic_is_decimated_to_50_hz(live_run):
    by_topic: dict[str, list[float]] = {}
    for topic, t, _ in live_run["seen"]["messages"]:
        by_topic.setdefault(topic, []).append(t)
    assert by_topic["/firmware/cycle"]
    for topic, ts in by_topic.items():
        burst = LOG_BURST if "log" in topic else 1
        # a token bucket of RATE per second: at most RATE·T + burst in any window T (+ 0.1 s of delivery jitter)
        assert len(ts) <= RATE * (ts[-1] - ts[0] + 0.1) + burst + 1, (topic, len(ts), ts[-1] - ts[0])
    # and the source was faster: the MCAP holds every cycle, the view a fraction
    cycles = live_run["summary"]["timing"]["cycles"]
    assert len(by_topic["/firmware/cycle"]) < cycles / 4


def test_a_viewer_that_never_reads_does_not_slow_the_run(live_run):
    assert live_run["stalled"].subscribed >= len(EXPECTED) - 2
    s = live_run["summary"]
    # lockstep: every cycle of the trajectory ran, none skipped (duration × rate, SYNCs from the first)
    assert s["ok"] and s["firmware"]["mode"] != "FAULT"
    assert s["firmware"]["t"] == pytest.approx(live_run["duration"])
    assert s["timing"]["cycles"] >= live_run["duration"] * live_run["rate"]
    assert s["live"]["published"] > 0 and s["live"]["malformed"] == 0
    # the reading viewer beside it was served throughout (a stalled peer does not hold the others up)
    cycle_msgs = [t for topic, t, _ in live_run["seen"]["messages"] if topic == "/firmware/cycle"]
    assert len(cycle_msgs) >= 20


def test_non_loopback_bind_refused_without_explicit_host():
    from tools.live.options import live_bind
    from tools.live.server import LiveError, LiveServer

    with pytest.raises(LiveError, match="not loopback"):
        LiveServer("0.0.0.0", 0)
    with pytest.raises(LiveError, match="not loopback"):
        LiveServer("192.0.2.1", 0)
    import argparse

    assert live_bind(argparse.Namespace(live_host=None, live_port=8765)) == ("127.0.0.1", 8765, False)
    assert live_bind(argparse.Namespace(live_host="0.0.0.0", live_port=1)) == ("0.0.0.0", 1, True)
    srv = LiveServer("127.0.0.1", 0)
    try:
        assert srv.port > 0
    finally:
        srv.stop()


def test_cli_refuses_a_foreign_tap_target_and_names_the_fix():
    with pytest.raises(LiveTapError, match="loopback"):
        loopback_target("udp:192.0.2.7:9000")
    with pytest.raises(LiveTapError, match="expected"):
        loopback_target("tcp:127.0.0.1:9000")
    assert loopback_target("udp:127.0.0.1:9000") == ("127.0.0.1", 9000)


def test_missing_foxglove_sdk_says_how_to_install(monkeypatch):
    from tools.live.server import INSTALL_HINT, LiveError, LiveServer

    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if the extra were not installed
    with pytest.raises(LiveError) as exc:
        LiveServer()
    assert str(exc.value) == INSTALL_HINT and "pip install" in INSTALL_HINT


def test_tap_keeps_50_per_second_of_a_1khz_topic_and_bursts_of_logs():
    now = [0]
    kept: list[tuple[str, int]] = []
    tap = LiveTap(lambda topic, name, schema, log_ns, data: kept.append((topic, log_ns)), clock=lambda: now[0])
    tap.channel(1, "/firmware/cycle", schemas.FIRMWARE_CYCLE)
    tap.channel(2, "/firmware/log", schemas.FOXGLOVE_LOG)
    for i in range(1, 2001):  # 2 s at 1 kHz
        now[0] = i * 1_000_000
        tap.offer(1, now[0], b"{}")
    assert len([k for k in kept if k[0] == "/firmware/cycle"]) == 100
    for _ in range(30):  # 30 log lines at once: a burst of LOG_BURST passes
        tap.offer(2, now[0], b"{}")
    assert len([k for k in kept if k[0] == "/firmware/log"]) == LOG_BURST
    assert not tap.offer(99, now[0], b"{}")  # an unregistered channel is ignored


def test_receiver_counts_malformed_and_unannounced_datagrams():
    from tools.live.server import TapReceiver

    got = []
    rx = TapReceiver(lambda *a: got.append(a))
    try:
        for d in (b"", b"Z123", b"A\x00", b"Dshort"):
            rx.handle(d)
        from runlog.live_tap import HEADER

        rx.handle(HEADER.pack(b"D", 1, 7, 5) + b"{}")
        assert (rx.malformed, rx.unknown, got) == (4, 1, [])
    finally:
        rx.stop()



def test_a_lost_announcement_costs_a_topic_at_most_half_a_second():
    """The tap's first datagrams of a channel (announcement and data) lost, as to a full socket
    buffer: the receiver counts its data as unknown until the re-announcement, which comes with the
    first message kept 0.5 s (announce_s) or more after the first one, and then publishes."""
    from runlog.live_tap import UdpSink
    from tools.live.server import TapReceiver

    class LosingFirst(UdpSink):
        def send(self, datagram: bytes) -> None:
            self.seen = getattr(self, "seen", 0) + 1
            if self.seen <= 2:   # the first announcement and the first data message
                self.dropped += 1
                return
            super().send(datagram)

    got = []
    rx = TapReceiver(lambda topic, name, schema, log_ns, data: got.append((topic, log_ns)))
    now = [0]
    tap = LiveTap(LosingFirst("127.0.0.1", rx.port), clock=lambda: now[0])
    try:
        tap.channel(1, "/reference", schemas.REFERENCE)
        for i in range(60):   # 50 Hz of kept messages for 1.2 s of tap clock
            now[0] = t = i * 20_000_000
            tap.offer(1, t, b'{"x": 0}')
        deadline = time.monotonic() + 10
        while rx.received < 61 and time.monotonic() < deadline:  # 24 + 35 data + announcements at 0.5 and 1.0 s
            time.sleep(0.01)
        # lost: message 0; unknown: messages 1..24 (before 0.5 s); published: from 25, re-announced with it
        # (the receiver then thins what came at once to its own 50 Hz of wall time)
        assert rx.received == 61 and rx.unknown == 24 and got[:1] == [("/reference", 25 * 20_000_000)], (
            rx.received, rx.unknown, got[:3])
    finally:
        tap.close()
        rx.stop()

def test_replay_serves_a_recorded_run_with_its_schemas(live_run):
    """``wmr-hil replay`` of the run recorded above: same topics and schemas, thinned to 50 Hz of playback."""
    run = live_run["out"] / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "replay", str(run), "--speed", "4", "--live-port", "0",
                             "--wait", "20"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("replay: "), line + proc.stderr.read()
    url = line.split(" on ")[1].split(",")[0]
    watcher = Watcher(url).start()
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        seen = watcher.stop()
    assert proc.returncode == 0, err
    chans = {c["topic"]: c for c in seen["channels"].values()}
    assert set(EXPECTED) <= set(chans)
    for topic, name in EXPECTED.items():
        assert chans[topic]["schemaName"] == name and json.loads(chans[topic]["schema"]) == SCHEMAS[name]
    assert_every_topic_received(seen, None)
    served = int(out.split("served ")[1].split()[0])
    assert 0 < served < 0.2 * int(out.split(" of ")[1].split()[0])


def test_firmware_live_serves_its_own_topics_alone(tmp_path, monkeypatch):
    """``wmr-hil firmware --live`` (no --out): the server in the firmware process, the firmware's topics only."""
    import subprocess
    import uuid

    from tools.bench.launch import PLANT_NO_MASTER_S, private_channel, start_firmware, start_plant, stop
    from tools.bench.protocol import GO

    scratch = tmp_path / "tmp"  # its own temporary directory: other runs on this host write theirs elsewhere
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    common = [*private_channel(f"fwlive-{uuid.uuid4()}"), "--mode", "lockstep"]
    # the plant waits for its master from its ready line on: the firmware's start-up (foxglove's
    # import) and the viewer's connection come first, which on a loaded host outlasted the plant's
    # default no-master limit of 10 s (the plant ended; the firmware's bring-up then found no drive).
    # The launcher's limit, a safety net, as for every launched plant
    plant = start_plant([*common, "--no-master-timeout", str(PLANT_NO_MASTER_S)])
    fw = None
    watcher = None
    try:
        # the firmware waits for go until the watcher is connected: a lockstep run of 6 s takes about
        # 1.5 s, which a watcher that a loaded host connects late could miss
        fw = start_firmware([*common, "--rate", "500", "--duration", "6", "--live", "--live-port", "0", "--wait-go"],
                            stdin=subprocess.PIPE)
        line = fw.stdout.readline()
        assert line.startswith("live: "), line
        watcher = Watcher(line.split()[4]).start()
        deadline = time.monotonic() + 30
        while "subprotocol" not in watcher.out and "error" not in watcher.out and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "subprotocol" in watcher.out, watcher.out.get("error", "the viewer did not connect")
        fw.stdin.write(GO + "\n")
        fw.stdin.flush()
        _, err = fw.communicate(timeout=120)
    finally:
        seen = watcher.stop() if watcher is not None else {}
        stop(plant)
        if fw is not None and fw.poll() is None:
            stop(fw, 5)
    assert fw.returncode == 0, err
    assert "channels" in seen, seen.get("error")
    topics = {c["topic"] for c in seen["channels"].values()}
    assert {"/firmware/cycle", "/controller/state", "/reference", "/robot/pose", "/tf"} <= topics
    assert not topics & {"/plant/truth", "/plant/log", "/plant/injection"}
    got = {t for t, _, _ in seen["messages"]}
    assert got >= {"/firmware/cycle", "/controller/state"}, (got, err[-2000:])
    assert not list(scratch.glob("wmr-hil-live-*.mcap"))   # the scratch log is gone


def test_publishing_to_a_stalled_subscriber_never_blocks():
    """100 MB to a subscriber that never reads (≫ any socket buffer): every publish returns — the
    server drops for that client rather than wait — and the client is still connected."""
    from tools.live.server import LiveServer

    srv = LiveServer("127.0.0.1", 0)
    schema = json.dumps(schemas.FIRMWARE_CYCLE).encode()
    for topic in EXPECTED:
        srv.channel(topic, "wmr_hil/FirmwareCycle", schema)
    client = StalledClient("127.0.0.1", srv.port)
    data = b'{"pad":"' + b"x" * 1000 + b'"}'
    done = threading.Event()

    def flood():
        for i in range(100_000):
            srv.publish("/firmware/cycle", "wmr_hil/FirmwareCycle", schema, i, data)
        done.set()

    t = threading.Thread(target=flood, daemon=True)
    t.start()
    try:
        assert done.wait(120), "publishing blocked on a client that does not read"
        assert client.subscribed >= len(EXPECTED) - 2
        client.sock.setblocking(False)
        assert client.sock.recv(1 << 16)   # still connected, data waiting unread
    finally:
        client.close()
        srv.stop()


def test_the_viewer_asks_again_for_a_subscription_refused_as_to_an_unknown_channel():
    """A server that refuses the first subscription to a channel it advertised ("Unknown channel ID",
    as foxglove-sdk's did once for a channel advertised at the run's start) and takes the second:
    the viewer subscribes again and gets the channel's messages."""
    import asyncio

    from websockets.asyncio.server import serve

    subscribes: list[dict] = []
    ready = threading.Event()
    port: list[int] = []
    stop_server = threading.Event()

    async def handler(ws):
        await ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": 3, "topic": "/firmware/cycle", "encoding": "json", "schemaName": "wmr_hil/FirmwareCycle",
             "schema": "{}", "schemaEncoding": "jsonschema"}]}))
        async for m in ws:
            d = json.loads(m)
            if d["op"] != "subscribe":
                continue
            subscribes.append(d)
            if len(subscribes) == 1:
                await ws.send(json.dumps({"op": "status", "level": 2, "message": "Unknown channel ID: 3"}))
            else:
                sub = d["subscriptions"][0]["id"]
                await ws.send(b"\x01" + struct.pack("<IQ", sub, 7) + b'{"cycle": 1}')

    async def main():
        async with serve(handler, "127.0.0.1", 0, subprotocols=[SUBPROTOCOL]) as server:
            port.append(server.sockets[0].getsockname()[1])
            ready.set()
            while not stop_server.is_set():
                await asyncio.sleep(0.01)

    t = threading.Thread(target=lambda: asyncio.run(main()), daemon=True)
    t.start()
    assert ready.wait(30)
    watcher = Watcher(f"ws://127.0.0.1:{port[0]}").start()
    deadline = time.monotonic() + 30   # a safety net: the event is the message's arrival
    while not watcher.out.get("messages") and time.monotonic() < deadline:
        time.sleep(0.01)
    seen = watcher.stop()
    stop_server.set()
    t.join(10)
    assert [(topic, payload) for topic, _, payload in seen["messages"]] == [("/firmware/cycle", b'{"cycle": 1}')]
    assert seen["resubscribed"] == 1 and len(subscribes) == 2
    assert subscribes[1]["subscriptions"] == subscribes[0]["subscriptions"]   # the same subscription id
