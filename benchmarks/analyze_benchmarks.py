"""``wmr-hil analyze`` at scale (issue 13): wall time and peak memory of the analysis next to
python-can's reader and the ``mcap`` package's reader iterating the same files, in the same run,
in A B B A order (each measurement its own process, so its peak RSS is its own).

Files (generated under /tmp/wmr_analyze_bench, reused when present, never committed):
- candump logs of a 500 Hz two-drive bus (5 frames a cycle): 1.5 M lines (10 min) and 6 M lines
  (40 min); ASC, BLF and PEAK TRC (2.1) of 1 M frames (``--frames N`` for other sizes; python-can's
  writers are slow), all through python-can's writers but the candump log;
- compressed copies (``--only gz`` / ``--only zst``): the candump, ASC, BLF and TRC logs of the first
  ``--frames`` size gzip- and zstd-compressed (``bus_300k.asc.gz``); python-can reads the ``.gz``
  (its LogReader decompresses by that suffix), and the plain file for ``.zst`` (it reads no zstd);
- MCAP runs of 60 s and 300 s at 1 kHz written with the project's run logger: every topic of a
  bench run at its rate (``/can/frames`` from both processes, cycle, truth, state, reference at
  1 kHz, poses and tf at 100 Hz, 14.3 messages a millisecond as a real run has), each message a
  copy of the first of its topic in ``--template RUN.mcap`` (a real bench run) with its times moved.

    python benchmarks/analyze_benchmarks.py --template out/paper/run.mcap [--rounds 2] [--only candump]
    python benchmarks/analyze_benchmarks.py --only mcap --runs out/r60 out/r300   # real bench runs, no synthetic
    python benchmarks/analyze_benchmarks.py --only candump --only asc --only blf --only trc --only gz --only zst \
        --lines 300000 --frames 300000 --rounds 2    # issue 29's 300 k-frame measurement

Real runs: ``wmr-hil bench --mode lockstep --rate 1000 --duration 60 --out out/r60`` (and 300): their
run.mcap against the mcap reader (ABBA), and ``tools.analysis.run.post_run`` on the merged file and on
the two part files. For a CAN log ``parse`` (the log reader alone, no analysis) is measured in the same
rounds (``median_parse_cpu_ratio``), and ``cli``: the whole ``wmr-hil analyze LOG --json F`` as a user runs
it (tools.cli's parser, the report printed and written; ``median_cli_cpu_ratio``). Besides wall time each measurement
gives its process's CPU time (``cpu_s``; ``median_cpu_ratio``): on a machine shared with other work, the fairer of
the two ratios. Every measurement is a fresh process timed from its start, imports included; python-can's is
``import can`` and ``can.LogReader`` iterating every message (nothing of ours in that process). The project's modules
are byte-compiled first, as an installed command's are.

Issue 29's figures (``--only speed``, ``report["speed"]``): the wall time of the whole ``wmr-hil analyze
LOG --json F`` process (the console script's body, ``tools.cli.main``: interpreter start, imports,
reading, the report printed and written, the interpreter's end) over that of python-can's reference
``can.LogReader`` alone iterating the same file, each timed from its spawn to its exit by this process,
with the child's max RSS (``wait4``), in A B B A order; candump, ASC, BLF and TRC logs of 300 k and
1.5 M frames (``--speed-frames``) written by python-can's own writers (``CanutilsLogWriter``, ``ASCWriter``,
``BLFWriter``, ``TRCWriter``). Per file: every round's ratio, their min and median, the goal (≤ 0.2;
ASC and BLF of 1.5 M frames ≤ 0.1; max RSS ≤ 300 MB) and whether the median meets it, and whether
both processes counted the same frames::

    python benchmarks/analyze_benchmarks.py --only speed --rounds 4 --json out/benchmarks/analyze.json
"""

from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parent))
_sys.path.insert(0, str(_Path(__file__).resolve().parent.parent))

