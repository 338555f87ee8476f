"""Real time at 1 kHz with default settings, N runs of S s, each beside a cyclictest of the same
period running at the same time (issue 12).

Per run: complete or FAULT (and why), deadline misses and skipped cycles, the gaps predicted
through (count, cycles, longest), the firmware's wake-latency p99; beside it cyclictest's p99, max
and how many of its wake-ups came later than one period. Targets: ≥ 9 of 10 complete; wake p99
≤ 2× cyclictest's. The load average is reported before and after each run (shared host).

    .venv/bin/python -m benchmarks.realtime_benchmarks --runs 10 --seconds 30 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
from pathlib import Path

from tools.bench.doctor import cyclictest
from tools.bench.launch import run_pair


def one_run(tmp: Path, rate: float, seconds: float, overrides: tuple[str, ...] = ()) -> dict:
    period_us = round(1e6 / rate)
    ref: dict = {}
    # cyclictest over the firmware's whole run, bring-up included (a little longer than the trajectory)
    t = threading.Thread(target=lambda: ref.update(cyclictest(period_us, seconds + 2.0)), daemon=True)
    load_before = os.getloadavg()[0]
    t.start()
    run = run_pair(tmp, *overrides, duration=seconds, mode="realtime", timeout=seconds * 3 + 120, rate=rate)
    t.join(seconds * 3 + 60)
    fw = run.firmware
    gaps = fw.get("gaps") or {}
    wake = fw.get("wake_latency_us") or {}
    out = {"complete": run.firmware_status == 0 and fw.get("cause") is None, "cause": fw.get("cause"),
           "t": fw.get("t"), "cycles": fw.get("cycles"), "misses": fw.get("misses"), "skipped": fw.get("skipped"),
           "miss_ratio": fw["misses"] / fw["cycles"] if fw.get("cycles") else None,
           "gaps": gaps.get("count"), "gap_cycles_predicted": gaps.get("cycles_predicted"),
           "gap_max_us": gaps.get("max_us"), "late_tpdo": fw.get("late_tpdo"),
           "wake_p99_us": wake.get("p99") if isinstance(wake, dict) else None,
           "wake_max_us": wake.get("max") if isinstance(wake, dict) else None,
           "cyclictest": ref, "granted": fw.get("realtime"), "plant_granted": run.plant.get("realtime"),
           "load_before": load_before, "load_after": os.getloadavg()[0]}
    if out["wake_p99_us"] is not None and ref.get("p99"):
        out["wake_p99_ratio_vs_cyclictest"] = out["wake_p99_us"] / ref["p99"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a setting for every run (default: none, the default settings)")
    ap.add_argument("--json")
    a = ap.parse_args()
    runs = []
    for i in range(a.runs):
        with tempfile.TemporaryDirectory() as tmp:
            r = one_run(Path(tmp), a.rate, a.seconds, tuple(a.set))
        runs.append(r)
        ct = r["cyclictest"]
        print(f"run {i + 1}/{a.runs}: {'complete' if r['complete'] else 'FAULT: ' + str(r['cause'])}  "
              f"misses {r['misses']}/{r['cycles']}  skipped {r['skipped']}  gaps {r['gaps']} "
              f"({r['gap_cycles_predicted']} cycles, longest {r['gap_max_us']} µs)  wake p99 {r['wake_p99_us']} µs | "
              f"cyclictest p99 {ct.get('p99')} max {ct.get('max')} µs, {ct.get('overruns_of_one_period')} "
              f"> 1 period | load {r['load_before']:.1f} → {r['load_after']:.1f}", flush=True)
    ratios = sorted(r["wake_p99_ratio_vs_cyclictest"] for r in runs if "wake_p99_ratio_vs_cyclictest" in r)
    summary = {"rate_hz": a.rate, "seconds": a.seconds, "settings": a.set, "runs": len(runs),
               "complete": sum(r["complete"] for r in runs),
               "wake_p99_ratio_median": ratios[len(ratios) // 2] if ratios else None,
               "gap_max_us": max((r["gap_max_us"] or 0 for r in runs), default=0),
               "cyclictest_overruns": sum(r["cyclictest"].get("overruns_of_one_period") or 0 for r in runs),
               "runs_detail": runs}
    print(json.dumps({k: v for k, v in summary.items() if k != "runs_detail"}))
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
