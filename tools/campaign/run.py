"""Running campaign cases: ``wmr-hil bench`` in a case worker process, its verdict, resume.

Each thread running cases has its worker (``tools.campaign.worker``), in its own session
(``start_new_session``), so that a case past its wall timeout is stopped as a whole: SIGTERM to the
group (the bench stops its two processes cleanly), a grace period, then SIGKILL to the group.
Every bench derives its own run id, hence its own multicast group and port, so parallel cases
never hear each other. A case folder is complete when ``case.json`` records a run that left a
``summary.json``; verdicts are judged again on every run of the campaign, so changed criteria
apply to cases already run.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from tools.campaign.file import Campaign, CaseSpec, Criterion
from tools.campaign.paths import lookup

ROOT = Path(__file__).resolve().parents[2]
GRACE_S = 5.0
LOG_TAIL_LINES = 20


class _Worker:
    """A ``tools.campaign.worker`` process of this thread: cases run in it one after another."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "tools.campaign.worker"], cwd=ROOT, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True,
                                     bufsize=0)
        self._buf = b""

    def send(self, argv: list[str], log: Path) -> bool:
        try:
            self.proc.stdin.write((json.dumps({"argv": argv, "log": str(log)}) + "\n").encode())
            return True
        except OSError:  # it ended (a signal between cases): the caller starts another
            return False

    def answer(self, wait_s: float) -> dict | None:
        """The case's answer line if it came within ``wait_s``, else None."""
        if b"\n" not in self._buf:
            ready, _, _ = select.select([self.proc.stdout], [], [], wait_s)
            if ready:
                chunk = os.read(self.proc.stdout.fileno(), 65536)
                self._buf += chunk
        if b"\n" not in self._buf:
            return None
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)

    def close(self) -> None:
        for s in (self.proc.stdin, self.proc.stdout):
            try:
                s.close()
            except OSError:
                pass
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            _kill_session(self.proc.pid)
            self.proc.wait()


_local = threading.local()
_workers: set[_Worker] = set()
_workers_lock = threading.Lock()


def _worker() -> _Worker:
    w = getattr(_local, "worker", None)
    if w is None or w.proc.poll() is not None:
        w = _local.worker = _Worker()
        with _workers_lock:
            _workers.add(w)
    return w


def _drop_worker(w: _Worker) -> None:
    _kill_session(w.proc.pid)  # anything of the case still in its session (its plant and firmware too)
    w.close()
    with _workers_lock:
        _workers.discard(w)
    if getattr(_local, "worker", None) is w:
        _local.worker = None


def close_workers() -> None:
    """End every case worker (the end of a campaign): each ends at the end of its input."""
    with _workers_lock:
        workers = list(_workers)
        _workers.clear()
    for w in workers:
        w.close()


