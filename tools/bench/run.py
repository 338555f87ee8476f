"""``wmr-hil bench``: plant and firmware as two OS processes on one bus, one merged MCAP, a summary.

The pair is started through the one launcher (``tools.bench.launch.Pair``), which resolves the
transport once (``auto``: vcan0 if the kernel has it, else host-local UDP multicast on a group
derived from the run id) and passes it to both processes; the choice is printed. Parts of a
process that died are kept next to ``run.mcap`` and the summary says so.

Stopping: SIGTERM, SIGINT (Ctrl-C) and SIGHUP do the same clean stop at any moment from the
start of ``cmd_bench`` (the CLI holds them until ``run`` has its handlers in), bring-up
included — the firmware zeroes the torque and disables the drives, then the plant is stopped,
both MCAP parts are closed and merged, ``summary.json`` says ``"stopped_by_signal": "SIGTERM"``
(etc.) and ``wmr-hil bench`` exits with 128 + the signal's number (143, 130, 129). A second
signal stops both processes at once (SIGKILL after 5 s); whatever parts exist are still
merged. If the bench itself is killed, its processes follow it (``tools.bench.lifetime``: at once on
Linux, within 5 s in all).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
import uuid
from pathlib import Path

from bus.bus_time import bus_load, cyclic_schedule
from host_realtime import cpu_seconds
from runlog.reader import Part, RunFileError, copy_merge, merge_parts, read_part
from tools.analysis.run import fault_streak, host_made, post_run, streak_line
from tools.bench.launch import LaunchError, Pair, PairResult
from tools.bench.lifetime import STOP_SIGNALS
from tools.judge.plant_view import PlantJudge
from tools.scenario import Scenario
from wmr_hil_errors import WmrHilError


class BenchError(WmrHilError, RuntimeError):
    pass


class _ProgressBar:
    """The stderr progress bar, fed by the firmware's ``progress`` lines."""

    def __init__(self, duration: float, show: bool) -> None:
        self.duration, self.show = duration, show
        self.t_start = time.monotonic()

    def __call__(self, t: float, mode: str) -> None:
        if not self.show:
            return
        frac = min(1.0, t / self.duration) if self.duration else 1.0
        bar = "#" * int(frac * 30)
        wall = time.monotonic() - self.t_start
        sys.stderr.write(f"\r[{bar:<30}] sim {t:6.2f}/{self.duration:g} s  wall {wall:6.1f} s  {mode:<8}")
        sys.stderr.flush()


@contextlib.contextmanager
def stop_signals_to(pair: Pair):
    """While inside: SIGTERM, SIGINT and SIGHUP ask ``pair`` for a clean stop (a second one
    escalates); they are unblocked on entry and the mask restored on exit. Only in the main
    thread (elsewhere signals cannot be caught: nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def handler(signum, _frame):
        name = signal.Signals(signum).name
        first = pair.stopped_by is None
        pair.request_stop(name)
        # os.write, not print: the handler may have interrupted a print to the same stream
        os.write(2, (f"\nbench: {name}: stopping cleanly (a second signal stops at once)\n" if first
                     else f"\nbench: {name}: stopping at once\n").encode())

    for s in STOP_SIGNALS:
        signal.signal(s, handler)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # held by cmd_bench since its start
    try:
        yield
    finally:
        # held again (cmd_bench: a late signal waits, unhandled, while the summary is printed)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for s, h in old.items():
            signal.signal(s, h)



def run(scenario: Scenario, scenario_args: list[str], mode: str, transport: str, channel: str | None,
        can_interface: str, rate: float | None, duration: float, out_dir: Path, bitrate: float,
        show_progress: bool = True, log_level: str = "full") -> dict:
    """Run the bench; returns the summary document (also written to ``out_dir/summary.json``).
    ``log_level``: what both processes' parts hold (``runlog.writer.LOG_LEVELS``)."""
    run_id = f"bench-{uuid.uuid4()}"
    out_dir.mkdir(parents=True, exist_ok=True)
    bar = _ProgressBar(duration, show_progress)
    launcher_from = cpu_seconds()
    try:
        level = ["--log", log_level]
        pair = Pair(out_dir, mode=mode, duration=duration, rate=rate, transport=transport, channel=channel,
                    can_interface=can_interface, scenario_args=scenario_args, run_id=run_id, progress=bar,
                    plant_args=level, firmware_args=level)
    except LaunchError as exc:
        raise BenchError(str(exc)) from None
    print(f"bench: {pair.transport.description}; mode {mode}; run {run_id}", flush=True)
    with stop_signals_to(pair):
        try:
            with pair:
                pair.wait()
        except LaunchError as exc:
            raise BenchError(str(exc)) from None
        if show_progress:
            sys.stderr.write("\n")
        summary = build_summary(pair.result, scenario, mode, rate, bitrate, out_dir, duration)
        summary["escalated"] = summary["escalated"] or pair.escalated  # a second signal after the stop counts too
        summary["log"] = log_summary(log_level)
        summary["cpu_s"] = cpu_summary(summary, launcher_from)
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def log_summary(level: str) -> dict:
    """The ``log`` object of a summary: the level and the topics it left out of the run."""
    from runlog.writer import LOG_LEVELS

    omitted = {producer: sorted(topics) for producer, topics in LOG_LEVELS[level].items()}
    return {"level": level, "omitted": omitted,
            "note": "no bus trace: the wire's timing figures and the judge's bus figures are absent"
            if "/can/frames" in omitted.get("plant", ()) else ""}


