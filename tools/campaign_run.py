"""Running campaign cases: one ``wmr-hil bench`` subprocess per case, its verdict, resume.

Each case runs in its own session (``start_new_session``) so that a case past its wall timeout is
stopped as a whole: SIGTERM to the group (the bench stops its two processes cleanly), a grace
period, then SIGKILL to the group. Every bench derives its own run id, hence its own multicast group
and port, so parallel cases never hear each other. A case folder is complete when ``case.json``
records a run that left a ``summary.json``; verdicts are judged again on every run of the campaign,
so changed criteria apply to cases already run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tools.campaign_file import Campaign, CaseSpec, Criterion
from tools.campaign_paths import lookup

ROOT = Path(__file__).resolve().parent.parent
GRACE_S = 5.0
LOG_TAIL_LINES = 20


def run_bench(args: list[str], case_dir: Path, timeout_s: float, grace_s: float = GRACE_S, stop=None) -> dict:
    """Run ``wmr-hil bench ARGS --out case_dir`` to its end, its timeout or ``stop`` (a threading.Event).

    The bench's output goes to ``case_dir/bench.log``; its pid to ``case_dir/bench.pid`` while it runs.
    """
    case_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("summary.json", "case.json"):
        (case_dir / stale).unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "tools.cli", "bench", *args, "--out", str(case_dir)]
    t0 = time.monotonic()
    timed_out = False
    with open(case_dir / "bench.log", "wb") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        (case_dir / "bench.pid").write_text(str(proc.pid))
        try:
            while proc.poll() is None:
                if time.monotonic() - t0 > timeout_s:
                    timed_out = True
                    stop_group(proc, grace_s)
                elif stop is not None and stop.is_set():
                    stop_group(proc, 2.0)
                else:
                    try:
                        proc.wait(0.1)
                    except subprocess.TimeoutExpired:
                        pass
        except BaseException:  # Ctrl-C or a cancelled worker: never leave a bench behind
            stop_group(proc, 2.0)
            raise
        finally:
            (case_dir / "bench.pid").unlink(missing_ok=True)
            _kill_session(proc.pid)  # anything of the case still in its session (its plant and firmware too)
    return {"exit_status": proc.returncode, "wall_s": time.monotonic() - t0, "timed_out": timed_out,
            "timeout_s": timeout_s}


def _kill_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _kill_session(sid: int) -> None:
    """SIGKILL every process of session ``sid``: the bench's children have process groups of their
    own (the launcher makes one each), so a kill of the bench's group alone would not reach them."""
    _kill_group(sid, signal.SIGKILL)
    for entry in os.listdir("/proc") if os.path.isdir("/proc") else ():
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) == sid:
                    os.kill(int(entry), signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def stop_group(proc: subprocess.Popen, grace_s: float) -> None:
    """SIGTERM to the case's process group, ``grace_s`` to stop, then SIGKILL to the group."""
    _kill_group(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        _kill_group(proc.pid, signal.SIGKILL)
        proc.wait()


def log_tail(case_dir: Path, lines: int = LOG_TAIL_LINES) -> str:
    try:
        text = (case_dir / "bench.log").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    return "\n".join(text.strip().splitlines()[-lines:])


def read_summary(case_dir: Path) -> dict | None:
    try:
        return json.loads((case_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def faulted(summary: dict) -> bool:
    """The firmware took its safety path (FAULT), as its summary and exit reason say."""
    fw = summary.get("firmware", {})
    return bool(fw.get("cause")) or fw.get("mode") == "FAULT" or "FAULT" in str(fw.get("reason", ""))


def broken(run: dict, summary: dict | None) -> str | None:
    """Why the case itself broke (verdict error), or None when the bench ran it to an outcome."""
    if run.get("task_error"):
        return f"the case's Ray task failed: {run['task_error']}"
    if run.get("timed_out"):
        return f"wall timeout after {run['timeout_s']:g} s"
    if summary is None:
        return f"bench exit {run.get('exit_status')} without a summary"
    if summary.get("stopped_by_signal"):
        return f"bench stopped by {summary['stopped_by_signal']}"
    if run.get("exit_status") not in (0, 1):
        return f"bench exit {run.get('exit_status')}"
    fw, plant = summary.get("firmware", {}), summary.get("plant", {})
    if "mode" not in fw:
        return f"firmware crashed (exit {fw.get('exit_status')}): {fw.get('reason', '')}"
    if plant.get("exit_status") != 0:
        return f"plant crashed (exit {plant.get('exit_status')}): {plant.get('reason', '')}"
    if summary.get("recovered"):
        return f"parts recovered from a crash: {summary['recovered']}"
    if not faulted(summary) and fw.get("exit_status") != 0:
        return f"firmware exit {fw.get('exit_status')}: {fw.get('reason', '')}"
    if "error" in summary.get("metrics", {}) and not faulted(summary):
        return f"no tracking metrics: {summary['metrics']['error']}"
    return None


def judge(expect: str, criteria: list[Criterion], run: dict, summary: dict | None, case_dir: Path,
          expect_cause: str = "") -> dict:
    """pass / fail / error with the message naming what decided it (criterion, limit, value)."""
    why = broken(run, summary)
    if why:
        return {"verdict": "error", "message": why, "log_tail": log_tail(case_dir)}
    assert summary is not None
    if faulted(summary):
        cause = str(summary["firmware"].get("cause") or summary["firmware"].get("reason", ""))
        if expect == "fault" and expect_cause and expect_cause not in cause:
            return {"verdict": "fail", "message": f"FAULT with cause {cause!r}; expected one with {expect_cause!r}"}
        if expect == "fault":
            return {"verdict": "pass", "message": f"FAULT as expected: {cause}"}
        return {"verdict": "fail", "message": f"unexpected FAULT: {summary['firmware'].get('cause') or ''}".strip()}
    if expect == "fault":
        return {"verdict": "fail", "message": "expected a FAULT; the run completed"}
    failures = []
    for c in criteria:
        value = lookup(summary, c.metric)
        if value is None:
            failures.append(f"{c.metric} not measured in this run (limit {c.describe()})")
        elif (v := c.violation(value)) is not None:
            failures.append(v)
    if failures:
        return {"verdict": "fail", "message": "; ".join(failures)}
    return {"verdict": "pass", "message": ""}


def case_record(spec: CaseSpec, camp: Campaign, run: dict, summary: dict | None, case_dir: Path) -> dict:
    verdict = judge(spec.expect, camp.criteria, run, summary, case_dir, spec.expect_cause)
    return {"case_id": spec.case_id, "name": spec.name, "kind": spec.kind, "params": spec.params, "seed": spec.seed,
            "expect": spec.expect, "overrides": list(spec.overrides), "run": run, **verdict}


def completed_run(case_dir: Path, case_id: str) -> dict | None:
    """The run record of a complete case folder (resume), or None when the case must run."""
    try:
        rec = json.loads((case_dir / "case.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if rec.get("case_id") != case_id or rec.get("verdict") == "error" or read_summary(case_dir) is None:
        return None
    return rec["run"]


def finish_case(spec: CaseSpec, camp: Campaign, run: dict, case_dir: Path, resumed: bool = False) -> dict:
    """Judge a case whose bench has ended and write ``case.json`` (the folder is then complete)."""
    rec = case_record(spec, camp, run, read_summary(case_dir), case_dir)
    rec["resumed"] = resumed
    (case_dir / "case.json").write_text(json.dumps(rec, indent=2), encoding="utf-8")
    return rec


def case_timeout(spec: CaseSpec, camp: Campaign) -> float:
    return spec.timeout_s or camp.timeout_s
