"""Campaign throughput of two checkouts of this project, side by side (issues 11, 28). Prints JSON lines.

The same lockstep cases as ``campaign_benchmarks.py`` (16 seeds of the paper scenario, 10 s at
500 Hz) run one after another and two at a time, with the code of checkout A and of checkout B,
in the order A B B A (``--rounds 2``: A B B A B A A B), each run in its own process whose imports
come from that checkout (checked); wall time and CPU time (the campaign's process and every case
process, all waited for) per run. For a change's effect measured in one session on one host,
instead of against figures from another day.

    python benchmarks/campaign_compare.py OLD_CHECKOUT NEW_CHECKOUT [--cases 16] [--duration 10]
        [--rounds 1] [--jobs 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

_ONE_RUN = r"""
import json, os, sys, tempfile
from pathlib import Path
root, jobs, cases, duration = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
sys.path[:0] = [root, os.path.join(root, "benchmarks")]
import campaign_benchmarks as cb
import tools.campaign.run
if not tools.campaign.run.__file__.startswith(root):
    sys.exit(f"imports came from {tools.campaign.run.__file__}, not from {root}")
from tools.campaign.commands import run_campaign
camp = cb._campaign(cases, duration)
import resource
def cpu():
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime
with tempfile.TemporaryDirectory() as tmp:
    load = os.getloadavg()[0]
    cpu0 = cpu()
    doc = run_campaign(camp, Path(tmp), "local", jobs, force=True, progress=False, report=False)
    cpu_s = cpu() - cpu0   # the campaign's and every case process's (each waited for by its parent)
    fig = cb._figures(doc, Path(tmp))
print(json.dumps({"checkout": root, "jobs": jobs, "load_avg_1min": load, "wall_s": doc["wall_s"], "cpu_s": cpu_s,
                  "case_loop_s_median": fig["case_loop_s_median"],
                  "case_overhead_s_median": fig["case_overhead_s_median"], "counts": doc["counts"]}))
"""


def one_run(checkout: Path, jobs: int, cases: int, duration: float) -> dict:
    """One campaign with ``checkout``'s code, in a process of its own (run from that checkout)."""
    r = subprocess.run([sys.executable, "-c", _ONE_RUN, str(checkout), str(jobs), str(cases), str(duration)],
                       cwd=checkout, capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise SystemExit(f"{checkout} --jobs {jobs}: {r.stderr.strip()[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a", type=Path, help="a checkout of this project (e.g. the last release)")
    ap.add_argument("b", type=Path, help="another checkout (e.g. this one)")
    ap.add_argument("--cases", type=int, default=16)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    a, b = args.a.resolve(), args.b.resolve()
    for checkout in (a, b):
        if not (checkout / "tools" / "campaign" / "run.py").exists():
            raise SystemExit(f"{checkout}: not a checkout of this project (no tools/campaign/run.py)")
    order = []
    for rnd in range(args.rounds):
        order += [a, b, b, a] if rnd % 2 == 0 else [b, a, a, b]
    for checkout in order:
        for jobs in args.jobs:
            print(json.dumps(one_run(checkout, jobs, args.cases, args.duration)), flush=True)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