def run_dut(scenario: Scenario, scenario_args: list[str], mode: str, transport: str, channel: str | None,
            can_interface: str, rate: float | None, duration: float, out_dir: Path, bitrate: float,
            log_level: str = "full") -> dict:
    """The plant and a device under test (``scenario.dut``, :mod:`tools.bench.dut`) for one run; the
    summary judged from the plant's side (also written to ``out_dir/summary.json``)."""
    from tools.bench.dut import DutRun

    rate_hz = rate or scenario.firmware.rate_hz
    try:   # a DutError (command not found, a bad placeholder) is the user's input: exit 2, as it is
        run = DutRun(scenario, scenario.dut, out_dir, mode=mode, duration=duration, rate_hz=rate_hz,
                     transport=transport, channel=channel, can_interface=can_interface,
                     scenario_args=[*scenario_args, "--log", log_level])
    except LaunchError as exc:
        raise BenchError(str(exc)) from None
    print(f"bench: {run.transport.description}; mode {mode}; run {run.run_id}; dut {' '.join(run.argv)}", flush=True)
    with stop_signals_to(run):
        try:
            res = run.run()
        except LaunchError as exc:
            raise BenchError(str(exc)) from None
    lines = run.plant_lines
    dut_part = write_dut_log(out_dir / "dut.mcap", res.lines)
    merge, recovered, _ = merge_run(out_dir, [run.plant_part, dut_part])
    judge = PlantJudge(scenario, duration)
    timing, _, topics = post_run([out_dir / "run.mcap"], scenario, bitrate, None, judge, metrics=False)
    view = judge.verdict()
    stopped_by = run.stopped_by if run.stopped_by in {s.name for s in STOP_SIGNALS} else None
    plant = {"exit_status": run.plant.returncode if run.plant else None,
             "reason": _last_line(lines.stderr if lines else ""), **((lines.summary or {}) if lines else {})}
    summary: dict = {"run_id": run.run_id, "transport": run.transport.description, "mode": mode,
                     "out": str(out_dir / "run.mcap"), "parts": merge.get("parts", {}), "recovered": recovered,
                     "dut": res.summary(), "plant": plant, "metrics": view["metrics"], "plant_view": view,
                     "timing": timing, "interrupted": stopped_by is not None, "stopped_by_signal": stopped_by,
                     "faults": [r["message"] for r in topics.get("/plant/log", []) if r["level"] >= 4]}
    kinds: dict[str, int] = {}
    for r in topics.get("/plant/injection", []):
        kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    summary["injected"] = kinds
    summary["log"] = log_summary(log_level)
    summary["judged"] = res.error is None and "error" not in view["metrics"]
    summary["verdict_reasons"] = dut_failures(summary)
    summary["ok"] = summary["judged"] and not summary["verdict_reasons"] and not recovered and stopped_by is None
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def dut_failures(summary: dict) -> list[str]:
    """Why a judged DUT run failed (empty: it passed): a DUT that crashed or ignored SIGTERM, torque
    sent to a drive that was not enabled, a plant that failed."""
    d, view = summary["dut"], summary["plant_view"]
    out = []
    if not d["stopped_by_bench"] and d["exit_status"] not in (0, None):
        out.append(f"the DUT exited with status {d['exit_status']}")
    if d["killed"]:
        out.append("the DUT ignored SIGTERM (killed after dut.stop_grace_s)")
    if view["torque_outside_operation_enabled"]:
        out.append(f"nonzero torque sent to a drive not in OPERATION ENABLED at "
                   f"{view['torque_outside_operation_enabled']} SYNC(s)")
    if summary["plant"].get("exit_status") not in (0, None):
        out.append(f"the plant exited with status {summary['plant']['exit_status']}")
    return out


