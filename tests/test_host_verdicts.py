"""Real-time verdicts that name the host: the host's stalls past the supervision's budget are counted
and named in every real-time summary, and a campaign calls a failure taken under them ``error: host``.

The stall of the integration test is made by the test (SIGSTOP of the firmware for 0.4 s, four
times the budget), so what it asserts holds on a loaded host too: a host's own stalls can only add.
Its supervision windows are widened to 100 ms so that a loaded host's own holds (tens of ms) do not
end the run before the test's stall.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.analysis.histogram import BIN_NS, StreamHistogram
from tools.bench.launch import Pair
from tools.bench.run import build_summary, exit_status, host_condition, stall_budget_ns
from tools.campaign.file import Criterion
from tools.campaign.run import judge
from tools.scenario import Scenario, scenario_from_dict


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-10**9, 10**9), min_size=1, max_size=300), st.integers(-10**9, 10**9))
def test_count_above_counts_the_values_above_a_threshold(values, threshold):
    h = StreamHistogram()
    h.add(np.array(values, np.int64))
    exact = sum(v > threshold for v in values)
    # to the bin resolution: values within a bin (or 0.05 % far out) of the threshold may go either way
    slack = sum(abs(v - threshold) <= max(BIN_NS, abs(threshold) * 1e-3) for v in values)
    assert abs(h.count_above(threshold) - exact) <= slack


def test_the_stall_budget_is_the_loss_window_less_two_periods():
    sc = Scenario()   # firmware.tpdo_loss_ms = 20
    assert stall_budget_ns(sc, 1000.0) == 18e6
    assert stall_budget_ns(sc, 500.0) == 16e6
    assert stall_budget_ns(sc, 100.0) == 10e6        # never below one period
    wide = scenario_from_dict({"firmware": {"tpdo_loss_ms": 50.0}})
    assert stall_budget_ns(wide, 1000.0) == 48e6


def test_the_host_condition_names_each_process_that_stalled():
    calm = host_condition({"budget_us": 18000.0, "firmware_wake": 0, "firmware_wake_max_us": 900.0,
                           "plant_latch": 0, "plant_latch_max_us": 300.0}, 1e6)
    assert not calm["stalled"] and calm["stall"] is None
    both = host_condition({"budget_us": 18000.0, "firmware_wake": 2, "firmware_wake_max_us": 31000.0,
                           "plant_latch": 1, "plant_latch_max_us": 25000.0}, 1e6)
    assert both["stalled"]
    assert "firmware woke up to 31.0 ms late (2 cycle(s) past 18.0 ms)" in both["stall"]
    assert "plant answered a SYNC up to 25.0 ms" in both["stall"]
    plant_only = host_condition({"budget_us": 18000.0, "firmware_wake": 0, "firmware_wake_max_us": 100.0,
                                 "plant_latch": 3, "plant_latch_max_us": 40000.0}, 1e6)
    assert plant_only["stalled"] and "firmware" not in plant_only["stall"]


CALM = {"budget_us": 18000.0, "firmware_wake": 0, "firmware_wake_max_us": 900.0, "plant_latch": 0,
        "plant_latch_max_us": 300.0}


@pytest.mark.parametrize("leg, hosts", [("firmware read", True), ("plant wake-up", True), ("SYNC transport", True),
                                        ("transport", True), ("plant compute", False), (None, False)])
def test_a_late_streak_fault_is_the_hosts_when_a_host_leg_made_it(leg, hosts):
    """A FAULT's late streak whose delays were mostly the processes' wake-ups and reads or the
    kernel's delivery is the host's; one whose delays were the plant's work (where an injected TPDO
    delay falls) or that has no leg is the controller's to answer for."""
    fault = {"drive": 2, "cycle": 700, "streak": {"cycles": 11}}
    if leg is not None:
        fault["leg"] = leg
    host = host_condition(CALM, 2e6, fault)
    assert host["stalled"] is hosts
    if hosts:
        assert host["stall"] == (f"drive 2 answered late for 11 cycles, most of each delay in the {leg} "
                                 "(the host's scheduling, not the plant's work)")
    assert not host_condition(CALM, 2e6, None)["stalled"]


def test_a_tpdo_late_by_the_hosts_share_alone_makes_the_runs_timing_the_hosts():
    calm = host_condition(CALM, 2e6, None, {"count": 40, "budget_us": 1200.0, "host_late": 0})
    assert not calm["stalled"] and calm["host_late_tpdos"] == 0
    host = host_condition(CALM, 2e6, None, {"count": 40, "budget_us": 1200.0, "host_late": 3})
    assert host["stalled"] and host["host_late_tpdos"] == 3
    assert host["stall"] == ("3 TPDO(s) late by the host's share alone (on time on the modelled bus: their "
                             "injected delays within the 1.20 ms TPDO wait)")
    assert host_condition(CALM, 2e6)["host_late_tpdos"] == 0    # a log without late TPDOs


def _summary(stalled: bool, max_torque: float, mode: str = "RUNNING") -> dict:
    """A real-time summary as the bench writes it, only the keys the verdict reads."""
    return {"firmware": {"exit_status": 0, "mode": mode, "cause": None, "reason": ""},
            "plant": {"exit_status": 0}, "recovered": {}, "stopped_by_signal": None,
            "metrics": {"max_abs_torque_nm": max_torque},
            "host": {"stalled": stalled, "stall": "the firmware woke up to 31.0 ms late" if stalled else None}}