import argparse
import compileall
import copy
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from report import emit

DIR = Path("/tmp/wmr_analyze_bench")
ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import resource, sys, time
kind, path = sys.argv[1], sys.argv[2]
t0 = time.perf_counter()
if kind == "analyze":
    from tools.analysis.analyze import analyze
    t1 = time.perf_counter()
    doc = analyze(path, 1e6, None, None)
    n = doc["timing"]["frames"]
elif kind == "cli":   # the whole command as a user runs it: tools.cli's parser, the report printed and written
    import contextlib, io, json, os, tempfile
    from tools.cli import main
    t1 = time.perf_counter()
    out = os.path.join(tempfile.mkdtemp(), "report.json")
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["analyze", path, "--json", out]) == 0
    with open(out) as fh:
        n = json.load(fh)["timing"]["frames"]
elif kind == "parse":
    import tools.analysis.numpy_one_thread  # as analyze loads numpy
    from tools.analysis.formats import CanLogReader
    t1 = time.perf_counter()
    n = sum(len(b) for b in CanLogReader(path))
elif kind == "python-can":
    import can
    t1 = time.perf_counter()
    n = 0
    for _ in can.LogReader(path):
        n += 1
elif kind == "post-run":
    from tools.analysis.run import post_run
    t1 = time.perf_counter()
    timing, metrics, _ = post_run(path.split(","), lockstep_period_s=float(sys.argv[3]) if len(sys.argv) > 3 else None)
    n = timing["frames"]
elif kind == "mcap":
    from mcap.reader import make_reader
    t1 = time.perf_counter()
    n = 0
    with open(path, "rb") as fh:
        for _ in make_reader(fh).iter_messages():
            n += 1
