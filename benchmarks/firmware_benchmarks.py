"""firmware_sim benchmarks (issue: firmware_sim). Prints a JSON report. Every figure is paired
with its reference measured in the same run (this machine is shared and noisy).

1. Lockstep: mean cycle time of the firmware over the bus (paper scenario, 1 kHz, 20 s) vs the
   raw python-can ping-pong round trip on the same transport, measured just before; the
   real-time factor of the run. Target: ratio ≤ 1.5.
2. Real time at 500 Hz and 1 kHz: wake latency p50/p99/p99.9/max of the firmware next to
   ``cyclictest`` (Debian rt-tests) run with the same period right before it; deadline-miss
   ratio; compute time per cycle p99. Targets: p99 ≤ 2x cyclictest's; misses ≤ 0.1 % at 1 kHz.

    python benchmarks/firmware_benchmarks.py [--seconds 60] [--json FILE]
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

from bus.transport import channel_for_run
from tools.bench.launch import run_pair
from tools.bench.udp_echo import measure_ping_pong


def _pct(values: list[float]) -> dict:
    v = sorted(values)
    if not v:
        return {}
    return {"n": len(v), "mean": sum(v) / len(v), "p50": v[len(v) // 2], "p99": v[int(len(v) * 0.99)],
            "p999": v[min(len(v) - 1, int(len(v) * 0.999))], "max": v[-1]}


def bench_lockstep(tmp: Path) -> dict:
    group, port = channel_for_run(f"fw-bench-{uuid.uuid4()}")
    rtt = [t / 1000.0 for t in measure_ping_pong(5000, group, port)]
    t0 = time.perf_counter()
    run = run_pair(tmp, duration=20.0, timeout=600)
    wall = time.perf_counter() - t0
    cycles = [c for c in run.topic(run.firmware_part, "/firmware/cycle")]
    running = cycles[5:-25]  # the RUNNING part
    durations = [(b["sync_sent_ns"] - a["sync_sent_ns"]) / 1000.0 for a, b in itertools.pairwise(running)]
    cyc = _pct(durations)
    ping = _pct(rtt)
    traj = run.firmware["t"]
    span_s = (running[-1]["sync_sent_ns"] - running[0]["sync_sent_ns"]) * 1e-9
    return {"cycle_us": cyc, "ping_pong_rtt_us": ping, "ratio_mean": cyc["mean"] / ping["mean"],
            "ratio_p50": cyc["p50"] / ping["p50"], "trajectory_s": traj, "cyclic_wall_s": span_s,
            "real_time_factor": traj / span_s, "whole_run_wall_s": wall}


def cyclictest(period_us: int, seconds: float) -> dict:
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"error": "cyclictest not found: apt-get install rt-tests (make bench-deps)"}
    loops = int(seconds * 1e6 / period_us)
    out = subprocess.run([exe, "-q", "-t1", "-p80", f"-i{period_us}", f"-l{loops}", "-h10000"],
                         capture_output=True, text=True, timeout=seconds * 3 + 60).stdout
    hist = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].isdigit() and parts[1].isdigit():
            hist += [int(parts[0])] * int(parts[1])
    overflow = [line for line in out.splitlines() if "Max Latencies" in line]
    return {"latency_us": _pct([float(h) for h in hist]), "loops": loops, "max_line": overflow[:1]}


def bench_realtime(tmp: Path, rate: float, seconds: float) -> dict:
    period_us = round(1e6 / rate)
    ref = cyclictest(period_us, seconds)
    run = run_pair(tmp, duration=seconds, mode="realtime", timeout=seconds * 3 + 120, rate=rate)
    cycles = run.topic(run.firmware_part, "/firmware/cycle")
    running = cycles[5:-25]
    wake = [c["wake_latency_ns"] / 1000.0 for c in running]
    compute = [c["compute_ns"] / 1000.0 for c in running]
    misses = sum(c["miss"] for c in running)
    out = {"rate_hz": rate, "firmware_wake_latency_us": _pct(wake), "cyclictest": ref,
           "deadline_miss_ratio": misses / len(running), "skipped_cycles": run.firmware.get("skipped"),
           "compute_us": _pct(compute), "granted": run.firmware.get("realtime"),
           "missing_tpdo": run.firmware.get("missing_tpdo"), "status": run.firmware_status,
           "cause": run.firmware.get("cause")}
    if ref.get("latency_us"):
        out["wake_p99_ratio_vs_cyclictest"] = out["firmware_wake_latency_us"]["p99"] / ref["latency_us"]["p99"]
    return out


from report import emit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="real-time run length per rate")
    ap.add_argument("--json")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    (tmp / "ls").mkdir()
    report = {"lockstep_1khz": bench_lockstep(tmp / "ls")}
    for rate in (500.0, 1000.0):
        (tmp / f"rt{rate:g}").mkdir(parents=True)
        report[f"realtime_{rate:g}hz"] = bench_realtime(tmp / f"rt{rate:g}", rate, args.seconds)
    emit(report, args.json)


if __name__ == "__main__":
    main()