def run_bench(args: list[str], case_dir: Path, timeout_s: float, grace_s: float = GRACE_S, stop=None) -> dict:
    """Run ``wmr-hil bench ARGS --out case_dir`` to its end, its timeout or ``stop`` (a threading.Event),
    in this thread's case worker (``tools.campaign.worker``: one Python start-up for all its cases).

    The bench's output goes to ``case_dir/bench.log``; the worker's pid to ``case_dir/bench.pid``
    while the case runs. A timeout or ``stop`` is SIGTERM to the worker's process group — the
    bench's clean stop — then SIGKILL after the grace period; that worker is not used again.
    """
    case_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("summary.json", "case.json"):
        (case_dir / stale).unlink(missing_ok=True)
    argv = ["bench", *args, "--out", str(case_dir)]
    t0 = time.monotonic()
    w = _worker()
    if not w.send(argv, case_dir / "bench.log"):
        _drop_worker(w)
        w = _worker()
        w.send(argv, case_dir / "bench.log")
    (case_dir / "bench.pid").write_text(str(w.proc.pid))
    timed_out, status, done = False, None, False
    try:
        while not done:
            ans = w.answer(0.1)
            if ans is not None:
                status, done = ans["exit_status"], True
            elif w.proc.poll() is not None:  # the worker died with the case (killed, crashed)
                status, done = w.proc.returncode, True
            elif time.monotonic() - t0 > timeout_s:
                timed_out = True
                stop_group(w.proc, grace_s)
            elif stop is not None and stop.is_set():
                stop_group(w.proc, 2.0)
    except BaseException:  # Ctrl-C or a cancelled worker thread: never leave a bench behind
        stop_group(w.proc, 2.0)
        _drop_worker(w)
        raise
    finally:
        (case_dir / "bench.pid").unlink(missing_ok=True)
    if timed_out or w.proc.poll() is not None or (stop is not None and stop.is_set()):
        _drop_worker(w)
    drop_merged_parts(case_dir)
    return {"exit_status": status, "wall_s": time.monotonic() - t0, "timed_out": timed_out,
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
    """SIGTERM to the case's process group, ``grace_s`` to stop, then SIGKILL to every process of
    the worker's session: the group alone would leave the bench's children (groups of their own)
    running, holding the case's files, and a worker that had left its group would not be reached."""
    _kill_group(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        _kill_session(proc.pid)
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


def drop_merged_parts(case_dir: Path) -> list[str]:
    """Remove a case's MCAP part files once ``run.mcap`` holds all of them: every part complete,
    nothing recovered, and the merged file's message count (its summary's statistics) the sum of
    the parts' — a case folder then holds each message once (half the disk, and half the bytes a
    Ray task sends back). A cut-off or damaged part, or any doubt, and the parts stay beside
    ``run.mcap`` for a look at what the merge could not take. Returns the names removed."""
    from tools.analysis.formats.mcap import McapStream

    summary = read_summary(case_dir)
    parts = (summary or {}).get("parts") or {}
    if not parts or summary.get("recovered") or not all(
            isinstance(v, dict) and v.get("complete") for v in parts.values()):
        return []
    if any(Path(name).name != name or not (case_dir / name).is_file() for name in parts):
        return []
    merged = McapStream(case_dir / "run.mcap", set()) if (case_dir / "run.mcap").is_file() else None
    if merged is None or merged.plan() is None or sum(merged.counts.values()) != sum(
            v.get("messages", -1) for v in parts.values()):
        return []
    for name in parts:
        (case_dir / name).unlink()
    return list(parts)


def faulted(summary: dict) -> bool:
    """The firmware took its safety path (FAULT), as its summary and exit reason say."""
    fw = summary.get("firmware", {})
    return bool(fw.get("cause")) or fw.get("mode") == "FAULT" or "FAULT" in str(fw.get("reason", ""))


def broken(run: dict, summary: dict | None, case_dir: Path | None = None) -> str | None:
    """Why the case itself broke (verdict error), or None when the bench ran it to an outcome; a
    bench that left no summary is named with the last line of its log (its one-line reason)."""
    if run.get("task_error"):
        return f"the case's Ray task failed: {run['task_error']}"
    if run.get("timed_out"):
        return f"wall timeout after {run['timeout_s']:g} s"
    if summary is None:
        last = log_tail(case_dir, 1).strip() if case_dir is not None else ""
        return f"bench exit {run.get('exit_status')} without a summary" + (f": {last}" if last else "")
    if summary.get("stopped_by_signal"):
        return f"bench stopped by {summary['stopped_by_signal']}"
    if "dut" in summary:
        return _dut_broken(summary)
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


def _dut_broken(summary: dict) -> str | None:
    """A DUT case that could not be judged (the DUT never enabled the drives, the plant crashed, …)."""
    if summary["plant"].get("exit_status") != 0:
        return f"plant crashed (exit {summary['plant'].get('exit_status')}): {summary['plant'].get('reason', '')}"
    if summary.get("recovered"):
        return f"parts recovered from a crash: {summary['recovered']}"
    if not summary.get("judged"):
        return f"not judged: {summary['dut'].get('error') or summary['metrics'].get('error', '')}"
    return None


def _criteria_failures(criteria: list[Criterion], summary: dict) -> list[str]:
    failures = []
    for c in criteria:
        value = lookup(summary, c.metric)
        if value is None:
            failures.append(f"{c.metric} not measured in this run (limit {c.describe()})")
        elif (v := c.violation(value)) is not None:
            failures.append(v)
    return failures


def judge_dut(expect: str, criteria: list[Criterion], summary: dict, within_ms: float | None) -> dict:
    """A DUT case's verdict: its own failures (crash, torque to a drive not enabled, …), then for
    ``safe_stop`` a safe state within ``within_ms`` of every timed injection, then the criteria."""
    failures = list(summary.get("verdict_reasons", []))
    if expect == "safe_stop":
        safe = summary["plant_view"]["time_to_safe_state_ms"]
        if not safe:
            failures.append("expected a safe stop after a timed injection; none was injected")
        for kind, st in safe.items():
            if st["ms"] is None:
                failures.append(f"no safe state after {kind} at t = {st['t_s']:.3f} s")
            elif st["ms"] > within_ms:
                failures.append(f"safe state {st['ms']:.1f} ms after {kind}, above within_ms {within_ms:g}")
    failures += _criteria_failures(criteria, summary)
    if failures:
        return {"verdict": "fail", "message": "; ".join(failures)}
    if expect == "safe_stop":
        return {"verdict": "pass", "message": "safe stop: " + ", ".join(
            f"{k} {st['ms']:.1f} ms" for k, st in summary["plant_view"]["time_to_safe_state_ms"].items())}
    return {"verdict": "pass", "message": ""}


def judge(expect: str, criteria: list[Criterion], run: dict, summary: dict | None, case_dir: Path,
          expect_cause: str = "", within_ms: float | None = None) -> dict:
    """pass / fail / error with the message naming what decided it (criterion, limit, value). A
    real-time case that failed while the host stalled past the supervision's budget, or made a TPDO
    late that the modelled bus had on time, is ``error`` with ``error_kind = "host"``: the host, not
    the controller, decided it (what it did named: ``tools.bench.run.host_condition``)."""
    why = broken(run, summary, case_dir)
    if why:
        return {"verdict": "error", "message": why, "log_tail": log_tail(case_dir)}
    assert summary is not None
    verdict = (judge_dut(expect, criteria, summary, within_ms) if "dut" in summary
               else _judge_run(expect, criteria, summary, expect_cause))
    host = summary.get("host") or {}
    if verdict["verdict"] == "fail" and host.get("stalled"):
        return {"verdict": "error", "error_kind": "host",
                "message": f"host: {host['stall']} (the run would have been: fail: {verdict['message']})"}
    return verdict


def _judge_run(expect: str, criteria: list[Criterion], summary: dict, expect_cause: str) -> dict:
    """The built-in firmware's case: its FAULT against the expectation, then the criteria."""
    if faulted(summary):
        cause = str(summary["firmware"].get("cause") or summary["firmware"].get("reason", ""))
        if expect == "fault" and expect_cause and expect_cause not in cause:
            return {"verdict": "fail", "message": f"FAULT with cause {cause!r}; expected one with {expect_cause!r}"}
        if expect == "fault":
            return {"verdict": "pass", "message": f"FAULT as expected: {cause}"}
        return {"verdict": "fail", "message": f"unexpected FAULT: {summary['firmware'].get('cause') or ''}".strip()}
    if expect == "fault":
        return {"verdict": "fail", "message": "expected a FAULT; the run completed"}
    failures = _criteria_failures(criteria, summary)
    if failures:
        return {"verdict": "fail", "message": "; ".join(failures)}
    return {"verdict": "pass", "message": ""}


def case_record(spec: CaseSpec, camp: Campaign, run: dict, summary: dict | None, case_dir: Path) -> dict:
    verdict = judge(spec.expect, camp.criteria, run, summary, case_dir, spec.expect_cause, spec.within_ms)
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
