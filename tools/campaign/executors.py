"""Executors of campaign cases: a local pool, or Ray tasks on a cluster.

``local``: a pool of ``jobs`` threads, each feeding its case worker process (``tools.campaign.worker``,
which runs ``wmr-hil bench`` cases one after another without a Python start-up each; the work is in
the workers; a thread per running case is all the parent needs, and Ctrl-C reaches the main thread,
which stops every running case's process group).
``ray``: each case is one Ray task (one CPU, SPREAD over the nodes) that runs the bench in a
temporary folder on the node it lands on (the bus is host-local, so a case never spans nodes) and
returns the bytes of that folder, written into ``DIR/cases/<id>/`` by the driver — the same on one
machine and on a real cluster.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from tools.campaign.file import Campaign, CaseSpec
from tools.campaign.run import case_timeout, close_workers, completed_run, finish_case, run_bench
from wmr_hil_errors import WmrHilError

RAY_HINT = "the ray executor needs Ray: pip install -e '.[ray]'  (or pip install 'ray>=2.6')"

OnEvent = Callable[[str, CaseSpec, dict | None], None]  # ("start" | "done", case, record)


@dataclass(frozen=True)
class Execution:
    """How a campaign's cases run: ``executor`` local | ray; ``jobs`` cases at a time (local; None: the
    CPU count); ``address`` the Ray cluster to join (None: a local Ray for the campaign); ``force``
    rerun complete cases."""

    executor: str = "local"
    jobs: int | None = None
    address: str | None = None
    force: bool = False

    @property
    def slots(self) -> int:
        """Cases at a time of the local pool."""
        return max(1, self.jobs or os.cpu_count() or 1)


LOCAL = Execution()  # the default: the local pool, a case per CPU


class CampaignInterruptedError(WmrHilError):
    """A stop signal (Ctrl-C, SIGTERM, SIGHUP) during a campaign: the finished cases are kept, the
    records so far are attached; ``signum`` is the signal's number."""

    def __init__(self, records: list[dict], signum: int = signal.SIGINT):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.records = records
        self.signum = signum


def _resumable(specs: list[CaseSpec], camp: Campaign, cases_dir: Path, force: bool,
               on_event: OnEvent) -> tuple[list[dict], list[CaseSpec]]:
    done, todo = [], []
    for spec in specs:
        run = None if force else completed_run(cases_dir / spec.case_id, spec.case_id)
        if run is None:
            todo.append(spec)
        else:
            rec = finish_case(spec, camp, run, cases_dir / spec.case_id, resumed=True)
            done.append(rec)
            on_event("done", spec, rec)
    return done, todo


class _Registry:
    """The running benches' Popen objects, so that Ctrl-C can stop them."""

    def __init__(self):
        self.lock = threading.Lock()
        self.procs: set = set()


