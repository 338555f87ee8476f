"""Write docs/benchmarks.md from the benchmarks' JSON reports (``make benchmarks`` runs it).

    python benchmarks/write_page.py out/benchmarks/controller.json out/benchmarks/bus.json … \\
        [--out docs/benchmarks.md] [--carried benchmarks/carried_over.md] [--update-carried] \\
        [--command "make benchmarks"] [--date "YYYY-MM-DD HH:MM UTC"]

A report's file name names its benchmark (``controller.json`` or ``controller_benchmarks.json``
→ ``controller``). The page states the machine (``uname``, CPU count, Python), the date and the
command once at the top, then one table a benchmark: figure, value, its reference, the ratio. A
benchmark with a formatter below gets its chosen rows; any other report gets its numbers
flattened. Each section carries the date it was measured (an HTML comment under its heading).
Benchmarks without a report in this run keep their section of ``--carried`` (figures measured
earlier; that file's first paragraph says where, each section's comment when), so a partial run
never loses the figures it did not measure; the page's head lists the carried sections by date.
``--update-carried`` (``make benchmarks``) then writes this run's sections into ``--carried``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ORDER = ("controller", "bus", "plant", "firmware", "realtime", "runlog", "mavlink", "live", "campaign",
         "repeat", "casecpu", "judge", "analyze", "mutation")
TITLES = {
    "controller": "controller step, digital simulation, tracking floor",
    "bus": "codecs and the udp_multicast wire",
    "plant": "the plant emulator alone",
    "firmware": "the firmware's cycle, lockstep and real time",
    "realtime": "real-time runs with time-based supervision",
    "runlog": "logging and the MCAP writer",
    "mavlink": "the MAVLink link under load",
    "live": "the live view's cost",
    "campaign": "campaigns",
    "repeat": "a real-time campaign run twice: the verdicts the host did not spoil",
    "casecpu": "CPU per simulated second of a bench case, by log level",
    "judge": "the plant-side judge's cost",
    "analyze": "streaming analysis of long captures",
    "mutation": "mutation testing",
}
COMMANDS = {
    "realtime": "python -m benchmarks.realtime_benchmarks",
}

Row = tuple[str, str, str, str]  # figure, value, reference, ratio


def fmt(x, unit: str = "") -> str:
    """A number as the page shows it: 3 significant digits, a unit after a space."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        text = f"{x:,}".replace(",", " ")
    elif isinstance(x, float):
        text = f"{x:.3g}" if abs(x) < 1e5 else f"{x:,.0f}".replace(",", " ")
    else:
        text = str(x)
    return f"{text} {unit}".strip() if unit else text


def ratio(a, b, suffix: str = "") -> str:
    try:
        return f"{a / b:.3g}{suffix}"
    except (TypeError, ZeroDivisionError):
        return "—"


def _span(values: Iterable) -> str:
    v = [x for x in values if isinstance(x, (int, float))]
    if not v:
        return "—"
    lo, hi = min(v), max(v)
    return fmt(lo) if lo == hi else f"{fmt(lo)}–{fmt(hi)}"


# --- one formatter a benchmark: the report → rows -------------------------------------------------

def rows_controller(r: dict) -> list[Row]:
    plain, numpy = r["controller_step"]["plain_floats"], r["controller_step"]["numpy"]
    t = r.get("targets", {})
    sim, floor = r["digital_simulation"], r["tracking_floor"]
    return [
        ("controller step, plain floats, p50 / p99", f"{fmt(plain['p50_us'])} / {fmt(plain['p99_us'], 'µs')}",
         f"target p99 ≤ {fmt(t.get('step_p99_us'), 'µs')}", ratio(plain["p99_us"], t.get("step_p99_us"))),
        ("the same equations on numpy, p50 / p99", f"{fmt(numpy['p50_us'])} / {fmt(numpy['p99_us'], 'µs')}",
         "plain floats, p50", ratio(numpy["p50_us"], plain["p50_us"], "x slower")),
        (f"digital simulation, {fmt(sim['duration_s'])} s paper run at 1 kHz, RK4 × 4",
         f"{fmt(sim['real_time_factor'])}x real time", f"target ≥ {fmt(t.get('real_time_factor'))}x",
         ratio(sim["real_time_factor"], t.get("real_time_factor"))),
        ("tracking floor, rms |e| last 10 s, tracking loop", fmt(floor["tracking_loop"]["rms_error_last10s"]),
         f"finite differences {fmt(floor['finite_difference']['rms_error_last10s'])}",
         f"{fmt(floor['ratio'])}x better (target ≥ {fmt(t.get('floor_ratio'))}x)"),
    ]


