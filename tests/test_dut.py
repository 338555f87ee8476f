"""A device under test in the loop (tools/bench/dut.py) and the plant-side judge (tools/judge/).

Integration tests start the real plant and a real foreign master (examples/dut_canopen.py, which
imports nothing of this project) over udp_multicast; the bad-DUT tests assert on the exit status,
the files left and that no process of the run is left. The judge's figures are checked against a
trace whose timing the test writes itself.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tools.judge.plant_view import PlantJudge
from tools.scenario import Scenario, ScenarioError, scenario_from_dict

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = "{python} examples/dut_canopen.py"


def bench(tmp: Path, *args: str, timeout: float = 180) -> tuple[subprocess.CompletedProcess, dict | None]:
    out = tmp / "run"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--transport", "udp_multicast", "--quiet",
                        "--out", str(out), *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    summary = out / "summary.json"
    return r, (json.loads(summary.read_text()) if summary.exists() else None)


def processes_with(marker: str) -> list[str]:
    """Command lines of this host's processes that contain ``marker`` (this test's own run id)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd and "pytest" not in cmd:
            found.append(cmd)
    return found


def test_the_example_dut_is_judged_from_the_plant_side(tmp_path):
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "3", "--rate", "250", "--dut", EXAMPLE)
    assert r.returncode == 0, r.stdout + r.stderr
    d, v = s["dut"], s["plant_view"]
    assert s["judged"] and s["ok"] and d["exit_status"] == 0 and not d["stopped_by_bench"]
    assert d["operation_enabled_s"] is not None and d["error"] is None
    # 3 s at 250 Hz after time zero, plus the SYNCs of the state walk's end and the safe stop
    assert 750 <= v["cycles"] <= 760
    assert v["cycles_without_rpdo"] == 0 and v["torque_outside_operation_enabled"] == 0
    assert v["sync_period_us"]["p50"] > 0 and set(v["rpdo_after_sync_us"]) == {"1", "2"}
    m = s["metrics"]
    assert m["final_error_norm"] < 0.1          # it tracks: from 1.56 m off at the start
    assert m["max_abs_torque_nm"] <= 10.0 + 1e-9
    # the reference it was given: the paper's unit circle at the control rate, written by the bench
    with open(tmp_path / "run" / "reference.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 250 + 1
    t = float(rows[100]["t"])
    assert t == pytest.approx(0.4)
    assert float(rows[100]["x"]) == pytest.approx(math.sin(t)) and float(rows[100]["y"]) == pytest.approx(
        1 - math.cos(t))
    # its output in the run: a log channel of its own
    from runlog.reader import read_topics

    topics, _ = read_topics(tmp_path / "run" / "run.mcap", {"/dut/log", "/plant/truth"})
    assert any("set up" in rec["message"] for rec in topics["/dut/log"])
    assert (tmp_path / "run" / "dut.stdout.log").read_text().count("dut:") >= 2


def test_the_built_in_firmware_as_a_dut_is_judged_as_the_built_in_launch_is(tmp_path):
    """The judge against the one we trust: the same firmware, once launched by the bench and once
    as a foreign command, gives the same plant-side metrics (lockstep: the same physics)."""
    fw = ("{python} -m tools.cli firmware --mode lockstep --transport {interface} --channel {channel} "
          "--port {port} --rate {rate} --duration {duration}")
    r1, own = bench(tmp_path / "a", "--mode", "lockstep", "--duration", "3", "--rate", "250")
    r2, dut = bench(tmp_path / "b", "--mode", "lockstep", "--duration", "3", "--rate", "250", "--dut", fw)
    assert r1.returncode == 0 and r2.returncode == 0, r1.stdout + r2.stdout + r2.stderr
    # the built-in run's own account (firmware records joined with plant truth) and the judge agree
    for key in ("final_error_norm", "rms_error_tail", "settling_time_s", "max_abs_torque_nm"):
        assert own["plant_view"]["metrics"][key] == pytest.approx(own["metrics"][key], rel=1e-6, abs=1e-9), key
        assert dut["metrics"][key] == pytest.approx(own["plant_view"]["metrics"][key], rel=0.05, abs=2e-3), key


def test_a_dut_command_that_does_not_exist_is_refused_before_the_plant_starts(tmp_path):
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "1", "--dut", "no-such-dut-program --x")
    assert r.returncode == 2 and "not found" in r.stderr and "no-such-dut-program" in r.stderr
    assert s is None and not (tmp_path / "run" / "plant.mcap").exists()


