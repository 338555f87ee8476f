"""``wmr-hil analyze`` / ``plot`` / ``export``: the timing story of a run or of any CiA 402 CAN log."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import tools.analysis.numpy_one_thread  # noqa: F401  (first: numpy with one OpenBLAS thread, see there)
from tools.analysis.formats import BY_SUFFIX, CanLogReader, LogReadError, log_suffix, reader_for
from tools.analysis.histogram import ERROR_US
from tools.analysis.timeline import worst_windows
from tools.analysis.wire import WireAnalysis

# runlog.reader (the mcap package) is imported where a run is read: a CAN log needs neither it nor
# pyarrow's Parquet writer. Its RunFileError is a ValueError, caught as one below.

LOG_SUFFIXES = tuple(BY_SUFFIX)   # .log, .asc, .blf, .trc (also .gz / .zst after them): a CAN log (else a run)


def cyclictest_baseline(period_us: int, loops: int) -> dict:
    import shutil
    import subprocess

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
    from tools.analysis.timing import stats

    return {"period_us": period_us, "loops": loops, "latency_us": stats(values)}


def _log_timing(p: Path, bitrate: float, channel: str | None, window_s: float, t_from: float | None,
                t_to: float | None) -> tuple[dict, dict[str, list[dict]], dict | None]:
    """The ``timing`` object of a CAN log (per interface), its timeline rows by interface and the
    start time the file records (``log_start``: ISO-8601 and where it was read, or None)."""
    reader = CanLogReader(p)
    wa = WireAnalysis(window_s, t_from, t_to)
    for batch in reader:
        wa.add(batch)
    accs = wa.finish()
    names = reader.interfaces
    reports = {names[i]: acc.report(bitrate) for i, acc in sorted(accs.items())}
    rows = {names[i]: acc.timeline_rows(bitrate) for i, acc in sorted(accs.items())}
    if not reports:
        raise ValueError(f"{p}: no CAN frames in this log ({reader.unreadable_lines} unreadable lines)"
                         if t_from is None and t_to is None else f"{p}: no CAN frames between --from and --to")
    unreadable = {"count": reader.unreadable_lines, "first_line": reader.first_unreadable_line}
    if channel is not None:
        if channel not in reports:
            raise ValueError(f"{p}: no interface {channel!r} in this log (it has {', '.join(reports)})")
        reports, rows = {channel: reports[channel]}, {channel: rows[channel]}
    timing: dict = {}
    if len(reports) == 1:
        timing.update(next(iter(reports.values())))
    else:
        timing["frames"] = sum(r["frames"] for r in reports.values())
        timing["frame_kinds"] = {k: sum(r["frame_kinds"][k] for r in reports.values())
                                 for k in next(iter(reports.values()))["frame_kinds"]}
    timing["interfaces"] = reports
    timing["unreadable_lines"] = unreadable
    timing["lines"] = reader.lines
    timing["percentile_error"] = ERROR_US
    return timing, rows, reader.log_start


def analyze(path: str, bitrate: float, plots: str | None, baseline: str | None, channel: str | None = None,
            t_from: float | None = None, t_to: float | None = None, window_s: float = 1.0) -> dict:
    p = Path(path)
    if log_suffix(p) in LOG_SUFFIXES:
        try:
            timing, rows, log_start = _log_timing(p, bitrate, channel, window_s, t_from, t_to)
        except LogReadError as exc:
            raise ValueError(str(exc)) from None
        # log_start: the file's own start time ({"time": ISO-8601, "source": …}; None: the format records none)
        doc = {"source": str(p), "kind": "can log", "format": reader_for(p).format, "log_start": log_start,
               "timing": timing}
    else:
        from tools.analysis.run import METRICS_TOPICS, read_run

        run = read_run(p, bitrate, window_s=window_s, t_from_s=t_from, t_to_s=t_to, metrics=True,
                       period_from_metadata=True)
        rt = run.timing
        timing = rt.report()
        names = list(rt.interfaces())
        if channel is not None and channel not in names:
            raise ValueError(f"{p}: no interface {channel!r} in this run (it has {', '.join(names) or 'none'})")
        timing["interfaces"] = {n: acc.report(bitrate) for n, acc in rt.interfaces().items()}
        rows = {names[0]: rt.timeline_rows()} if names else {}
        doc = {"source": str(p), "kind": "run", "complete": run.complete, "read_error": run.error,
               "topics": run.counts, "timing": timing}
        expected = ("/can/frames", "/firmware/cycle", "/plant/truth", "/controller/state")
        missing = [t for t in expected if t not in run.counts]
        if missing:
            doc["missing_topics"] = missing
        doc["metrics"] = run.metrics   # over the whole run, streamed
        if plots and "error" not in run.metrics:   # the time-series figures need the series: read whole
            from runlog.reader import read_topics
            from tools.analysis.series import result_from_topics
            from tools.tracking.plots import plot_run

            topics, _ = read_topics(p, set(METRICS_TOPICS))
            doc["plots"] = [str(x) for x in plot_run(result_from_topics(topics), plots, p.stem)]
        if plots:
            doc.setdefault("plots", []).extend(str(x) for x in plot_timing(rt, plots))
    doc["timeline"] = {"window_s": window_s, "windows": sum(len(r) for r in rows.values()),
                       "worst": worst_windows(rows)}
    if t_from is not None or t_to is not None:
        doc["timeline"]["from_s"], doc["timeline"]["to_s"] = t_from, t_to
    if plots and rows:
        from tools.analysis.timeline import write_timeline

        doc.setdefault("plots", []).extend(str(x) for x in write_timeline(rows, plots, window_s))
    if baseline == "cyclictest":
        sp = doc["timing"].get("sync_period_us") or {}
        period_us = round(sp.get("p50", 1000)) if sp else 1000
        loops = min(60_000_000 // period_us, max(1000, doc["timing"].get("cycles", sp.get("n", 1000) if sp else 1000)))
        doc["baseline"] = {"cyclictest": cyclictest_baseline(period_us, loops)}
    return doc


def plot_timing(rt, out_dir: str) -> list[Path]:
    """Histograms of wake latency and compute time (from the streaming histograms' bins)."""
    from tools.tracking.plots import pyplot, save_figure

    if not rt.cycles:
        return []
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, h, label, color in ((axes[0], rt.wake, "wake latency", "C0"), (axes[1], rt.compute, "compute per cycle",
                                                                          "C1")):
        hist = h.histogram(100)
        edges = hist["edges"]
        ax.stairs(hist["counts"], edges, fill=True, color=color)
        ax.set(xlabel=f"{label} [µs]", ylabel="cycles", title=label, yscale="log")
    return [save_figure(fig, out / "timing_histograms.png")]


STAT_KEYS = ("sync_period_us", "sync_jitter_us", "wake_latency_us", "compute_us", "cycle_time_us",
             "sample_to_actuation_us", "tpdo_to_rpdo_us")


def _print_wire(t: dict, indent: str = "  ") -> None:
    for key in STAT_KEYS:
        st = t.get(key)
        if st:
            print(f"{indent}{key:24s} mean {st['mean']:9.1f}  p50 {st['p50']:9.1f}  p99 {st['p99']:9.1f}  "
                  f"min {st['min']:9.1f}  max {st['max']:9.1f}")
    for node, st in t.get("tpdo_response_us", {}).items():
        if st:
            print(f"{indent}TPDO response node {node:3s}    p50 {st['p50']:9.1f}  p99 {st['p99']:9.1f}")
    if t.get("late_tpdos") or t.get("missing_tpdos"):
        late = "n/a (lockstep)" if t["late_tpdos"] is None else t["late_tpdos"]
        print(f"{indent}late TPDOs {late}  missing TPDOs {t['missing_tpdos']}")
    bl = t.get("bus_load", {})
    if bl.get("mean") is not None:
        print(f"{indent}bus load at {bl['bitrate'] / 1e3:g} kbit/s: mean {100 * bl['mean']:.1f} %, "
              f"max {100 * bl['max']:.1f} %")
    k = t.get("frame_kinds")
    if k and (k["fd"] or k["remote"] or k["error"] or k["extended"]):
        print(f"{indent}frames: {k['data']} data, {k['fd']} FD, {k['remote']} remote, {k['error']} error, "
              f"{k['extended']} extended-id")
    if t.get("unknown_ids"):
        print(f"{indent}unknown ids: {t['unknown_ids']}")
    ev = t.get("events", {})
    if any(ev.values()):
        print(f"{indent}events: {ev['emcy']} EMCY, {ev['nmt']} NMT commands, {ev['bootup']} boot-ups")


def cmd_analyze(args) -> int:
    if getattr(args, "compare", None):
        return cmd_compare(args)
    if not args.run:
        print("wmr-hil analyze: give RUN.mcap or a CAN log, or --compare A B", file=sys.stderr)
        return 2
    try:
        doc = analyze(args.run, args.bitrate, args.plots, args.baseline, getattr(args, "channel", None),
                      getattr(args, "t_from", None), getattr(args, "t_to", None), getattr(args, "window", 1.0))
    except (ValueError, OSError) as exc:
        print(f"wmr-hil analyze: {exc}", file=sys.stderr)
        return 2
    t = doc["timing"]
    print(f"{doc['source']}: {doc['kind']}, {t['frames']} frames"
          + ("" if doc.get("complete", True) else f" (cut off: {doc.get('read_error')})"))
    if doc.get("log_start"):
        print(f"  log start: {doc['log_start']['time']} ({doc['log_start']['source']})")
    bad = t.get("unreadable_lines")
    if bad and bad["count"]:
        print(f"  unreadable lines: {bad['count']} (first: line {bad['first_line']})")
    interfaces = t.get("interfaces", {})
    if len(interfaces) > 1:
        for name, rep in interfaces.items():
            print(f" interface {name}: {rep['frames']} frames")
            _print_wire(rep, "    ")
    else:
        _print_wire(t)
    if "deadline_miss_ratio" in t:
        print(f"  deadline misses: {t['deadline_misses']} of {t['cycles']} ({100 * t['deadline_miss_ratio']:.3f} %), "
              f"{t['deadline_miss_clusters']} clusters")
    if t.get("gaps"):
        g = t["gaps"]
        print(f"  predicted gaps: {g['count']}, length p50 {g['length_p50_us']:.1f} µs, "
              f"max {g['length_max_us']:.1f} µs, "
              f"{g['cycles_predicted']} cycles predicted")
    ls = t.get("late_streaks")
    if ls and ls["count"]:
        from tools.analysis.late import streak_line

        print(f"  late streaks: {ls['count']} ({ls['late_cycles']} cycles), by leg {ls['by_dominant_leg']}")
        for rec in ls["streaks"]:
            print(f"    {streak_line(rec)}")
    worst = doc["timeline"]["worst"]
    if worst and worst[0].get("sync_jitter_p99_us"):
        w = worst[0]
        late = "" if w.get("late_tpdos") is None else f"{w['late_tpdos']} late / "   # None: lockstep
        print(f"  worst {doc['timeline']['window_s']:g} s window: t = {w['t_s']:.0f} s ({w['interface']}), "
              f"SYNC jitter p99 {w['sync_jitter_p99_us']:.1f} µs, period max {w['sync_period_max_us']:.1f} µs, "
              f"{late}{w['missing_tpdos']} missing TPDOs")
    if doc.get("missing_topics"):
        print(f"  missing: {', '.join(doc['missing_topics'])}")
    if "error" in doc.get("metrics", {}):
        print(f"  metrics: {doc['metrics']['error']}")
    if "baseline" in doc:
        print(f"  baseline: {doc['baseline']}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return 0


COMPARED = (("frames", None), ("sync_period_us", "mean"), ("sync_period_us", "p50"), ("sync_period_us", "p99"),
            ("sync_period_us", "max"), ("sync_jitter_us", "p50"), ("sync_jitter_us", "p99"),
            ("sync_jitter_us", "max"), ("late_tpdos", None), ("missing_tpdos", None), ("bus_load", "mean"),
            ("bus_load", "max"), ("error_frames", None), ("wake_latency_us", "p50"), ("wake_latency_us", "p99"),
            ("wake_latency_us", "max"), ("compute_us", "p99"), ("cycle_time_us", "p99"),
            ("deadline_misses", None), ("sample_to_actuation_us", "p99"), ("tpdo_to_rpdo_us", "p99"))


def compare_rows(a: dict, b: dict) -> list[dict]:
    """The timing figures of two reports side by side: name, A, B, B − A (None where either lacks it)."""
    def get(t: dict, key: str, sub: str | None):
        v = t.get(key)
        if sub is not None:
            v = v.get(sub) if isinstance(v, dict) else None
        return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    nodes = sorted(set(a.get("tpdo_response_us", {})) | set(b.get("tpdo_response_us", {})), key=str)
    rows = []
    for key, sub in COMPARED:
        va, vb = get(a, key, sub), get(b, key, sub)
        if va is None and vb is None:
            continue
        rows.append({"figure": key if sub is None else f"{key}.{sub}", "a": va, "b": vb,
                     "diff": None if va is None or vb is None else vb - va})
    for n in nodes:
        for sub in ("p50", "p99"):
            va = (a.get("tpdo_response_us", {}).get(n) or {}).get(sub)
            vb = (b.get("tpdo_response_us", {}).get(n) or {}).get(sub)
            rows.append({"figure": f"tpdo_response_us[{n}].{sub}", "a": va, "b": vb,
                         "diff": None if va is None or vb is None else vb - va})
    return rows


def cmd_compare(args) -> int:
    a_path, b_path = args.compare
    docs = []
    try:
        for path in (a_path, b_path):
            docs.append(analyze(path, args.bitrate, None, None, getattr(args, "channel", None),
                                getattr(args, "t_from", None), getattr(args, "t_to", None),
                                getattr(args, "window", 1.0)))
    except (ValueError, OSError) as exc:
        print(f"wmr-hil analyze: {exc}", file=sys.stderr)
        return 2
    ta, tb = docs[0]["timing"], docs[1]["timing"]
    if "sync_period_us" not in ta or "sync_period_us" not in tb:
        print("wmr-hil analyze: --compare needs one interface per log: give --channel NAME", file=sys.stderr)
        return 2
    rows = compare_rows(ta, tb)

    def fmt(v):
        return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    print(f"A: {a_path}\nB: {b_path}")
    print(f"  {'figure':30s} {'A':>12s} {'B':>12s} {'B - A':>12s}")
    for r in rows:
        print(f"  {r['figure']:30s} {fmt(r['a']):>12s} {fmt(r['b']):>12s} {fmt(r['diff']):>12s}")
    if args.json:
        Path(args.json).write_text(json.dumps({"a": a_path, "b": b_path, "rows": rows}, indent=2), encoding="utf-8")
    return 0


def cmd_plot(args) -> int:
    from runlog.reader import read_topics
    from tools.analysis.series import result_from_topics
    from tools.tracking.plots import plot_run

    try:
        topics, _ = read_topics(args.run)
        paths = plot_run(result_from_topics(topics), args.out, Path(args.run).stem)
    except (ValueError, OSError) as exc:
        print(f"wmr-hil plot: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


def cmd_export(args) -> int:
    from tools.analysis.export import FORMATS, export_frames

    out = args.output or str(Path(args.run).with_suffix(FORMATS[args.format]))
    try:
        n = export_frames(args.run, out, args.format, args.source)
    except (ValueError, OSError) as exc:
        print(f"wmr-hil export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {n} frames to {out}")
    return 0