def rows_bus(r: dict) -> list[Row]:
    c, p = r["cycle_codecs"], r["udp_multicast_ping_pong"]
    return [
        ("one control cycle's frames encoded + decoded, struct codecs", fmt(c["struct_codecs_us"], "µs"), "—", "—"),
        ("the same through canopen's PDO API", fmt(c["canopen_pdo_api_us"], "µs"), "struct codecs",
         ratio(c["canopen_pdo_api_us"], c["struct_codecs_us"], "x slower")),
        ("the same through cantools", fmt(c["cantools_us"], "µs"), "struct codecs",
         ratio(c["cantools_us"], c["struct_codecs_us"], "x slower")),
        (f"python-can udp_multicast ping-pong between two processes ({p['rounds']} rounds), p50 / p99",
         f"{fmt(p['p50_us'])} / {fmt(p['p99_us'], 'µs')}", "p50", ratio(p["p99_us"], p["p50_us"])),
    ]


def rows_plant(r: dict) -> list[Row]:
    a, b, rt = r["lockstep_no_logging"], r["lockstep_logging"], r["realtime_1khz"]
    return [
        ("lockstep step with the physics running, p50 / p99",
         f"{fmt(a['whole_step_us']['p50'])} / {fmt(a['whole_step_us']['p99'], 'µs')}", "—", "—"),
        ("lockstep SYNC in → last TPDO out, p50", fmt(a["sync_to_last_tpdo_us"]["p50"], "µs"), "whole step, p50",
         ratio(a["sync_to_last_tpdo_us"]["p50"], a["whole_step_us"]["p50"])),
        ("lockstep step with logging, p50", fmt(b["whole_step_us"]["p50"], "µs"), "without logging",
         ratio(b["whole_step_us"]["p50"], a["whole_step_us"]["p50"])),
        ("real-time plant: latch instant after the SYNC's receive stamp, p50 / p99",
         f"{fmt(rt['latch_minus_arrival_us']['p50'])} / {fmt(rt['latch_minus_arrival_us']['p99'], 'µs')}", "—", "—"),
    ]


def rows_firmware(r: dict) -> list[Row]:
    ls = r["lockstep_1khz"]
    out: list[Row] = [
        ("lockstep bench at 1 kHz, mean cycle", fmt(ls["cycle_us"]["mean"], "µs"),
         "mean udp_multicast ping-pong of the same run",
         ratio(ls["cycle_us"]["mean"], ls["ping_pong_rtt_us"]["mean"], " (target ≤ 1.5)")),
        ("lockstep paper run at 1 kHz", f"{fmt(ls['real_time_factor'])}x real time", "—", "—"),
    ]
    for key, rt in r.items():
        if not key.startswith("realtime_") or not isinstance(rt, dict) or "firmware_wake_latency_us" not in rt:
            continue
        rate = key.removeprefix("realtime_")
        wake, ref = rt["firmware_wake_latency_us"], rt.get("cyclictest") or {}
        ref_p99 = (ref.get("latency_us") or {}).get("p99")
        out += [
            (f"real time {rate}, wake latency p99", fmt(wake["p99"], "µs"), f"cyclictest p99 {fmt(ref_p99, 'µs')}",
             ratio(wake["p99"], ref_p99)),
            (f"real time {rate}, deadline misses", fmt(rt["deadline_miss_ratio"] * 100, "%"), "target ≤ 0.1 %",
             ratio(rt["deadline_miss_ratio"] * 100, 0.1)),
            (f"real time {rate}, compute p99", fmt(rt["compute_us"]["p99"], "µs"), "—",
             "FAULT: " + str(rt["cause"]) if rt.get("cause") else "ran to its end"),
        ]
    return out