def test_a_dut_that_crashes_is_named_with_its_status_and_stderr(tmp_path):
    crash = "{python} -c 'import sys; print(\"dut boom\", file=sys.stderr); sys.exit(3)'"
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "1", "--dut", crash)
    assert r.returncode == 2, r.stdout + r.stderr          # could not be judged
    assert s["dut"]["exit_status"] == 3 and "dut boom" in s["dut"]["stderr_tail"]
    assert "before every drive was in OPERATION ENABLED" in s["dut"]["error"]
    assert (tmp_path / "run" / "run.mcap").exists() and s["plant"]["exit_status"] == 0
    assert processes_with(str(tmp_path)) == []


def test_a_dut_that_never_enables_and_ignores_sigterm_is_killed_and_named(tmp_path):
    scenario = tmp_path / "s.toml"
    stubborn = (f"{sys.executable} -c \"import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                f"print('{tmp_path}', flush=True); time.sleep(120)\"")
    scenario.write_text(f"[dut]\ncommand = {json.dumps(stubborn)}\nready_timeout_s = 1.0\nstop_grace_s = 0.5\n")
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "1", "--scenario", str(scenario))
    assert r.returncode == 2, r.stdout + r.stderr
    d = s["dut"]
    assert "within 1 s" in d["error"] and d["stopped_by_bench"] and d["killed"]
    assert d["exit_status"] == -9
    assert (tmp_path / "run" / "run.mcap").exists()
    assert processes_with(str(tmp_path)) == []


def test_a_dut_given_by_option_takes_its_settings_from_set(tmp_path):
    """--dut names the program, --set dut.… its settings (a [dut] without a command is settings alone)."""
    stubborn = (f"{sys.executable} -c \"import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                f"print('{tmp_path}', flush=True); time.sleep(120)\"")
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "1", "--dut", stubborn,
                 "--set", "dut.ready_timeout_s=1.0", "--set", "dut.stop_grace_s=0.5")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "within 1 s" in s["dut"]["error"] and s["dut"]["killed"]   # the defaults: 30 s, 5 s
    assert processes_with(str(tmp_path)) == []


def test_dut_settings_without_a_dut_are_refused_before_anything_starts(tmp_path):
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "1", "--set", "dut.ready_timeout_s=5")
    assert r.returncode == 2 and "--dut" in r.stderr and "dut.command" in r.stderr, r.stdout + r.stderr
    assert s is None and not (tmp_path / "run" / "plant.mcap").exists()


def test_the_dut_section_is_checked_field_by_field():
    assert scenario_from_dict({"dut": {"command": "a {rate}"}}).dut.command == ("a", "{rate}")
    settings = scenario_from_dict({"dut": {"ready_timeout_s": 60.0}}).dut   # its command from --dut
    assert settings.command == () and settings.ready_timeout_s == 60.0
    with pytest.raises(ScenarioError, match=r"dut\.ready_timeout_s"):
        scenario_from_dict({"dut": {"ready_timeout_s": 0.0}})
    for bad, field in (({"command": []}, "dut.command"), ({"command": "x", "env": {"A": 1}}, "dut.env"),
                       ({"command": "x", "ready_timeout_s": 0.0}, "dut.ready_timeout_s"),
                       ({"command": "x", "stop_grace_s": -1.0}, "dut.stop_grace_s"),
                       ({"command": "x", "colour": 1}, "dut.colour")):
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            scenario_from_dict({"dut": bad})


def test_an_unknown_placeholder_is_named():
    from tools.bench.dut import DutError, fill

    assert fill(["x", "{rate}", "{{literal}}"], {"rate": "500"}) == ["x", "500", "{literal}"]
    with pytest.raises(DutError, match="unknown placeholder 'bogus'"):
        fill(["{bogus}"], {"rate": "500"})