def slot_cpu(slot: int, jobs: int) -> int | None:
    """The CPU of pool slot ``slot`` when the pool runs one case per CPU (2 ≤ ``jobs`` ≤ the CPUs this
    process may use), else None (one case at a time may use every CPU; with more slots than CPUs the
    kernel places them)."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if jobs < 2 or jobs > len(cpus) or slot >= len(cpus):
        return None
    return cpus[slot]


def cpu_args(spec: CaseSpec, camp: Campaign, cpu: int | None) -> list[str]:
    """Real-time cases side by side: the case of a pool slot with a CPU of its own has its plant and
    firmware pinned to that CPU (the firmware's SCHED_FIFO priority is above the plant's, so on one
    CPU it waits for the drives' answers while they run). Without this every case's firmware takes
    the last CPU (``firmware.cpu`` = -2) and the firmwares of parallel cases preempt each other.
    Nothing without a slot CPU or when the case chooses its CPUs."""
    if camp.mode != "realtime" or cpu is None:
        return []
    if spec.scenario.firmware.cpu != -2 or spec.scenario.plant.cpu != -2:
        return []
    return ["--set", f"firmware.cpu={cpu}", "--set", f"plant.cpu={cpu}"]


def run_local(specs: list[CaseSpec], camp: Campaign, cases_dir: Path, jobs: int, force: bool,
              on_event: OnEvent) -> list[dict]:
    records, todo = _resumable(specs, camp, cases_dir, force, on_event)
    stop = threading.Event()
    slots, next_slot, slot_lock = threading.local(), iter(range(jobs)), threading.Lock()

    def one(spec: CaseSpec) -> dict | None:
        if stop.is_set():
            return None
        if not hasattr(slots, "k"):
            with slot_lock:
                slots.k = next(next_slot)
        on_event("start", spec, None)
        args = spec.bench_args(camp) + cpu_args(spec, camp, slot_cpu(slots.k, jobs))
        run = run_bench(args, cases_dir / spec.case_id, case_timeout(spec, camp), stop=stop)
        if stop.is_set():
            return None  # interrupted: not judged, not complete; the next run does it again
        return finish_case(spec, camp, run, cases_dir / spec.case_id)

    pool = ThreadPoolExecutor(max_workers=max(1, jobs), thread_name_prefix="case")
    futures: dict = {}
    try:
        for s in todo:   # inside: a stop while the cases are handed to the pool stops those handed
            futures[pool.submit(one, s)] = s
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for f in finished:
                rec = f.result()
                if rec is not None:
                    records.append(rec)
                    on_event("done", futures[f], rec)
    except KeyboardInterrupt as exc:
        stop.set()
        pool.shutdown(wait=True, cancel_futures=True)
        raise CampaignInterruptedError(records, getattr(exc, "signum", signal.SIGINT)) from None
    finally:
        close_workers()
    pool.shutdown()
    return records


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def renice(target: int) -> int:
    """Set this process's niceness to ``target`` where the OS allows it; the niceness it then runs at.

    Ray starts its workers at niceness 15, and a case's processes inherit it: on a shared node a
    case would run on what the node has left, and a real-time case's wake latency would say so.
    Lowering it needs CAP_SYS_NICE or RLIMIT_NICE; where refused, the case runs as it was."""
    if os.nice(0) != target:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, target)
        except OSError:
            pass
    return os.nice(0)


def _ray_case(args: list[str], timeout_s: float, nice: int = 0) -> tuple[dict, dict[str, bytes]]:
    """Body of the Ray task: the bench in a temporary folder on this node, at the driver's
    niceness ``nice`` (``renice``); its record (with the niceness it ran at) and files."""
    import tempfile

    import ray

    ran_at = renice(nice)
    with tempfile.TemporaryDirectory(prefix="wmr-hil-case-") as tmp:
        case_dir = Path(tmp) / "case"
        run = run_bench(args, case_dir, timeout_s)
        files = {p.name: p.read_bytes() for p in case_dir.iterdir() if p.is_file()}
    run["nice"] = ran_at
    run["node_id"] = ray.get_runtime_context().get_node_id()
    run["host"] = socket.gethostname()
    return run, files


def run_ray(specs: list[CaseSpec], camp: Campaign, cases_dir: Path, address: str | None, force: bool,
            on_event: OnEvent) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise RuntimeError(RAY_HINT) from None
    records, todo = _resumable(specs, camp, cases_dir, force, on_event)
    if not todo:
        return records
    started_here = not ray.is_initialized()
    if started_here:
        kw = {"address": address} if address else {}
        ray.init(**kw, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    task = ray.remote(num_cpus=1, scheduling_strategy="SPREAD", max_retries=0)(_ray_case)
    refs = {}
    for spec in todo:
        refs[task.remote(spec.bench_args(camp), case_timeout(spec, camp), os.nice(0))] = spec
        on_event("start", spec, None)
    try:
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            for ref in ready:
                spec = refs[ref]
                case_dir = cases_dir / spec.case_id
                try:
                    run, files = ray.get(ref)
                except Exception as exc:  # the task itself died (node lost, worker killed)
                    run, files = {"exit_status": None, "wall_s": 0.0, "timed_out": False,
                                  "task_error": f"{type(exc).__name__}: {exc}"}, {}
                if case_dir.exists():
                    shutil.rmtree(case_dir)
                case_dir.mkdir(parents=True)
                for name, data in files.items():
                    (case_dir / name).write_bytes(data)
                rec = finish_case(spec, camp, run, case_dir)
                records.append(rec)
                on_event("done", spec, rec)
    except KeyboardInterrupt as exc:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise CampaignInterruptedError(records, getattr(exc, "signum", signal.SIGINT)) from None
    finally:
        if started_here:
            ray.shutdown()
    return records


def run_cases(specs: list[CaseSpec], camp: Campaign, out: Path, ex: Execution = LOCAL,
              on_event: OnEvent | None = None) -> list[dict]:
    """Run (or resume) ``specs``; their records in the order they finished."""
    cases_dir = out / "cases"
    cases_dir.mkdir(parents=True, exist_ok=True)
    ev = on_event or (lambda *_: None)
    if ex.executor == "ray":
        return run_ray(specs, camp, cases_dir, ex.address, ex.force, ev)
    if ex.executor != "local":
        raise ValueError(f"--executor {ex.executor!r} must be local or ray")
    return run_local(specs, camp, cases_dir, ex.slots, ex.force, ev)


class Progress:
    """A live line on stderr: cases done / running / failed and an ETA (one line per case without a tty)."""

    def __init__(self, total: int, stream=None):
        self.total, self.done, self.running, self.bad = total, 0, 0, 0
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.t0 = time.monotonic()
        self.lock = threading.Lock()

    def __call__(self, what: str, spec: CaseSpec, rec: dict | None) -> None:
        with self.lock:
            if what == "start":
                self.running += 1
                return
            if not rec or not rec.get("resumed"):
                self.running = max(0, self.running - 1)
            self.done += 1
            self.bad += rec is not None and rec["verdict"] != "pass"
            elapsed = time.monotonic() - self.t0
            eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
            frac = self.done / self.total if self.total else 1.0
            bar = "#" * int(frac * 24)
            line = (f"[{bar:<24}] {self.done}/{self.total} done  {self.running} running  {self.bad} not passed  "
                    f"ETA {eta:5.0f} s")
            if self.tty:
                self.stream.write("\r" + line + ("\n" if self.done == self.total else ""))
            else:
                verdict = rec["verdict"] if rec else "?"
                self.stream.write(f"{line}  {verdict}: {spec.name}\n")
            self.stream.flush()