def rows_realtime(r: dict) -> list[Row]:
    return [
        (f"runs of {fmt(r['seconds'])} s at {fmt(r['rate_hz'])} Hz complete", f"{r['complete']} of {r['runs']}",
         "target ≥ 90 %", ratio(r["complete"], 0.9 * r["runs"])),
        ("wake latency p99", _span(x.get("wake_p99_us") for x in r.get("runs_detail", [])),
         "cyclictest p99 of the same run", f"median {fmt(r['wake_p99_ratio_median'])} (target ≤ 2)"),
        ("longest gap predicted through", fmt(r["gap_max_us"] / 1000, "ms"), "supervision window 20 ms",
         ratio(r["gap_max_us"] / 1000, 20.0)),
    ]


def _ab_rows(r: dict, what: str) -> list[Row]:
    out = []
    for key, label in (("compute_us_p99", "compute p99"), ("wake_latency_us_p99", "wake latency p99")):
        if key in r:
            x = r[key]
            out.append((f"{what}, {label}", f"median {fmt(x['median_b_over_a'])} ({_span(x['b_over_a'])})",
                        f"identical-run spread {_span(x['identical_runs_spread'])}",
                        "inside the noise" if x["median_b_over_a"] <= max(x["identical_runs_spread"] or [1.0])
                        else "outside the noise"))
    return out


def rows_runlog(r: dict) -> list[Row]:
    w = r["writer"]
    a = r["analyze"]
    return [("MCAP writer (JSON + zstd)", fmt(w["messages_per_s"], "msg/s"), "—",
             f"{fmt(w['queue_us_per_message'])} µs queued a message"),
            *_ab_rows(r["logging_cost_1khz"], "logging on / off"),
            ("`wmr-hil analyze` of a 60 s lockstep run", fmt(a["analyze_wall_s"], "s"), "the bench's wall time",
             ratio(a["analyze_wall_s"], a["bench_60s_lockstep_wall_s"]))]


def rows_mavlink(r: dict) -> list[Row]:
    return _ab_rows(r, "PARAM_REQUEST_LIST flood / idle link")


def rows_live(r: dict) -> list[Row]:
    c = r["tap_cost"]
    return [("the tap, per offered message", fmt(c["offer_us_per_message"], "µs"),
             f"orjson's encoding of the same record {fmt(c['orjson_encode_us_per_message'], 'µs')}",
             ratio(c["offer_us_per_message"], c["orjson_encode_us_per_message"])),
            ("the tap, per CAN frame counted for the bus load", fmt(c["frame_offer_us_per_message"], "µs"), "—", "—"),
            *_ab_rows(r, "live view on / off")]


def rows_campaign(r: dict) -> list[Row]:
    out = []
    ex = r["executors"]
    for name, runs in ex.items():
        walls = [x["wall_s"] for x in runs]
        out.append((f"{r['cases']} lockstep cases of {fmt(r['duration_s'])} s, {name}, wall", _span(walls) + " s",
                    "one after another", _span(r["speedup_vs_sequential"].get(name, [])) + "x faster"))
    bound = r.get("speedup_if_cpu_bound")
    if bound:
        out.append(("the most two at a time can gain on 2 CPUs: CPUs ÷ CPUs one case keeps busy", _span(bound) + "x",
                    "CPU per case is the lever (issue 28)", "—"))
    over = [x["case_overhead_s_median"] for runs in ex.values() for x in runs]
    out.append(("per-case overhead, median", _span(over) + " s", "target ≤ 1 s",
                ratio(max(over), r.get("targets", {}).get("case_overhead_s_max", 1.0))))
    return out


def rows_repeat(r: dict) -> list[Row]:
    out = _repeat_rows(r, "")
    if "control" in r:
        c = r["control"]
        out += _repeat_rows(c, "control: ")
        out.append(("control: cases the host spoiled (TPDOs late on the modelled bus itself)",
                    str(c["spoiled_in_either"]), "target 0", "met" if c["spoiled_in_either"] == 0 else "NOT met"))
    return out