# ----------------------------------------------------------------- the judge on a trace of known timing
def _truth(t: float, ns: int, states: list[str], tau=(0.0, 0.0), target=(0, 0), pose=None) -> dict:
    x, y, th = pose if pose is not None else (math.sin(t), 1 - math.cos(t), t)   # on the reference
    return {"t": t, "x": x, "y": y, "theta": th, "v": 1.0, "omega": 1.0, "tau_cmd": list(tau),
            "target_permille": list(target), "drive_states": states, "sample_time_ns": ns}


OE, SO = "OPERATION ENABLED", "SWITCHED ON"


def test_the_judge_measures_a_trace_whose_timing_it_was_given():
    judge = PlantJudge(Scenario(), duration=None, nodes=(1, 2))
    t0 = 5_000_000_000
    syncs = [t0 + k * 1_000_000 for k in range(-2, 101)]       # 1 ms period; two before time zero
    ids, times = [], []
    for k, s in enumerate(syncs):
        ids.append(0x080)
        times.append(s)
        if k != 50:                                           # cycle 50: no RPDO of drive 2
            ids.append(0x202)
            times.append(s + 300_000)
        ids.append(0x201)
        times.append(s + 200_000 + (k % 2) * 100_000)         # 200 or 300 µs after its SYNC
    judge.add_frames(ids, times)
    truth = [_truth(0.0, syncs[0], [SO, SO], target=(5, 0)), _truth(0.0, syncs[1], [SO, SO])]
    for k in range(101):
        t = k * 1e-3
        states = [OE, OE] if k < 60 else [SO, SO]
        # zero torque from k = 56 while still enabled: safe only once no drive is enabled either (k = 60)
        truth.append(_truth(t, syncs[k + 2], states, tau=(1.0, -1.0) if k < 56 else (0.0, 0.0),
                            target=(7, 7) if k < 62 else (0, 0)))
    judge.add("/plant/truth", truth)
    judge.add("/plant/injection", [{"kind": "drive_fault", "t": 0.055, "detail": "drive 1"},
                                   {"kind": "drop_tx", "t": 0.01, "detail": ""}])
    v = judge.plant_view()
    assert v["time_zero_s"] == 0.0 and v["cycles"] == 101
    assert v["sync_period_us"]["p50"] == pytest.approx(1000.0) and v["sync_period_us"]["std"] == pytest.approx(0.0)
    assert v["rpdo_after_sync_us"]["1"]["max"] == pytest.approx(300.0)
    assert v["rpdo_after_sync_us"]["1"]["p50"] in (pytest.approx(200.0), pytest.approx(300.0))
    assert v["rpdo_after_sync_us"]["2"]["p99"] == pytest.approx(300.0)
    assert v["cycles_without_rpdo"] == 1                     # the interval after SYNC 50 (cycle 48 from zero)
    # target torque 7 ‰ reached the drives at the first two SYNCs out of OPERATION ENABLED (k = 60,
    # 61): the first was sent before the master could know (its TPDO still said enabled), the second
    # after; the 5 ‰ before time zero is the bring-up's, not judged
    assert v["torque_outside_operation_enabled"] == 1
    # fault at 55 ms; safe (no drive enabled, zero torque) from 60 ms on; a frame effect is no timed fault
    assert set(v["time_to_safe_state_ms"]) == {"drive_fault"}
    assert v["time_to_safe_state_ms"]["drive_fault"]["ms"] == pytest.approx(5.0)
    m = judge.metrics()
    assert m["final_error_norm"] == pytest.approx(0.0, abs=1e-12)   # on the reference throughout
    assert m["max_abs_torque_nm"] == pytest.approx(1.0)


def test_the_judge_measures_the_error_against_the_reference():
    """A robot held 0.5 m beside the start of the circle: |e| is that distance (θ on the reference)."""
    judge = PlantJudge(Scenario(), nodes=(1, 2))
    judge.add("/plant/truth", [_truth(k * 0.01, k, [OE, OE], pose=(0.0, -0.5, 0.0)) for k in range(3)])
    m = judge.metrics()
    ref_x, ref_y = math.sin(0.02), 1 - math.cos(0.02)
    e = math.hypot(ref_x, ref_y + 0.5)
    # at t = 0.02: θ_r = 0.02, so |e| = sqrt(e1² + e2² + e3²) with e3 = 0.02
    assert m["final_error_norm"] == pytest.approx(math.sqrt(e * e + 0.02 ** 2))


