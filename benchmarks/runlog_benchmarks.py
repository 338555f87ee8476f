"""MCAP logging and analysis benchmarks (issue: bench and analyze). Prints a JSON report.

1. Cost of logging on the real-time loop: plant + firmware at 1 kHz in real time, with both MCAP
   parts written and with none (the same run length, one after the other in this run); the
   firmware's own wake-latency and compute-time percentiles. Target: p99 ratios ≤ 1.1.
2. Writer throughput: typical cycle messages queued and encoded, messages per second.
3. ``analyze`` time for a 60 s run at 1 kHz (made in lockstep).

    python benchmarks/runlog_benchmarks.py [--seconds 30] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import json
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from bus.transport import channel_for_run
from runlog.schemas import CONTROLLER_STATE, FIRMWARE_CYCLE
from runlog.writer import RunLog

ROOT = Path(__file__).resolve().parent.parent


def _pair(seconds: float, logging: bool, tmp: Path) -> dict:
    run_id = f"rl-bench-{uuid.uuid4()}"
    group, port = channel_for_run(run_id)
    common = ["--transport", "udp_multicast", "--channel", group, "--port", str(port), "--mode", "realtime"]
    outs = (["--out", str(tmp / "plant.mcap")], ["--out", str(tmp / "firmware.mcap")]) if logging else ([], [])
    cmd = [sys.executable, "-m", "tools.cli"]
    plant = subprocess.Popen([*cmd, "plant", *common, *outs[0]], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    while plant.stdout.readline().strip() != "ready":
        pass
    fw = subprocess.run([*cmd, "firmware", *common, "--duration", str(seconds), *outs[1]], cwd=ROOT,
                        capture_output=True, text=True, timeout=seconds * 3 + 60)
    plant.terminate()
    plant.wait(30)
    summary = next(json.loads(line[8:]) for line in fw.stdout.splitlines() if line.startswith("summary "))
    return {k: summary[k] for k in ("wake_latency_us", "compute_us", "misses", "cycles", "missing_tpdo")}


def bench_logging(seconds: float) -> dict:
    tmp = Path(tempfile.mkdtemp())
    off = _pair(seconds, False, tmp)
    on = _pair(seconds, True, tmp)
    ratio = {f"{what}_{p}": on[what][p] / off[what][p] for what in ("wake_latency_us", "compute_us")
             for p in ("p50", "p99")}
    return {"logging_off": off, "logging_on": on, "ratios_on_over_off": ratio}


def bench_writer(n: int = 100_000) -> dict:
    log = RunLog(Path(tempfile.mkdtemp()) / "w.mcap", "bench")
    c1, c2 = log.channel("/firmware/cycle", FIRMWARE_CYCLE), log.channel("/controller/state", CONTROLLER_STATE)
    cyc = {"cycle": 1, "deadline_ns": 1, "wake_ns": 2, "sync_sent_ns": 3, "tpdo_rx_ns": [4, 5], "rpdo_sent_ns": 6,
           "compute_ns": 7, "wake_latency_ns": 1, "miss": False, "missing_tpdo": [], "sample_age_us": 12.5}
    st = {"t": 0.1, "e": [0.1, 0.2, 0.3], "k": [5.0, 5.0, 5.0], "v_c": [1.0, 1.0], "eta": [0.0, 0.0],
          "f_hat": [1.0, 2.0], "velocity": [1.0, 1.0], "pose": [0.0, 0.0, 0.0], "tau": [0.1, 0.2],
          "tau_q": [0.1, 0.2], "torque_permille": [100, 200]}
    t0 = time.perf_counter()
    for i in range(n // 2):
        log.write(c1, i, i, cyc)
        log.write(c2, i, i, st)
    t_queue = time.perf_counter() - t0
    log.close()
    total = time.perf_counter() - t0
    return {"messages": n, "queue_us_per_message": t_queue / n * 1e6, "messages_per_s": n / total,
            "file_bytes": log.path.stat().st_size}


def bench_analyze() -> dict:
    out = Path(tempfile.mkdtemp())
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--duration", "60", "--out", str(out), "--quiet"],
                   cwd=ROOT, capture_output=True, timeout=900)
    t1 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(out / "run.mcap"), "--json",
                        str(out / "a.json")], cwd=ROOT, capture_output=True, text=True, timeout=900)
    t2 = time.perf_counter()
    return {"bench_60s_lockstep_wall_s": t1 - t0, "analyze_wall_s": t2 - t1, "status": r.returncode,
            "run_mcap_bytes": (out / "run.mcap").stat().st_size}


from report import emit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--json")
    args = ap.parse_args()
    report = {"writer": bench_writer(), "logging_cost_1khz": bench_logging(args.seconds), "analyze": bench_analyze()}
    emit(report, args.json)


if __name__ == "__main__":
    main()