def _repeat_rows(r: dict, label: str) -> list[Row]:
    out = []
    for k, run in enumerate(r["runs"], 1):
        c = run["counts"]
        out.append((f"{label}run {k}: `{r.get('campaign', '')}`, {r['cases']} real-time cases, --jobs {r['jobs']}",
                    f"{c['pass']} pass, {c['fail']} fail, {c['error']} error ({c.get('host', 0)} error: host)",
                    f"wall {fmt(run['wall_s'])} s, load {fmt(run['load_avg_before'])} before", "—"))
    kinds = ", ".join(f"{k} {v}" for k, v in sorted(r["spoiled_by"].items())) or "—"
    out.append((f"{label}cases the host spoiled in either run", str(r["spoiled_in_either"]),
                f"by kind (per run): {kinds}", "—"))
    out.append((f"{label}cases it spoiled in neither whose verdicts differ", f"{r['differ']} of {r['compared']}",
                "target 0", "met" if r["differ"] == 0 else "NOT met"))
    for d in r["differing_cases"][:10]:
        out.append((f"  differs: {d['name']}", f"{d['first']} / {d['second']}", "—", "—"))
    return out


def rows_casecpu(r: dict) -> list[Row]:
    sim = r["cpu_ms_per_simulated_s"]["simulate"]
    out = [("in-process digital simulation of the same case", _span(sim) + " ms CPU / simulated s", "—", "—")]
    for level, ratios in r["ratio_to_simulate"].items():
        out.append((f"lockstep bench case, --log {level}", _span(r["cpu_ms_per_simulated_s"][level])
                    + " ms CPU / simulated s", "the simulation, same round",
                    f"{_span(ratios)}x (median {fmt(r['median_ratio_to_simulate'][level])}x; target ≤ 6x full, "
                    "≤ 4x summary)"))
    for level, procs in r.get("cpu_ms_per_simulated_s_by_process", {}).items():
        out.append((f"  --log {level} by process: plant / firmware / launcher",
                    " / ".join(_span(procs[p]) for p in ("plant", "firmware", "launcher")) + " ms CPU / simulated s",
                    "the summary's cpu_s", "—"))
    for proc, prof in (r.get("profile_buckets") or {}).items():
        out.append((f"  --log full, {proc}'s Python time in its loop by bucket (py-spy, {prof['samples']} samples)",
                    ", ".join(f"{b} {fmt(pct)} %" for b, pct in prof["percent"].items()),
                    "samples holding the GIL (system calls not in them)", "—"))
    floor = r.get("transport_floor")
    if floor:
        raw = floor["raw"]["cpu_us_per_cycle"]
        for kind, label in (("python-can", "python-can's bus, a can.Message a frame"),
                            ("project", "this project's bus (recv_frame, send_data)"), ("raw", "raw datagrams")):
            f = floor[kind]
            out.append((f"transport floor: a cycle's 5 frames between 2 processes, {label}",
                        f"{fmt(f['cpu_us_per_cycle'])} µs CPU / cycle ({fmt(f['cpu_ms_per_simulated_s_at_500_hz'])} "
                        "ms / simulated s at 500 Hz)", "raw datagrams, same run",
                        f"{fmt(f['cpu_us_per_cycle'] / raw)}x"))
    for kind, label in (("project", "this project's bus"), ("raw", "raw datagrams")):
        least = (r.get("least_cost") or {}).get(kind)
        if least:
            above = least["above_least_ms_per_simulated_s"]
            out.append((f"the least a bench case could cost over {label}: the simulation's work + that floor",
                        f"{fmt(least['least_ms_per_simulated_s'])} ms CPU / simulated s; each level above it: "
                        + ", ".join(f"{level} {fmt(ms)}" for level, ms in above.items()),
                        "the simulation, same run",
                        f"{fmt(least['least_ratio_to_simulate'])}x (no level's ratio can go below it)"))
    for kind, label in (("project", "this project's bus"), ("raw", "raw datagrams")):
        bound = (r.get("rtf_bound_1khz") or {}).get(kind)
        if bound:
            out.append((f"lockstep at 1 kHz over {label}: the shortest a cycle could be (the simulation's cycle "
                        "+ that floor, one process after the other)",
                        f"{fmt(bound['least_cycle_us'])} µs", "1 ms of simulated time",
                        f"real-time factor ≤ {fmt(bound['real_time_factor_at_most'])}x (target ≥ 10x)"))
    return out


