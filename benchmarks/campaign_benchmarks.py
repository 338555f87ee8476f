"""Campaign benchmark (issue 11). Prints a JSON report.

The same 16 lockstep cases of 10 s (one grid point × 16 seeds, paper scenario, 500 Hz) run one
after another (``--jobs 1``), two at a time (``--jobs 2``) and on a local Ray instance, in the same
run, in that order and then again in reverse order when ``--rounds 2`` (ABBA-like against the
shared host's drift). Per executor: wall time and the speed-up over one after another; per case:
its wall time, the bench's control loop time (cycles × mean cycle time, from the summary) and the
overhead between them (process starts, bring-up, merge, analysis); for the local executors the CPU
time of all the processes, and from that of one after another the speed-up that the CPUs alone
would allow (the host's CPUs / the CPUs one case at a time keeps busy). Targets on this 2-core machine:
``--jobs 2`` ≥ 1.6x one after another; per-case overhead ≤ 1 s.

    python benchmarks/campaign_benchmarks.py [--cases 16] [--duration 10] [--rounds 1] [--no-ray] [--json FILE]

``--stages N``: instead, N lockstep cases of ``--duration`` s run one after another through the
bench's own ``run`` in this process, each stage of the per-case overhead timed apart: the pair's
start (plant and firmware Python start-ups, the plant's ``ready``), the firmware's bring-up and end
(its wall time less the control loop's), the pair's stop, the merge, the summary's topics, the
tracking metrics and the timing analysis; plus one ``wmr-hil bench`` process's own start-up
(``import tools.bench.run``), which the campaign's case workers pay once per job slot.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time
import tomllib
from pathlib import Path

from report import emit

from tools.campaign.commands import run_campaign
from tools.campaign.executors import ray_available
from tools.campaign.file import parse_campaign


def _campaign(cases: int, duration: float):
    return parse_campaign(tomllib.loads(f"""
[campaign]
name = "bench"
mode = "lockstep"
rate = 500
duration = {duration}

[seeds]
count = {cases}
"""))


def _figures(doc: dict, out: Path) -> dict:
    walls, loops, overheads = [], [], []
    for r in doc["cases"]:
        s = json.loads((out / "cases" / r["case_id"] / "summary.json").read_text())
        t = s["timing"]
        loop = t["cycles"] * t["cycle_time_us"]["mean"] * 1e-6
        walls.append(r["run"]["wall_s"])
        loops.append(loop)
        overheads.append(r["run"]["wall_s"] - loop)
    return {"wall_s": doc["wall_s"], "counts": doc["counts"], "sum_case_wall_s": sum(walls),
            "case_wall_s_median": statistics.median(walls), "case_loop_s_median": statistics.median(loops),
            "case_overhead_s_median": statistics.median(overheads), "case_overhead_s_max": max(overheads),
            "not_passed": [f"{r['verdict']}: {r['message']}" for r in doc["cases"] if r["verdict"] != "pass"]}


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (the case workers, which
    count the plants and firmwares they waited for)."""
    own, ended = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + ended.ru_utime + ended.ru_stime


def stages(cases: int, duration: float) -> dict:
    """The per-stage breakdown of the per-case overhead (module docstring), medians over ``cases``."""
    import subprocess
    import sys

    import tools.bench.launch as launch
    import tools.bench.run as bench
    from tools.scenario import scenario_from_dict

    timed: dict[str, list[float]] = {}

    def wrap(owner, name: str, key: str) -> None:
        f = getattr(owner, name)

        def timed_call(*a, **kw):
            t = time.monotonic()
            try:
                return f(*a, **kw)
            finally:
                timed.setdefault(key, []).append(time.monotonic() - t)
        setattr(owner, name, timed_call)

    for owner, name, key in ((launch.Pair, "start", "pair_start_s"), (launch.Pair, "stop", "pair_stop_s"),
                             (bench, "merge_run", "merge_s"), (bench, "post_run", "post_run_s")):
        if hasattr(owner, name):
            wrap(owner, name, key)
    sc = scenario_from_dict({})
    for _ in range(cases):
        with tempfile.TemporaryDirectory(prefix="campaign-stages-") as tmp:
            t0 = time.monotonic()
            s = bench.run(sc, [], "lockstep", "udp_multicast", None, "vcan0", 500, duration, Path(tmp), 1e6,
                          show_progress=False)
            total = time.monotonic() - t0
        loop = s["timing"]["cycles"] * s["timing"]["cycle_time_us"]["mean"] * 1e-6
        timed.setdefault("loop_s", []).append(loop)
        timed.setdefault("bringup_and_end_s", []).append(s["wall_time_s"] - loop)
        timed.setdefault("overhead_in_process_s", []).append(total - loop)
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-c", "import tools.bench.run"], check=True)
        timed.setdefault("bench_process_start_s", []).append(time.monotonic() - t0)
    return {k: statistics.median(v) for k, v in timed.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stages", type=int, metavar="N", help="the per-stage breakdown of N cases instead")
    ap.add_argument("--cases", type=int, default=16)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--no-ray", action="store_true", help="the local executors only")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.stages:
        load = os.getloadavg()
        emit({"duration_s": args.duration, "cases": args.stages, "load_avg_at_start": load,
              "median": stages(args.stages, args.duration), "load_avg_at_end": os.getloadavg()}, args.json)
        return
    camp = _campaign(args.cases, args.duration)
    executors = [("sequential", "local", 1), ("jobs2", "local", 2)]
    if ray_available() and not args.no_ray:
        executors.append(("ray_local", "ray", None))
    results: dict[str, list[dict]] = {name: [] for name, _, _ in executors}
    loads = []
    for rnd in range(args.rounds):
        order = executors if rnd % 2 == 0 else executors[::-1]
        for name, executor, jobs in order:
            with tempfile.TemporaryDirectory(prefix="campaign-bench-") as tmp:
                loads.append(os.getloadavg()[0])
                t0, cpu0 = time.monotonic(), _cpu_s()
                doc = run_campaign(camp, Path(tmp), executor, jobs, force=True, progress=False, report=False)
                cpu = _cpu_s() - cpu0
                fig = _figures(doc, Path(tmp))
                fig["total_s_incl_start"] = time.monotonic() - t0
                if executor == "local":  # Ray's workers are not our children: their CPU is not counted here
                    fig["cpu_s"] = cpu
                    fig["cpu_s_per_case"] = cpu / args.cases
                    fig["cpus_busy_mean"] = cpu / doc["wall_s"]
                results[name].append(fig)
    seq = [r["wall_s"] for r in results["sequential"]]
    report = {"cases": args.cases, "duration_s": args.duration, "rounds": args.rounds, "cpus": os.cpu_count(),
              "load_avg_1min_at_starts": loads, "executors": results,
              "speedup_vs_sequential": {name: [s / r["wall_s"] for s, r in zip(seq, rs)] for name, rs in
                                        results.items()},
              # the speed-up if running two at a time were limited by the CPUs alone, at the CPU a case
              # takes one at a time: the host's CPUs / the CPUs one case at a time keeps busy. Where
              # one at a time waits on slow hand-overs (a loaded host), the measured one can pass it
              "speedup_if_cpu_bound": [len(os.sched_getaffinity(0)) / r["cpus_busy_mean"]
                                       for r in results["sequential"]],
              "targets": {"jobs2_speedup_min": 1.6, "case_overhead_s_max": 1.0}}
    emit(report, args.json)


if __name__ == "__main__":
    main()
