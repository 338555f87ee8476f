"""The firmware against the real plant process over udp_multicast: the paper scenario in
lockstep agrees with the in-process digital simulation; every fault path ends in FAULT with zero
torque on the wire; SIGTERM leaves both drives disabled."""

import functools
import threading

import numpy as np
import pytest

from tools.bench.launch import Pair
from tools.bench.launch import run_pair as run_bench
from tools.scenario import apply_override, scenario_from_dict
from tools.tracking.metrics import compute_metrics
from tools.tracking.simulation import run_simulation

PERIOD_CYCLES_PER_S = 1000


@functools.cache
def digital_reference():
    data = {}
    apply_override(data, "simulation.actuation_delay=0.001")  # synchronous RPDO: one period
    return run_simulation(scenario_from_dict(data))


def test_paper_scenario_in_lockstep_matches_the_digital_simulation(tmp_path):
    # a loaded host may hold the plant's answer past the 0.1 s lockstep wait (then predicted through,
    # which is not the simulation's step) or a heartbeat (wall clock) past its timeout: wait longer here
    run = run_bench(tmp_path, "firmware.lockstep_tpdo_timeout_s=2", "firmware.drive_heartbeat_timeout_ms=5000",
                    "firmware.master_heartbeat_timeout_ms=5000", "firmware.lockstep_sync_watchdog_ms=5000",
                    duration=20.0, timeout=300)
    assert run.firmware_status == 0, run.firmware_stderr
    assert run.firmware["mode"] == "STOPPED" and run.firmware["missing_tpdo"] == 0
    truth = {round(r["t"] * 1e6): r for r in run.topic(run.plant_part, "/plant/truth")}
    sim = digital_reference()
    diffs = []
    for i, t in enumerate(sim["t"]):
        r = truth[round(t * 1e6)]
        diffs.append(max(abs(r["x"] - sim["x"][i]), abs(r["y"] - sim["y"][i]), abs(r["theta"] - sim["theta"][i])))
    # the same physics, controller, quantisation and pipeline: agreement to round-off (measured 4.6e-12)
    assert max(diffs) < 1e-9
    m = compute_metrics(sim)
    assert m["rms_error_tail"] == pytest.approx(2.75e-4, rel=0.05)  # the floor both reach
    state = run.topic(run.firmware_part, "/controller/state")
    assert len(state) == 20001 and state[0]["t"] == 0.0 and state[-1]["t"] == pytest.approx(20.0)


def _stamp_ns(record):
    return record["header"]["stamp"]["sec"] * 10**9 + record["header"]["stamp"]["nsec"]


def _rpdo_torques_after(run, t_fault_ns):
    """(controlword, torque) of each RPDO the drives received that the firmware sent after the fault.

    Which RPDOs were sent after the fault is the firmware's own record (its send times and its
    FAULT are stamped by one clock in one process); the plant's receive time cannot say it: a plant
    the host stalls reads an RPDO sent before the fault after the firmware logged the fault (its
    torque not zero) — a race between two processes. The plant receives each id's RPDOs in the
    order sent, so those after the first ``sent before the fault`` of that id are the ones."""
    sent = [f for f in run.topic(run.firmware_part, "/can/frames") if f["direction"] == "tx"]
    received = [f for f in run.topic(run.plant_part, "/can/frames") if f["direction"] == "rx"]
    out = []
    for cob_id in (0x201, 0x202):
        before = sum(1 for f in sent if f["id"] == cob_id and _stamp_ns(f) <= t_fault_ns)
        for f in [f for f in received if f["id"] == cob_id][before:]:
            data = bytes(f["data"])
            out.append((_stamp_ns(f), int.from_bytes(data[:2], "little"),
                        int.from_bytes(data[2:4], "little", signed=True)))
    return [(cw, torque) for _, cw, torque in sorted(out)]