def test_a_run_that_never_enabled_is_not_judged():
    judge = PlantJudge(Scenario(), nodes=(1, 2))
    judge.add("/plant/truth", [_truth(0.0, k, [SO, OE]) for k in range(5)])
    assert "never" in judge.metrics()["error"] and judge.plant_view()["time_zero_s"] is None


# ----------------------------------------------------------------- a campaign over a DUT
DUT_CAMPAIGN = """
[campaign]
name = "dut"
mode = "lockstep"
rate = 250.0
duration = 2.0
dut = "{python} examples/dut_canopen.py"

[[case]]
name = "clean"

[[case]]
name = "drive fault"
set = { "injection.drive_fault_node" = 1, "injection.drive_fault_time_s" = 1.0 }
expect = "safe_stop"
within_ms = 20.0

[[case]]
name = "drive fault, too strict"
set = { "injection.drive_fault_node" = 2, "injection.drive_fault_time_s" = 1.0 }
expect = "safe_stop"
within_ms = 1.0

[[criterion]]
metric = "plant_view.cycles_without_rpdo"
max = 0
"""


def test_a_campaign_judges_the_dut_case_by_case(tmp_path):
    """At 250 Hz in lockstep a master that reacts to the fault in the next cycle is safe one period
    (4 ms) after it: within 20 ms, not within 1 ms."""
    camp = tmp_path / "dut.toml"
    camp.write_text(DUT_CAMPAIGN, encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "tools.cli", "campaign", str(camp), "--out", str(tmp_path / "c"),
                        "--jobs", "1", "--no-report"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    doc = json.loads((tmp_path / "c" / "campaign.json").read_text())
    by = {c["name"]: c for c in doc["cases"]}
    assert by["clean"]["verdict"] == "pass", by["clean"]
    assert by["drive fault"]["verdict"] == "pass", by["drive fault"]
    assert "drive_fault" in by["drive fault"]["message"]
    assert by["drive fault, too strict"]["verdict"] == "fail"
    assert "above within_ms 1" in by["drive fault, too strict"]["message"]
    assert r.returncode == 1, r.stdout + r.stderr   # one case failed
    assert doc["dut"] == ["{python}", "examples/dut_canopen.py"]
    assert 'name="dut" value="{python} examples/dut_canopen.py"' in (tmp_path / "c" / "junit.xml").read_text()


def test_a_dut_campaign_refuses_the_built_in_firmwares_fault_expectation():
    from tools.campaign.file import CampaignError, parse_campaign

    doc = {"campaign": {"name": "x", "dut": "prog"}, "case": [{"name": "f", "expect": "fault"}]}
    with pytest.raises(CampaignError, match="safe_stop"):
        parse_campaign(doc)
    with pytest.raises(CampaignError, match="within_ms"):
        parse_campaign({"campaign": {"name": "x", "dut": "prog"}, "case": [{"name": "f", "expect": "safe_stop"}]})
    camp = parse_campaign({"campaign": {"name": "x", "dut": "prog {rate}"}, "case": [{"name": "c"}]})
    args = camp.cases[0].bench_args(camp)
    assert shlex.split(args[args.index("--dut") + 1]) == ["prog", "{rate}"]
    assert camp.cases[0].scenario.dut.command == ("prog", "{rate}")   # part of the case's id


FLOOD = r"""
import os, can
bus = can.Bus(interface="udp_multicast", channel=os.environ["WMR_HIL_CHANNEL"],
              port=int(os.environ["WMR_HIL_PORT"]), hop_limit=0, fd=False)
print("flooding", flush=True)
while True:   # until the bench stops it: unknown ids and a malformed RPDO, as fast as it can
    bus.send(can.Message(arbitration_id=0x123, data=b"\xff" * 8, is_extended_id=False))
    bus.send(can.Message(arbitration_id=0x201, data=b"\x01", is_extended_id=False))
"""


def test_a_dut_that_floods_the_bus_leaves_the_plant_standing(tmp_path):
    script = tmp_path / "flood.py"
    script.write_text(FLOOD, encoding="utf-8")
    scenario = tmp_path / "s.toml"
    # the DUT floods from its start until the bench gives up on it: 10 s, many times its start-up
    # (python and python-can: ~0.3 s on a quiet host, seconds on a loaded one, when 2 s saw no frame)
    scenario.write_text(f"[dut]\ncommand = [\"{{python}}\", \"{script}\"]\nready_timeout_s = 10.0\n"
                        "stop_grace_s = 1.0\n", encoding="utf-8")
    r, s = bench(tmp_path, "--mode", "lockstep", "--duration", "1", "--scenario", str(scenario))
    assert r.returncode == 2, r.stdout + r.stderr            # never enabled a drive: not judged
    assert "within 10 s" in s["dut"]["error"] and s["dut"]["stopped_by_bench"]
    plant = s["plant"]
    assert plant["exit_status"] == 0
    assert plant["unknown_id"] > 0 and plant["malformed"] > 0   # counted and dropped, the plant stood
    from runlog.reader import read_part

    assert read_part(tmp_path / "run" / "run.mcap").complete
    assert processes_with(str(tmp_path)) == []


def test_a_dut_run_is_live_with_the_reference_and_the_judges_error(tmp_path):
    """--live with --dut: the plant's topics through its tap, and what the judge adds from them."""
    pytest.importorskip("foxglove")
    from tools.live.client import Watcher

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "bench", "--transport", "udp_multicast", "--quiet",
                             "--mode", "lockstep", "--duration", "8", "--rate", "250", "--out", str(out),
                             "--live", "--live-port", "0", "--live-wait", "60", "--dut", EXAMPLE],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()
    assert first.startswith("live: "), first + proc.stderr.read()
    url = first.split()[4]
    assert proc.stdout.readline().startswith("live: waiting")
    watcher = Watcher(url).start()
    try:
        rest, err = proc.communicate(timeout=240)
    finally:
        seen = watcher.stop()
    assert proc.returncode == 0, rest + err
    topics = {t for t, _, _ in seen["messages"]}
    assert {"/plant/truth", "/judge/error", "/reference", "/reference/pose"} <= topics, topics
    errors = [json.loads(p) for t, _, p in seen["messages"] if t == "/judge/error"]
    # the example tracks: from 1.56 m off at the start the live error comes down (the taps forward
    # about 50 a second of wall time, so a fast lockstep run shows a few points of its path)
    assert errors[-1]["t"] > errors[0]["t"] and errors[-1]["norm"] < 0.5 * errors[0]["norm"], errors
    summary = json.loads((out / "summary.json").read_text())
    assert summary["live"]["judge_published"] >= 3 * len(errors)


