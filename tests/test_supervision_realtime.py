"""Supervision in time, in real time over udp_multicast: a killed plant faults the firmware at
the first cycle past the loss window (by the firmware's own cycle records, not by how fast this
host is), a killed firmware faults the drives on their SYNC watchdog; every gap is logged."""

import re
import signal
import time
import uuid

from bus.transport import open_udp_multicast
from runlog.reader import read_topics
from tools.bench.launch import PLANT_NO_MASTER_S, private_channel, start_firmware, start_plant, stop, summary_of
from tools.bench.protocol import PROGRESS, parse_line


def _start(tmp_path, *overrides, duration=30.0):
    sets = [a for o in overrides for a in ("--set", o)]
    channel = private_channel(f"sup-{uuid.uuid4()}")
    common = [*channel, "--mode", "realtime", *sets]
    # the plant's no-master limit as the launcher sets it (a safety net): the default 10 s of wall
    # time could run out while a loaded host is still starting the firmware's interpreter
    plant = start_plant([*common, "--out", str(tmp_path / "plant.mcap"), "--no-master-timeout",
                         str(PLANT_NO_MASTER_S)])
    fw = start_firmware([*common, "--rate", "1000", "--duration", str(duration), "--progress",
                         "--out", str(tmp_path / "firmware.mcap")])
    return plant, fw, channel


def _wait_running(fw, t_s=1.0):
    """Until the firmware reports ``t_s`` of trajectory while RUNNING (its progress lines: an event;
    a fixed sleep of 4 s was outlasted by a loaded host's start-up, and the kill then fell on the
    bring-up). That the firmware was RUNNING at the kill is asserted by the cause it gives too."""
    while True:
        line = fw.stdout.readline()
        assert line, f"the firmware ended before it ran {t_s} s: {fw.communicate()[1]}"
        kind, value = parse_line(line)
        if kind == PROGRESS and value[1] == "RUNNING" and value[0] >= t_s:
            return


def _wait_emcy_of_both_drives(listener, limit_s=60.0):
    """Until both drives sent their EMCY (their fault: an event on the bus); ``limit_s`` a safety net."""
    deadline, seen = time.monotonic() + limit_s, set()
    while seen != {0x081, 0x082} and time.monotonic() < deadline:
        msg = listener.recv(0.5)
        if msg is not None and msg.arbitration_id in (0x081, 0x082):
            seen.add(msg.arbitration_id)
    return seen


# a window far above this shared host's stalls (SCHED_FIFO is throttled when the helpers' runs together
# take 95 % of a CPU), so that nothing but the kill trips it; the default is the same code path
WINDOW_MS = 300.0


def test_killed_plant_faults_at_the_first_cycle_past_the_window(tmp_path):
    plant, fw, _ = _start(tmp_path, f"firmware.tpdo_loss_ms={WINDOW_MS}", "firmware.sync_watchdog_ms=5000",
                          "firmware.rpdo_watchdog_ms=200", "firmware.drive_heartbeat_timeout_ms=5000")
    out = ""
    try:
        _wait_running(fw)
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
    plant, fw, channel = _start(tmp_path, f"firmware.sync_watchdog_ms={WINDOW_MS}", "firmware.tpdo_loss_ms=5000",
                                "firmware.drive_heartbeat_timeout_ms=5000",
                                "firmware.master_heartbeat_timeout_ms=5000")
    listener = None
    try:
        _wait_running(fw)
        group, port = channel[channel.index("--channel") + 1], int(channel[channel.index("--port") + 1])
        listener = open_udp_multicast(group, port)   # hop limit 0, as the bench's processes
        fw.send_signal(signal.SIGKILL)
        fw.wait(10)
        # the drives' trips are events on the bus (a fixed 1 s sleep after the kill stood for them)
        assert _wait_emcy_of_both_drives(listener) == {0x081, 0x082}
    finally:
        if listener is not None:
            listener.shutdown()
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