def _assert_faulted(run, cause_part):
    assert run.firmware_status == 1, run.firmware_stderr
    assert run.firmware["cause"] and cause_part in run.firmware["cause"], run.firmware
    assert f"FAULT: {run.firmware['cause']}" in run.firmware_stderr
    log = run.topic(run.firmware_part, "/firmware/log")
    t_fault = next(r["timestamp"]["sec"] * 10**9 + r["timestamp"]["nsec"] for r in log if "-> FAULT" in r["message"])
    after = _rpdo_torques_after(run, t_fault + 1)
    # every RPDO the drives received after the fault: zero torque, quick stop (then disable voltage)
    assert after and all(torque == 0 for _, torque in after)
    assert after[0][0] in (0x0002, 0x0000)
    return t_fault


def test_a_gap_longer_than_the_sample_stamps_wrap_keeps_trajectory_time(tmp_path):
    # the drives' sample stamps are 16-bit µs: they wrap at 65.536 ms. Drive 1 stops answering for
    # 100 ms (plant time, lockstep: 100 cycles of 1 ms) inside a 200 ms window: predicted through,
    # and the first sample after it must advance trajectory time by 100 ms, not by 100 − 65.536 ms
    run = run_bench(tmp_path, "injection.stop_tpdo_node=1", "injection.stop_tpdo_time_s=0.5",
                    "injection.stop_tpdo_duration_s=0.1", "firmware.tpdo_loss_ms=200",
                    "firmware.lockstep_tpdo_timeout_s=0.005", duration=1.0)
    assert run.firmware_status == 0, run.firmware_stderr
    gaps = [g for g in run.topic(run.firmware_part, "/firmware/gap") if g["node"] == 1]
    longest = max(gaps, key=lambda g: g["length_us"])
    assert 95 <= longest["cycles_predicted"] <= 105
    state = run.topic(run.firmware_part, "/controller/state")
    t = [r["t"] for r in state]
    steps = np.diff(t)
    assert steps.min() > 0
    # the jump over the gap: its cycles at 1 ms each (one cycle's sample delay either side)
    assert steps.max() == pytest.approx((longest["cycles_predicted"] + 1) * 1e-3, abs=1.5e-3)


def test_missing_tpdo_is_predicted_through_then_faults_after_the_loss_window(tmp_path):
    from firmware_sim.config import TPDO_LOSS_MS

    run = run_bench(tmp_path, "injection.stop_tpdo_node=1", "injection.stop_tpdo_time_s=0.5")
    # lockstep measures the loss in bench time: the first cycle past the window (1 ms periods) faults
    cycles_past = int(TPDO_LOSS_MS) + 1
    _assert_faulted(run, f"drive 1: no TPDO for {cycles_past:.1f} ms ({cycles_past} cycles predicted; "
                         f"limit {TPDO_LOSS_MS:g} ms)")
    cycles = run.topic(run.firmware_part, "/firmware/cycle")
    state = run.topic(run.firmware_part, "/controller/state")
    # the last measured controller state is before the stop; the cycles after it were predicted
    assert state[-1]["t"] == pytest.approx(0.499, abs=0.002)
    # the gap open at the fault (a loaded host may have caused short ones before it, predicted through)
    gaps = run.topic(run.firmware_part, "/firmware/gap")
    last = gaps[-1]
    assert (last["node"], last["cycles_predicted"], last["length_us"], last["cause"]) == (
        1, cycles_past, cycles_past * 1000, "missing")
    assert all(g["length_us"] <= TPDO_LOSS_MS * 1000 for g in gaps[:-1])
    first = next(c["cycle"] for c in cycles if c["sync_sent_ns"] == last["t_ns"])
    assert first > 0 and run.firmware["fault_cycle"] == first + cycles_past - 1
    assert all(1 in c["missing_tpdo"] for c in cycles if first <= c["cycle"] <= run.firmware["fault_cycle"])
    assert run.firmware["gaps"]["count"] == len(gaps) and run.firmware["gaps"]["first"] == gaps[:20]


