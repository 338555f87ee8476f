"""The plant-side judge's cost (issue: any firmware in the loop). Prints a JSON report.

One lockstep bench run of ``--duration`` s is made once; then the bench's post-run read of its
``run.mcap`` (``tools.analysis.run.post_run``) is timed with and without the judge fed on the same
read, in ABBA rounds, each as CPU time of this process. The judge's cost is the difference, given
as a fraction of the post-run read and of the whole lockstep run's wall time (target: < 5 %).

    python benchmarks/judge_benchmarks.py [--duration 20] [--rounds 3] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import emit

from tools.analysis.run import post_run
from tools.judge.plant_view import PlantJudge
from tools.scenario import Scenario

ROOT = Path(__file__).resolve().parent.parent


def timed(run: Path, judge: bool) -> float:
    start = time.process_time()
    j = PlantJudge(Scenario()) if judge else None
    post_run([run], Scenario(), 1e6, 0.002, j)
    if j is not None:
        j.verdict()
    return time.process_time() - start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r"
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport",
                        "udp_multicast", "--quiet", "--duration", str(a.duration), "--out", str(out)],
                       cwd=ROOT, check=True, capture_output=True)
        bench_wall = time.monotonic() - t0
        run = out / "run.mcap"
        timed(run, True)   # warm-up
        with_j, without = [], []
        for _ in range(a.rounds):   # A B B A
            without.append(timed(run, False))
            with_j.append(timed(run, True))
            with_j.append(timed(run, True))
            without.append(timed(run, False))
    cost = statistics.median(with_j) - statistics.median(without)
    emit({"duration_s": a.duration, "bench_wall_s": bench_wall,
          "post_run_cpu_s": {"without_judge": statistics.median(without), "with_judge": statistics.median(with_j)},
          "judge_cpu_s": cost, "judge_vs_post_run": cost / statistics.median(without),
          "judge_vs_bench_wall": cost / bench_wall}, a.json)


if __name__ == "__main__":
    main()