def write_dut_log(path: Path, lines: list[tuple[int, str, str]]) -> Path:
    """The DUT's output lines as ``/dut/log`` (``foxglove.Log``: stdout info, stderr warning) in an MCAP part."""
    from runlog.writer import RunLog

    log = RunLog(path, "dut")
    try:
        for t_ns, stream, line in lines:
            log.log(t_ns, "info" if stream == "stdout" else "warning", line, "/dut/log")
    finally:
        log.close()
    return path


def dut_exit_status(summary: dict) -> int:
    """``wmr-hil bench --dut``'s exit status: 128 + the signal's number if a signal stopped it, 2 if
    the run could not be judged (the DUT never enabled the drives, crashed before, …), 1 judged and
    failed, 0 passed."""
    sig = summary.get("stopped_by_signal")
    if sig:
        return 128 + signal.Signals[sig].value
    if not summary["judged"]:
        return 2
    return 0 if summary["ok"] else 1


def print_dut_summary(s: dict) -> None:
    d, m, v = s["dut"], s.get("metrics", {}), s["plant_view"]
    print(f"run: {s['out']}")
    print(f"dut: {' '.join(d['command'])}")
    print(f"dut: exit {d['exit_status']}  {d['ended']}" + ("  (stopped by the bench)" if d["stopped_by_bench"] else "")
          + (f"  operation enabled after {d['operation_enabled_s']:.2f} s" if d["operation_enabled_s"] is not None
             else ""))
    if d["error"]:
        print(f"not judged: {d['error']}")
        for line in d["stderr_tail"][-5:]:
            print(f"  dut stderr: {line}")
    if m:
        print(tracking_line(m, "tracking (plant truth vs reference)"))
    sp = v.get("sync_period_us")
    print(f"plant view: cycles {v['cycles']}  SYNC period p50/p99/max "
          f"{_fmt(sp)}/{_fmt(sp, 'p99')}/{_fmt(sp, 'max')} µs  cycles without RPDO {v['cycles_without_rpdo']}  "
          f"torque outside OPERATION ENABLED {v['torque_outside_operation_enabled']}")
    for kind, st in v["time_to_safe_state_ms"].items():
        print(f"safe state after {kind}: " + ("never" if st["ms"] is None else f"{st['ms']:.1f} ms"))
    for r in s["verdict_reasons"]:
        print(f"fail: {r}")
    if s["faults"]:
        print("faults: " + "; ".join(s["faults"][:5]))


def stall_budget_ns(scenario: Scenario, rate_hz: float) -> float:
    """The longest stall of the host the supervision is designed to ride through [ns]: the loss
    window ``firmware.tpdo_loss_ms`` less two periods (a stall delays a SYNC and its answer by a
    period each; docs/supervision.md), at least one period."""
    period = 1e9 / rate_hz
    return max(period, scenario.firmware.tpdo_loss_ms * 1e6 - 2 * period)