def test_a_dut_run_replays_with_the_plants_topics_and_the_duts_log(tmp_path):
    """``wmr-hil replay`` of a DUT run: the plant's topics and the DUT's own log channel."""
    pytest.importorskip("foxglove")
    from tools.live.client import Watcher

    r, _ = bench(tmp_path, "--mode", "lockstep", "--duration", "2", "--rate", "250", "--dut", EXAMPLE)
    assert r.returncode == 0, r.stdout + r.stderr
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "replay", str(tmp_path / "run" / "run.mcap"),
                             "--speed", "4", "--live-port", "0", "--wait", "30"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("replay: "), line + proc.stderr.read()
    watcher = Watcher(line.split(" on ")[1].split(",")[0]).start()
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        seen = watcher.stop()
    assert proc.returncode == 0, err
    topics = {c["topic"] for c in seen["channels"].values()}
    assert {"/plant/truth", "/can/frames", "/dut/log"} <= topics, topics
    assert not topics & {"/firmware/cycle", "/controller/state"}   # no built-in firmware in this run


def test_the_example_dut_imports_nothing_of_this_project():
    """examples/dut_canopen.py is what a user brings: canopen, python-can and the standard library."""
    import ast

    tree = ast.parse((ROOT / "examples" / "dut_canopen.py").read_text(encoding="utf-8"))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            roots.add(node.module.split(".")[0])
    project = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    assert project and not roots & project, roots & project
    assert {"canopen", "can"} <= roots
