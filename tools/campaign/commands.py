"""``wmr-hil campaign FILE.toml``: run a campaign, write its verdicts, tables and report.

Exit status 0 when every case passed, 1 when any failed, 2 when any could not run or the file is bad
(one line naming the key, before anything runs).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from tools.bench.lifetime import StopSignals

if TYPE_CHECKING:
    from tools.campaign.file import Campaign

# the campaign's modules are imported when a campaign runs, not when the command line is built (every
# ``wmr-hil`` process builds it: the plant and the firmware of each case too)


def add_parsers(sub) -> None:
    c = sub.add_parser("campaign", help="a test campaign: a grid of cases with verdicts, JUnit, tables, report")
    c.add_argument("file", help="campaign TOML (see scenarios/campaigns/)")
    c.add_argument("--out", help="output directory (default: out/campaign/<name>)")
    c.add_argument("--jobs", type=int, help="cases at a time, local executor (default: CPU count)")
    c.add_argument("--executor", choices=("local", "ray"), default="local")
    c.add_argument("--address", help="ray: join this cluster (auto, ray://HOST:10001); default: a local Ray")
    c.add_argument("--force", action="store_true", help="rerun cases whose folders are complete")
    c.add_argument("--json", help="also write campaign.json here")
    c.add_argument("--no-report", action="store_true", help="skip report.html and its plots")
    c.add_argument("--retry-host-errors", type=int, default=0, metavar="N",
                   help="run the cases the host spoiled (error: host) again, up to N times each")
    c.set_defaults(func=cmd_campaign)


def host_check(camp: Campaign) -> dict | None:
    """``wmr-hil doctor`` once before a real-time campaign (its rate, 3 s of cyclictest where the
    host has it): the host the verdicts were taken on, for the report. None in lockstep."""
    if camp.mode != "realtime":
        return None
    from tools.bench.doctor import doctor

    base = camp.cases[0].scenario if camp.cases else None
    rate = camp.rate or (base.firmware.rate_hz if base else 1000.0)
    window = base.firmware.tpdo_loss_ms if base else 20.0
    return doctor(rate, 3.0, window, False)


def retry_host_errors(records: list[dict], camp: Campaign, out: Path, ex, rounds: int, on_event=None) -> list[dict]:
    """Run the cases whose verdict is ``error: host`` again, up to ``rounds`` times each; their
    last record replaces the first, with ``host_retries`` saying how often it ran again."""
    from tools.campaign.executors import run_cases

    by_id = {r["case_id"]: r for r in records}
    specs = {s.case_id: s for s in camp.cases}
    for attempt in range(1, rounds + 1):
        again = [specs[i] for i, r in by_id.items() if r.get("error_kind") == "host" and i in specs]
        if not again:
            break
        for rec in run_cases(again, camp, out, ex, on_event):
            rec["host_retries"] = attempt
            by_id[rec["case_id"]] = rec
    return list(by_id.values())


def run_campaign(camp: Campaign, out: Path, executor: str = "local", jobs: int | None = None,
                 address: str | None = None, force: bool = False, progress: bool = True,
                 report: bool = True, retry_host: int = 0) -> dict:
    """Run every case and search of ``camp`` into ``out``; the campaign.json document."""
    from tools.campaign.executors import CampaignInterruptedError, Execution, Progress, run_cases
    from tools.campaign.outputs import result_rows, write_json, write_junit, write_tables
    from tools.campaign.search import run_searches

    out.mkdir(parents=True, exist_ok=True)
    started = datetime.now(UTC).isoformat(timespec="seconds")
    t0 = time.monotonic()
    on_event = Progress(len(camp.cases)) if progress and camp.cases else None
    interrupted = False
    records: list[dict] | None = None
    searches: list[dict] = []
    with StopSignals() as signals:
        host = None
        try:
            host = host_check(camp)
            if host is not None:
                from tools.bench.doctor import one_line

                print(f"campaign {camp.name}: real time on {one_line()}", file=sys.stderr)
            ex = Execution(executor, jobs, address, force)
            records = run_cases(camp.cases, camp, out, ex, on_event)
            if retry_host:
                records = retry_host_errors(records, camp, out, Execution(executor, jobs, address, False), retry_host)
            searches = run_searches(camp, out, ex) if camp.searches else []
        except CampaignInterruptedError as exc:
            # stopped in the grid: what it finished; stopped in a search: the grid's cases, all finished
            records, searches, interrupted = (exc.records if records is None else records), [], True
        except KeyboardInterrupt:
            # stopped outside a run of cases (the host check, a resume's judging, Ray's start): the
            # finished cases' folders are complete on disk, a rerun resumes them
            records, searches, interrupted = records or [], [], True
        signals.armed = False   # the outputs are written whole: a signal now only says so in the exit status
        stopped_by = signal.Signals(signals.received) if interrupted and signals.received else None
        doc = _document(camp, out, executor, jobs, host, started, time.monotonic() - t0, records, searches,
                        interrupted, stopped_by)
        write_junit(out / "junit.xml", camp.name, records, searches, doc["wall_s"], " ".join(camp.dut))
        rows = result_rows(records + [p for s in searches for p in s.get("probe_records", [])], out / "cases")
        write_tables(out, rows)
        if report and not interrupted:
            from tools.campaign.report import write_report

            doc["report"] = str(write_report(out, camp, records, rows, searches, host))
        _stopped_after(doc, signals.received)
        write_json(out, doc)
    _stopped_after(doc, signals.received)   # one that came while campaign.json was written
    return doc


def _stopped_after(doc: dict, signum: int | None) -> None:
    """A stop signal that came once every case had finished (the outputs were being written): the
    campaign is whole, its exit status says it was asked to stop."""
    if signum and not doc["interrupted"]:
        doc["stopped_by_signal"] = signal.Signals(signum).name
        doc["exit_status"] = 128 + signum


def _document(camp: Campaign, out: Path, executor: str, jobs: int | None, host: dict | None, started: str,
              wall: float, records: list[dict], searches: list[dict], interrupted: bool,
              stopped_by: signal.Signals | None) -> dict:
    """``campaign.json``: the campaign, its host, counts, speed-up, exit status and every record."""
    from tools.campaign.file import project_version
    from tools.campaign.outputs import counts, exit_status

    order = {c.case_id: i for i, c in enumerate(camp.cases)}
    records.sort(key=lambda r: order.get(r["case_id"], len(order)))
    ran = [r for r in records if not r.get("resumed")]
    probes = [p for s in searches for p in s.get("probe_records", [])]
    case_time = sum(r["run"].get("wall_s", 0.0) for r in ran + probes)
    return {"name": camp.name, "version": project_version(), "started": started, "wall_s": wall,
            "executor": executor, "jobs": jobs, "mode": camp.mode, "rate": camp.rate, "duration": camp.duration,
            "dut": list(camp.dut) or None, "host": host, "log": camp.log,
            "axes": [{"key": k, "values": v} for k, v in camp.axes], "seeds": camp.seeds,
            "criteria": [c.__dict__ for c in camp.criteria], "counts": counts(records),
            "cases_run": len(ran), "cases_resumed": len(records) - len(ran), "sum_case_wall_s": case_time,
            "speedup": case_time / wall if wall > 0 and ran else None, "interrupted": interrupted,
            "stopped_by_signal": stopped_by.name if stopped_by else None,
            "exit_status": (128 + stopped_by.value if stopped_by else 128 + signal.SIGINT if interrupted
                            else exit_status(records, searches)),
            "searches": [{k: v for k, v in s.items() if k != "probe_records"} for s in searches],
            "cases": records}


def final_line(doc: dict) -> str:
    c = doc["counts"]
    n = c["pass"] + c["fail"] + c["error"]
    sp = doc["speedup"]
    speed = (f"speed-up {sp:.2f}x over one after another (sum of case times {doc['sum_case_wall_s']:.1f} s)"
             if sp else "no case run (all resumed)")
    extra = "".join(f"; search {s['key']}: {s['message']}" for s in doc["searches"])
    host = f" ({c['host']} of them the host's)" if c.get("host") else ""
    return (f"campaign {doc['name']}: {n} cases: {c['pass']} pass, {c['fail']} fail, {c['error']} error{host} "
            f"({doc['cases_resumed']} resumed); wall {doc['wall_s']:.1f} s; {speed}{extra}")


def cmd_campaign(args: argparse.Namespace) -> int:
    from tools.campaign.executors import RAY_HINT, ray_available
    from tools.campaign.file import load_campaign

    camp = load_campaign(args.file)
    if args.executor == "ray" and not ray_available():
        print(f"wmr-hil campaign: {RAY_HINT}", file=sys.stderr)
        return 2
    if args.jobs is not None and args.jobs < 1:
        print("wmr-hil campaign: --jobs must be at least 1", file=sys.stderr)
        return 2
    # absolute: the case workers run with the project as their working directory, not the caller's
    out = (Path(args.out) if args.out else Path("out/campaign") / camp.name).absolute()
    if args.retry_host_errors < 0:
        print("wmr-hil campaign: --retry-host-errors must be at least 0", file=sys.stderr)
        return 2
    doc = run_campaign(camp, out, args.executor, args.jobs, args.address, args.force, report=not args.no_report,
                       retry_host=args.retry_host_errors)
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2, default=str), encoding="utf-8")
    for r in doc["cases"]:
        if r["verdict"] != "pass":
            print(f"{r['verdict'].upper()}: {r['name']}: {r['message']}")
    print(final_line(doc))
    if doc["interrupted"]:
        print(f"wmr-hil campaign: interrupted by {doc['stopped_by_signal']}; {len(doc['cases'])} finished cases "
              f"kept in {out}", file=sys.stderr)
    return doc["exit_status"]
