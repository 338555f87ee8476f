"""``wmr-hil campaign`` end to end: verdicts, JUnit read back, tables, resume, errors, bad input.

One small lockstep campaign (0.25 s of trajectory per case, two at a time) is run once for the
module: a grid over the firmware's torque limit, an expected drive fault, a case that fails its
criterion, a case whose bench this test kills (crash → error), and a case past its wall timeout.
The expected verdicts follow from the physics, not from a run: a wheel torque limit (0x6072) of
3 or 4 N·m bounds max|τ| below the criterion's 5 N·m, while the unlimited (10 N·m) controller asks
for more than 5 N·m in the first quarter second of the paper scenario (its initial posture error
saturates the torque within 0.2 s; the test checks that from the run's own logged torques).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from runlog.reader import read_topics
from tools.campaign.file import CampaignError, Criterion, load_campaign, parse_campaign
from tools.campaign.paths import check_metric_path, lookup, numeric_leaves

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "tools.cli"]

HEAD = """
[campaign]
name = "small"
mode = "lockstep"
duration = 0.25
"""
GRID = """
[[axis]]
key = "firmware.max_torque_nm"
values = [3.0, 4.0]
"""
FAULT = """
[[case]]
name = "drive fault"
set = { "injection.drive_fault_node" = 1, "injection.drive_fault_time_s" = 0.1 }
expect = "fault"
"""
FAILS = """
[[case]]
name = "unlimited torque"
set = { "firmware.max_torque_nm" = 10.0 }
"""
KILLED = """
[[case]]
name = "killed"
seed = 7
set = { "firmware.max_torque_nm" = 2.0 }
"""
TIMEOUT = """
[[case]]
name = "too slow"
seed = 8
# every TPDO 50 ms late: 250 cycles take 12.5 s (a plain 0.25 s case, its processes forked, may end in 0.3 s)
set = { "firmware.max_torque_nm" = 2.0, "injection.latency_tx_us" = 50000.0 }
timeout_s = 0.3
"""
CRITERION = """
[[criterion]]
metric = "metrics.max_abs_torque_nm"
max = 5.0
"""


def _write(path: Path, *parts: str) -> Path:
    path.write_text("".join(parts), encoding="utf-8")
    return path


def _campaign(path: Path, out: Path, *extra: str, kill: str | None = None,
              report: bool = False) -> subprocess.CompletedProcess:
    """Run ``wmr-hil campaign``; with ``kill``, SIGKILL that case's bench as soon as it has started."""
    killer = None
    if kill is not None:
        case = next(c for c in load_campaign(path).cases if c.name == kill)
        pid_file = out / "cases" / case.case_id / "bench.pid"

        def kill_it() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                try:
                    os.kill(int(pid_file.read_text()), signal.SIGKILL)
                    return
                except (OSError, ValueError):
                    time.sleep(0.02)

        killer = threading.Thread(target=kill_it, daemon=True)
        killer.start()
    res = subprocess.run([*CLI, "campaign", str(path), "--out", str(out), "--jobs", "2",
                          *([] if report else ["--no-report"]), *extra],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    if killer is not None:
        killer.join(5)
    return res


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    path = _write(d / "small.toml", HEAD, GRID, FAULT, FAILS, KILLED, TIMEOUT, CRITERION)
    out = d / "out"
    res = _campaign(path, out, kill="killed")
    return path, out, res


def _by_name(out: Path) -> dict[str, dict]:
    return {c["name"]: c for c in json.loads((out / "campaign.json").read_text())["cases"]}


def test_verdicts_and_exit_status(small):
    _, out, res = small
    assert res.returncode == 2, res.stdout + res.stderr  # errors present
    cases = _by_name(out)
    assert {n: c["verdict"] for n, c in cases.items()} == {
        "firmware.max_torque_nm=3.0 [seed 1]": "pass", "firmware.max_torque_nm=4.0 [seed 1]": "pass",
        "drive fault": "pass", "unlimited torque": "fail", "killed": "error", "too slow": "error"}
    # the failure names criterion, limit and value; the value is the one of its own summary
    fail = cases["unlimited torque"]
    summary = json.loads((out / "cases" / fail["case_id"] / "summary.json").read_text())
    value = summary["metrics"]["max_abs_torque_nm"]
    assert value > 5.0
    assert "metrics.max_abs_torque_nm" in fail["message"] and "max 5" in fail["message"]
    assert f"{value:.6g}" in fail["message"]
    # independently of the summary: the torques the controller logged exceed 5 N·m, the limited ones do not
    for name, limit in (("unlimited torque", None), ("firmware.max_torque_nm=3.0 [seed 1]", 3.0)):
        topics, _ = read_topics(out / "cases" / cases[name]["case_id"] / "run.mcap", {"/controller/state"})
        peak = max(abs(t) for s in topics["/controller/state"] for t in s["tau_q"])
        assert (peak > 5.0) if limit is None else (peak <= limit + 1e-3)
    # the expected fault really was the drive fault
    assert "drive 1" in cases["drive fault"]["message"]
    # errors carry what broke and the tail of the log; the others finished regardless
    assert "without a summary" in cases["killed"]["message"]
    assert "wall timeout" in cases["too slow"]["message"]
    assert cases["too slow"]["log_tail"] is not None
    last = res.stdout.strip().splitlines()[-1]
    assert "6 cases: 3 pass, 1 fail, 2 error" in last and "speed-up" in last
    # no process of a case outlived the campaign
    for c in cases.values():
        pid_file = out / "cases" / c["case_id"] / "bench.pid"
        assert not pid_file.exists()


def test_a_whole_merge_leaves_run_mcap_alone_and_a_broken_case_its_parts(small):
    """A case that ran to its summary keeps run.mcap only (its parts are in it: mcap's own reader
    counts every message the parts had); the killed case, which never merged, keeps what it wrote."""
    from mcap.reader import make_reader

    _, out, _ = small
    cases = _by_name(out)
    for name in ("firmware.max_torque_nm=3.0 [seed 1]", "drive fault", "unlimited torque"):
        d = out / "cases" / cases[name]["case_id"]
        summary = json.loads((d / "summary.json").read_text())
        assert sorted(p.name for p in d.glob("*.mcap")) == ["run.mcap"], name
        with open(d / "run.mcap", "rb") as fh:
            n = sum(1 for _ in make_reader(fh).iter_messages())
        assert n == sum(v["messages"] for v in summary["parts"].values()) > 0
    killed = out / "cases" / cases["killed"]["case_id"]
    assert not (killed / "run.mcap").exists()


def _case_folder(d: Path, messages: int, parts: dict, recovered: dict | None = None) -> Path:
    from mcap.writer import Writer

    d.mkdir()
    with open(d / "run.mcap", "wb") as fh:
        w = Writer(fh)
        w.start()
        ch = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        for i in range(messages):
            w.add_message(ch, log_time=i, data=b"{}", publish_time=i)
        w.finish()
    for name in parts:
        (d / name).write_bytes(b"part")
    (d / "summary.json").write_text(json.dumps({"parts": parts, "recovered": recovered or {}}))
    return d


def test_parts_are_dropped_only_when_run_mcap_holds_them_all(tmp_path):
    from tools.campaign.run import drop_merged_parts

    whole = {"plant.mcap": {"complete": True, "messages": 3}, "firmware.mcap": {"complete": True, "messages": 4}}
    d = _case_folder(tmp_path / "whole", 7, whole)
    assert sorted(drop_merged_parts(d)) == ["firmware.mcap", "plant.mcap"]
    assert sorted(p.name for p in d.iterdir()) == ["run.mcap", "summary.json"]
    kept = {
        "fewer": (6, whole, None),                                    # run.mcap lacks a message
        "recovered": (7, whole, {"plant.mcap": "cut off"}),
        "cut off": (7, {**whole, "plant.mcap": {"complete": False, "messages": 3}}, None),
        "elsewhere": (7, {"../plant.mcap": {"complete": True, "messages": 7}}, None),
    }
    for name, (n, parts, recovered) in kept.items():
        folder = tmp_path / name.replace(" ", "_")
        if name == "elsewhere":
            folder.mkdir()
            (folder / "summary.json").write_text(json.dumps({"parts": parts, "recovered": {}}))
            (tmp_path / "plant.mcap").write_bytes(b"not ours")
        else:
            _case_folder(folder, n, parts, recovered)
        assert drop_merged_parts(folder) == [], name
    assert (tmp_path / "plant.mcap").exists() and (tmp_path / "fewer" / "plant.mcap").exists()
    assert drop_merged_parts(tmp_path / "nothing") == []


def test_junit_read_back(small):
    _, out, _ = small
    root = ET.parse(out / "junit.xml").getroot()
    suites = root.findall("testsuite") if root.tag == "testsuites" else [root]
    assert len(suites) == 1
    suite = suites[0]
    assert suite.get("name") == "small"
    cases = suite.findall("testcase")
    assert int(suite.get("tests")) == len(cases) == 6
    outcome = {}
    for tc in cases:
        kinds = [child.tag for child in tc if child.tag in ("failure", "error", "skipped")]
        assert len(kinds) <= 1
        outcome[tc.get("name")] = kinds[0] if kinds else "passed"
        assert float(tc.get("time")) >= 0
    assert int(suite.get("failures")) == sum(v == "failure" for v in outcome.values()) == 1
    assert int(suite.get("errors")) == sum(v == "error" for v in outcome.values()) == 2
    assert outcome["unlimited torque"] == "failure" and outcome["killed"] == "error"
    grid = next(tc for tc in cases if tc.get("name") == "firmware.max_torque_nm=4.0 [seed 1]")
    props = {p.get("name"): p.get("value") for p in grid.find("properties")}
    assert props["firmware.max_torque_nm"] == "4.0" and props["seed"] == "1"
    msg = next(tc for tc in cases if tc.get("name") == "unlimited torque").find("failure").get("message")
    assert "metrics.max_abs_torque_nm" in msg and "5" in msg


def test_results_tables(small):
    _, out, _ = small
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 6
    by = {r["name"]: r for r in table}
    assert by["firmware.max_torque_nm=3.0 [seed 1]"]["param.firmware.max_torque_nm"] == 3.0
    assert by["unlimited torque"]["verdict"] == "fail"
    assert by["firmware.max_torque_nm=3.0 [seed 1]"]["metrics.max_abs_torque_nm"] <= 3.0 + 1e-3
    assert "timing.cycles" in by["drive fault"]
    csv_lines = (out / "results.csv").read_text().strip().splitlines()
    assert len(csv_lines) == 7


def test_known_paths_cover_a_real_summary(small):
    """The static path list of tools/campaign/paths.py against a real bench summary."""
    _, out, _ = small
    case = _by_name(out)["firmware.max_torque_nm=4.0 [seed 1]"]
    summary = json.loads((out / "cases" / case["case_id"] / "summary.json").read_text())
    leaves = numeric_leaves({k: summary[k] for k in ("metrics", "timing", "firmware", "plant", "wall_time_s",
                                                     "plant_view")})
    missing = [p for p in leaves if check_metric_path(p) is not None]
    assert not missing, missing


def test_a_metric_path_is_checked_and_looked_up_key_by_key():
    # a dotted path's keys, one by one ("part" is only ever an MCAP part file): what is wrong is named
    assert check_metric_path("timing.sync_period_us.p99") is None
    msg = check_metric_path("timing.sync_period_us")
    assert msg.startswith("timing.sync_period_us is not a number; name one of its keys (") and "p99" in msg
    assert check_metric_path("timing.nope").startswith("'nope' is not in timing (known: ")
    assert check_metric_path("wall_time_s.x") == "wall_time_s is a number; nothing below it"
    summary = {"plant": {"drives": [{"q": 1.5}]}, "wall_time_s": 3}
    assert lookup(summary, "plant.drives.0.q") == 1.5 and lookup(summary, "plant.drives.1.q") is None
    assert Criterion("wall_time_s", min=1, max=2).describe() == "wall_time_s ≥ 1 and ≤ 2"


def test_resume_reruns_only_what_is_not_complete(small, tmp_path):
    path, out, _ = small
    cases = _by_name(out)
    mtimes = {n: (out / "cases" / c["case_id"] / "run.mcap").stat().st_mtime_ns
              for n, c in cases.items() if c["verdict"] != "error"}
    res = _campaign(path, out)
    again = _by_name(out)
    assert {n for n, c in again.items() if c["resumed"]} == set(mtimes)
    for n in mtimes:
        assert (out / "cases" / again[n]["case_id"] / "run.mcap").stat().st_mtime_ns == mtimes[n]
        assert again[n]["verdict"] == cases[n]["verdict"]
    assert again["killed"]["verdict"] == "pass"  # rerun, nobody kills it this time
    assert again["too slow"]["verdict"] == "error"
    assert res.returncode == 2
    # the same cases without the error ones: all resumed; exit 1 for the failing one, 0 without it
    only_fail = _write(tmp_path / "f.toml", HEAD, GRID, FAULT, FAILS, CRITERION)
    res = _campaign(only_fail, out)
    assert res.returncode == 1 and "(4 resumed)" in res.stdout, res.stdout + res.stderr
    all_pass = _write(tmp_path / "p.toml", HEAD, GRID, FAULT, CRITERION)
    res = _campaign(all_pass, out, report=True)
    assert res.returncode == 0 and "(3 resumed)" in res.stdout, res.stdout + res.stderr
    # the report of the resumed cases: its images exist and are PNGs, every case is listed
    page = (out / "report.html").read_text()
    images = re.findall(r"<img src='([^']+)'>", page)
    assert "plots/verdicts.png" in images and "plots/heat_metrics_max_abs_torque_nm.png" in images
    for img in images:
        assert (out / img).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert all(name in page for name in ("drive fault", "firmware.max_torque_nm=3.0 [seed 1]"))


@pytest.mark.parametrize(("text", "named"), [
    (HEAD + "bogus = 1\n" + GRID, "campaign.bogus"),
    (HEAD + GRID.replace("firmware.max_torque_nm", "firmware.max_torque"), "firmware.max_torque"),
    (HEAD + GRID.replace("[3.0, 4.0]", "[]"), "axis[0].values"),
    (HEAD + GRID.replace("[3.0, 4.0]", "[3.0, -1.0]"), "firmware.max_torque_nm"),
    (HEAD + GRID + CRITERION.replace("max_abs_torque_nm", "max_torque"), "criterion[0].metric"),
    (HEAD + GRID + CRITERION.replace("metrics.max_abs_torque_nm", "timing.cycle_time_us"), "criterion[0].metric"),
    (HEAD + GRID + CRITERION + '[[search]]\nkey = "injection.latency_tx_us"\n', "search[0].range"),
    (HEAD + FAULT.replace('"fault"', '"crash"'), "case[0].expect"),
    (HEAD + GRID + "[[criterion]]\nmetric = \"metrics.final_error_norm\"\n", "criterion[0]"),
])
def test_bad_input_names_the_key(text, named):
    import tomllib

    with pytest.raises(CampaignError) as exc:
        parse_campaign(tomllib.loads(text))
    assert named in str(exc.value)
    assert "\n" not in str(exc.value)


def test_bad_file_one_line_exit_2_before_anything_runs(tmp_path):
    path = _write(tmp_path / "bad.toml", HEAD, GRID, CRITERION.replace("max_abs_torque_nm", "nope"))
    res = subprocess.run([*CLI, "campaign", str(path), "--out", str(tmp_path / "out")], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "criterion[0].metric" in res.stderr
    assert not (tmp_path / "out").exists()


def test_case_id_is_the_resolved_scenario():
    import tomllib

    a = parse_campaign(tomllib.loads(HEAD + GRID))
    # the same scenario reached another way (an explicit case setting what the grid point sets) has the same id
    b = parse_campaign(tomllib.loads(HEAD + '[[case]]\nname = "x"\nset = { "firmware.max_torque_nm" = 4.0 }\n'))
    assert b.cases[0].case_id == a.cases[1].case_id != a.cases[0].case_id
    c = parse_campaign(tomllib.loads(HEAD.replace("0.25", "0.3") + GRID))
    assert c.cases[1].case_id != a.cases[1].case_id


UNTIL_STOPPED = """
[[case]]
name = "runs until stopped"
set = { "firmware.max_torque_nm" = 3.0 }
"""


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("sig, times", [(signal.SIGINT, 1), (signal.SIGTERM, 1), (signal.SIGHUP, 1),
                                        (signal.SIGINT, 3)], ids=["SIGINT", "SIGTERM", "SIGHUP", "SIGINT-x3"])
def test_a_stop_signal_keeps_finished_cases_and_leaves_no_process(tmp_path, sig, times):
    """Ctrl-C, a process manager's SIGTERM, a closed terminal's SIGHUP; and Ctrl-C pressed three
    times (the later ones during the stop of the running case: the stop and campaign.json are never
    cut short). The campaign is started with SIGINT ignored, as a shell's ``cmd &`` (or a CI
    runner's) starts it: a ``kill -INT`` must stop it all the same (it did not: under ``make
    test-stress`` this test waited 60 s for a campaign that ignored it)."""
    # the signal must come while the second case runs: a second case of 0.25 s (~1.2 s of wall time)
    # was over, and the whole campaign with it, before a loaded host let this test send it (exit 0).
    # Now the run is an hour long: the first case ends by itself on its drive fault (expected, a
    # pass), the second runs until stopped, so the signal cannot come too late
    path = _write(tmp_path / "c.toml", HEAD.replace("duration = 0.25", "duration = 3600"), FAULT, UNTIL_STOPPED,
                  CRITERION)
    out = tmp_path / "out"
    camp = load_campaign(path)
    proc = subprocess.Popen([*CLI, "campaign", str(path), "--out", str(out), "--jobs", "1", "--no-report"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_ignore_sigint)
    first = out / "cases" / camp.cases[0].case_id / "case.json"
    second_pid = out / "cases" / camp.cases[1].case_id / "bench.pid"
    try:
        deadline = time.monotonic() + 120   # a safety net: the events are the two files
        while not (first.exists() and second_pid.exists() and second_pid.read_text().strip().isdigit()) and (
                time.monotonic() < deadline):
            time.sleep(0.05)
        bench_pid = int(second_pid.read_text())
        for _ in range(times):
            proc.send_signal(sig)
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:   # the second case would run for an hour: its bench follows the campaign
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + sig, stdout + stderr
    assert f"interrupted by {sig.name}" in stderr
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["interrupted"] and doc["stopped_by_signal"] == sig.name
    assert [c["name"] for c in doc["cases"]] == [camp.cases[0].name]
    assert json.loads(first.read_text())["verdict"] == "pass"
    assert not (out / "cases" / camp.cases[1].case_id / "case.json").exists()  # not complete: rerun next time
    with pytest.raises(ProcessLookupError):
        os.kill(bench_pid, 0)


def test_ray_executor_without_ray_says_how_to_install(tmp_path):
    path = _write(tmp_path / "r.toml", HEAD, GRID)
    code = ("import sys; sys.modules['ray'] = None; from tools.cli import main; "
            f"sys.exit(main(['campaign', {str(path)!r}, '--executor', 'ray', '--out', {str(tmp_path / 'o')!r}]))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "pip install -e '.[ray]'" in res.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["latency_jitter", "faults", "late_on_the_model"])
def test_shipped_campaigns_are_valid(name):
    camp = load_campaign(ROOT / "scenarios" / "campaigns" / f"{name}.toml")
    assert camp.cases and len({c.case_id for c in camp.cases}) == len(camp.cases)


def test_parallel_realtime_cases_get_a_cpu_each():
    """Without pinning, every real-time case's firmware takes the last CPU (firmware.cpu = -2) and the
    firmwares of cases side by side preempt each other (both SCHED_FIFO at one priority)."""
    import tomllib

    from tools.campaign.executors import cpu_args, slot_cpu

    cpus = sorted(os.sched_getaffinity(0))
    rt = parse_campaign(tomllib.loads(HEAD.replace('"lockstep"', '"realtime"') + GRID))
    if len(cpus) >= 2:
        assert [slot_cpu(slot, 2) for slot in (0, 1)] == cpus[:2]
        pinned = [cpu_args(rt.cases[0], rt, slot_cpu(slot, 2)) for slot in (0, 1)]
        assert pinned == [["--set", f"firmware.cpu={c}", "--set", f"plant.cpu={c}"] for c in cpus[:2]]
    assert slot_cpu(0, 1) is None                                    # one at a time: the scenario's own choice
    assert slot_cpu(0, len(cpus) + 1) is None                        # more slots than CPUs: not pinned
    assert cpu_args(rt.cases[0], rt, None) == []
    lock = parse_campaign(tomllib.loads(HEAD + GRID))
    assert cpu_args(lock.cases[0], lock, 0) == []                    # lockstep has no deadlines
    own = parse_campaign(tomllib.loads(HEAD.replace('"lockstep"', '"realtime"') + GRID.replace(
        "[[axis]]", '[[case]]\nname = "own cpu"\nset = { "firmware.cpu" = 0 }\n\n[[axis]]')))
    assert cpu_args(next(c for c in own.cases if c.name == "own cpu"), own, 1) == []


def test_a_summary_log_campaign_keeps_its_verdicts_and_says_its_level(tmp_path):
    """log = "summary": every case runs without the firmware's copy of the bus; the verdicts are the
    full log's (a lockstep case is the same run), the summary and the report say which level."""
    import tomllib

    from tools.campaign.commands import run_campaign

    text = HEAD + GRID + CRITERION

    def with_log(level: str):
        return parse_campaign(tomllib.loads(text.replace("duration = 0.25", f'duration = 0.25\nlog = "{level}"')))

    full, light = parse_campaign(tomllib.loads(text)), with_log("summary")
    assert light.log == "summary" and "--log" in light.cases[0].bench_args(light)
    assert {c.case_id for c in full.cases}.isdisjoint({c.case_id for c in light.cases})
    a = run_campaign(full, tmp_path / "full", jobs=2, progress=False)
    b = run_campaign(light, tmp_path / "light", jobs=2, progress=False)
    assert [(r["name"], r["verdict"]) for r in a["cases"]] == [(r["name"], r["verdict"]) for r in b["cases"]]
    case = b["cases"][0]
    s = json.loads((tmp_path / "light" / "cases" / case["case_id"] / "summary.json").read_text())
    assert s["log"]["level"] == "summary" and "/can/frames" in s["log"]["omitted"]["firmware"]
    part_topics = {m for m in read_topics(tmp_path / "light" / "cases" / case["case_id"] / "run.mcap")[0]}
    assert "/can/frames" in part_topics          # the plant's trace: the analysis and the judge read it
    page = (tmp_path / "light" / "report.html").read_text()
    assert b["log"] == "summary" and "Log level of every case: summary" in page
    with pytest.raises(CampaignError, match=r"campaign\.log"):
        with_log("some")
