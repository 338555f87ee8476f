"""Live view benchmark (issue 16). Prints a JSON report.

The firmware in real time at 1 kHz, both processes logging their MCAP parts: without the live
view (A), then with it (B) — both processes' taps on, the Foxglove server and the tap receiver in
this process as ``wmr-hil bench --live`` hosts them, and one client subscribed to every channel
and reading — in alternating rounds (ABBA). The firmware's own wake-latency and compute-time
percentiles, the B/A ratio of each round and the spread between identical runs (this machine's
noise floor). Target: the ratios inside that spread.

    python benchmarks/live_benchmarks.py [--seconds 20] [--rounds 3] [--rate 1000] [--json FILE]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import uuid
from pathlib import Path

from report import ab_rounds, emit

from runlog.live_tap import ENV
from tools.bench.launch import private_channel, start_firmware, start_plant, summary_of
from tools.bench.launch import stop as stop_process
from tools.live.client import Watcher


def _run(seconds: float, live: bool, rate: float = 1000.0) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="live-bench-"))
    common = [*private_channel(f"live-bench-{uuid.uuid4()}"), "--mode", "realtime"]
    server = None
    counts: dict = {}
    client = None
    if live:
        from tools.live.server import BenchLive

        server = BenchLive("127.0.0.1", 0)
        os.environ.update(server.receiver.env)
        client = Watcher(server.server.url, keep=False).start()  # subscribes to every channel, reads all
    try:
        plant = start_plant([*common, "--out", str(tmp / "plant.mcap")])
        fw = start_firmware([*common, "--rate", str(rate), "--duration", str(seconds), "--out", str(tmp / "fw.mcap")])
        try:
            out, _ = fw.communicate(timeout=seconds * 3 + 60)
        finally:
            stop_process(plant)
            if fw.poll() is None:
                stop_process(fw, 5)
    finally:
        os.environ.pop(ENV, None)
        if client is not None:
            seen = client.stop(2)
            counts = {"channels": len(seen.get("channels", {})), "messages": seen.get("count", 0)}
        served = server.stop() if server is not None else {}
        for p in tmp.iterdir():
            p.unlink()
        tmp.rmdir()
    s = summary_of(out)
    return {"mode": s["mode"], "cause": s["cause"], "t": s["t"], "wake_latency_us": s["wake_latency_us"],
            "compute_us": s["compute_us"], "misses": s["misses"], "cycles": s["cycles"],
            "live": {**served, **counts} if live else None, "load_average": os.getloadavg()}


def tap_cost(n: int = 200_000) -> dict:
    """The tap alone, where it runs (the writer's idle time): µs per offered message of a 1 kHz
    /firmware/cycle record (a clock stepping 1 ms a message: 1 in 20 kept and sent as a datagram to
    a loopback socket), beside orjson encoding of the same record, which the writer does anyway."""
    import socket

    import orjson

    from runlog.live_tap import LiveTap, UdpSink
    from runlog.schemas import FIRMWARE_CYCLE

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    msg = {"cycle": 1, "deadline_ns": 10**12, "wake_ns": 10**12 + 900, "sync_sent_ns": 10**12 + 2000,
           "tpdo_rx_ns": [10**12 + 60000, 10**12 + 70000], "tpdo_stamp_us": [123, 456], "rpdo_sent_ns": 10**12 + 90000,
           "compute_ns": 41000, "wake_latency_ns": 900, "miss": False, "missing_tpdo": [], "sample_age_us": 95.5}
    data = orjson.dumps(msg)
    now = [0]
    tap = LiveTap(UdpSink("127.0.0.1", rx.getsockname()[1]), clock=lambda: now[0])
    tap.channel(1, "/firmware/cycle", FIRMWARE_CYCLE)
    t0 = time.perf_counter()
    for i in range(n):
        now[0] = i * 1_000_000
        tap.offer(1, now[0], data)
    offer_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        orjson.dumps(msg)
    encode_us = (time.perf_counter() - t0) / n * 1e6
    from runlog.records import can_frame_record
    from runlog.schemas import CAN_FRAME

    frame = orjson.dumps(can_frame_record(0x181, bytes(8), "rx", 10**12, "TPDO1", "plant"))
    tap.channel(2, "/can/frames", CAN_FRAME)   # every frame is counted for the bus load, then decimated
    t0 = time.perf_counter()
    for i in range(n):
        now[0] = i * 250_000   # 4 kHz of frames
        tap.offer(2, now[0], frame)
    frame_us = (time.perf_counter() - t0) / n * 1e6
    rx.close()
    return {"offer_us_per_message": offer_us, "frame_offer_us_per_message": frame_us,
            "orjson_encode_us_per_message": encode_us, "kept": tap.kept,
            "sent": tap._sink.sent, "dropped": tap.dropped, "messages": n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each real-time run")
    ap.add_argument("--rounds", type=int, default=3, help="pairs of runs, live view off and on")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    ap.add_argument("--json")
    args = ap.parse_args()
    t0 = time.monotonic()
    load_start = os.getloadavg()
    cost = tap_cost()
    report = ab_rounds(lambda live: _run(args.seconds, live, args.rate), args.rounds)
    emit({"seconds_per_run": args.seconds, "rate_hz": args.rate, "load_average_start": load_start,
          "a_is": "live view off", "b_is": "live view on, one client subscribed",
          "load_average_end": os.getloadavg(), "wall_s": time.monotonic() - t0, "tap_cost": cost, **report},
         args.json)


if __name__ == "__main__":
    main()
