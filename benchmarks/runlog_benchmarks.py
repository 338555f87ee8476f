"""MCAP logging and analysis benchmarks (issue: bench and analyze). Prints a JSON report.

1. Cost of logging on the real-time loop: plant + firmware at 1 kHz in real time, with both MCAP
   parts written and with none, in alternating rounds (ABBA) of the same run length; the
   firmware's own wake-latency and compute-time percentiles, the on/off ratios of each round and,
   as this machine's noise floor, the ratios between identical runs. Target: p99 ratios ≤ 1.1.
2. Writer throughput: typical cycle messages queued and encoded, messages per second.
3. ``analyze`` time for a 60 s run at 1 kHz (made in lockstep).

    python benchmarks/runlog_benchmarks.py [--seconds 30] [--rounds 3] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from runlog.schemas import CONTROLLER_STATE, FIRMWARE_CYCLE
from runlog.writer import RunLog
from tools.bench.launch import run_pair

ROOT = Path(__file__).resolve().parent.parent


def _pair(seconds: float, logging: bool, tmp: Path) -> dict:
    run = run_pair(tmp if logging else None, duration=seconds, mode="realtime", timeout=seconds * 3 + 60)
    return {k: run.firmware[k] for k in ("wake_latency_us", "compute_us", "misses", "cycles", "missing_tpdo",
                                         "mode", "cause")}


def bench_logging(seconds: float, rounds: int) -> dict:
    """A = no MCAP part written, B = both parts written."""
    tmp = Path(tempfile.mkdtemp())
    return {"seconds_per_run": seconds, "a_is": "logging off", "b_is": "logging on",
            **ab_rounds(lambda logging: _pair(seconds, logging, tmp), rounds)}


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
    subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--rate", "1000", "--duration", "60", "--out", str(out),
                    "--quiet"], cwd=ROOT, capture_output=True, timeout=900)
    t1 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(out / "run.mcap"), "--json",
                        str(out / "a.json")], cwd=ROOT, capture_output=True, text=True, timeout=900)
    t2 = time.perf_counter()
    return {"bench_60s_lockstep_wall_s": t1 - t0, "analyze_wall_s": t2 - t1, "status": r.returncode,
            "run_mcap_bytes": (out / "run.mcap").stat().st_size}


from report import ab_rounds, emit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each real-time run")
    ap.add_argument("--rounds", type=int, default=3, help="pairs of runs, logging off and on")
    ap.add_argument("--json")
    args = ap.parse_args()
    report = {"writer": bench_writer(), "logging_cost_1khz": bench_logging(args.seconds, args.rounds),
              "analyze": bench_analyze()}
    emit(report, args.json)


if __name__ == "__main__":
    main()
