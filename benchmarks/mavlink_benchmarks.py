"""MAVLink link benchmark (issue: MAVLink). Prints a JSON report.

The firmware in real time at 1 kHz with the MAVLink link on: a ground station that only listens,
then one flooding PARAM_REQUEST_LIST (200/s) while reading all telemetry, one run after the other;
the firmware's own wake-latency and compute-time percentiles. Target: p99 ratios ≤ 1.1.

    python benchmarks/mavlink_benchmarks.py [--seconds 20] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

from pymavlink import mavutil
from report import emit

from bus.transport import channel_for_run

ROOT = Path(__file__).resolve().parent.parent


def _run(seconds: float, flood: bool) -> dict:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    group, udp_port = channel_for_run(f"mav-bench-{uuid.uuid4()}")
    common = ["--transport", "udp_multicast", "--channel", group, "--port", str(udp_port), "--mode", "realtime",
              "--set", "firmware.mavlink=true", "--set", f"firmware.mavlink_port={port}"]
    cmd = [sys.executable, "-m", "tools.cli"]
    plant = subprocess.Popen([*cmd, "plant", *common], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    while plant.stdout.readline().strip() != "ready":
        pass
    fw = subprocess.Popen([*cmd, "firmware", *common, "--rate", "1000", "--duration", str(seconds)], cwd=ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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
    out, _ = fw.communicate(timeout=seconds * 3 + 60)
    stop.set()
    t.join(2)
    plant.terminate()
    plant.wait(30)
    gcs.close()
    s = next(json.loads(line[8:]) for line in out.splitlines() if line.startswith("summary "))
    return {"mode": s["mode"], "cause": s["cause"], "t": s["t"],
            "wake_latency_us": s["wake_latency_us"], "compute_us": s["compute_us"], "misses": s["misses"],
            "cycles": s["cycles"], "mavlink": s["mavlink"], "gcs_messages_received": received["n"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--json")
    args = ap.parse_args()
    idle, flooded = _run(args.seconds, False), _run(args.seconds, True)
    ratios = {f"{w}_{p}": flooded[w][p] / idle[w][p] for w in ("wake_latency_us", "compute_us") for p in ("p50", "p99")}
    emit({"idle": idle, "flooded": flooded, "ratios_flooded_over_idle": ratios}, args.json)


if __name__ == "__main__":
    main()