def rows_judge(r: dict) -> list[Row]:
    return [(f"plant-side judge on a {fmt(r['duration_s'])} s lockstep run", fmt(r["judge_cpu_s"], "s CPU"),
             f"the bench's wall time {fmt(r['bench_wall_s'], 's')}",
             f"{fmt(100 * r['judge_vs_bench_wall'])} % (target < 5 %)"),
            ("the same", fmt(r["judge_cpu_s"], "s CPU"),
             f"the post-run read {fmt(r['post_run_cpu_s']['without_judge'], 's')}",
             f"{fmt(100 * r['judge_vs_post_run'])} %")]


def rows_analyze(r: dict) -> list[Row]:
    out = []
    for x in r.get("speed", {}).get("figures", []):   # issue 29: the whole command vs python-can's reader alone
        out.append((f"`wmr-hil analyze`, {x['format']} log of {fmt(x['frames'])} frames ({fmt(x['size_mb'], 'MB')}), "
                    "wall time, whole process",
                    f"max RSS {fmt(x['analyze_max_rss_mb'], 'MB')} (target ≤ {fmt(x['goal_max_rss_mb'], 'MB')})",
                    "python-can's LogReader alone",
                    f"{fmt(x['min_wall_ratio'])}–{fmt(x['median_wall_ratio'])} min–median "
                    f"(target ≤ {fmt(x['goal_wall_ratio'])}; CPU {fmt(x['median_cpu_ratio_analyze_over_reference'])})"))
    for x in r.get("results", []):
        if "median_cpu_ratio" in x:
            out.append((f"{Path(x['file']).name} ({fmt(x['size_mb'], 'MB')}), CPU time",
                        f"peak {fmt(x['analyze_peak_rss_mb'], 'MB')}", f"{x['reference']}'s reader",
                        f"{fmt(x['median_cpu_ratio'])} (reference / analyze)"))
    return out


def rows_mutation(r: dict) -> list[Row]:
    def killed(m: dict) -> str:
        timeouts = f" + {m['timeout']} timeout" if m.get("timeout") else ""
        return f"{m.get('killed', '—')} killed{timeouts} of {m.get('total', '—')}"
    return [(f"`{m['target']}`", killed(m), "all mutants", fmt(m.get("score_percent"), "%")) for m in r["mutation"]]


MUTATION_NOTES = ROOT / "benchmarks" / "mutation_notes.md"
_SURVIVOR = re.compile(r"^(?P<mod>[\w.]+?)\.x(?:_(?P<func>\w+)|ǁ(?P<cls>\w+)ǁ(?P<meth>\w+))__mutmut_(?P<n>\d+)$")
_NAMED = re.compile(r"`(?P<name>[A-Za-z_][\w.]*)`(?P<nums>(?:[\s,]*\d+(?:\s*[–-]\s*\d+)?)*)")


def survivor_key(name: str) -> tuple[str, str | None, str, int] | None:
    """mutmut's ``controller.digital_step.xǁDigitalControlStepǁ__init____mutmut_43`` → (module
    ``digital_step``, class, function, number); None for a name of another shape."""
    m = _SURVIVOR.match(name)
    if m is None:
        return None
    module = m["mod"].rsplit(".", 1)[-1]
    return module, m["cls"], m["func"] or m["meth"], int(m["n"])


def _label(key: tuple[str, str | None, str, int]) -> str:
    module, cls, func, _ = key
    return ".".join(p for p in (module, cls, func) if p)


def notes_section(target: str, notes: str) -> list[str]:
    """The bullets of mutation_notes.md's "Equivalent survivors" subsection for ``target``
    (``controller/*`` → ``### controller/``), each joined onto one line."""
    _, _, rest = notes.partition("## Equivalent survivors")
    heading = target.rstrip("*")
    bullets: list[str] = []
    inside = False
    for line in rest.splitlines():
        if line.startswith("#"):
            inside = line.strip("# ").strip().strip("`") == heading
            continue
        if not inside:
            continue
        if line.startswith("- "):
            bullets.append(line[2:].strip())
        elif line.startswith("  ") and bullets:
            bullets[-1] += " " + line.strip()
    return bullets