def host_condition(stalls: dict, period_ns: float, late_fault: dict | None = None,
                   late_tpdos: dict | None = None) -> dict:
    """The ``host`` object of a real-time summary: the host's stalls past the supervision's budget
    during the run, named; a real-time verdict taken while ``stalled`` says more of the host than
    of the controller (a campaign calls such a failure ``error: host``). ``late_fault``: the late
    streak a FAULT came from (``tools.analysis.late.fault_streak``); one that a host leg dominated
    (the processes' wake-ups and reads, the kernel's delivery: not the plant's work, where an
    injected delay falls) is the host's as well, however short each of its delays. ``late_tpdos``
    (``late_streaks.late_tpdos``): a TPDO late only by the host's share — its modelled time (the
    injected holds and the bus model's wire time) within the firmware's TPDO wait, so on time on
    the modelled bus — makes the run's timing the host's too: what the controller got is not what
    the scenario models, and a verdict on it would change with the host's load."""
    named = []
    host_late = (late_tpdos or {}).get("host_late", 0)
    if host_made(late_fault):
        streak = late_fault["streak"]
        named.append(f"drive {late_fault['drive']} answered late for {streak['cycles']} cycles, most of each delay in "
                     f"the {late_fault['leg']} (the host's scheduling, not the plant's work)")
    if stalls["firmware_wake"]:
        named.append(f"the firmware woke up to {stalls['firmware_wake_max_us'] / 1e3:.1f} ms late "
                     f"({stalls['firmware_wake']} cycle(s) past {stalls['budget_us'] / 1e3:.1f} ms)")
    if stalls["plant_latch"]:
        named.append(f"the plant answered a SYNC up to {stalls['plant_latch_max_us'] / 1e3:.1f} ms after it arrived "
                     f"({stalls['plant_latch']} SYNC(s) past {stalls['budget_us'] / 1e3:.1f} ms)")
    if host_late:
        named.append(f"{host_late} TPDO(s) late by the host's share alone (on time on the modelled bus: their "
                     f"injected delays within the {late_tpdos['budget_us'] / 1e3:.2f} ms TPDO wait)")
    return {"period_us": period_ns / 1e3, "stall_budget_us": stalls["budget_us"], "host_late_tpdos": host_late,
            "firmware_wake_stalls": stalls["firmware_wake"], "firmware_wake_max_us": stalls["firmware_wake_max_us"],
            "plant_latch_stalls": stalls["plant_latch"], "plant_latch_max_us": stalls["plant_latch_max_us"],
            "stalled": bool(named), "stall": "; ".join(named) or None}


def _last_line(text: str) -> str:
    return text.splitlines()[-1] if text else ""


def merge_run(out_dir: Path, parts: list[Path]) -> tuple[dict, dict, list[Part] | None]:
    """Merge the readable ``parts`` into ``out_dir/run.mcap``; returns (merge report, what was
    recovered, the parts read — None when they were closed properly and merged by copying their
    chunks, without reading a message: ``runlog.reader.copy_merge``)."""
    present = [p for p in parts if p is not None and p.exists()]
    if present and len(present) == len([p for p in parts if p is not None]):
        merge = copy_merge(present, out_dir / "run.mcap")
        if merge is not None:
            return merge, {}, None
    read, recovered = [], {}
    for p in parts:
        try:
            part = read_part(p)
        except RunFileError as exc:
            recovered[p.name] = str(exc)
            continue
        read.append(part)
        if not part.complete:
            recovered[p.name] = f"cut off ({part.error}); {len(part.messages)} messages recovered"
    return (merge_parts(read, out_dir / "run.mcap") if read else {}), recovered, read


def cpu_summary(summary: dict, launcher_from: dict[str, float]) -> dict[str, float | None]:
    """CPU time of the run by process [s, user + system]: the plant's and the firmware's as they
    reported it (None when one did not), the launcher's since ``launcher_from`` (its start-up,
    the wait and the summary's analysis), and their total."""
    def total(cpu: dict | None) -> float | None:
        return round(cpu["user"] + cpu["system"], 4) if isinstance(cpu, dict) else None

    now = cpu_seconds()
    out = {"plant": total(summary["plant"].get("cpu_s")), "firmware": total(summary["firmware"].get("cpu_s")),
           "launcher": round(now["user"] - launcher_from["user"] + now["system"] - launcher_from["system"], 4)}
    out["total"] = None if None in out.values() else round(sum(out.values()), 4)
    return out