def test_drive_fault_statusword_and_emcy(tmp_path):
    run = run_bench(tmp_path, "injection.drive_fault_node=2", "injection.drive_fault_time_s=0.3")
    # EMCY 0x5000 and the TPDO with the fault bit arrive in the same cycle; the statusword is checked first
    _assert_faulted(run, "drive 2 statusword 0x0208: fault bit set")
    assert run.firmware["emcy"] == 1
    state = run.topic(run.firmware_part, "/controller/state")
    assert state[-1]["t"] == pytest.approx(0.299, abs=0.002)  # FAULT in the cycle the drive faulted
    assert run.plant["faulted"] == [2]


def test_emcy_alone_faults(tmp_path):
    # a node floods 0x081 (drive 1's EMCY id) with error code 0x0101: FAULT on the first one
    run = run_bench(tmp_path, "injection.babble_id=0x081", "injection.babble_rate_hz=50",
                    "injection.babble_start_s=0.2")
    _assert_faulted(run, "EMCY 0x0101 from drive 1")


def test_lost_drive_heartbeat(tmp_path):
    run = run_bench(tmp_path, "injection.stop_heartbeat_node=2", "injection.stop_heartbeat_time_s=0.1",
                    duration=5.0)
    _assert_faulted(run, "drive 2 heartbeat lost")


def test_stale_repeated_tpdo(tmp_path):
    run = run_bench(tmp_path, "injection.repeat_tpdo_node=2", "injection.repeat_tpdo_time_s=0.4")
    _assert_faulted(run, "drive 2: stale TPDO (sample time stamp repeated) for 21.0 ms")
    assert run.firmware["stale_tpdo"] >= 21
    gaps = run.topic(run.firmware_part, "/firmware/gap")
    assert [(g["node"], g["cause"]) for g in gaps] == [(2, "stale")]


def test_nan_in_the_control_path(tmp_path):
    run = run_bench(tmp_path, "firmware.nan_test_time_s=0.25")
    _assert_faulted(run, "non-finite value in the control path at t = 0.2500 s")
    state = run.topic(run.firmware_part, "/controller/state")
    assert state[-1]["t"] == pytest.approx(0.249, abs=1e-9)   # the NaN cycle sent no torque


def test_sigterm_leaves_both_drives_disabled(tmp_path):
    # stopped once the firmware reports 0.5 s of trajectory (an event, not a wall-clock wait: a slow
    # bring-up on a loaded host would otherwise stop it before the drives were ever enabled)
    running = threading.Event()
    with Pair(tmp_path, duration=60.0, rate=1000.0,
              progress=lambda t, mode: running.set() if t >= 0.5 else None) as pair:
        assert running.wait(120.0), "the firmware never reported 0.5 s of trajectory"
        pair.request_stop("test")
        assert pair.wait(120.0)
    run = pair.result
    assert run.firmware_status == 0, run.firmware_stderr
    assert "stopped by signal" in run.firmware_stderr
    assert run.firmware["drives"] == {"1": "SWITCH ON DISABLED", "2": "SWITCH ON DISABLED"}
    assert {n: d["state"] for n, d in run.plant["drives"].items()} == {"1": "SWITCH ON DISABLED",
                                                                      "2": "SWITCH ON DISABLED"}
    assert all(d["nmt"] == 4 for d in run.plant["drives"].values())   # NMT stopped
    assert 0.5 < run.firmware["t"] < 59.0   # stopped by the signal, well before the end
    assert np.isfinite(run.firmware["t"])


