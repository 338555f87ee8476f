"""MAVLink link benchmark (issue: MAVLink). Prints a JSON report.

The firmware in real time at 1 kHz with the MAVLink link on: a ground station that only listens,
then one flooding PARAM_REQUEST_LIST (200/s) while reading all telemetry, in alternating rounds
(ABBA); the firmware's own wake-latency and compute-time percentiles, the flooded/idle ratio of
each round and the spread between identical runs (this machine's noise floor). Target: p99
ratios ≤ 1.1.

    python benchmarks/mavlink_benchmarks.py [--seconds 20] [--rounds 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import socket
import threading
import time
import uuid

from pymavlink import mavutil
from report import ab_rounds, emit

from tools.bench.launch import Pair


def _run(seconds: float, flood: bool) -> dict:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    pair = Pair(None, mode="realtime", duration=seconds, rate=1000, run_id=f"mav-bench-{uuid.uuid4()}",
                overrides=["firmware.mavlink=true", f"firmware.mavlink_port={port}"])
    stop = threading.Event()
    received = {"n": 0}

    def ground_station():
        next_flood = 0.0
        while not stop.is_set():
            m = gcs.recv_match(blocking=True, timeout=0.005)
            if m is not None:
                received["n"] += 1
            if flood and gcs.clients and time.monotonic() >= next_flood:
                next_flood = time.monotonic() + 0.005
                gcs.mav.param_request_list_send(1, 1)

    t = threading.Thread(target=ground_station, daemon=True)
    t.start()
    try:
        with pair:
            pair.wait(seconds * 3 + 60)
    finally:
        stop.set()
        t.join(2)
        gcs.close()
    s = pair.result.firmware
    return {"mode": s["mode"], "cause": s["cause"], "t": s["t"],
            "wake_latency_us": s["wake_latency_us"], "compute_us": s["compute_us"], "misses": s["misses"],
            "cycles": s["cycles"], "mavlink": s["mavlink"], "gcs_messages_received": received["n"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each real-time run")
    ap.add_argument("--rounds", type=int, default=3, help="pairs of runs, link idle and flooded")
    ap.add_argument("--json")
    args = ap.parse_args()
    emit({"seconds_per_run": args.seconds, "a_is": "link idle", "b_is": "PARAM_REQUEST_LIST flood",
          **ab_rounds(lambda flood: _run(args.seconds, flood), args.rounds)}, args.json)


if __name__ == "__main__":
    main()
