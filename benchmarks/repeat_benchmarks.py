"""The same real-time campaign run twice on this host: do its verdicts hold? (issue 26). Prints a JSON report.

Runs ``wmr-hil campaign FILE --jobs N --force`` twice (default: the shipped
``scenarios/campaigns/latency_jitter.toml``, 64 real-time cases at 500 Hz, two at a time), each
into a fresh folder, and compares the verdicts case by case. A case the host spoiled in either run
(``error: host``: a stall past the supervision's budget, a late-streak FAULT a host leg made, or
TPDOs late by the host's share alone — ``docs/supervision.md``) says nothing of the controller and
is left out; every other case must have the same verdict in both runs (target: none differ). The
report also gives each run's counts, wall time and load, and what spoiled the spoiled ones.

A control is run the same way (``--control``, default the shipped
``scenarios/campaigns/late_on_the_model.toml``): cases whose TPDOs are late on the modelled bus
itself, whose failures are the controller's — the host must spoil none of them, and their
verdicts (fail among them) must repeat.

    python benchmarks/repeat_benchmarks.py [--campaign FILE] [--control FILE] [--jobs 2] [--json FILE]
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from report import emit

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "scenarios" / "campaigns" / "latency_jitter.toml"
CONTROL = ROOT / "scenarios" / "campaigns" / "late_on_the_model.toml"
# what a host-spoiled case's message names (tools.bench.run.host_condition's phrases)
SPOILERS = {"late TPDOs": "late by the host's share alone", "late-streak FAULT": "answered late for",
            "firmware stall": "the firmware woke up", "plant stall": "the plant answered a SYNC"}


def run_once(campaign: Path, out: Path, jobs: int) -> dict:
    """One campaign run; its campaign.json with the wall time and the load before it."""
    load = os.getloadavg()[0]
    r = subprocess.run([sys.executable, "-m", "tools.cli", "campaign", str(campaign), "--out", str(out), "--jobs",
                        str(jobs), "--force", "--no-report"], cwd=ROOT, capture_output=True, text=True, timeout=7200)
    doc_path = out / "campaign.json"
    if not doc_path.is_file():
        raise SystemExit(f"campaign did not finish (exit {r.returncode}): {r.stderr.strip()[-2000:]}")
    doc = json.loads(doc_path.read_text(encoding="utf-8"))
    doc["load_avg_before"] = load
    return doc


def spoiled_by(record: dict) -> list[str]:
    """What spoiled an ``error: host`` case, by kind (its message names each)."""
    return [kind for kind, phrase in SPOILERS.items() if phrase in record.get("message", "")]


def compare(a: dict, b: dict) -> dict:
    """The two runs case by case: those spoiled in either, and the others whose verdicts differ."""
    ra = {r["case_id"]: r for r in a["cases"]}
    rb = {r["case_id"]: r for r in b["cases"]}
    both = sorted(set(ra) & set(rb))
    host = {i for i in both if "host" in (ra[i].get("error_kind"), rb[i].get("error_kind"))}
    differ = [{"name": ra[i]["name"], "first": ra[i]["verdict"], "second": rb[i]["verdict"],
               "first_message": ra[i].get("message", ""), "second_message": rb[i].get("message", "")}
              for i in both if i not in host and ra[i]["verdict"] != rb[i]["verdict"]]
    kinds: dict[str, int] = {}
    for run in (ra, rb):
        for i in host:
            if run[i].get("error_kind") == "host":
                for k in spoiled_by(run[i]):
                    kinds[k] = kinds.get(k, 0) + 1
    return {"cases": len(both), "spoiled_in_either": len(host), "compared": len(both) - len(host),
            "differ": len(differ), "differing_cases": differ, "spoiled_by": kinds}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--campaign", type=Path, default=DEFAULT)
    ap.add_argument("--control", type=Path, default=CONTROL)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json")
    args = ap.parse_args()
    report = twice(args.campaign, args.jobs)
    report["control"] = twice(args.control, args.jobs)
    report["target"] = {"differ": 0, "control_spoiled": 0}
    emit(report, args.json)


def twice(campaign: Path, jobs: int) -> dict:
    """``campaign`` run twice and compared."""
    runs = []
    with tempfile.TemporaryDirectory(prefix="repeat-bench-") as tmp:
        for k in range(2):
            runs.append(run_once(campaign, Path(tmp) / f"run{k}", jobs))
    name = campaign.relative_to(ROOT) if campaign.is_relative_to(ROOT) else campaign
    return {"campaign": str(name), "jobs": jobs,
            "runs": [{"counts": d["counts"], "wall_s": d["wall_s"], "load_avg_before": d["load_avg_before"]}
                     for d in runs], **compare(*runs)}


if __name__ == "__main__":
    main()