def test_a_failure_under_a_stalled_host_is_the_hosts_and_a_pass_stays_a_pass(tmp_path):
    limit = [Criterion("metrics.max_abs_torque_nm", max=5.0)]
    run = {"exit_status": 0}
    assert judge("complete", limit, run, _summary(False, 7.0), tmp_path)["verdict"] == "fail"
    spoiled = judge("complete", limit, run, _summary(True, 7.0), tmp_path)
    assert spoiled["verdict"] == "error" and spoiled["error_kind"] == "host"
    assert "31.0 ms late" in spoiled["message"] and "above max 5" in spoiled["message"]
    assert judge("complete", limit, run, _summary(True, 3.0), tmp_path)["verdict"] == "pass"
    lockstep = _summary(False, 7.0)
    lockstep["host"] = None                             # lockstep: the host's clock decides nothing
    assert judge("complete", limit, run, lockstep, tmp_path)["verdict"] == "fail"


def test_a_stall_of_the_firmware_is_named_and_the_fault_it_caused_is_the_hosts(tmp_path):
    moving = threading.Event()

    def progress(t: float, mode: str) -> None:
        if t >= 0.5:
            moving.set()

    wide = ("firmware.tpdo_loss_ms=100", "firmware.sync_watchdog_ms=100")
    with Pair(tmp_path, mode="realtime", duration=3.0, rate=500, progress=progress, overrides=wide) as pair:
        if not moving.wait(60):
            pytest.fail(f"the run ended before 0.5 s: {pair.stop().firmware.get('reason')!r}\n"
                        f"{pair.result.firmware_stderr[-1500:]}")
        os.kill(pair.firmware.pid, signal.SIGSTOP)
        time.sleep(0.4)                                 # four times the 96 ms budget at 500 Hz
        os.kill(pair.firmware.pid, signal.SIGCONT)
        assert pair.wait(120)
    sc = scenario_from_dict({"firmware": {"tpdo_loss_ms": 100.0, "sync_watchdog_ms": 100.0}})
    summary = build_summary(pair.result, sc, "realtime", 500.0, 1e6, tmp_path, 3.0)
    host = summary["host"]
    assert host["stall_budget_us"] == 96000.0
    assert host["stalled"] and host["firmware_wake_stalls"] >= 1
    assert host["firmware_wake_max_us"] >= 390_000     # the stop less at most one period's sleep
    assert "the firmware woke up" in host["stall"]
    # the drives saw no SYNC for 400 ms (their SYNC watchdog: 100 ms) and faulted the run
    assert summary["firmware"]["mode"] == "FAULT" or summary["firmware"]["cause"], summary["firmware"]
    verdict = judge("complete", [], {"exit_status": exit_status(summary)}, summary, tmp_path)
    assert verdict["verdict"] == "error" and verdict["error_kind"] == "host", verdict


def test_host_errors_are_run_again_and_counted(tmp_path, monkeypatch):
    """``--retry-host-errors``: only the cases the host spoiled run again, their last record counts."""
    from tools.campaign import commands, executors
    from tools.campaign.file import parse_campaign
    from tools.campaign.outputs import counts

    camp = parse_campaign({"campaign": {"name": "h", "mode": "realtime", "duration": 0.5},
                           "case": [{"name": n, "seed": i} for i, n in enumerate("abc")]})
    ids = [c.case_id for c in camp.cases]
    first = [{"case_id": ids[0], "verdict": "pass"}, {"case_id": ids[1], "verdict": "error", "error_kind": "host"},
             {"case_id": ids[2], "verdict": "error", "error_kind": "host"}]
    assert counts(first)["host"] == 2
    ran = []

    def run_cases(specs, camp, out, ex, on_event=None):
        ran.append([s.name for s in specs])
        # b passes when run again; c is spoiled again each time
        return [{"case_id": s.case_id, "verdict": "pass" if s.name == "b" else "error", "error_kind":
                 None if s.name == "b" else "host"} for s in specs]

    monkeypatch.setattr(executors, "run_cases", run_cases)
    final = {r["case_id"]: r for r in commands.retry_host_errors(first, camp, tmp_path, None, 3)}
    assert ran == [["b", "c"], ["c"], ["c"]]
    assert final[ids[0]]["verdict"] == "pass" and "host_retries" not in final[ids[0]]
    assert final[ids[1]]["verdict"] == "pass" and final[ids[1]]["host_retries"] == 1
    assert final[ids[2]]["error_kind"] == "host" and final[ids[2]]["host_retries"] == 3


def test_a_real_time_campaign_names_its_host_in_the_report(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    camp = tmp_path / "rt.toml"
    camp.write_text('[campaign]\nname = "rt"\nmode = "realtime"\nduration = 0.5\nrate = 250.0\n\n'
                    '[[case]]\nname = "clean"\n', encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "tools.cli", "campaign", str(camp), "--out", str(tmp_path / "o"),
                        "--jobs", "1", "--retry-host-errors", "1"], cwd=root, capture_output=True, text=True,
                       timeout=300)
    doc = json.loads((tmp_path / "o" / "campaign.json").read_text())
    assert set(doc["host"]["checks"]) >= {"preempt_rt", "cpus", "sched_fifo"}
    assert "cyclictest" in doc["host"]                    # its figures, or why it could not run
    assert "host" in doc["counts"]
    page = (tmp_path / "o" / "report.html").read_text()
    assert "<h2>Host</h2>" in page and "spoiled by the host" in page
    case = doc["cases"][0]
    summary = json.loads((tmp_path / "o" / "cases" / case["case_id"] / "summary.json").read_text())
    assert summary["host"]["stall_budget_us"] == 12000.0   # 20 ms less two 4 ms periods
    assert r.returncode in (0, 1, 2), r.stderr