def judged(bullet: str, default_module: str | None) -> set[tuple[str | None, str | None, str, int]]:
    """The mutants a bullet judges: each `name` followed by its numbers (``5–8`` a range); a name
    without a module takes the one of the name before it in the bullet (or ``default_module``)."""
    out = set()
    module = default_module
    for m in _NAMED.finditer(bullet):
        parts = m["name"].split(".")
        nums = re.findall(r"(\d+)(?:\s*[–-]\s*(\d+))?", m["nums"])
        if not nums or not all(p.isidentifier() for p in parts):
            continue
        if len(parts) >= 2:
            module = parts[0]
            parts = parts[1:]
        cls = parts[0] if len(parts) == 2 else None
        for a, b in nums:
            for n in range(int(a), int(b or a) + 1):
                out.add((module, cls, parts[-1], n))
    return out


def survivors_text(r: dict, notes_path: Path = MUTATION_NOTES) -> str:
    """Under the mutation table: each module's survivors and why each is equivalent (from
    benchmarks/mutation_notes.md); a survivor the notes do not judge is named as such."""
    notes = notes_path.read_text(encoding="utf-8") if notes_path.is_file() else ""
    out = []
    for m in r["mutation"]:
        names = m.get("survivors") or []
        if not names:
            continue
        keys = [k for k in map(survivor_key, names) if k is not None]
        single = m["target"].rsplit("/", 1)[-1].removesuffix(".py") if m["target"].endswith(".py") else None
        bullets = notes_section(m["target"], notes)
        claimed = set().union(*(judged(b, single) for b in bullets)) if bullets else set()

        groups: dict[str, list[int]] = {}
        for k in keys:
            groups.setdefault(_label(k), []).append(k[3])
        listing = "; ".join(f"`{label}` {', '.join(map(str, sorted(ns)))}" for label, ns in sorted(groups.items()))
        out.append(f"Survivors of `{m['target']}` in this run ({len(names)}): {listing}.")
        missing = [k for k in keys if k not in claimed and (k[0], None, k[2], k[3]) not in claimed]
        if bullets:
            out.append("")
            out.append("Each judged equivalent (`benchmarks/mutation_notes.md`), with why:")
            out.append("")
            out += [f"- {b}" for b in bullets]
        out.append("")
        out.append("Not judged in the notes: " + (", ".join(f"`{_label(k)}` {k[3]}" for k in missing) + "."
                                                  if missing else "none."))
        out.append("")
    return "\n".join(out).rstrip()


EXTRA: dict[str, Callable[[dict], str]] = {"mutation": survivors_text}


FORMATTERS: dict[str, Callable[[dict], list[Row]]] = {
    name: globals()[f"rows_{name}"] for name in ORDER}


def flatten(x, prefix: str = "") -> list[Row]:
    """Every number of a report (no formatter for it, or its formatter failed), one row each."""
    if isinstance(x, dict):
        return [row for k, v in x.items() for row in flatten(v, f"{prefix}.{k}" if prefix else str(k))]
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return [(f"`{prefix}`", fmt(x), "—", "—")]
    return []


