"""Supervision in time, in real time over udp_multicast: a killed plant faults the firmware at
the first cycle past the loss window (by the firmware's own cycle records, not by how fast this
host is), a killed firmware faults the drives on their SYNC watchdog; every gap is logged."""

import re
import signal
import time
import uuid

from runlog.reader import read_topics
from tools.bench.launch import private_channel, start_firmware, start_plant, stop, summary_of


def _start(tmp_path, *overrides, duration=30.0):
    sets = [a for o in overrides for a in ("--set", o)]
    common = [*private_channel(f"sup-{uuid.uuid4()}"), "--mode", "realtime", *sets]
    plant = start_plant([*common, "--out", str(tmp_path / "plant.mcap")])
    fw = start_firmware([*common, "--rate", "1000", "--duration", str(duration),
                         "--out", str(tmp_path / "firmware.mcap")])
    return plant, fw


def _wait_running(fw):
    """Bring-up and the enable walk take well under a second; 4 s leaves room for a loaded host. That
    the firmware was RUNNING at the kill is asserted by the cause it gives (a loss while running)."""
    time.sleep(4.0)
    assert fw.poll() is None, fw.communicate()[1]


# a window far above this shared host's stalls (SCHED_FIFO is throttled when the helpers' runs together
# take 95 % of a CPU), so that nothing but the kill trips it; the default is the same code path
WINDOW_MS = 300.0


def test_killed_plant_faults_at_the_first_cycle_past_the_window(tmp_path):
    plant, fw = _start(tmp_path, f"firmware.tpdo_loss_ms={WINDOW_MS}", "firmware.sync_watchdog_ms=5000",
                       "firmware.rpdo_watchdog_ms=200", "firmware.drive_heartbeat_timeout_ms=5000")
    out = ""
    try:
        _wait_running(fw)
        time.sleep(1.0)
        plant.send_signal(signal.SIGKILL)
        out, err = fw.communicate(timeout=60)
    finally:
        stop(plant, 5)
        if fw.poll() is None:
            stop(fw, 5)
    s = summary_of(out)
    assert fw.returncode == 1, err
    assert s["mode"] == "STOPPED" and re.match(r"drive [12]: no TPDO for [\d.]+ ms \(\d+ cycles predicted; limit "
                                               rf"{WINDOW_MS:g} ms\)", s["cause"]), s["cause"]
    topics, _ = read_topics(tmp_path / "firmware.mcap", {"/firmware/cycle", "/firmware/gap"})
    cycles = {c["cycle"]: c for c in topics["/firmware/cycle"]}
    node = int(s["cause"].split()[1].rstrip(":"))
    gap = [g for g in topics["/firmware/gap"] if g["node"] == node][-1]   # open at the fault, logged at the end
    first = next(k for k, c in cycles.items() if c["sync_sent_ns"] == gap["t_ns"])
    fault = s["fault_cycle"]
    assert gap["cycles_predicted"] == sum(1 for k in cycles if first <= k <= fault)
    assert all(node in cycles[k]["missing_tpdo"] for k in cycles if first <= k <= fault)
    # the fault came at the first cycle whose loss exceeded the window: the loss one cycle earlier was within it
    # (> in ns, which the gap record floors to µs: a loss of 300.0004 ms is logged as 300000 µs)
    assert gap["length_us"] >= WINDOW_MS * 1000
    before = max(k for k in cycles if k < fault)
    if before >= first:
        step_us = (cycles[fault]["sync_sent_ns"] - cycles[before]["sync_sent_ns"]) / 1000
        assert gap["length_us"] - step_us <= WINDOW_MS * 1000 + 1
    assert s["gaps"]["count"] >= 1 and s["gaps"]["max_us"] >= gap["length_us"]


def test_killed_firmware_faults_the_drives_on_their_sync_watchdog(tmp_path):
    plant, fw = _start(tmp_path, f"firmware.sync_watchdog_ms={WINDOW_MS}", "firmware.tpdo_loss_ms=5000",
                       "firmware.drive_heartbeat_timeout_ms=5000", "firmware.master_heartbeat_timeout_ms=5000")
    try:
        _wait_running(fw)
        time.sleep(1.0)
        fw.send_signal(signal.SIGKILL)
        fw.wait(10)
        time.sleep(1.0)
    finally:
        out, _ = stop(plant, 10)
        if fw.poll() is None:
            stop(fw, 5)
    s = summary_of(out)
    assert sorted(s["faulted"]) == [1, 2]
    assert all(d["watchdog_trips"] >= 1 for d in s["drives"].values())
    topics, _ = read_topics(tmp_path / "plant.mcap", {"/plant/log"})
    trips = [r["message"] for r in topics["/plant/log"] if "no SYNC for" in r["message"]]
    assert len(trips) == 2
    for text in trips:
        ms = float(re.search(r"no SYNC for ([\d.]+) ms", text).group(1))
        # the window written to 0x2003 (firmware.sync_watchdog_ms); the drive trips strictly past it,
        # and the message rounds to 0.1 ms (300.04 ms reads "300.0")
        assert ms >= WINDOW_MS