t2 = time.perf_counter()
ru = resource.getrusage(resource.RUSAGE_SELF)
print(t2 - t0, t2 - t1, ru.ru_maxrss / 1024, n, ru.ru_utime + ru.ru_stime)
"""


def measure(kind: str, path: Path | str, *extra: str) -> dict:
    if kind == "python-can" and str(path).endswith(".zst"):   # python-can reads no zstd: the plain file
        path = str(path)[:-4]
    r = subprocess.run([sys.executable, "-c", CHILD, kind, str(path), *extra], cwd=ROOT, capture_output=True,
                       text=True, check=True)
    wall, work, rss, n, cpu = r.stdout.split()
    return {"wall_s": float(wall), "after_imports_s": float(work), "peak_rss_mb": float(rss), "items": int(n),
            "cpu_s": float(cpu), "load": os.getloadavg()[0]}


def abba(path: Path, reference: str, rounds: int) -> dict:
    """``analyze`` and ``reference`` in A B B A order; for a CAN log also ``parse`` (our reader
    alone, no analysis) between them, so the parse's share of the analysis is seen."""
    kinds = ("analyze", "cli", "parse", reference) if reference == "python-can" else ("analyze", reference)
    runs: dict[str, list[dict]] = {k: [] for k in kinds}
    with open(path, "rb") as fh:   # in the page cache for every measurement, the first one included
        while fh.read(1 << 24):
            pass
    for i in range(rounds):
        order = kinds if i % 2 == 0 else kinds[::-1]
        for kind in order:
            runs[kind].append(measure(kind, path))
            print(f"  {path.name} {kind}: {runs[kind][-1]}", file=sys.stderr, flush=True)
    ratios = [r["wall_s"] / a["wall_s"] for a, r in zip(runs["analyze"], runs[reference])]
    cpu = [r["cpu_s"] / a["cpu_s"] for a, r in zip(runs["analyze"], runs[reference])]
    work = [r["after_imports_s"] / a["after_imports_s"] for a, r in zip(runs["analyze"], runs[reference])]
    extra = {}
    if "parse" in runs:
        extra = {"cli_cpu_ratios": [r["cpu_s"] / a["cpu_s"] for a, r in zip(runs["cli"], runs[reference])],
                 "cli_wall_ratios": [r["wall_s"] / a["wall_s"] for a, r in zip(runs["cli"], runs[reference])],
                 "parse_cpu_ratios": [r["cpu_s"] / a["cpu_s"] for a, r in zip(runs["parse"], runs[reference])],
                 "parse_after_imports_ratios": [r["after_imports_s"] / a["after_imports_s"]
                                                for a, r in zip(runs["parse"], runs[reference])]}
        extra["median_cli_cpu_ratio"] = statistics.median(extra["cli_cpu_ratios"])
        extra["median_cli_wall_ratio"] = statistics.median(extra["cli_wall_ratios"])
        extra["cli_peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs["cli"])
        extra["median_parse_cpu_ratio"] = statistics.median(extra["parse_cpu_ratios"])
        extra["median_parse_after_imports_ratio"] = statistics.median(extra["parse_after_imports_ratios"])
    return {**extra, "file": str(path), "size_mb": path.stat().st_size / 1e6, "reference": reference, "runs": runs,
            f"{reference}_time_over_analyze_time": ratios, "median_ratio": statistics.median(ratios),
            "after_imports_ratios": work, "median_after_imports_ratio": statistics.median(work),
            "cpu_ratios": cpu, "median_cpu_ratio": statistics.median(cpu),
            "analyze_peak_rss_mb": max(r["peak_rss_mb"] for r in runs["analyze"]),
            f"{reference}_peak_rss_mb": max(r["peak_rss_mb"] for r in runs[reference])}


# issue 29: wall of the whole `wmr-hil analyze` run over python-can's LogReader alone, by frames and format
SPEED_GOALS = {300_000: {"candump": 0.2, "asc": 0.2, "blf": 0.2, "trc": 0.2},
               1_500_000: {"candump": 0.2, "asc": 0.1, "blf": 0.1, "trc": 0.2}}
RSS_GOAL_MB = 300.0
SPEED_SUFFIX = {"candump": ".log", "asc": ".asc", "blf": ".blf", "trc": ".trc"}
CONSOLE_SCRIPT = "import sys; from tools.cli import main; sys.exit(main())"   # what the wmr-hil script runs
REFERENCE = "import sys, can\nn = 0\nfor _ in can.LogReader(sys.argv[1]):\n    n += 1\nprint(n)"


def timed(argv: list[str]) -> dict:
    """One process, timed from its spawn to its exit (wall [s]), its max RSS [MB] (``wait4``), its
    standard output."""
    import tempfile

    with tempfile.TemporaryFile() as out:
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=subprocess.DEVNULL)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode:
            raise RuntimeError(f"{argv[2:]}: exit status {p.returncode}")
        out.seek(0)
        text = out.read().decode()
    return {"wall_s": wall, "max_rss_mb": ru.ru_maxrss / 1024, "cpu_s": ru.ru_utime + ru.ru_stime,
            "load": os.getloadavg()[0], "stdout": text}