def build_summary(res: PairResult, scenario: Scenario, mode: str, rate: float | None, bitrate: float,
                  out_dir: Path, duration: float | None = None) -> dict:
    """The bench's summary document of a pair's run: merges its parts into ``run.mcap`` first.
    ``plant_view`` is the plant-side judge's (:mod:`tools.judge.plant_view`) over ``duration`` [s]
    of trajectory; ``metrics`` the firmware's own account (its records joined with plant truth)."""
    merge, recovered, _ = merge_run(out_dir, [res.plant_part, res.firmware_part])
    stopped_by = res.stopped_by if res.stopped_by in {s.name for s in STOP_SIGNALS} else None
    summary: dict = {"run_id": res.run_id, "transport": res.transport, "mode": mode, "wall_time_s": res.wall_time_s,
                     "out": str(out_dir / "run.mcap"), "parts": merge.get("parts", {}), "recovered": recovered,
                     "firmware": {"exit_status": res.firmware_status, "reason": _last_line(res.firmware_stderr),
                                  **res.firmware},
                     "plant": {"exit_status": res.plant_status, "reason": _last_line(res.plant_stderr),
                               **res.plant},
                     "interrupted": stopped_by is not None, "stopped_by_signal": stopped_by,
                     "escalated": res.escalated, "plant_died": res.plant_died}
    fw_rate = rate or scenario.firmware.rate_hz
    # one streamed read of the merged run: timing, tracking metrics, the judge and the log/injection records
    judge = PlantJudge(scenario, duration)
    budget = stall_budget_ns(scenario, fw_rate) if mode == "realtime" else None
    tpdo_wait = scenario.firmware.tpdo_budget * 1e9 / fw_rate if mode == "realtime" else None
    timing, summary["metrics"], topics = post_run([out_dir / "run.mcap"], scenario, bitrate,
                                                  1.0 / fw_rate if mode == "lockstep" else None, judge,
                                                  stall_budget_ns=budget, tpdo_budget_ns=tpdo_wait)
    summary["plant_view"] = judge.verdict()
    traj = res.firmware.get("t", 0.0)
    cyc = timing.get("cycle_time_us")
    if cyc and traj and timing.get("cycles"):
        timing["real_time_factor"] = traj / (timing["cycles"] * cyc["mean"] * 1e-6)
    timing["bus_load_model"] = {"bitrate": bitrate, "cyclic_fraction": bus_load(cyclic_schedule(fw_rate), bitrate),
                                "cyclic_fraction_worst_stuffing": bus_load(cyclic_schedule(fw_rate), bitrate, True)}
    late = timing.get("late_streaks")
    late_fault = None
    if late is not None:   # a FAULT on a late streak: which leg it was
        late_fault = fault_streak(late, summary["firmware"].get("cause"), summary["firmware"].get("fault_cycle"))
        if late_fault is not None:
            late["fault"] = late_fault
    stalls = timing.pop("host_stalls", None)
    summary["host"] = (host_condition(stalls, 1e9 / fw_rate, late_fault, (late or {}).get("late_tpdos"))
                       if budget is not None else None)
    summary["timing"] = timing
    summary["faults"] = [r["message"] for r in topics.get("/plant/log", []) + topics.get("/firmware/log", [])
                         if r["level"] >= 4]
    kinds: dict[str, int] = {}
    for r in topics.get("/plant/injection", []):
        kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    summary["injected"] = kinds
    summary["ok"] = res.firmware_status == 0 and res.plant_status == 0 and not recovered and stopped_by is None
    return summary


def exit_status(summary: dict) -> int:
    """``wmr-hil bench``'s exit status: 128 + the signal's number if a signal stopped it, 0 if the
    run was fine, 1 otherwise (a fault, a process that failed, a part cut off)."""
    sig = summary.get("stopped_by_signal")
    if sig:
        return 128 + signal.Signals[sig].value
    return 0 if summary["ok"] and summary["firmware"].get("mode") != "FAULT" else 1


def tracking_line(m: dict, label: str, extra: str = "") -> str:
    """The tracking metrics in one line (or why there are none)."""
    if "error" in m:
        return f"{label}: {m['error']}"
    return (f"{label}: final |e| {m['final_error_norm']:.3g}  rms|e| 2nd half {m['rms_error_tail']:.3g}  "
            f"settle {m['settling_time_s']:.2f} s  max|τ| {m['max_abs_torque_nm']:.2f} N·m{extra}")


