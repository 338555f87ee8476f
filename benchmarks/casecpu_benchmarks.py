"""CPU per simulated second of a lockstep bench case (issue: campaign throughput). Prints a JSON report.

The standard campaign case (paper scenario, 500 Hz, lockstep) at each log level, and the in-process
digital simulation of the same case (``wmr-hil simulate --mode digital``, the same controller and
physics, no CAN, no log): CPU of every process the command starts (``RUSAGE_CHILDREN``), start-up
cancelled by differencing a long and a short run (the simulation's long one ten times longer: it
costs ~1/20 as much), rounds in A B … B A order so that a drift of the
shared host's speed falls on every variant alike. The figure to quote is each level's ratio to the
simulation, measured in the same round.

    python benchmarks/casecpu_benchmarks.py [--rounds 2] [--long 12] [--short 2] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from report import emit

ROOT = Path(__file__).resolve().parent.parent
LEVELS = ("full", "summary", "minimal")


def cpu_s(cmd: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def bench(level: str, duration: float, out: Path) -> list[str]:
    return [sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport", "udp_multicast",
            "--quiet", "--rate", "500", "--duration", str(duration), "--log", level, "--out", str(out)]


def simulate(duration: float) -> list[str]:
    return [sys.executable, "-m", "tools.cli", "simulate", "--mode", "digital", "--set",
            "simulation.sample_rate=500", "--duration", str(duration)]


def per_sim_second(make, long_s: float, short_s: float) -> float:
    return (cpu_s(make(long_s)) - cpu_s(make(short_s))) / (long_s - short_s)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--long", type=float, default=12.0)
    ap.add_argument("--short", type=float, default=2.0)
    ap.add_argument("--json")
    a = ap.parse_args()
    variants = ["simulate", *LEVELS]
    got: dict[str, list[float]] = {v: [] for v in variants}
    ratios: dict[str, list[float]] = {v: [] for v in LEVELS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            order = variants if r % 2 == 0 else variants[::-1]
            this = {}
            for v in order:
                make = simulate if v == "simulate" else (lambda d, v=v: bench(v, d, Path(tmp) / v))
                # the simulation costs ~1/20 of a case: ten times the simulated time, so that its
                # difference stands well above the start-ups' noise (±0.1 s CPU)
                long_s = a.long * 10 if v == "simulate" else a.long
                this[v] = per_sim_second(make, long_s, a.short)
                got[v].append(this[v])
            for v in LEVELS:
                ratios[v].append(this[v] / this["simulate"])
    emit({"case": "paper scenario, 500 Hz, lockstep", "long_s": a.long, "short_s": a.short, "rounds": a.rounds,
          "cpu_ms_per_simulated_s": {v: [round(x * 1e3, 1) for x in xs] for v, xs in got.items()},
          "ratio_to_simulate": {v: [round(x, 1) for x in xs] for v, xs in ratios.items()},
          "median_ratio_to_simulate": {v: round(statistics.median(xs), 1) for v, xs in ratios.items()}}, a.json)


if __name__ == "__main__":
    main()