def speed_figure(fmt: str, frames: int, rounds: int) -> dict:
    """Issue 29's figure of one log: ``wmr-hil analyze LOG --json F`` vs python-can's LogReader, ABBA."""
    import json
    import tempfile

    path = python_can_log(SPEED_SUFFIX[fmt], frames)
    with open(path, "rb") as fh:   # in the page cache for every measurement, the first one included
        while fh.read(1 << 24):
            pass
    report_json = Path(tempfile.mkdtemp()) / "report.json"
    argv = {"analyze": [sys.executable, "-c", CONSOLE_SCRIPT, "analyze", str(path), "--json", str(report_json)],
            "python-can": [sys.executable, "-c", REFERENCE, str(path)]}
    runs: dict[str, list[dict]] = {"analyze": [], "python-can": []}
    counts = {}
    for i in range(rounds):
        for kind in (("analyze", "python-can") if i % 2 == 0 else ("python-can", "analyze")):
            r = timed(argv[kind])
            out = r.pop("stdout")
            counts[kind] = (json.loads(report_json.read_text())["timing"]["frames"] if kind == "analyze"
                            else int(out.split()[-1]))
            runs[kind].append(r)
            print(f"  speed {path.name} {kind}: {r}", file=sys.stderr, flush=True)
    ratios = [a["wall_s"] / b["wall_s"] for a, b in zip(runs["analyze"], runs["python-can"])]
    cpu = [a["cpu_s"] / b["cpu_s"] for a, b in zip(runs["analyze"], runs["python-can"])]   # a loaded host's check
    goal = SPEED_GOALS.get(frames, {}).get(fmt, 0.2)
    rss = max(r["max_rss_mb"] for r in runs["analyze"])
    return {"format": fmt, "frames": frames, "file": str(path), "size_mb": path.stat().st_size / 1e6,
            "writer": "python-can", "reference": "python-can", "rounds": rounds,
            "analyze_wall_s": [r["wall_s"] for r in runs["analyze"]],
            "reference_wall_s": [r["wall_s"] for r in runs["python-can"]],
            "wall_ratios": ratios, "min_wall_ratio": min(ratios), "median_wall_ratio": statistics.median(ratios),
            "cpu_ratios": cpu, "median_cpu_ratio_analyze_over_reference": statistics.median(cpu),
            "load_during": [r["load"] for k in runs for r in runs[k]],
            "goal_wall_ratio": goal, "meets_goal": statistics.median(ratios) <= goal and rss <= RSS_GOAL_MB,
            "analyze_max_rss_mb": rss, "reference_max_rss_mb": max(r["max_rss_mb"] for r in runs["python-can"]),
            "goal_max_rss_mb": RSS_GOAL_MB, "frames_analyze": counts["analyze"],
            "frames_python_can": counts["python-can"], "counts_agree": counts["analyze"] == counts["python-can"],
            "runs": runs}


def set_dir(d: Path) -> None:
    global DIR
    DIR = d
    DIR.mkdir(parents=True, exist_ok=True)