def table(rows: list[Row]) -> str:
    lines = ["| figure | value | reference | ratio |", "|---|---|---|---|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


MEASURED = re.compile(r"^<!-- measured (.+?) -->$", re.M)


def section(name: str, report: dict, date: str = "") -> str:
    """The page's section of one report; ``date``: when it was measured, kept under the heading."""
    try:
        rows = FORMATTERS[name](report) if name in FORMATTERS else flatten(report)
    except (KeyError, TypeError, IndexError, ValueError, StopIteration) as e:
        rows = [("(report not in the expected shape: " + type(e).__name__ + f" {e})", "—", "—", "—")]
        rows += flatten(report)
    command = COMMANDS.get(name, f"python benchmarks/{name}_benchmarks.py")
    speed = report.get("python_speed_us")
    stamp = f"<!-- measured {date} -->\n" if date else ""
    head = f"## {name} — {TITLES.get(name, name)}\n\n{stamp}`{command}`"
    if speed is not None:
        head += f" (this run's `python_speed_us`: {fmt(speed)})"
    try:
        extra = EXTRA[name](report) if name in EXTRA else ""
    except (KeyError, TypeError, ValueError) as e:
        extra = f"(the survivors could not be listed: {type(e).__name__} {e})"
    return f"{head}\n\n{table(rows)}\n" + (f"\n{extra}\n" if extra else "")


def carried_sections(path: Path) -> tuple[str, dict[str, str]]:
    """The carried-over file: its first paragraph (when and where) and its sections by benchmark."""
    if not path.is_file():
        return "", {}
    text = path.read_text(encoding="utf-8")
    head, _, rest = text.partition("\n## ")
    parts = re.split(r"^## ", "## " + rest, flags=re.M) if rest else []
    sections = {}
    for part in parts:
        if part.strip():
            name = part.split()[0]
            sections[name] = "## " + part.rstrip() + "\n"
    return head.strip(), sections


def measured(section_text: str) -> str:
    """The date a section says it was measured, or "an undated run"."""
    found = MEASURED.search(section_text)
    return found.group(1) if found else "an undated run"


def carried_line(head: str, sections: dict[str, str], names: list[str]) -> str:
    """The page's line on the carried sections ``names``: ``head``, then each date and its sections."""
    by_date: dict[str, list[str]] = {}
    for name in names:
        by_date.setdefault(measured(sections[name]), []).append(name)
    dates = "; ".join(f"{date} for {_and(group)}" for date, group in sorted(by_date.items()))
    return f"{head.rstrip(':. ')}: {dates}; not rerun since."


def _and(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def carried_file(head: str, sections: dict[str, str]) -> str:
    """The carried-over file: its head paragraph, then every section in the page's order."""
    names = sorted(sections, key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n))
    return head.strip() + "\n\n" + "\n".join(sections[n].rstrip() + "\n" for n in names)


def machine() -> str:
    u = platform.uname()
    return (f"`{u.system} {u.release} {u.machine}` ({u.node}), {os.cpu_count()} CPUs, "
            f"Python {platform.python_version()}")


def report_name(path: Path) -> str:
    return path.stem.removeprefix("bench_").removesuffix("_benchmarks")


def page(reports: dict[str, dict], carried: tuple[str, dict[str, str]], command: str, date: str) -> str:
    carried_head, carried = carried
    names = sorted(set(reports) | set(carried), key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n))
    fresh = [n for n in names if n in reports]
    old = [n for n in names if n not in reports]
    out = [
        "# Benchmarks",
        "",
        "<!-- written by benchmarks/write_page.py (`make benchmarks`): edit that, not this page -->",
        "",
        f"Measured {date} on {machine()}, by `{command}`"
        + (f": {', '.join(fresh)}." if fresh else " (no report in this run)."),
    ]
    if old and carried_head:
        out += ["", carried_line(carried_head, carried, old)]
    out += [
        "",
        "The host is a shared 2-core VM whose speed changes from day to day, so each figure stands "
        "beside its reference measured in the same run (the ratio column), and each report starts "
        "with `python_speed_us`, a fixed plain-float loop timed in that run. Timing is never asserted "
        "in the tests.",
        "",
        "<!-- not runnable: the whole set takes an hour and more (real-time runs, campaigns) -->",
        "```sh",
        "make benchmarks                                    # all of them, then this page",
        'make benchmarks BENCHMARKS="controller bus"        # some; the others keep their figures',
        "```",
        "",
    ]
    for name in names:
        out.append(section(name, reports[name], date) if name in reports else carried[name])
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reports", nargs="*", type=Path, help="JSON reports of the benchmark scripts")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md")
    ap.add_argument("--carried", type=Path, default=ROOT / "benchmarks" / "carried_over.md",
                    help="figures measured earlier, kept for benchmarks without a report")
    ap.add_argument("--update-carried", action="store_true",
                    help="write this run's sections into --carried, for the next partial run")
    ap.add_argument("--command", default="make benchmarks")
    ap.add_argument("--date", default=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"))
    args = ap.parse_args(argv)
    reports = {}
    for path in args.reports:
        try:
            reports[report_name(path)] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            print(f"write_page: {path}: {e}", file=sys.stderr)
            return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    carried = carried_sections(args.carried)
    args.out.write_text(page(reports, carried, args.command, args.date), encoding="utf-8")
    print(f"wrote {args.out} ({len(reports)} fresh report(s))", file=sys.stderr)
    if args.update_carried and reports:
        head, sections = carried
        sections = {**sections, **{n: section(n, r, args.date) for n, r in reports.items()}}
        args.carried.write_text(carried_file(head, sections), encoding="utf-8")
        print(f"wrote {args.carried} ({len(sections)} section(s))", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
