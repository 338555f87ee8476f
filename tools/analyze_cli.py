"""``wmr-hil analyze`` / ``plot`` / ``export``: the timing story of a run or of any CiA 402 CAN log."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

from tools.analysis import run_timing, wire_timing
from tools.export import export_frames, frames_from_log
from tools.runfile import RunFileError, read_topics

LOG_SUFFIXES = (".log", ".asc", ".blf")


def _run_meta(part) -> dict[str, str]:
    meta: dict[str, str] = {}
    for md in part.metadata:
        meta.update({f"{md.name}.{k}": v for k, v in md.metadata.items()})
    return meta


def cyclictest_baseline(period_us: int, loops: int) -> dict:
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"error": "cyclictest not installed (Debian: apt-get install rt-tests)"}
    out = subprocess.run([exe, "-q", "-t1", "-p80", f"-i{period_us}", f"-l{loops}", "-h10000"],
                         capture_output=True, text=True, timeout=loops * period_us * 3e-6 + 60).stdout
    values: list[float] = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].isdigit() and parts[1].isdigit():
            values += [float(int(parts[0]))] * int(parts[1])
    from tools.analysis import stats

    return {"period_us": period_us, "loops": loops, "latency_us": stats(values)}


def analyze(path: str, bitrate: float, plots: str | None, baseline: str | None) -> dict:
    p = Path(path)
    if p.suffix.lower() in LOG_SUFFIXES:
        frames, bad = frames_from_log(p)
        if not frames:
            raise ValueError(f"{p}: no CAN frames in this log ({bad} unreadable lines)")
        doc = {"source": str(p), "kind": "can log", "timing": wire_timing(frames, bitrate), "unreadable_lines": bad}
    else:
        topics, part = read_topics(p)
        meta = _run_meta(part)
        lockstep = meta.get("firmware.mode") == "lockstep"
        rate = float(meta.get("firmware.rate_hz", 0) or 0)
        period = 1.0 / rate if lockstep and rate else None
        doc = {"source": str(p), "kind": "run", "complete": part.complete, "read_error": part.error,
               "topics": {t: len(v) for t, v in topics.items()},
               "timing": run_timing(topics, bitrate, period)}
        expected = ("/can/frames", "/firmware/cycle", "/plant/truth", "/controller/state")
        missing = [t for t in expected if t not in topics]
        if missing:
            doc["missing_topics"] = missing
        try:
            from tools.metrics import compute_metrics
            from tools.run_result import result_from_topics

            res = result_from_topics(topics)
            doc["metrics"] = compute_metrics(res)
            if plots:
                from tools.plots import plot_run

                doc["plots"] = [str(x) for x in plot_run(res, plots, p.stem)]
        except ValueError as exc:
            doc["metrics"] = {"error": str(exc)}
        if plots:
            doc.setdefault("plots", []).extend(str(x) for x in plot_timing(topics, doc["timing"], plots))
    if baseline == "cyclictest":
        sp = doc["timing"].get("sync_period_us") or {}
        period_us = round(sp.get("p50", 1000)) if sp else 1000
        loops = min(60_000_000 // period_us, max(1000, doc["timing"].get("cycles", sp.get("n", 1000) if sp else 1000)))
        doc["baseline"] = {"cyclictest": cyclictest_baseline(period_us, loops)}
    return doc


def plot_timing(topics: dict, timing: dict, out_dir: str) -> list[Path]:
    """Histograms of wake latency and compute time, latency over time."""
    from tools.plots import _pyplot, _save

    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    cycles = topics.get("/firmware/cycle", [])
    if cycles:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        axes[0].hist([c["wake_latency_ns"] / 1000 for c in cycles], bins=100, log=True)
        axes[0].set(xlabel="wake latency [µs]", ylabel="cycles", title="wake latency")
        axes[1].hist([c["compute_ns"] / 1000 for c in cycles], bins=100, log=True, color="C1")
        axes[1].set(xlabel="compute time [µs]", title="compute per cycle")
        paths.append(_save(fig, out / "timing_histograms.png"))
        fig, ax = plt.subplots(figsize=(10, 4))
        t0 = cycles[0]["deadline_ns"]
        ax.plot([(c["deadline_ns"] - t0) * 1e-9 for c in cycles], [c["wake_latency_ns"] / 1000 for c in cycles],
                ",", label="wake latency")
        ax.plot([(c["deadline_ns"] - t0) * 1e-9 for c in cycles],
                [(c["rpdo_sent_ns"] - c["wake_ns"]) / 1000 for c in cycles], ",", label="wake → RPDO")
        ax.set(xlabel="t [s]", ylabel="[µs]", title="latency over time", yscale="log")
        ax.legend(markerscale=20)
        paths.append(_save(fig, out / "latency_over_time.png"))
    return paths


def cmd_analyze(args) -> int:
    try:
        doc = analyze(args.run, args.bitrate, args.plots, args.baseline)
    except (RunFileError, ValueError, OSError) as exc:
        print(f"wmr-hil analyze: {exc}", file=sys.stderr)
        return 2
    t = doc["timing"]
    print(f"{doc['source']}: {doc['kind']}, {t['frames']} frames"
          + ("" if doc.get("complete", True) else f" (cut off: {doc.get('read_error')})"))
    for key in ("sync_period_us", "sync_jitter_us", "wake_latency_us", "compute_us", "cycle_time_us",
                "sample_to_actuation_us", "tpdo_to_rpdo_us"):
        st = t.get(key)
        if st:
            print(f"  {key:24s} mean {st['mean']:9.1f}  p50 {st['p50']:9.1f}  p99 {st['p99']:9.1f}  "
                  f"min {st['min']:9.1f}  max {st['max']:9.1f}")
    for node, st in t.get("tpdo_response_us", {}).items():
        if st:
            print(f"  TPDO response node {node:3s}    p50 {st['p50']:9.1f}  p99 {st['p99']:9.1f}")
    if "deadline_miss_ratio" in t:
        print(f"  deadline misses: {t['deadline_misses']} of {t['cycles']} ({100 * t['deadline_miss_ratio']:.3f} %), "
              f"{t['deadline_miss_clusters']} clusters")
    bl = t["bus_load"]
    if bl["mean"] is not None:
        print(f"  bus load at {bl['bitrate'] / 1e3:g} kbit/s: mean {100 * bl['mean']:.1f} %, "
              f"max {100 * bl['max']:.1f} %")
    if t["unknown_ids"] or t["error_frames"]:
        print(f"  unknown ids: {t['unknown_ids']}  error frames: {t['error_frames']}")
    if doc.get("missing_topics"):
        print(f"  missing: {', '.join(doc['missing_topics'])}")
    if "baseline" in doc:
        print(f"  baseline: {doc['baseline']}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return 0


def cmd_plot(args) -> int:
    from tools.plots import plot_run
    from tools.run_result import result_from_topics

    try:
        topics, _ = read_topics(args.run)
        paths = plot_run(result_from_topics(topics), args.out, Path(args.run).stem)
    except (RunFileError, ValueError, OSError) as exc:
        print(f"wmr-hil plot: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


def cmd_export(args) -> int:
    from tools.export import FORMATS

    out = args.output or str(Path(args.run).with_suffix(FORMATS[args.format]))
    try:
        n = export_frames(args.run, out, args.format, args.source)
    except (RunFileError, ValueError, OSError) as exc:
        print(f"wmr-hil export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {n} frames to {out}")
    return 0