def candump(lines: int) -> Path:
    from tools.analysis.synthlog import cia402_bus, write_candump

    path = DIR / f"bus_{lines // 1000}k.log"
    if not path.exists():
        write_candump(path, [cia402_bus(lines // 5)])
    return path


def compressed(path: Path, kind: str) -> Path:
    """A gzip (``gz``) or zstd (``zst``) copy of ``path`` next to it (``x.asc.gz``), streamed."""
    import gzip
    import shutil

    import zstandard

    out = path.with_name(f"{path.name}.{kind}")
    if not out.exists():
        with open(path, "rb") as src:
            if kind == "gz":
                with gzip.open(out, "wb", compresslevel=6) as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
            else:
                with open(out, "wb") as dst:
                    zstandard.ZstdCompressor(level=3).copy_stream(src, dst)
    return out


def python_can_log(suffix: str, frames: int = 1_000_000) -> Path:
    from tools.analysis.synthlog import cia402_bus, write_python_can

    # a candump log by python-can's writer: named apart from candump()'s (the project's writer)
    path = DIR / f"bus_{frames // 1000}k{'_python_can' if suffix == '.log' else ''}{suffix}"
    if not path.exists():
        write_python_can(path, cia402_bus(frames // 5))
    return path


def _templates(run: Path) -> dict[str, dict]:
    import orjson
    from mcap.reader import make_reader

    out: dict[str, dict] = {}
    with open(run, "rb") as fh:
        for _, channel, msg in make_reader(fh).iter_messages():
            key = channel.topic
            if key == "/can/frames":
                rec = orjson.loads(msg.data)
                key = f"/can/frames {rec['source']}"
            if key not in out:
                out[key] = orjson.loads(msg.data)
    return out


def synth_run(seconds: int, template: Path) -> Path:
    """A run of ``seconds`` at 1 kHz through the project's run logger (see the module docstring)."""
    from runlog import schemas
    from runlog.writer import RunLog, stamp

    path = DIR / f"run_{seconds}s.mcap"
    if path.exists():
        return path
    tpl = _templates(template)
    log = RunLog(path, "bench", chunk_size=1 << 20)
    log.metadata("firmware", {"mode": "lockstep", "rate_hz": "1000"})
    names = {"/can/frames": schemas.CAN_FRAME, "/firmware/cycle": schemas.FIRMWARE_CYCLE,
             "/plant/truth": schemas.PLANT_TRUTH}
    ch = {t: log.channel(t, names.get(t, {"title": t, "type": "object"}))
          for t in ("/can/frames", "/firmware/cycle", "/plant/truth", "/controller/state", "/reference",
                    "/robot/pose", "/reference/pose", "/tf")}
    frames = [(0x080, 1, 0), (0x201, 4, 300), (0x202, 4, 310), (0x181, 8, 60), (0x182, 8, 75)]
    t0 = 1_000_000_000_000
    for k in range(seconds * 1000):
        base = t0 + k * 1_000_000
        for cid, dlc, off in frames:
            ns = base + off * 1000
            for source in ("plant", "firmware"):
                rec = dict(tpl[f"/can/frames {source}"])
                rec["header"] = {"stamp": stamp(ns), "frame_id": "can"}
                rec["id"], rec["dlc"], rec["data"] = cid, dlc, [0] * dlc
                log.write(ch["/can/frames"], ns, ns, rec)
        cyc = dict(tpl["/firmware/cycle"])
        cyc.update(cycle=k, deadline_ns=base, wake_ns=base, sync_sent_ns=base, rpdo_sent_ns=base + 300_000,
                   tpdo_rx_ns=[base + 60_000, base + 75_000], wake_latency_ns=0, miss=False, missing_tpdo=[])
        log.write(ch["/firmware/cycle"], base + 300_000, base + 300_000, cyc)
        for topic in ("/plant/truth", "/controller/state", "/reference"):
            rec = copy.deepcopy(tpl[topic])
            rec["t"] = k * 1e-3
            if topic == "/plant/truth":
                rec["sample_time_ns"], rec["sync_arrival_ns"] = base + 20_000, base + 10_000
            log.write(ch[topic], base + 50_000, base + 50_000, rec)
        if k % 10 == 0:
            for topic in ("/robot/pose", "/reference/pose", "/tf"):
                log.write(ch[topic], base, base, tpl[topic])
        if k % 100 == 0:
            log.drain(log.pending)
    log.close()
    return path


def post_run_figures(run_dir: Path, rounds: int) -> dict:
    """The bench's own post-run analysis (timing + metrics + summary topics) of a real run, on the
    merged run.mcap and on the two part files."""
    from tools.analysis.formats.mcap import McapStream
    from tools.analysis.run import lockstep_period

    head = McapStream(run_dir / "run.mcap", set())
    head.plan()   # the summary: metadata
    p = lockstep_period({f"{n}.{k}": v for n, d in head.metadata.items() for k, v in d.items()})
    period = [str(p)] if p else []
    out: dict = {"run": str(run_dir), "kind": "post-run", "lockstep_period_s": p, "merged": [], "parts": []}
    for _ in range(rounds):
        out["merged"].append(measure("post-run", run_dir / "run.mcap", *period))
        out["parts"].append(measure("post-run", f"{run_dir / 'plant.mcap'},{run_dir / 'firmware.mcap'}", *period))
        print(f"  {run_dir.name} post-run: {out['merged'][-1]} / parts {out['parts'][-1]}", file=sys.stderr,
              flush=True)
    for k in ("merged", "parts"):
        out[f"{k}_median_after_imports_s"] = statistics.median(r["after_imports_s"] for r in out[k])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2, help="A B rounds (alternating order)")
    ap.add_argument("--template", help="a bench run.mcap whose messages the synthetic runs copy")
    ap.add_argument("--only", choices=("candump", "asc", "blf", "trc", "gz", "zst", "mcap", "speed"), action="append")
    ap.add_argument("--speed-frames", type=int, action="append",
                    help="issue 29's sizes (--only speed; default 300 k and 1.5 M frames)")
    ap.add_argument("--lines", type=int, action="append", help="candump sizes (default 1.5 M and 6 M lines)")
    ap.add_argument("--frames", type=int, action="append", help="ASC/BLF/TRC sizes (default 1 M frames)")
    ap.add_argument("--runs", nargs="+", default=[], help="bench run directories (run.mcap, plant.mcap, firmware.mcap"
                    ", summary.json): analyze vs mcap on run.mcap, and the bench's post-run analysis (post_run)")
    ap.add_argument("--json")
    ap.add_argument("--dir", type=Path, default=DIR, help=f"where the generated files are kept (default {DIR})")
    args = ap.parse_args()
    set_dir(args.dir)
    # as an installed command runs: the project's modules compiled once (python-can's are, in site-packages);
    # with PYTHONDONTWRITEBYTECODE set every child would compile them again (~40 ms of CPU)
    for package in ("tools", "bus", "runlog", "wmr_hil_errors"):
        compileall.compile_dir(ROOT / package, quiet=1)
    only = set(args.only or ("speed", "candump", "asc", "blf", "trc", "mcap"))
    sizes = args.frames or [1_000_000]
    report: dict = {"uptime_load_start": os.getloadavg(), "cpus": os.cpu_count(), "results": []}
    t_start = time.time()
    if "speed" in only:
        figures = [speed_figure(fmt, frames, max(args.rounds, 2)) for frames in args.speed_frames or SPEED_GOALS
                   for fmt in SPEED_SUFFIX]
        report["speed"] = {"what": "wall of `wmr-hil analyze LOG --json F` / wall of python-can's LogReader alone, "
                                   "each a fresh process timed from spawn to exit, ABBA",
                           "all_meet_goals": all(f["meets_goal"] and f["counts_agree"] for f in figures),
                           "figures": figures}
    if "candump" in only:
        for lines in args.lines or (1_500_000, 6_000_000):
            report["results"].append(abba(candump(lines), "python-can", args.rounds))
    for suffix in (".asc", ".blf", ".trc"):
        if suffix[1:] in only:
            for frames in sizes:
                report["results"].append(abba(python_can_log(suffix, frames), "python-can", args.rounds))
    for kind in ("gz", "zst"):
        if kind in only:
            plain = [candump((args.lines or [1_500_000])[0])] + [python_can_log(s, sizes[0])
                                                                   for s in (".asc", ".blf", ".trc")]
            for path in plain:
                report["results"].append(abba(compressed(path, kind), "python-can", args.rounds))
    if "mcap" in only and (args.template or not args.runs):
        if not args.template and not args.only:   # the default run (make benchmarks): no bench run to copy
            print("analyze_benchmarks: no --template RUN.mcap: the MCAP runs skipped", file=sys.stderr)
        elif not args.template:
            ap.error("--template RUN.mcap is needed for the MCAP runs (a bench run: wmr-hil bench --rate 1000)")
        else:
            for seconds in (60, 300):
                report["results"].append(abba(synth_run(seconds, Path(args.template)), "mcap", args.rounds))
    for d in map(Path, args.runs):
        report["results"].append(abba(d / "run.mcap", "mcap", args.rounds))
        report["results"].append(post_run_figures(d, args.rounds))
    report["uptime_load_end"] = os.getloadavg()
    report["wall_s"] = time.time() - t_start
    emit(report, args.json)


if __name__ == "__main__":
    main()
