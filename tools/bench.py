"""``wmr-hil bench``: plant and firmware as two OS processes on one bus, one merged MCAP, a summary.

The transport is chosen once here (``auto``: vcan0 if the kernel has it, else host-local UDP
multicast on a group derived from the run id) and passed to both processes explicitly, so they
cannot disagree; the choice is printed. Ctrl-C stops the firmware cleanly (drives disabled), then
the plant. Parts of a process that died are kept next to ``run.mcap`` and the summary says so.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

from bus.bus_time import bus_load, cyclic_schedule
from bus.transport import channel_for_run, socketcan_problem
from tools.analysis import run_timing_of_file
from tools.launch import LaunchError, start_firmware, start_plant
from tools.metrics import compute_metrics
from tools.run_result import result_from_topics
from tools.runfile import RunFileError, merge_parts, read_part, read_topics
from tools.scenario import Scenario


class BenchError(RuntimeError):
    pass


def choose_transport(kind: str, channel: str | None, can_interface: str, run_id: str) -> tuple[list[str], str]:
    """CLI arguments for both processes and a description of the choice."""
    if kind == "socketcan" or (kind == "auto" and socketcan_problem(channel or can_interface) is None):
        ch = channel or can_interface
        return ["--transport", "socketcan", "--channel", ch], f"socketcan on {ch}"
    if kind in ("auto", "udp_multicast"):
        why = "" if kind != "auto" else f" (auto: {socketcan_problem(channel or can_interface)})"
        group, port = channel_for_run(run_id)
        return (["--transport", "udp_multicast", "--channel", group, "--port", str(port)],
                f"udp_multicast on {group}:{port}, hop limit 0{why}")
    raise BenchError(f"transport {kind!r} cannot connect two processes (use auto, socketcan or udp_multicast)")


def _progress_reader(stream, state: dict, show: bool, duration: float, t_start: float) -> None:
    for line in stream:
        line = line.strip()
        if line.startswith("progress "):
            _, t, mode = line.split(" ", 2)
            state["t"], state["mode"] = float(t), mode
            if show:
                frac = min(1.0, float(t) / duration) if duration else 1.0
                bar = "#" * int(frac * 30)
                wall = time.monotonic() - t_start
                sys.stderr.write(f"\r[{bar:<30}] sim {float(t):6.2f}/{duration:g} s  wall {wall:6.1f} s  {mode:<8}")
                sys.stderr.flush()
        elif line.startswith("summary "):
            state["summary"] = json.loads(line[len("summary "):])
        else:
            state.setdefault("lines", []).append(line)


def run(scenario: Scenario, scenario_args: list[str], mode: str, transport: str, channel: str | None,
        can_interface: str, rate: float | None, duration: float, out_dir: Path, bitrate: float,
        show_progress: bool = True) -> dict:
    """Run the bench; returns the summary document (also written to ``out_dir/summary.json``)."""
    run_id = f"bench-{uuid.uuid4()}"
    out_dir.mkdir(parents=True, exist_ok=True)
    tr_args, tr_desc = choose_transport(transport, channel, can_interface, run_id)
    print(f"bench: {tr_desc}; mode {mode}; run {run_id}", flush=True)
    plant_part, fw_part = out_dir / "plant.mcap", out_dir / "firmware.mcap"
    common = [*scenario_args, "--mode", mode, *tr_args]
    try:
        plant = start_plant([*common, "--out", str(plant_part)])
    except LaunchError as exc:
        raise BenchError(str(exc)) from None
    plant_out: dict = {}
    threading.Thread(target=_progress_reader, args=(plant.stdout, plant_out, False, duration, 0), daemon=True).start()
    rate_args = ["--rate", str(rate)] if rate else []
    t_start = time.monotonic()
    fw = start_firmware([*common, *rate_args, "--duration", str(duration), "--progress", "--out", str(fw_part)])
    fw_state: dict = {}
    reader = threading.Thread(target=_progress_reader, args=(fw.stdout, fw_state, show_progress, duration, t_start),
                              daemon=True)
    reader.start()
    interrupted = False
    try:
        while fw.poll() is None:
            try:
                fw.wait(0.2)
            except subprocess.TimeoutExpired:
                if plant.poll() is not None:  # the plant died: stop the firmware
                    fw.send_signal(signal.SIGTERM)
    except KeyboardInterrupt:
        interrupted = True
        fw.send_signal(signal.SIGTERM)
        fw.wait(30)
    wall = time.monotonic() - t_start
    reader.join(5)
    fw_err = fw.stderr.read().strip()
    plant.send_signal(signal.SIGTERM)
    try:
        plant.wait(30)
    except subprocess.TimeoutExpired:
        plant.kill()
        plant.wait()
    plant_err = plant.stderr.read().strip()
    if show_progress:
        sys.stderr.write("\n")
    parts, recovered = [], {}
    for p in (plant_part, fw_part):
        try:
            part = read_part(p)
        except RunFileError as exc:
            recovered[p.name] = str(exc)
            continue
        parts.append(part)
        if not part.complete:
            recovered[p.name] = f"cut off ({part.error}); {len(part.messages)} messages recovered"
    merge = merge_parts(parts, out_dir / "run.mcap") if parts else {}
    wanted = {"/can/frames", "/firmware/cycle", "/plant/truth", "/controller/state", "/reference", "/plant/log",
              "/firmware/log", "/plant/injection"}
    topics, _ = read_topics(out_dir / "run.mcap", wanted) if parts else ({}, None)
    summary: dict = {"run_id": run_id, "transport": tr_desc, "mode": mode, "wall_time_s": wall,
                     "out": str(out_dir / "run.mcap"), "parts": merge.get("parts", {}), "recovered": recovered,
                     "firmware": {"exit_status": fw.returncode, "reason": fw_err.splitlines()[-1] if fw_err else "",
                                  **fw_state.get("summary", {})},
                     "plant": {"exit_status": plant.returncode,
                               "reason": plant_err.splitlines()[-1] if plant_err else "",
                               **plant_out.get("summary", {})},
                     "interrupted": interrupted}
    try:
        res = result_from_topics(topics, scenario)
        summary["metrics"] = compute_metrics(res)
    except ValueError as exc:
        summary["metrics"] = {"error": str(exc)}
    fw_rate = rate or scenario.firmware.rate_hz
    timing = run_timing_of_file(out_dir / "run.mcap", bitrate, 1.0 / fw_rate if mode == "lockstep" else None)
    traj = fw_state.get("summary", {}).get("t", 0.0)
    cyc = timing.get("cycle_time_us")
    if cyc and traj and timing.get("cycles"):
        timing["real_time_factor"] = traj / (timing["cycles"] * cyc["mean"] * 1e-6)
    timing["bus_load_model"] = {"bitrate": bitrate, "cyclic_fraction": bus_load(cyclic_schedule(fw_rate), bitrate),
                                "cyclic_fraction_worst_stuffing": bus_load(cyclic_schedule(fw_rate), bitrate, True)}
    summary["timing"] = timing
    summary["faults"] = [r["message"] for r in topics.get("/plant/log", []) + topics.get("/firmware/log", [])
                         if r["level"] >= 4]
    kinds: dict[str, int] = {}
    for r in topics.get("/plant/injection", []):
        kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
    summary["injected"] = kinds
    summary["ok"] = fw.returncode == 0 and plant.returncode == 0 and not recovered
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def _fmt(st: dict | None, key: str = "p50") -> str:
    return "-" if not st else f"{st[key]:.1f}"


def print_summary(s: dict) -> None:
    m, t = s.get("metrics", {}), s.get("timing", {})
    fw = s["firmware"]
    print(f"run: {s['out']}  ({s['wall_time_s']:.1f} s wall)")
    print(f"firmware: exit {fw['exit_status']}  {fw.get('reason', '')}")
    if s["recovered"]:
        print(f"parts recovered: {s['recovered']}")
    if "error" in m:
        print(f"tracking: {m['error']}")
    elif m:
        print(f"tracking: final |e| {m['final_error_norm']:.3g}  rms|e| 2nd half {m['rms_error_tail']:.3g}  "
              f"settle {m['settling_time_s']:.2f} s  max|τ| {m['max_abs_torque_nm']:.2f} N·m  "
              f"k {'/'.join(f'{k:.3g}' for k in m['final_gains'])}")
    w = t.get("wake_latency_us")
    print(f"timing: cycles {t.get('cycles', 0)}  cycle p50 {_fmt(t.get('cycle_time_us'))} µs  "
          f"wake latency p50/p99/max {_fmt(w)}/{_fmt(w, 'p99')}/{_fmt(w, 'max')} µs  "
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
    if s["faults"]:
        print("faults: " + "; ".join(s["faults"][:5]))
    if s["injected"]:
        print(f"injected: {s['injected']}")