def test_lockstep_waits_for_a_plant_the_host_stalled(tmp_path):
    """Lockstep has no deadline: a plant stopped for 0.7 s (SIGSTOP, as a loaded host or VM stalls a
    process) is waited for (``lockstep_answer_timeout_s`` widened to 2 s here, and
    ``lockstep_tpdo_timeout_s`` too: the stop may fall between a SYNC's two TPDOs), its answer is that
    cycle's sample — nothing is predicted through — and no heartbeat is lost: a heartbeat is lost
    in lockstep when it is late (400 ms the drives', 500 ms the master's) on the clock and in bench
    time, which the stall stops too."""
    import os
    import signal
    import time

    # the stall must fall on the cycles, not on the bring-up: it starts once the firmware reports
    # 0.5 s of trajectory (an event; a fixed 1 s sleep fell on a bring-up that a loaded host made slow)
    running = threading.Event()
    with Pair(tmp_path, mode="lockstep", duration=10.0, rate=1000,
              overrides=("firmware.lockstep_answer_timeout_s=2", "firmware.lockstep_tpdo_timeout_s=2"),
              progress=lambda t, mode: running.set() if t >= 0.5 else None) as pair:
        assert running.wait(120), "the firmware never reported 0.5 s of trajectory"
        os.kill(pair.plant.pid, signal.SIGSTOP)
        time.sleep(0.7)   # the stall under test (how long the plant is stopped), not a wait for an event
        os.kill(pair.plant.pid, signal.SIGCONT)
        assert pair.wait(120)
    run = pair.result
    assert run.firmware["cause"] is None, run.firmware_stderr[-2000:]   # no FAULT (a faulted run ends STOPPED too)
    assert run.firmware["mode"] == "STOPPED"
    cycles = run.topic(run.firmware_part, "/firmware/cycle")
    waits = [max(t for t in c["tpdo_rx_ns"] if t is not None) - c["sync_sent_ns"] for c in cycles
             if any(t is not None for t in c["tpdo_rx_ns"])]
    assert max(waits) > 0.6e9            # the stall fell on a cycle that waited for its answer
    assert run.firmware["predicted"] == 0 and run.firmware["gaps"]["count"] == 0


def test_a_host_stall_longer_than_the_stamps_wrap_keeps_trajectory_time_on_the_plants(tmp_path):
    """Real time: the firmware held (SIGSTOP) for 150 ms, longer than the drives' 16-bit µs stamps
    wrap (65.536 ms); the overrun skips the periods it missed. The wraps over the gap are counted
    from the master's clock — skipped periods included (counting only the cycles run,
    trajectory time fell 65.536 ms behind the plant's, and every later controller sample of a
    loaded host's run lost its plant-truth record). Now from the SYNCs' send times: wherever in the
    cycle the stall falls. Windows wide: the stall must not end the run."""
    import os
    import signal
    import time

    from runlog.reader import read_topics
    from tools.analysis.series import result_from_topics

    moving = threading.Event()

    def progress(t: float, mode: str) -> None:
        if t >= 0.5:
            moving.set()

    wide = ("firmware.tpdo_loss_ms=2000", "firmware.sync_watchdog_ms=2000", "firmware.missing_tpdo_limit=1000",
            "firmware.drive_heartbeat_timeout_ms=5000", "firmware.master_heartbeat_timeout_ms=5000")
    with Pair(tmp_path, mode="realtime", duration=1.5, rate=500, progress=progress, overrides=wide) as pair:
        assert moving.wait(60), pair.stop().firmware_stderr[-1500:]
        os.kill(pair.firmware.pid, signal.SIGSTOP)
        time.sleep(0.15)
        os.kill(pair.firmware.pid, signal.SIGCONT)
        assert pair.wait(120)
    run = pair.result
    assert run.firmware_status == 0, run.firmware_stderr
    assert run.firmware["skipped"] >= 0.15 / 0.002 - 2     # the stall's periods, skipped
    topics, _ = read_topics(run.firmware_part, {"/controller/state", "/reference"})
    topics.update(read_topics(run.plant_part, {"/plant/truth"})[0])
    state = topics["/controller/state"]
    steps = np.diff([s["t"] for s in state])
    assert steps.max() >= 0.148                             # the jump over the stall, not 150 − 65.5 ms
    # one jump: the stall is not split between the sample after it and the next (it was when the
    # stall came before the cycle's SYNC and the wraps were counted from the periods run)
    assert sorted(steps)[-2] < 0.02
    assert len(result_from_topics(topics).data) == len(state)