def _fmt(st: dict | None, key: str = "p50") -> str:
    return "-" if not st else f"{st[key]:.1f}"


def print_summary(s: dict) -> None:
    m, t = s.get("metrics", {}), s.get("timing", {})
    fw = s["firmware"]
    print(f"run: {s['out']}  ({s['wall_time_s']:.1f} s wall)")
    print(f"firmware: exit {fw['exit_status']}  {fw.get('reason', '')}")
    if s.get("stopped_by_signal"):
        print(f"stopped by {s['stopped_by_signal']}" + (" (second signal: stopped at once)" if s["escalated"] else ""))
    if s["recovered"]:
        print(f"parts recovered: {s['recovered']}")
    features = fw.get("drive_features") or {}
    off = [name for name, state in features.items() if state != "on"]
    if off:  # the drive's EDS lacks them: what this run did without (summary.json: why)
        print(f"drive: {Path(str(fw.get('eds', ''))).name}: off for this drive: {', '.join(off)}")
    if m:
        print(tracking_line(m, "tracking", f"  k {'/'.join(f'{k:.3g}' for k in m['final_gains'])}"
                            if "final_gains" in m else ""))
    w = t.get("wake_latency_us")
    # lockstep: the firmware never sleeps to a deadline, so a wake latency does not exist
    wake = ("wake latency: does not apply in lockstep  " if s.get("mode") == "lockstep" else
            f"wake latency p50/p99/max {_fmt(w)}/{_fmt(w, 'p99')}/{_fmt(w, 'max')} µs  ")
    print(f"timing: cycles {t.get('cycles', 0)}  cycle p50 {_fmt(t.get('cycle_time_us'))} µs  {wake}"
          f"misses {t.get('deadline_misses', 0)} ({100 * t.get('deadline_miss_ratio', 0):.3f} %)  "
          f"compute p99 {_fmt(t.get('compute_us'), 'p99')} µs")
    a = t.get("sample_to_actuation_us")
    rtf = t.get("real_time_factor")
    print(f"latency: sample→actuation p50/p99 {_fmt(a)}/{_fmt(a, 'p99')} µs  "
          f"TPDO response p50 {', '.join(f'{n}: {_fmt(v)}' for n, v in t.get('tpdo_response_us', {}).items())} µs"
          + (f"  real-time factor {rtf:.2f}" if rtf else ""))
    bl = t.get("bus_load", {})
    if bl.get("mean") is not None:
        print(f"bus load at {bl['bitrate'] / 1e3:g} kbit/s: mean {100 * bl['mean']:.1f} %  max {100 * bl['max']:.1f} % "
              f"(model: {100 * t['bus_load_model']['cyclic_fraction']:.1f} %)")
    late = t.get("late_streaks")
    if late:
        for rec in late["streaks"]:
            print(streak_line(rec))
        if late["count"] > late["listed"]:
            print(f"late streaks: {late['count']} in all ({late['late_cycles']} cycles), "
                  f"by leg {late['by_dominant_leg']}; the longest: {streak_line(late['longest'])}")
        if "fault" in late:
            f = late["fault"]
            wake = f["streak"].get("firmware_wake_max_us")
            print(f"fault cause: drive {f['drive']} answered late for {f['streak']['cycles']} cycles: "
                  + (f"the {f['leg']}" if "leg" in f else "no leg attributable (not in the log)")
                  + (f"; the firmware woke up to {wake / 1e3:.1f} ms late then" if wake and wake > 1e3 else ""))
    if s["faults"]:
        print("faults: " + "; ".join(s["faults"][:5]))
    if s["injected"]:
        print(f"injected: {s['injected']}")
    if s.get("host") and s["host"]["stalled"]:
        print(f"host: the run's timing was the host's: {s['host']['stall']}")
    cpu = s.get("cpu_s")
    if cpu and cpu.get("total") is not None:
        print(f"cpu: {cpu['total']:.2f} s (plant {cpu['plant']:.2f}, firmware {cpu['firmware']:.2f}, "
              f"launcher {cpu['launcher']:.2f})")
